"""Forward and inverse kinematics on (..., J, 4) rotations and (..., J, 3) translations."""
from __future__ import annotations

import numpy as np

from . import quat


def fk(local_rot: np.ndarray, local_pos: np.ndarray, parents) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations and positions from local ones. Leading axes broadcast.

    ``local_pos[..., j, :]`` is joint j's translation in its parent's frame (the root's
    is its global position).
    """
    local_rot = np.asarray(local_rot, dtype=np.float64)
    local_pos = np.asarray(local_pos, dtype=np.float64)
    shape = np.broadcast_shapes(local_rot.shape[:-1], local_pos.shape[:-1])
    grot = np.empty(shape + (4,))
    gpos = np.empty(shape + (3,))
    local_rot = np.broadcast_to(local_rot, shape + (4,))
    local_pos = np.broadcast_to(local_pos, shape + (3,))
    grot[..., 0, :] = local_rot[..., 0, :]
    gpos[..., 0, :] = local_pos[..., 0, :]
    for j in range(1, len(parents)):
        p = parents[j]
        gpos[..., j, :] = quat.rotate(grot[..., p, :], local_pos[..., j, :]) + gpos[..., p, :]
        grot[..., j, :] = quat.mul(grot[..., p, :], local_rot[..., j, :])
    return grot, gpos


def ik(global_rot: np.ndarray, global_pos: np.ndarray, parents) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`fk`: local rotations and translations from global ones."""
    global_rot = np.asarray(global_rot, dtype=np.float64)
    global_pos = np.asarray(global_pos, dtype=np.float64)
    parents = np.asarray(parents)
    lrot = global_rot.copy()
    lpos = global_pos.copy()
    p = parents[1:]
    lrot[..., 1:, :] = quat.mul(quat.inv(global_rot[..., p, :]), global_rot[..., 1:, :])
    lpos[..., 1:, :] = quat.inv_rotate(global_rot[..., p, :], global_pos[..., 1:, :] - global_pos[..., p, :])
    return lrot, lpos


def local_from_global_rotations(global_rot: np.ndarray, parents) -> np.ndarray:
    """Local rotations from global ones (root unchanged)."""
    global_rot = np.asarray(global_rot, dtype=np.float64)
    parents = np.asarray(parents)
    out = global_rot.copy()
    out[..., 1:, :] = quat.mul(quat.inv(global_rot[..., parents[1:], :]), global_rot[..., 1:, :])
    return out


def clip_fk(clip) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations (T, J, 4) and positions (T, J, 3) of a Clip."""
    return fk(clip.rotations, clip.positions, clip.skeleton.parents)


def rest_fk(skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Global rotations and positions of a skeleton's rest pose."""
    return fk(skeleton.rest_rotations, skeleton.offsets, skeleton.parents)
