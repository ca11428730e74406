"""Joints inside a limb bone (Rigify's B-bone segments ``DEF-thigh.L.001``, Daz Genesis'
``lThighTwist`` / ``lShldrTwist``, a metatarsal) are rigid with the bone: carried back from
LaFAN1, each limb of the rig points where LaFAN1's limb points. They used to take a share
of the next joint's rotation, which bent the thigh in its middle and moved the knee: every
fill on these rigs was refused (foot 14-20 cm from the model's pose), found by QA."""
import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import RigMap

import rigs

LIMBS = [(s + a, s + b) for s in ("Left", "Right") for a, b in
         (("UpLeg", "Leg"), ("Leg", "Foot"), ("Foot", "Toe"), ("Arm", "ForeArm"), ("ForeArm", "Hand"))]


@pytest.mark.parametrize("make", [rigs.rigify_rig, rigs.genesis_rig], ids=["rigify", "genesis8"])
def test_limbs_point_where_lafan1_limbs_point(make):
    sk, expected = make(np.random.default_rng(3))
    rm = RigMap.build(sk)
    walk = read_bvh("samples/walk_lafan1.bvh")
    on_rig = rm.from_lafan1(walk)
    _, p_l = clip_fk(walk)
    _, p_r = clip_fk(on_rig)
    names = walk.skeleton.names
    worst = 0.0
    for a, b in LIMBS:
        dl = p_l[:, names.index(b)] - p_l[:, names.index(a)]
        dr = p_r[:, sk.names.index(expected[b])] - p_r[:, sk.names.index(expected[a])]
        cos = np.sum(dl * dr, -1) / (np.linalg.norm(dl, axis=-1) * np.linalg.norm(dr, axis=-1))
        worst = max(worst, float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max()))
    assert worst < 1.0, worst          # degrees between the rig's limb and LaFAN1's, any frame


def test_chain_ends_on_a_rig_with_its_own_joint_axes():
    """A rig with arbitrary joint axes (glTF and USD rigs: the hands, toes and head are
    leaves with no End Site), standing in LaFAN1's canonical T-pose, and the sample walk
    expressed on it exactly (each joint's world rotation is LaFAN1's times a constant turn
    of its own axes). Carried onto LaFAN1 it must be the capture again, leaves included.
    The leaves' bones were read in their parents' axes: the hands came out 100-140 deg off."""
    from usdinbetween.interchange.kinematics import fk, local_from_global_rotations
    from usdinbetween.interchange.skeleton import Skeleton, lafan1
    rng = np.random.default_rng(11)
    lf = lafan1()
    walk = read_bvh("samples/walk_lafan1.bvh")
    tpose = RigMap.build(rigs.opaque(rigs.mixamo_rig(np.random.default_rng(0)))).target_ref   # LaFAN1 in the T-pose
    _, p_t = fk(local_from_global_rotations(tpose, lf.parents), lf.offsets, lf.parents)
    J = len(lf)
    C = quat.normalize(rng.normal(size=(J, 4)))                    # each joint's own axes
    R = quat.mul(tpose, C)                                          # the rig's rest: the T-pose in its axes
    parents = np.asarray(lf.parents)
    # one extra joint (a pectoral helper on the chest) keeps it off the exact LaFAN1 path
    names = [f"j{i}" for i in range(J + 1)]
    chest = lf.index("Spine2")
    par = np.concatenate([parents, [chest]])
    pos_t = np.concatenate([p_t, [p_t[chest] + np.array([6.0, -4.0, 9.0])]])
    Rr = np.concatenate([R, R[chest:chest + 1]])
    offs = np.array([pos_t[j] if par[j] < 0 else quat.inv_rotate(Rr[par[j]], pos_t[j] - pos_t[par[j]]) for j in range(J + 1)])
    rig = Skeleton(names, par, offs, rest_rotations=local_from_global_rotations(Rr, par), name="own_axes")
    g, p = fk(walk.rotations, walk.positions, lf.parents)
    G = np.concatenate([quat.mul(g, C[None]), quat.mul(g[:, chest], C[chest])[:, None]], axis=1)
    loc = local_from_global_rotations(G, par)
    pos = np.repeat(offs[None], walk.num_frames, axis=0)
    pos[:, 0] = p[:, 0]
    from usdinbetween.interchange.clip import Clip
    on_rig = Clip(rig, loc, pos, fps=walk.fps)
    back = RigMap.build(rig).to_lafan1(on_rig)
    for n in ("LeftHand", "RightHand", "LeftToe", "RightToe", "Head"):
        err = np.degrees(quat.angle(back.rotations[:, lf.index(n)], walk.rotations[:, lf.index(n)])).max()
        assert err < 2.0, (n, err)
