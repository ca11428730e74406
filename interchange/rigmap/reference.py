"""Reference (T-)pose calibration: small pure numpy functions.

Both skeletons of a RigMap are brought into one shared canonical T-pose, facing +Z
with +X the character's left and +Y up: legs down, feet and toes forward, spine, neck
and head up, arms along +-X. A rig's pose is taken as given (its rest pose, a
standing frame of capture, or explicit local axes), turned so the body faces +Z, and
each mapped bone is swung (shortest rotation) onto its canonical direction; joints
with no mapped bone keep their local rotation relative to the parent.
"""
from __future__ import annotations

import numpy as np

from .. import quat
from ..kinematics import fk
from .names import END_MARKER

# Canonical direction of the bone that leaves each LaFAN1 joint, in the T-pose.
UP, DOWN, FWD = (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)
LEFT, RIGHT = (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)
CANONICAL = {
    "Spine": UP, "Spine1": UP, "Spine2": UP, "Neck": UP, "Head": UP,
    "LeftUpLeg": DOWN, "LeftLeg": DOWN, "LeftFoot": FWD, "LeftToe": FWD,
    "RightUpLeg": DOWN, "RightLeg": DOWN, "RightFoot": FWD, "RightToe": FWD,
    "LeftShoulder": LEFT, "LeftArm": LEFT, "LeftForeArm": LEFT, "LeftHand": LEFT,
    "RightShoulder": RIGHT, "RightArm": RIGHT, "RightForeArm": RIGHT, "RightHand": RIGHT,
}
# The LaFAN1 joint that the bone of each joint points to (None: a leaf).
CHAIN_CHILD = {
    "Hips": "Spine", "Spine": "Spine1", "Spine1": "Spine2", "Spine2": "Neck", "Neck": "Head", "Head": None,
    "LeftUpLeg": "LeftLeg", "LeftLeg": "LeftFoot", "LeftFoot": "LeftToe", "LeftToe": None,
    "RightUpLeg": "RightLeg", "RightLeg": "RightFoot", "RightFoot": "RightToe", "RightToe": None,
    "LeftShoulder": "LeftArm", "LeftArm": "LeftForeArm", "LeftForeArm": "LeftHand", "LeftHand": None,
    "RightShoulder": "RightArm", "RightArm": "RightForeArm", "RightForeArm": "RightHand", "RightHand": None,
}

_AXIS = {"+X": LEFT, "-X": RIGHT, "+Y": UP, "-Y": DOWN, "+Z": FWD, "-Z": (0.0, 0.0, -1.0)}


def rotation_from_axes(x_dir, z_dir) -> np.ndarray:
    """The rotation whose local +X and +Z axes point along ``x_dir`` and ``z_dir``."""
    x = np.asarray(x_dir, float) / np.linalg.norm(x_dir)
    z = np.asarray(z_dir, float)
    z = z - np.dot(z, x) * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return quat.from_matrix(np.stack([x, y, z], axis=1))


def globals_from_axes(names, axes: dict) -> np.ndarray:
    """Global rotations from a preset's ``{"joint": {"x": "+Y", "z": "+X"}}`` axes table."""
    out = quat.identity((len(names),))
    by_len = sorted(axes, key=len, reverse=True)
    for i, n in enumerate(names):
        # A prefixed name ("rig:Hips", "x_Hips") takes the axes of the longest table name
        # it ends with; a joint the table lacks (an extra joint) keeps the identity.
        key = n if n in axes else next((k for k in by_len if n.endswith(k)), None)
        if key is not None:
            a = axes[key]
            out[i] = rotation_from_axes(_AXIS[a["x"]], _AXIS[a["z"]])
    return out


def body_frame(gpos: np.ndarray, hips: int, head: int, left_hip: int, right_hip: int) -> np.ndarray:
    """Rotation taking the pose's body frame (left, up, forward) onto (+X, +Y, +Z)."""
    up = gpos[head] - gpos[hips]
    up /= np.linalg.norm(up)
    left = gpos[left_hip] - gpos[right_hip]
    left = left - np.dot(left, up) * up
    left /= np.linalg.norm(left)
    fwd = np.cross(left, up)
    body = quat.from_matrix(np.stack([left, up, fwd], axis=1))
    return quat.inv(body)


def _leaf_direction(j, lafan, offsets, parents, local_rot, grot, end_sites, forward=None, names=None) -> np.ndarray:
    """The bone direction, in its own axes, of a joint that ends a chain of the map (hand,
    head, toe): its End Site; else its one child joint if that ends the bone (an end marker,
    or a leaf in line: Mixamo's ToeBase > Toe_End, Head > HeadTop_End); else, where the bone
    into it runs along one of its parent's axes (the convention of engine and DCC rigs: UE
    and Maya X, Blender Y along the bone), the same axis of its own; else (world-aligned or arbitrary joint axes) a toe lies flat along
    ``forward`` (world) in the standing pose and a hand or head carries on its incoming
    bone. The incoming bone used to be read in the parent's axes as if they were the
    joint's own: on a rig with its own joint axes a hand came out 138 deg off."""
    ends = [e for e in end_sites.get(j, []) if np.linalg.norm(e) > 1e-6]
    if ends:
        return np.asarray(ends[0], float)
    kids = [c for c in range(len(parents)) if parents[c] == j]
    off = np.asarray(offsets[j], float)
    n = np.linalg.norm(off)
    if len(kids) == 1 and np.linalg.norm(offsets[kids[0]]) > 1e-6:
        # the one child continues the bone only if it is an end marker, or a leaf that runs on
        # in line with the bone into the joint (within 45 deg): CC's head has one child, its
        # face root 5 cm forward, and the head came out 79 deg off (found by review). A child
        # with joints of its own (a face root over jaw and eyes) starts another part, wherever
        # it sits: a face root as far up as forward passed the 45 deg test, and the head went
        # to LaFAN1 pitched 45 deg (the fill's toes 22 cm off; found by QA)
        child = np.asarray(offsets[kids[0]], float)
        incoming = quat.inv_rotate(local_rot[j], off) if n > 1e-9 else child
        cos = float(np.dot(child, incoming) / (np.linalg.norm(child) * max(np.linalg.norm(incoming), 1e-12)))
        leaf = kids[0] not in set(int(p) for p in parents)
        if (names is not None and END_MARKER.search(names[kids[0]])) or (leaf and cos > np.cos(np.radians(45.0))):
            return child
    if n > 1e-9 and np.abs(off).max() / n > np.cos(np.radians(5.0)):
        return off
    if lafan.endswith("Toe") and forward is not None:
        return quat.inv_rotate(grot[j], _flat_toe(grot, parents, j, off, forward))
    return quat.inv_rotate(local_rot[j], off)


def _flat_toe(grot, parents, j, off, forward) -> np.ndarray:
    """World direction of a toe with no bone of its own to read: flat on the ground (the
    standing pose is Y up) along the foot, the ankle-to-toe offset with its height taken
    out (a turned-out foot keeps its turn); the body's forward, flattened, where the offset
    has no length on the ground. The body's forward itself (hips to head as up) tilted the
    toe with the torso: 2.15 deg up on a LaFAN1-proportioned rig, and the fill of a VRM or
    glTF rig with a leaf toe and its own joint axes moved the knee 8.8 cm (found by QA)."""
    ground = np.array([1.0, 0.0, 1.0])
    p = parents[j]
    a = (quat.rotate(grot[p], off) if p >= 0 else np.asarray(off, float)) * ground
    f = np.asarray(forward, float) * ground
    if np.linalg.norm(a) > 0.2 * np.linalg.norm(off) and np.dot(a, f) > 0:
        return a / np.linalg.norm(a)
    return f / np.linalg.norm(f) if np.linalg.norm(f) > 1e-9 else np.asarray(forward, float)


def bone_directions(offsets: np.ndarray, parents, local_rot: np.ndarray, mapping: dict, end_sites: dict,
                    forward=None, names=None) -> dict[int, np.ndarray]:
    """For each mapped source joint, the direction (in its own local frame) of the bone
    to the source joint mapped to its chain child; for a leaf of the map
    :func:`_leaf_direction` (``forward``: the body's forward in the world, for toes).
    Independent of the pose for direct children."""
    grot, gpos = fk(local_rot, offsets, parents)
    out = {}
    inv_map = {v: k for k, v in mapping.items() if v is not None}
    for j, lafan in inv_map.items():
        if lafan == "Hips":
            continue
        child = CHAIN_CHILD[lafan]
        while child is not None and mapping.get(child) is None:
            child = CHAIN_CHILD[child]
        if child is not None:
            v = quat.inv_rotate(grot[j], gpos[mapping[child]] - gpos[j])
        else:
            v = _leaf_direction(j, lafan, offsets, parents, local_rot, grot, end_sites, forward, names)
        n = np.linalg.norm(v)
        if n > 1e-9:
            out[j] = v / n
    return out


def reference_globals(offsets, parents, local_rot, mapping: dict, end_sites=None, names=None) -> np.ndarray:
    """Global rotations of a rig in the canonical T-pose, starting from the pose
    ``local_rot`` (J, 4). ``mapping``: LaFAN1 joint name -> rig joint index (or None);
    ``names``: the rig's joint names (end markers among chain ends' children)."""
    end_sites = end_sites or {}
    parents = np.asarray(parents)
    local_rot = quat.normalize(np.asarray(local_rot, float))
    grot, gpos = fk(local_rot, offsets, parents)
    w = body_frame(gpos, mapping["Hips"], mapping["Head"], mapping["LeftUpLeg"], mapping["RightUpLeg"])
    dirs = bone_directions(offsets, parents, local_rot, mapping, end_sites, forward=quat.inv_rotate(w, np.array(FWD)),
                           names=names)
    inv_map = {v: k for k, v in mapping.items() if v is not None}
    out = np.empty_like(grot)
    for j in range(len(parents)):
        p = parents[j]
        pose = quat.mul(w, local_rot[j]) if p < 0 else quat.mul(out[p], local_rot[j])
        if j in dirs and inv_map.get(j) in CANONICAL:
            swing = quat.between(quat.rotate(pose, dirs[j]), CANONICAL[inv_map[j]])
            pose = quat.mul(swing, pose)
        out[j] = quat.normalize(pose)
    return out
