"""Rig maps against physical facts, not against themselves.

The rigs here are typed in by hand: a T-pose in centimetres with +X the character's left,
+Y up and +Z forward, joint names from each preset's JSON, random local joint frames. They
do not come from the rig map's own reference pose (tests/rigs.py builds its rigs from it,
so a mirrored or turned reference would go unnoticed there). Expectations:

- a pose with the left arm hanging down, the right thigh raised forward and the body
  turned keeps every mapped bone's world direction on LaFAN1 (2 deg), the hip midpoint's
  path (scaled by leg length, 0.5 cm), and so the left hand is down on the character's left;
- the same back from LaFAN1 onto the rig;
- the stored calibrations are what they claim: LaFAN1's explicit axes put its own offsets in
  the canonical T-pose, and Bandai's stored pose is frame 0 of the clip it names;
- a real Bandai walk converted onto LaFAN1 keeps its bone directions and its hip path.
"""
from __future__ import annotations

import json
import tarfile
from pathlib import Path

import numpy as np
import pytest

import usdinbetween.interchange.rigmap as _rigmap_pkg
from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.rigmap import RigMap
from usdinbetween.interchange.skeleton import Skeleton, lafan1

from conftest_shared import BANDAI

PRESETS = Path(_rigmap_pkg.__file__).resolve().parent / "presets"
LAFAN = lafan1().names
PARENT = {"Hips": None, "LeftUpLeg": "Hips", "LeftLeg": "LeftUpLeg", "LeftFoot": "LeftLeg", "LeftToe": "LeftFoot",
          "RightUpLeg": "Hips", "RightLeg": "RightUpLeg", "RightFoot": "RightLeg", "RightToe": "RightFoot",
          "Spine": "Hips", "Spine1": "Spine", "Spine2": "Spine1", "Neck": "Spine2", "Head": "Neck",
          "LeftShoulder": "Spine2", "LeftArm": "LeftShoulder", "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm",
          "RightShoulder": "Spine2", "RightArm": "RightShoulder", "RightForeArm": "RightArm", "RightHand": "RightForeArm"}
# A T-pose typed in by hand: +X left, +Y up, +Z forward, cm.
TPOSE = {"Hips": (0, 95, 0), "LeftUpLeg": (9, 90, 0), "LeftLeg": (9, 50, 1.5), "LeftFoot": (9, 9, -1),
         "LeftToe": (9, 2, 13), "Spine": (0, 105, -1), "Spine1": (0, 118, -1), "Spine2": (0, 131, -1),
         "Neck": (0, 150, -1), "Head": (0, 160, 0), "LeftShoulder": (3, 146, -1), "LeftArm": (17, 146, -1),
         "LeftForeArm": (45, 146, -1), "LeftHand": (71, 146, -1)}
for _n, _p in list(TPOSE.items()):
    if _n.startswith("Left"):
        TPOSE["Right" + _n[4:]] = (-_p[0], _p[1], _p[2])
# The bone that leaves each joint ends at this joint (the chains above).
# (Hips has none here: its orientation is the body frame, and the spine's start above the
# hip joints differs from rig to rig.)
CHILD = {p: c for c, p in PARENT.items() if p is not None and p != "Hips" and not (p == "Spine2" and c != "Neck")}


def presets_rest():
    out = []
    for f in sorted(PRESETS.glob("*.json")):
        d = json.loads(f.read_text())
        if d.get("calibration", "rest") == "rest":
            out.append(d["name"])
    return out


def rig_for(preset: str, rng):
    """The hand-typed T-pose rig with the preset's joint names (first spelling, prefixes of
    strip_prefixes added), absent joints left out, random local frames."""
    d = json.loads((PRESETS / f"{preset}.json").read_text())
    prefix = "mixamorig:" if d.get("strip_prefixes") else ""
    names, lafan_of = [], {}
    for n in LAFAN:
        spell = d["joints"].get(n) or []
        if spell:
            names.append(prefix + spell[0])
            lafan_of[prefix + spell[0]] = n
    parents = []
    for rn in names:
        p = PARENT[lafan_of[rn]]
        while p is not None and not d["joints"].get(p):
            p = PARENT[p]
        parents.append(-1 if p is None else names.index(prefix + d["joints"][p][0]))
    pos = np.array([TPOSE[lafan_of[n]] for n in names], float)
    F = quat.normalize(rng.normal(size=(len(names), 4)))
    offsets, rest = np.zeros((len(names), 3)), np.zeros((len(names), 4))
    for j, p in enumerate(parents):
        if p < 0:
            offsets[j], rest[j] = pos[j], F[j]
        else:
            offsets[j] = quat.inv_rotate(F[p], pos[j] - pos[p])
            rest[j] = quat.mul(quat.inv(F[p]), F[j])
    return Skeleton(names, parents, offsets, rest_rotations=rest, name=preset), lafan_of


def axis_angle(deg, axis):
    return quat.from_angle_axis(np.radians(deg), np.asarray(axis, float))


def posed_clip(sk, lafan_of, T=12, rng=None):
    """World-space deltas from the rest (T-)pose: the left arm lowered to hang down, the
    right thigh raised forward, small random bends everywhere, the body turning about Y
    and walking forward. Joints keep their parent's delta unless given one."""
    rng = rng or np.random.default_rng(0)
    J = len(sk)
    grest, prest = fk(sk.rest_rotations, sk.offsets, sk.parents)
    idx = {lafan_of[n]: i for i, n in enumerate(sk.names)}
    rot = np.zeros((T, J, 4))
    pos = np.repeat(sk.offsets[None], T, 0)
    for t in range(T):
        s = t / (T - 1)
        D = {"LeftArm": axis_angle(-80 * s - 5, [0, 0, 1]), "RightUpLeg": axis_angle(-60 * s - 5, [1, 0, 0])}
        for n in ("Spine", "Neck", "LeftForeArm", "RightLeg", "LeftLeg", "RightArm"):
            if n in idx:
                D[n] = quat.normalize(quat.from_scaled_angle_axis(rng.normal(0, 0.15, 3)))
        yaw = axis_angle(40 * s, [0, 1, 0])
        G = np.zeros((J, 4))
        for j in range(J):
            p = sk.parents[j]
            own = D.get(lafan_of[sk.names[j]])
            if p < 0:
                d = yaw
            else:
                d = quat.mul(G[p], quat.inv(grest[p]))   # the parent's world delta
                if own is not None:
                    d = quat.mul(d, own)
            G[j] = quat.mul(d, grest[j])
        for j in range(J):
            p = sk.parents[j]
            rot[t, j] = G[j] if p < 0 else quat.mul(quat.inv(G[p]), G[j])
        pos[t, 0] = sk.offsets[0] + np.array([0, 0, 60 * s])
    return Clip(sk, quat.unroll(rot), pos, fps=30)


def bone_dirs(gpos, index_of):
    """{joint: unit world direction of its bone (joint -> chain child)} for the joints
    present in ``index_of`` (LaFAN1 name -> index), skipping absent ones along the chain."""
    out = {}
    for n, i in index_of.items():
        c = CHILD.get(n)
        while c is not None and c not in index_of:
            c = CHILD.get(c)
        if c is None:
            continue
        v = gpos[..., index_of[c], :] - gpos[..., i, :]
        out[(n, c)] = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return out


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))


def check_same_motion(src_pos, src_index, dst_pos, dst_index, scale, tol_deg=2.0, tol_cm=0.5):
    """Bone directions and the scaled hip-midpoint path agree."""
    a, b = bone_dirs(src_pos, src_index), bone_dirs(dst_pos, dst_index)
    common = set(a) & set(b)
    assert len(common) >= 14, sorted(common)
    worst = max(((float(angle_deg(a[k], b[k]).max()), k) for k in common))
    assert worst[0] < tol_deg, worst
    # the pelvis: the direction from the right hip joint to the left one (the hips' own turn)
    def across(p, i):
        v = p[:, i["LeftUpLeg"]] - p[:, i["RightUpLeg"]]
        return v / np.linalg.norm(v, axis=-1, keepdims=True)
    pelvis = float(angle_deg(across(src_pos, src_index), across(dst_pos, dst_index)).max())
    assert pelvis < tol_deg, ("pelvis", pelvis)
    mid_s = 0.5 * (src_pos[:, src_index["LeftUpLeg"]] + src_pos[:, src_index["RightUpLeg"]])
    mid_d = 0.5 * (dst_pos[:, dst_index["LeftUpLeg"]] + dst_pos[:, dst_index["RightUpLeg"]])
    assert np.abs((mid_s - mid_s[:1]) * scale - (mid_d - mid_d[:1])).max() < tol_cm
    return worst[0]


def leg_length(p, index):
    return sum(np.linalg.norm(p[index[s + b]] - p[index[s + c]]) for s in ("Left", "Right")
               for b, c in (("UpLeg", "Leg"), ("Leg", "Foot"))) / 2


@pytest.mark.parametrize("preset", presets_rest())
def test_preset_keeps_the_physical_pose_on_lafan1(preset):
    rng = np.random.default_rng(1)
    sk, lafan_of = rig_for(preset, rng)
    rm = RigMap.build(sk, preset)
    clip = posed_clip(sk, lafan_of, rng=rng)
    _, ps = fk(clip.rotations, clip.positions, sk.parents)
    src_index = {lafan_of[n]: i for i, n in enumerate(sk.names)}
    on = rm.to_lafan1(clip)
    _, pl = fk(on.rotations, on.positions, on.skeleton.parents)
    lidx = {n: i for i, n in enumerate(LAFAN)}
    _, tp = fk(quat.identity((22,)), lafan1().offsets, lafan1().parents)
    scale = leg_length(tp, lidx) / leg_length(np.array([TPOSE[n] for n in LAFAN], float), lidx)
    check_same_motion(ps, src_index, pl, lidx, scale)
    # physical facts on the last frame, turned back by the known 40 deg: the left hand hangs
    # down on the character's left, the right hand is level on its right, the right knee is
    # forward, the head is up
    p = quat.inv_rotate(axis_angle(40, [0, 1, 0]), pl[-1] - pl[-1, 0])
    L = lambda n: p[lidx[n]]  # noqa: E731
    arm = np.linalg.norm(L("LeftForeArm") - L("LeftArm")) + np.linalg.norm(L("LeftHand") - L("LeftForeArm"))
    assert L("LeftHand")[0] > 5 and L("LeftArm")[1] - L("LeftHand")[1] > 0.8 * arm
    assert L("RightHand")[0] < -0.8 * arm
    assert L("RightLeg")[2] - L("RightUpLeg")[2] > 0.5 * np.linalg.norm(L("RightLeg") - L("RightUpLeg"))
    assert L("Head")[1] > L("Neck")[1] > L("Hips")[1] > L("LeftLeg")[1]
    assert L("LeftUpLeg")[0] > 0 > L("RightUpLeg")[0]


@pytest.mark.parametrize("preset", presets_rest())
def test_preset_carries_lafan1_back_onto_the_rig(preset):
    rng = np.random.default_rng(2)
    sk, lafan_of = rig_for(preset, rng)
    rm = RigMap.build(sk, preset)
    on = rm.to_lafan1(posed_clip(sk, lafan_of, rng=rng))
    back = rm.from_lafan1(on)
    _, pl = fk(on.rotations, on.positions, on.skeleton.parents)
    _, pb = fk(back.rotations, back.positions, sk.parents)
    lidx = {n: i for i, n in enumerate(LAFAN)}
    check_same_motion(pl, lidx, pb, {lafan_of[n]: i for i, n in enumerate(sk.names)}, 1.0 / rm.scale)


def test_lafan1_axes_are_the_canonical_tpose():
    """LaFAN1's stored explicit axes put LaFAN1's own offsets into the T-pose they claim:
    facing +Z, left on +X, legs down, arms out, feet forward."""
    sk = lafan1()
    axes = json.loads((PRESETS / "lafan1.json").read_text())["calibration"]["axes"]
    vec = {"+X": [1, 0, 0], "-X": [-1, 0, 0], "+Y": [0, 1, 0], "-Y": [0, -1, 0], "+Z": [0, 0, 1], "-Z": [0, 0, -1]}
    G = np.zeros((22, 4))
    for j, n in enumerate(sk.names):    # the rotation whose columns are the stated x and z axes
        x, z = np.array(vec[axes[n]["x"]], float), np.array(vec[axes[n]["z"]], float)
        G[j] = quat.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))
    p = np.zeros((22, 3))
    for j in range(1, 22):
        p[j] = p[sk.parents[j]] + quat.rotate(G[sk.parents[j]], sk.offsets[j])
    i = {n: k for k, n in enumerate(sk.names)}
    expected = {"LeftUpLeg": [0, -1, 0], "LeftLeg": [0, -1, 0], "LeftFoot": [0, 0, 1], "Spine": [0, 1, 0],
                "Spine1": [0, 1, 0], "Spine2": [0, 1, 0], "Neck": [0, 1, 0], "LeftShoulder": [1, 0, 0],
                "LeftArm": [1, 0, 0], "LeftForeArm": [1, 0, 0], "RightArm": [-1, 0, 0], "RightForeArm": [-1, 0, 0],
                "RightUpLeg": [0, -1, 0], "RightLeg": [0, -1, 0], "RightFoot": [0, 0, 1]}
    for n, d in expected.items():
        c = CHILD[n]
        v = (p[i[c]] - p[i[n]]) / np.linalg.norm(p[i[c]] - p[i[n]])
        assert angle_deg(v, np.array(d, float)) < 35, (n, v)     # real capture bones are not straight
    assert p[i["LeftUpLeg"]][0] > 0 > p[i["RightUpLeg"]][0] and p[i["LeftHand"]][0] > 40
    assert p[i["Head"]][1] > p[i["Hips"]][1] + 40 and p[i["LeftToe"]][2] > p[i["LeftFoot"]][2]


# ------------------------------------------------------------------ real data

def bandai_clip(tmp_path, name):
    arch = BANDAI / f"{name.split('/')[0]}.tar.xz"
    if not arch.exists():
        pytest.skip(f"Bandai Namco data not found at {BANDAI} (the shared data folder beside the checkout)")
    from usdinbetween.interchange.bvh import read_bvh
    with tarfile.open(arch) as tf:
        data = tf.extractfile(tf.getmember(name)).read()
    out = tmp_path / Path(name).name
    out.write_bytes(data)
    return read_bvh(out)


def test_bandai_calibration_pose_is_the_frame_it_names(tmp_path):
    d = json.loads((PRESETS / "bandai.json").read_text())
    stem, _, frame = d["calibration_source"].partition(" frame ")
    dataset = stem.split("_")[0]
    clip = bandai_clip(tmp_path, f"{dataset}/{stem}.bvh")
    f = int(frame)
    for n, q in d["calibration_pose"].items():
        got = clip.rotations[f, clip.skeleton.index(n)]
        q = np.array(q, float)
        s = 1.0 if np.dot(got, q) >= 0 else -1.0
        assert np.abs(got - s * q).max() < 2e-6, (n, got, q)


def test_real_bandai_walk_keeps_its_bone_directions_on_lafan1(tmp_path):
    clip = bandai_clip(tmp_path, "dataset-1/dataset-1_walk_normal_001.bvh").slice(0, 200)
    rm = RigMap.build(clip.skeleton, None, calibration_pose=clip.rotations[0])
    assert rm.preset == "bandai"
    on = rm.to_lafan1(clip)
    _, ps = fk(clip.rotations, clip.positions, clip.skeleton.parents)
    _, pl = fk(on.rotations, on.positions, on.skeleton.parents)
    src_index = {n: rm.mapping[n] for n in LAFAN if rm.mapping.get(n) is not None}
    worst = check_same_motion(ps, src_index, pl, {n: i for i, n in enumerate(LAFAN)}, rm.scale, tol_deg=2.0,
                              tol_cm=0.5)
    print(f"largest bone direction difference on the real walk: {worst:.2f} deg")
