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


# --------------------------------------------------------------------------------------
# Rig conventions built from their published joint lists (names, hierarchy, extra joints)
# on LaFAN1's T-pose proportions, for the structure matcher's tests. Each builder returns
# (skeleton, expected map {LaFAN1 joint: rig joint or None}).

def _tpose(scale):
    sk = lafan1()
    base = lafan1_tpose_positions(scale)
    return {n: base[i] for i, n in enumerate(sk.names)}


def _lerp(a, b, t):
    return a + (b - a) * t


def rig_from_rows(rows, rng, frames="random", name="synthetic") -> Skeleton:
    """``rows``: (name, parent name or None, world position in the rest pose)."""
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    sk = rig_from_positions(names, parents, np.array([r[2] for r in rows], float), rng, frames=frames)
    sk.name = name
    return sk


def _fingers(rows, hand, pos, side, fmt, n_fingers=5, segs=3, s=1.0):
    """Finger chains below ``hand`` pointing along the arm (+-X), spread in Z."""
    out = []
    for f in range(n_fingers):
        z = (f - 1.5) * 2.0 * s
        p = pos + np.array([side * (3.0 if f == 0 else 9.0) * s, -1.0 * s if f == 0 else 0.0, z + (4.0 * s if f == 0 else 0.0)])
        parent = hand
        for k in range(segs):
            n = fmt.format(f=f, k=k)
            out.append((n, parent, p.copy()))
            parent = n
            p = p + np.array([side * (2.5 - 0.4 * f) * s, 0, 0])
    rows += out


UP = np.array([0.0, 1.0, 0.0])
FWD = np.array([0.0, 0.0, 1.0])


def biped_rig(rng, s=1.0):
    """3ds Max Biped (Character Studio, default structure): Bip01 > Bip01 Pelvis > legs and
    spine; the clavicles hang from Bip01 Neck (so the neck is the chest where the arms
    branch: LaFAN1 Spine2; LaFAN1 Neck has no joint); nubs end the chains; twist bones."""
    P = _tpose(s)
    rows = [("Bip01", None, P["Hips"] * np.array([1, 0, 1])), ("Bip01 Pelvis", "Bip01", P["Hips"]),
            ("Bip01 Footsteps", "Bip01", P["Hips"] * np.array([1, 0, 1])),
            ("Bip01 Spine", "Bip01 Pelvis", P["Spine"]), ("Bip01 Spine1", "Bip01 Spine", P["Spine1"]),
            ("Bip01 Spine2", "Bip01 Spine1", P["Spine2"]), ("Bip01 Neck", "Bip01 Spine2", P["Neck"]),
            ("Bip01 Head", "Bip01 Neck", P["Head"]), ("Bip01 HeadNub", "Bip01 Head", P["Head"] + UP * 18 * s)]
    for side, L, sg in (("Left", "L", 1), ("Right", "R", -1)):
        rows += [(f"Bip01 {L} Thigh", "Bip01 Pelvis", P[side + "UpLeg"]), (f"Bip01 {L} Calf", f"Bip01 {L} Thigh", P[side + "Leg"]),
                 (f"Bip01 {L} Foot", f"Bip01 {L} Calf", P[side + "Foot"]), (f"Bip01 {L} Toe0", f"Bip01 {L} Foot", P[side + "Toe"]),
                 (f"Bip01 {L} Toe0Nub", f"Bip01 {L} Toe0", P[side + "Toe"] + FWD * 4 * s),
                 (f"Bip01 {L} Clavicle", "Bip01 Neck", P[side + "Shoulder"]),
                 (f"Bip01 {L} UpperArm", f"Bip01 {L} Clavicle", P[side + "Arm"]),
                 (f"Bip01 {L} UpArmTwist", f"Bip01 {L} UpperArm", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.5)),
                 (f"Bip01 {L} Forearm", f"Bip01 {L} UpperArm", P[side + "ForeArm"]),
                 (f"Bip01 {L} ForeTwist", f"Bip01 {L} Forearm", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (f"Bip01 {L} Hand", f"Bip01 {L} Forearm", P[side + "Hand"])]
        _fingers(rows, f"Bip01 {L} Hand", P[side + "Hand"], sg, f"Bip01 {L} Finger{{f}}{{k}}", s=s)
    sk = rig_from_rows(rows, rng, name="biped")
    exp = {"Hips": "Bip01 Pelvis", "Spine": "Bip01 Spine", "Spine1": "Bip01 Spine2", "Spine2": "Bip01 Neck", "Neck": None,
           "Head": "Bip01 Head"}
    for side, L in (("Left", "L"), ("Right", "R")):
        exp.update({side + "UpLeg": f"Bip01 {L} Thigh", side + "Leg": f"Bip01 {L} Calf", side + "Foot": f"Bip01 {L} Foot",
                    side + "Toe": f"Bip01 {L} Toe0", side + "Shoulder": f"Bip01 {L} Clavicle", side + "Arm": f"Bip01 {L} UpperArm",
                    side + "ForeArm": f"Bip01 {L} Forearm", side + "Hand": f"Bip01 {L} Hand"})
    return sk, exp


def humanik_rig(rng, s=1.0, ns="Character1_"):
    """Maya HumanIK: Reference > Hips; Spine..Spine3; Neck, Neck1, Head; roll bones beside
    the limb segments (LeftArmRoll, LeftForeArmRoll, LeftUpLegRoll, LeftLegRoll)."""
    P = _tpose(s)
    c = ns
    rows = [(c + "Reference", None, P["Hips"] * np.array([1, 0, 1])), (c + "Hips", c + "Reference", P["Hips"]),
            (c + "Spine", c + "Hips", P["Spine"]), (c + "Spine1", c + "Spine", P["Spine1"]),
            (c + "Spine2", c + "Spine1", _lerp(P["Spine1"], P["Spine2"], 0.5)), (c + "Spine3", c + "Spine2", P["Spine2"]),
            (c + "Neck", c + "Spine3", P["Neck"]), (c + "Neck1", c + "Neck", _lerp(P["Neck"], P["Head"], 0.5)),
            (c + "Head", c + "Neck1", P["Head"])]
    for side, sg in (("Left", 1), ("Right", -1)):
        rows += [(c + side + "UpLeg", c + "Hips", P[side + "UpLeg"]), (c + side + "Leg", c + side + "UpLeg", P[side + "Leg"]),
                 (c + side + "UpLegRoll", c + side + "UpLeg", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.5)),
                 (c + side + "Foot", c + side + "Leg", P[side + "Foot"]),
                 (c + side + "LegRoll", c + side + "Leg", _lerp(P[side + "Leg"], P[side + "Foot"], 0.5)),
                 (c + side + "ToeBase", c + side + "Foot", P[side + "Toe"]),
                 (c + side + "Shoulder", c + "Spine3", P[side + "Shoulder"]), (c + side + "Arm", c + side + "Shoulder", P[side + "Arm"]),
                 (c + side + "ArmRoll", c + side + "Arm", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.5)),
                 (c + side + "ForeArm", c + side + "Arm", P[side + "ForeArm"]),
                 (c + side + "ForeArmRoll", c + side + "ForeArm", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (c + side + "Hand", c + side + "ForeArm", P[side + "Hand"])]
        _fingers(rows, c + side + "Hand", P[side + "Hand"], sg, c + side + "Hand{f}{k}", s=s)
    sk = rig_from_rows(rows, rng, name="humanik")
    exp = {n: c + n for n in lafan1().names}
    exp.update({"LeftToe": c + "LeftToeBase", "RightToe": c + "RightToeBase", "Spine2": c + "Spine3"})
    return sk, exp


def character_creator_rig(rng, s=1.0, face=(1.0, 5.0)):
    """Reallusion Character Creator (CC3/CC4): CC_Base_BoneRoot > CC_Base_Hip > CC_Base_Pelvis
    (legs) and CC_Base_Waist > Spine01 > Spine02 (arms, two neck twists, breasts, ribs);
    twist and share bones beside the limb segments; a facial root under the head, ``face``
    = (up, forward) cm from it."""
    P = _tpose(s)
    rows = [("CC_Base_BoneRoot", None, P["Hips"] * np.array([1, 0, 1])), ("CC_Base_Hip", "CC_Base_BoneRoot", P["Hips"]),
            ("CC_Base_Pelvis", "CC_Base_Hip", P["Hips"]), ("CC_Base_Waist", "CC_Base_Hip", P["Spine"]),
            ("CC_Base_Spine01", "CC_Base_Waist", P["Spine1"]), ("CC_Base_Spine02", "CC_Base_Spine01", P["Spine2"]),
            ("CC_Base_NeckTwist01", "CC_Base_Spine02", P["Neck"]),
            ("CC_Base_NeckTwist02", "CC_Base_NeckTwist01", _lerp(P["Neck"], P["Head"], 0.5)),
            ("CC_Base_Head", "CC_Base_NeckTwist02", P["Head"]),
            ("CC_Base_FacialBone", "CC_Base_Head", P["Head"] + (UP * face[0] + FWD * face[1]) * s),
            ("CC_Base_JawRoot", "CC_Base_FacialBone", P["Head"] + (FWD * 6 - UP * 2) * s),
            ("CC_Base_L_Eye", "CC_Base_FacialBone", P["Head"] + (UP * 6 + FWD * 8 + np.array([3, 0, 0])) * s),
            ("CC_Base_R_Eye", "CC_Base_FacialBone", P["Head"] + (UP * 6 + FWD * 8 - np.array([3, 0, 0])) * s)]
    for side, L, sg in (("Left", "L", 1), ("Right", "R", -1)):
        b = f"CC_Base_{L}_"
        rows += [(b + "Thigh", "CC_Base_Pelvis", P[side + "UpLeg"]), (b + "Calf", b + "Thigh", P[side + "Leg"]),
                 (b + "ThighTwist01", b + "Thigh", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.3)),
                 (b + "KneeShareBone", b + "Calf", P[side + "Leg"]),
                 (b + "CalfTwist01", b + "Calf", _lerp(P[side + "Leg"], P[side + "Foot"], 0.5)),
                 (b + "Foot", b + "Calf", P[side + "Foot"]), (b + "ToeBase", b + "Foot", P[side + "Toe"]),
                 (b + "Clavicle", "CC_Base_Spine02", P[side + "Shoulder"]), (b + "Upperarm", b + "Clavicle", P[side + "Arm"]),
                 (b + "UpperarmTwist01", b + "Upperarm", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.3)),
                 (b + "Forearm", b + "Upperarm", P[side + "ForeArm"]),
                 (b + "ElbowShareBone", b + "Forearm", P[side + "ForeArm"]),
                 (b + "ForearmTwist01", b + "Forearm", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (b + "Hand", b + "Forearm", P[side + "Hand"]),
                 (b + "RibsTwist", "CC_Base_Spine02", _lerp(P["Spine2"], P[side + "Shoulder"], 0.5) - UP * 8 * s),
                 (b + "Breast", "CC_Base_Spine02", _lerp(P["Spine2"], P[side + "Shoulder"], 0.4) + FWD * 8 * s)]
        _fingers(rows, b + "Hand", P[side + "Hand"], sg, b + "Finger{f}{k}", s=s)
    sk = rig_from_rows(rows, rng, name="character-creator")
    exp = {"Hips": "CC_Base_Hip", "Spine": "CC_Base_Waist", "Spine1": "CC_Base_Spine01", "Spine2": "CC_Base_Spine02",
           "Neck": "CC_Base_NeckTwist01", "Head": "CC_Base_Head"}
    for side, L in (("Left", "L"), ("Right", "R")):
        b = f"CC_Base_{L}_"
        exp.update({side + "UpLeg": b + "Thigh", side + "Leg": b + "Calf", side + "Foot": b + "Foot", side + "Toe": b + "ToeBase",
                    side + "Shoulder": b + "Clavicle", side + "Arm": b + "Upperarm", side + "ForeArm": b + "Forearm",
                    side + "Hand": b + "Hand"})
    return sk, exp


def genesis_rig(rng, s=1.0):
    """Daz Genesis 8: hip > pelvis > lThighBend > lThighTwist > lShin > lFoot > lMetatarsals >
    lToe > toes; hip > abdomenLower > abdomenUpper > chestLower > chestUpper (collars, neck,
    pectorals); bend/twist pairs in the arm chain (lShldrBend > lShldrTwist > lForearmBend >
    lForearmTwist > lHand)."""
    P = _tpose(s)
    rows = [("hip", None, P["Hips"]), ("pelvis", "hip", P["Hips"] - UP * 1.5 * s),
            ("abdomenLower", "hip", P["Spine"]), ("abdomenUpper", "abdomenLower", P["Spine1"]),
            ("chestLower", "abdomenUpper", _lerp(P["Spine1"], P["Spine2"], 0.4)), ("chestUpper", "chestLower", P["Spine2"]),
            ("neckLower", "chestUpper", P["Neck"]), ("neckUpper", "neckLower", _lerp(P["Neck"], P["Head"], 0.5)),
            ("head", "neckUpper", P["Head"]),
            ("lEye", "head", P["Head"] + (UP * 7 + FWD * 8 + np.array([3, 0, 0])) * s),
            ("rEye", "head", P["Head"] + (UP * 7 + FWD * 8 - np.array([3, 0, 0])) * s)]
    for side, l, sg in (("Left", "l", 1), ("Right", "r", -1)):
        toe = P[side + "Toe"]
        rows += [(l + "ThighBend", "pelvis", P[side + "UpLeg"]), (l + "ThighTwist", l + "ThighBend", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.4)),
                 (l + "Shin", l + "ThighTwist", P[side + "Leg"]), (l + "Foot", l + "Shin", P[side + "Foot"]),
                 (l + "Metatarsals", l + "Foot", _lerp(P[side + "Foot"], toe, 0.3)), (l + "Toe", l + "Metatarsals", toe),
                 (l + "BigToe", l + "Toe", toe + FWD * 3 * s), (l + "BigToe_2", l + "BigToe", toe + FWD * 5 * s),
                 (l + "SmallToe1", l + "Toe", toe + (FWD * 2.5 + np.array([sg * 2.0, 0, 0])) * s),
                 (l + "Collar", "chestUpper", P[side + "Shoulder"]), (l + "ShldrBend", l + "Collar", P[side + "Arm"]),
                 (l + "ShldrTwist", l + "ShldrBend", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.45)),
                 (l + "ForearmBend", l + "ShldrTwist", P[side + "ForeArm"]),
                 (l + "ForearmTwist", l + "ForearmBend", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (l + "Hand", l + "ForearmTwist", P[side + "Hand"]),
                 (l + "Pectoral", "chestUpper", _lerp(P["Spine2"], P[side + "Shoulder"], 0.5) + FWD * 9 * s)]
        _fingers(rows, l + "Hand", P[side + "Hand"], sg, l + "Finger{f}{k}", s=s)
    sk = rig_from_rows(rows, rng, name="genesis8")
    exp = {"Hips": "hip", "Spine": "abdomenLower", "Spine1": "abdomenUpper", "Spine2": "chestUpper", "Neck": "neckLower", "Head": "head"}
    for side, l in (("Left", "l"), ("Right", "r")):
        exp.update({side + "UpLeg": l + "ThighBend", side + "Leg": l + "Shin", side + "Foot": l + "Foot", side + "Toe": l + "Toe",
                    side + "Shoulder": l + "Collar", side + "Arm": l + "ShldrBend", side + "ForeArm": l + "ForearmBend",
                    side + "Hand": l + "Hand"})
    return sk, exp


def makehuman_rig(rng, s=1.0):
    """MakeHuman / MPFB default skeleton: root (the hips) > spine05..spine01 > neck01..03 >
    head; clavicle.L > shoulder01.L > upperarm01/02.L > lowerarm01/02.L > wrist.L;
    pelvis.L > upperleg01/02.L > lowerleg01/02.L > foot.L > five toe chains (the big toe has
    two joints, the others three: the toe is the base of the longest chain, toe2-1)."""
    P = _tpose(s)
    rows = [("root", None, P["Hips"]), ("spine05", "root", P["Spine"]),
            ("spine04", "spine05", _lerp(P["Spine"], P["Spine1"], 0.5)), ("spine03", "spine04", P["Spine1"]),
            ("spine02", "spine03", _lerp(P["Spine1"], P["Spine2"], 0.5)), ("spine01", "spine02", P["Spine2"]),
            ("neck01", "spine01", P["Neck"]), ("neck02", "neck01", _lerp(P["Neck"], P["Head"], 0.33)),
            ("neck03", "neck02", _lerp(P["Neck"], P["Head"], 0.66)), ("head", "neck03", P["Head"])]
    for side, L, sg in (("Left", "L", 1), ("Right", "R", -1)):
        toe = P[side + "Toe"]
        rows += [(f"pelvis.{L}", "root", _lerp(P["Hips"], P[side + "UpLeg"], 0.5) + UP * 3 * s),
                 (f"upperleg01.{L}", f"pelvis.{L}", P[side + "UpLeg"]),
                 (f"upperleg02.{L}", f"upperleg01.{L}", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.5)),
                 (f"lowerleg01.{L}", f"upperleg02.{L}", P[side + "Leg"]),
                 (f"lowerleg02.{L}", f"lowerleg01.{L}", _lerp(P[side + "Leg"], P[side + "Foot"], 0.5)),
                 (f"foot.{L}", f"lowerleg02.{L}", P[side + "Foot"]),
                 (f"clavicle.{L}", "spine01", P[side + "Shoulder"]),
                 (f"shoulder01.{L}", f"clavicle.{L}", _lerp(P[side + "Shoulder"], P[side + "Arm"], 0.8) + UP * 2 * s),
                 (f"upperarm01.{L}", f"shoulder01.{L}", P[side + "Arm"]),
                 (f"upperarm02.{L}", f"upperarm01.{L}", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.5)),
                 (f"lowerarm01.{L}", f"upperarm02.{L}", P[side + "ForeArm"]),
                 (f"lowerarm02.{L}", f"lowerarm01.{L}", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (f"wrist.{L}", f"lowerarm02.{L}", P[side + "Hand"]),
                 (f"breast.{L}", "spine01", _lerp(P["Spine2"], P[side + "Shoulder"], 0.5) + FWD * 9 * s)]
        for t in range(1, 6):
            base = toe + np.array([sg * (t - 1) * 1.5, 0, -(t - 1) * 1.2]) * s
            parent = f"foot.{L}"
            for k in range(1, 4 if t > 1 else 3):
                n = f"toe{t}-{k}.{L}"
                rows.append((n, parent, base + FWD * (k - 1) * 2.2 * s))
                parent = n
        _fingers(rows, f"wrist.{L}", P[side + "Hand"], sg, f"finger{{f}}-{{k}}.{L}", s=s)
    sk = rig_from_rows(rows, rng, name="makehuman")
    exp = {"Hips": "root", "Spine": "spine05", "Spine1": "spine03", "Spine2": "spine01", "Neck": "neck01", "Head": "head"}
    for side, L in (("Left", "L"), ("Right", "R")):
        exp.update({side + "UpLeg": f"upperleg01.{L}", side + "Leg": f"lowerleg01.{L}", side + "Foot": f"foot.{L}",
                    side + "Toe": f"toe2-1.{L}", side + "Shoulder": f"clavicle.{L}", side + "Arm": f"upperarm01.{L}",
                    side + "ForeArm": f"lowerarm01.{L}", side + "Hand": f"wrist.{L}"})
    return sk, exp


def rigify_rig(rng, s=1.0):
    """Blender Rigify deform bones: DEF-spine (pelvis) > .001-.003 (chest) > .004/.005 (neck)
    > .006 (head); B-bone twist segments in the chains (DEF-upper_arm.L > DEF-upper_arm.L.001
    > DEF-forearm.L > DEF-forearm.L.001 > DEF-hand.L; thigh/shin likewise); DEF-pelvis.L and
    DEF-breast.L helpers; palms and fingers."""
    P = _tpose(s)
    rows = [("DEF-spine", None, P["Hips"]), ("DEF-spine.001", "DEF-spine", P["Spine"]), ("DEF-spine.002", "DEF-spine.001", P["Spine1"]),
            ("DEF-spine.003", "DEF-spine.002", P["Spine2"]), ("DEF-spine.004", "DEF-spine.003", P["Neck"]),
            ("DEF-spine.005", "DEF-spine.004", _lerp(P["Neck"], P["Head"], 0.5)), ("DEF-spine.006", "DEF-spine.005", P["Head"])]
    for side, L, sg in (("Left", "L", 1), ("Right", "R", -1)):
        rows += [(f"DEF-pelvis.{L}", "DEF-spine", _lerp(P["Hips"], P[side + "UpLeg"], 0.5) + FWD * 6 * s),
                 (f"DEF-thigh.{L}", "DEF-spine", P[side + "UpLeg"]),
                 (f"DEF-thigh.{L}.001", f"DEF-thigh.{L}", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.5)),
                 (f"DEF-shin.{L}", f"DEF-thigh.{L}.001", P[side + "Leg"]),
                 (f"DEF-shin.{L}.001", f"DEF-shin.{L}", _lerp(P[side + "Leg"], P[side + "Foot"], 0.5)),
                 (f"DEF-foot.{L}", f"DEF-shin.{L}.001", P[side + "Foot"]), (f"DEF-toe.{L}", f"DEF-foot.{L}", P[side + "Toe"]),
                 (f"DEF-shoulder.{L}", "DEF-spine.003", P[side + "Shoulder"]),
                 (f"DEF-upper_arm.{L}", f"DEF-shoulder.{L}", P[side + "Arm"]),
                 (f"DEF-upper_arm.{L}.001", f"DEF-upper_arm.{L}", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.5)),
                 (f"DEF-forearm.{L}", f"DEF-upper_arm.{L}.001", P[side + "ForeArm"]),
                 (f"DEF-forearm.{L}.001", f"DEF-forearm.{L}", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.5)),
                 (f"DEF-hand.{L}", f"DEF-forearm.{L}.001", P[side + "Hand"]),
                 (f"DEF-breast.{L}", "DEF-spine.003", _lerp(P["Spine2"], P[side + "Shoulder"], 0.5) + FWD * 9 * s)]
        _fingers(rows, f"DEF-hand.{L}", P[side + "Hand"], sg, f"DEF-f{{f}}.0{{k}}.{L}", s=s)
    sk = rig_from_rows(rows, rng, name="rigify")
    from usdinbetween.interchange.rigmap import load_preset
    exp = {k: (v[0] if v else None) for k, v in load_preset("rigify")["joints"].items()}
    return sk, exp


def preset_rig(name, rng, s=1.0):
    """A rig named after a preset's joint names on the LaFAN1 hierarchy (joints the preset
    lacks removed, their children reparented), plus the convention's usual extras:
    CMU's LHipJoint/RHipJoint, Neck1 and fingers; UE4's twist and IK bones."""
    from usdinbetween.interchange.rigmap import load_preset
    sk = lafan1()
    P = _tpose(s)
    pj = load_preset(name)["joints"]
    nm_ = {n: (pj[n][0] if pj[n] else None) for n in sk.names}
    rows = []
    for i, n in enumerate(sk.names):
        if nm_[n] is None:
            continue
        p = sk.parents[i]
        while p >= 0 and nm_[sk.names[p]] is None:
            p = sk.parents[p]
        rows.append([nm_[n], nm_[sk.names[p]] if p >= 0 else None, P[n]])
    if name == "cmu":
        for side, L in (("Left", "L"), ("Right", "R")):
            rows.insert(1, [f"{L}HipJoint", "Hips", P["Hips"]])
            next(r for r in rows if r[0] == side + "UpLeg")[1] = f"{L}HipJoint"
            rows += [[f"{side}FingerBase", side + "Hand", P[side + "Hand"] + np.array([6 if L == "L" else -6, 0, 0]) * s],
                     [f"{side}HandIndex1", f"{side}FingerBase", P[side + "Hand"] + np.array([9 if L == "L" else -9, 0, 0]) * s],
                     [f"{L}Thumb", side + "Hand", P[side + "Hand"] + np.array([3 if L == "L" else -3, 0, 4]) * s]]
        rows.insert(len(rows), ["Neck1", "Neck", _lerp(P["Neck"], P["Head"], 0.5)])
        next(r for r in rows if r[0] == "Head")[1] = "Neck1"
    if name == "ue4":
        rows.insert(0, ["root", None, P["Hips"] * np.array([1, 0, 1])])
        rows[1][1] = "root"
        for side, l in (("Left", "l"), ("Right", "r")):
            rows += [[f"upperarm_twist_01_{l}", f"upperarm_{l}", _lerp(P[side + "Arm"], P[side + "ForeArm"], 0.3)],
                     [f"lowerarm_twist_01_{l}", f"lowerarm_{l}", _lerp(P[side + "ForeArm"], P[side + "Hand"], 0.7)],
                     [f"thigh_twist_01_{l}", f"thigh_{l}", _lerp(P[side + "UpLeg"], P[side + "Leg"], 0.3)],
                     [f"calf_twist_01_{l}", f"calf_{l}", _lerp(P[side + "Leg"], P[side + "Foot"], 0.7)]]
        rows += [["ik_foot_root", "root", np.zeros(3)], ["ik_foot_l", "ik_foot_root", P["LeftFoot"]],
                 ["ik_foot_r", "ik_foot_root", P["RightFoot"]], ["ik_hand_root", "root", np.zeros(3)],
                 ["ik_hand_gun", "ik_hand_root", P["RightHand"]], ["ik_hand_r", "ik_hand_gun", P["RightHand"]],
                 ["ik_hand_l", "ik_hand_gun", P["LeftHand"]]]
    # parents before children
    order, done = [], set()
    while len(order) < len(rows):
        for r in rows:
            if r[0] not in done and (r[1] is None or r[1] in done):
                order.append(tuple(r))
                done.add(r[0])
    sk2 = rig_from_rows(order, rng, name=name)
    return sk2, {k: v for k, v in nm_.items()}


def opaque(sk: Skeleton) -> Skeleton:
    """The same rig with every joint renamed j0, j1, ...: only structure and rest pose left."""
    return sk.copy(names=[f"j{i}" for i in range(len(sk))])
