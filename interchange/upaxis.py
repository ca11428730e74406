"""Which way is up in a clip that does not say: Z-up motion in a Y-up file format.

BVH has no up axis; Blender, 3ds Max and Unreal tooling write Z-up ones (the skeleton built
standing along +Z, or only the root turned). The model and the LaFAN1 skeleton are Y up.
The up of a clip is read from its motion: the direction from the hips to the head. A clip
whose head is above its hips along +Z in most frames is taken as Z-up and turned (a quarter
turn about X, +Z onto +Y) for the model, and back for the output. Only +Z is recognised (the
other convention in use): a character lying along X, or upside down, is motion, not a
convention. All numpy; pure functions.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .kinematics import fk

Z_UP_TO_Y_UP = np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0.0, 0.0])   # w, x, y, z: -90 deg about X
Z_UP_SHARE = 0.75       # share of frames whose up is within 45 deg of +Z
Y_UP_VETO = 0.10        # ... and fewer than this share along +Y (else the rest pose decides)
_COS45 = np.sqrt(0.5)
_MAX_FRAMES = 240       # frames looked at (evenly spread)


def up_directions(rotations, positions, parents, hips: int, head: int) -> np.ndarray:
    """(T, 3) unit vectors from the hips to the head in world space, for each frame."""
    _, p = fk(np.asarray(rotations, dtype=np.float64), np.asarray(positions, dtype=np.float64), parents)
    d = p[..., head, :] - p[..., hips, :]
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)


def is_z_up(up: np.ndarray, rest_up=None) -> bool:
    """True when most of the (T, 3) up directions point along +Z. When a tenth of them also
    point along +Y (one clip standing and lying: a Y-up clip of getting up from lying prone
    towards +Z was taken for Z-up and its feet clamped on the wrong axis, found by QA; or a
    Z-up clip knocked down towards +Y), the skeleton's rest pose decides: ``rest_up`` (3,),
    its hips-to-head direction, standing along +Z; without one standing either way, Y up
    (the file formats' own convention)."""
    up = np.asarray(up, dtype=np.float64).reshape(-1, 3)
    if not (len(up) and np.mean(up[:, 2] > _COS45) >= Z_UP_SHARE):
        return False
    if np.mean(up[:, 1] > _COS45) < Y_UP_VETO:
        return True
    return rest_up is not None and float(np.asarray(rest_up, float)[2]) > _COS45


def clip_up_rotation(clip, hips: int, head: int):
    """The rotation (w, x, y, z) that turns ``clip``'s world Y up (``Z_UP_TO_Y_UP`` for a
    Z-up clip), or None when it is Y up already."""
    T = clip.num_frames
    idx = np.unique(np.linspace(0, T - 1, min(T, _MAX_FRAMES)).astype(int))
    up = up_directions(clip.rotations[idx], clip.positions[idx], clip.skeleton.parents, hips, head)
    sk = clip.skeleton
    rest_up = up_directions(sk.rest_rotations[None], sk.offsets[None], sk.parents, hips, head)[0]
    return Z_UP_TO_Y_UP.copy() if is_z_up(up, rest_up) else None


def pose_up_rotation(pose, offsets, parents, hips: int, head: int):
    """Like :func:`clip_up_rotation` for one pose (local rotations (J, 4))."""
    up = up_directions(np.asarray(pose)[None], np.asarray(offsets)[None], parents, hips, head)
    return Z_UP_TO_Y_UP.copy() if is_z_up(up) else None


def turn_roots(rotations, positions, parents, q):
    """Local rotations and translations with the whole figure turned by ``q`` in world
    space (each root joint's rotation and translation), as new arrays."""
    rot = np.array(rotations, dtype=np.float64, copy=True)
    pos = np.array(positions, dtype=np.float64, copy=True)
    for r in np.flatnonzero(np.asarray(parents) < 0):
        rot[..., r, :] = quat.mul(np.asarray(q, dtype=np.float64), rot[..., r, :])
        pos[..., r, :] = quat.rotate(np.asarray(q, dtype=np.float64), pos[..., r, :])
    return rot, pos


def turn_clip(clip, q):
    """A copy of ``clip`` turned by ``q`` in world space."""
    rot, pos = turn_roots(clip.rotations, clip.positions, clip.skeleton.parents, q)
    return clip.copy(rotations=rot, positions=pos)


def bone_frame_rotation(offsets, ref_offsets, tol: float = 0.02, allow_identity: bool = False):
    """``(R, s)`` (R as w, x, y, z) with ``offsets`` = s R ``ref_offsets`` for every bone (least
    squares, Kabsch), when that fits within ``tol`` of the bones' lengths and R is not the
    identity (unless ``allow_identity``); else None. A skeleton whose bones are all turned by
    one rotation is the reference skeleton exported from a tool with other axes (LaFAN1
    through Blender's BVH export: offsets, rotations and root in Z-up world)."""
    o = np.asarray(offsets, dtype=np.float64)[1:]
    r = np.asarray(ref_offsets, dtype=np.float64)[1:]
    if o.shape != r.shape or not len(o):
        return None
    u, sv, vt = np.linalg.svd(o.T @ r)
    d = 1.0 if np.linalg.det(u @ vt) >= 0 else -1.0
    R = u @ np.diag([1.0, 1.0, d]) @ vt
    s = float(np.sum(sv * np.array([1.0, 1.0, d])) / max(np.sum(r * r), 1e-12))
    if s <= 0 or np.any(np.linalg.norm(o - s * r @ R.T, axis=1) > tol * np.linalg.norm(o, axis=1) + 1e-6 * s):
        return None
    if abs(s - 1.0) < 1e-3:
        s = 1.0                                   # the same units (offsets rounded in the file)
    q = quat.from_matrix(R)
    if quat.angle(q, quat.identity(())) < np.radians(1.0):
        if not allow_identity:
            return None
        q = quat.identity(())
    return q, s


def rebase_bones(clip, q):
    """The clip with every bone frame turned by ``q`` (offsets ``q o``, local rotations
    ``q r q^-1``, root ``q p``): the same motion seen in axes turned by ``q``. Its inverse
    undoes :func:`bone_frame_rotation`'s turn."""
    q = np.asarray(q, dtype=np.float64)
    qi = quat.inv(q)
    rot = quat.mul(quat.mul(q, clip.rotations), qi)
    pos = quat.rotate(q, clip.positions)
    bind = clip.skeleton.bind_rotations
    sk = clip.skeleton.copy(offsets=quat.rotate(q, clip.skeleton.offsets),
                            rest_rotations=quat.mul(quat.mul(q, clip.skeleton.rest_rotations), qi),
                            bind_rotations=None if bind is None else quat.mul(quat.mul(q, bind), qi))
    return clip.copy(skeleton=sk, rotations=rot, positions=pos)
