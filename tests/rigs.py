"""Synthetic rigs for the tests: engine-style skeletons built from a pose of joint
positions with arbitrary per-joint local frames (so rest orientations differ from
LaFAN1's), in a T-pose or an A-pose."""
from __future__ import annotations

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.skeleton import Skeleton, lafan1

LAFAN_T_POSITIONS = None


def lafan1_tpose_positions(scale=1.0):
    """LaFAN1 joint positions in the canonical T-pose (+X left, +Y up, +Z forward)."""
    from usdinbetween.interchange.rigmap import RigMap
    sk = lafan1()
    rm = RigMap.build(sk, "lafan1")
    local = quat.normalize(np.concatenate([rm.target_ref[:1], quat.mul(quat.inv(rm.target_ref[sk.parents[1:]]), rm.target_ref[1:])]))
    _, p = fk(local, sk.offsets, sk.parents)
    return p * scale


def rig_from_positions(names, parents, positions, rng, frames="random") -> Skeleton:
    """A skeleton whose rest pose puts joints at ``positions`` with random local frames."""
    J = len(names)
    F = quat.normalize(rng.normal(size=(J, 4))) if frames == "random" else quat.identity((J,))
    offsets = np.zeros((J, 3))
    rest = np.zeros((J, 4))
    for j in range(J):
        p = parents[j]
        if p < 0:
            offsets[j] = positions[j]
            rest[j] = F[j]
        else:
            offsets[j] = quat.inv_rotate(F[p], positions[j] - positions[p])
            rest[j] = quat.mul(quat.inv(F[p]), F[j])
    return Skeleton(names, parents, offsets, rest_rotations=rest, name="synthetic")


def _arm_down(pos, names, angle_deg):
    """Lower both arms about the shoulder joint (A-pose) by ``angle_deg``."""
    pos = pos.copy()
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        pivot = pos[names.index(side + "Arm")]
        q = quat.from_angle_axis(np.radians(angle_deg) * sgn, [0, 0, -1.0])
        for part in ("Arm", "ForeArm", "Hand"):
            i = names.index(side + part)
            pos[i] = pivot + quat.rotate(q, pos[i] - pivot)
    return pos


def mixamo_rig(rng, spelling="mixamorig:", frames="random"):
    """Mixamo-named rig in a T-pose rest; ``frames="identity"`` makes the zero pose the
    T-pose, as in a BVH export (BVH has no rest rotations)."""
    sk = lafan1()
    pos = lafan1_tpose_positions(0.9)
    names = [spelling + ("LeftToeBase" if n == "LeftToe" else "RightToeBase" if n == "RightToe" else n) for n in sk.names]
    return rig_from_positions(names, list(sk.parents), pos, rng, frames=frames)


def ue5_rig(rng, a_pose=45.0):
    """UE5 Manny-named rig: root above pelvis, spine_01..05, neck_01..02, A-pose rest."""
    sk = lafan1()
    base = _arm_down(lafan1_tpose_positions(1.1), sk.names, a_pose)
    P = {n: base[i] for i, n in enumerate(sk.names)}
    rows = [("root", None, np.array([0.0, 0.0, 0.0])), ("pelvis", "root", P["Hips"])]
    sides = {"Left": "l", "Right": "r"}
    for side, s in sides.items():
        rows += [(f"thigh_{s}", "pelvis", P[side + "UpLeg"]), (f"calf_{s}", f"thigh_{s}", P[side + "Leg"]),
                 (f"foot_{s}", f"calf_{s}", P[side + "Foot"]), (f"ball_{s}", f"foot_{s}", P[side + "Toe"])]
    sp = [P["Spine"], 0.5 * (P["Spine"] + P["Spine1"]), P["Spine1"], 0.5 * (P["Spine1"] + P["Spine2"]), P["Spine2"]]
    parent = "pelvis"
    for k, p in enumerate(sp, 1):
        rows.append((f"spine_0{k}", parent, p))
        parent = f"spine_0{k}"
    rows += [("neck_01", "spine_05", P["Neck"]), ("neck_02", "neck_01", 0.5 * (P["Neck"] + P["Head"])), ("head", "neck_02", P["Head"])]
    for side, s in sides.items():
        rows += [(f"clavicle_{s}", "spine_05", P[side + "Shoulder"]), (f"upperarm_{s}", f"clavicle_{s}", P[side + "Arm"]),
                 (f"lowerarm_{s}", f"upperarm_{s}", P[side + "ForeArm"]), (f"hand_{s}", f"lowerarm_{s}", P[side + "Hand"]),
                 (f"index_01_{s}", f"hand_{s}", P[side + "Hand"] + np.array([8.0 if s == 'l' else -8.0, 0, 0]))]
    rows += [("ik_foot_root", "root", np.zeros(3))]
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    return rig_from_positions(names, parents, np.array([r[2] for r in rows]), rng)


def bandai_shaped_rig(rng):
    """Bandai-named rig with joint_Root above Hips and no Spine1."""
    sk = lafan1()
    base = lafan1_tpose_positions(0.95)
    P = {n: base[i] for i, n in enumerate(sk.names)}
    rows = [("joint_Root", None, np.zeros(3)), ("Hips", "joint_Root", P["Hips"]), ("Spine", "Hips", P["Spine"]),
            ("Chest", "Spine", P["Spine2"]), ("Neck", "Chest", P["Neck"]), ("Head", "Neck", P["Head"])]
    for side, s in (("Left", "L"), ("Right", "R")):
        rows += [(f"Shoulder_{s}", "Chest", P[side + "Shoulder"]), (f"UpperArm_{s}", f"Shoulder_{s}", P[side + "Arm"]),
                 (f"LowerArm_{s}", f"UpperArm_{s}", P[side + "ForeArm"]), (f"Hand_{s}", f"LowerArm_{s}", P[side + "Hand"])]
    for side, s in (("Left", "L"), ("Right", "R")):
        rows += [(f"UpperLeg_{s}", "Hips", P[side + "UpLeg"]), (f"LowerLeg_{s}", f"UpperLeg_{s}", P[side + "Leg"]),
                 (f"Foot_{s}", f"LowerLeg_{s}", P[side + "Foot"]), (f"Toes_{s}", f"Foot_{s}", P[side + "Toe"])]
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    return rig_from_positions(names, parents, np.array([r[2] for r in rows]), rng)


def random_lafan1_motion(rng, T=40, amplitude=0.6, absorb_spine1=False):
    """A smooth random LaFAN1 clip around the canonical T-pose. With ``absorb_spine1``
    Spine1's world-space change is the slerp midpoint of Spine's and Spine2's (the
    motion a rig without Spine1 can represent exactly)."""
    from usdinbetween.interchange.clip import Clip
    from usdinbetween.interchange.kinematics import local_from_global_rotations
    from usdinbetween.interchange.rigmap import RigMap
    sk = lafan1()
    ref = RigMap.build(sk, "lafan1").target_ref
    J = len(sk)
    t = np.linspace(0, 1, T)[:, None, None]
    w = rng.normal(size=(1, J, 3)) * amplitude
    ph = rng.uniform(0, 2 * np.pi, size=(1, J, 3))
    aa = w * np.sin(2 * np.pi * t + ph)
    local_ref = local_from_global_rotations(ref, sk.parents)
    local = quat.mul(local_ref[None], quat.from_scaled_angle_axis(aa))
    if absorb_spine1:
        from usdinbetween.interchange.kinematics import fk as _fk
        G, _ = _fk(local, sk.offsets, sk.parents)
        s, s1, s2 = (sk.index(n) for n in ("Spine", "Spine1", "Spine2"))
        d0 = quat.mul_inv(G[:, s], ref[s])
        d2 = quat.mul_inv(G[:, s2], ref[s2])
        G[:, s1] = quat.mul(quat.slerp(d0, d2, 0.5), ref[s1])
        local = local_from_global_rotations(G, sk.parents)
    root = np.stack([np.sin(t[:, 0, 0] * 3) * 50, 90 + 3 * np.cos(t[:, 0, 0] * 5), t[:, 0, 0] * 200], axis=-1)
    return Clip.from_root(sk, quat.unroll(local), root, fps=30)
