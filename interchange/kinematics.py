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


def bind_pose_rotations(world: np.ndarray, parents, rest_t: np.ndarray, rest_q: np.ndarray, known=None,
                        root_from_bind: bool = True, tol: float = 0.02) -> np.ndarray | None:
    """Local rotations (J, 4) of the bind pose a file gives as joint world matrices (J, 4, 4),
    column vectors: USD ``bindTransforms`` (transposed), the inverses of glTF's inverse bind
    matrices. A joint not ``known`` (a node between skin joints), or whose matrix puts it off
    its bone's rest length by more than ``tol`` (bones are rigid: an exporter's identity
    matrix for an unweighted bone), stands at its rest transform under its parent (its rest
    offset is rigid, so its place is right and its children's lengths are checked as
    before); the root keeps its rest rotation unless ``root_from_bind``; the joints right
    under the root are not checked (the hips of a rig with a root bone move).

    None where the matrices are not a pose of this skeleton (more than a tenth of its bones off
    their length), a joint's matrix is singular or mirrored, or the pose is the rest pose
    (every joint within 1 deg)."""
    world = np.asarray(world, dtype=np.float64)
    J = len(parents)
    known = np.ones(J, bool) if known is None else np.asarray(known, bool)
    if world.shape != (J, 4, 4) or not np.isfinite(world[known]).all():
        return None
    W, have = world.copy(), np.zeros(J, bool)
    out = np.array(rest_q, dtype=np.float64, copy=True)
    bones, off = 0, 0
    for j in range(J):                       # parents first
        p = parents[j]
        rest = np.eye(4)
        rest[:3, :3], rest[:3, 3] = quat.to_matrix(rest_q[j]), rest_t[j]
        if p >= 0 and not have[p]:           # under a joint with no bind: nothing to say
            continue
        if not known[j]:
            if p >= 0:
                W[j], have[j] = W[p] @ rest, True
            continue
        try:
            local = W[j] if p < 0 else np.linalg.solve(W[p], W[j])
        except np.linalg.LinAlgError:
            return None
        s = np.linalg.norm(local[:3, :3], axis=0)
        if (s < 1e-9).any() or np.linalg.det(local[:3, :3]) <= 0:
            return None
        rest_len = float(np.linalg.norm(rest_t[j]))
        # a joint right under the root carries the motion in engine rigs (UE's root -> pelvis):
        # its offset is where the hips were when the file was written, not a bone
        if p >= 0 and parents[p] >= 0 and rest_len > 1e-6:
            bones += 1
            if abs(np.linalg.norm(local[:3, 3]) - rest_len) > tol * rest_len:
                off += 1
                W[j], have[j] = W[p] @ rest, True
                continue
        have[j] = True
        if p >= 0 or root_from_bind:
            out[j] = quat.from_matrix(local[:3, :3] / s)
    if bones and off > 0.1 * bones:
        return None
    if (quat.angle(out, rest_q) < np.radians(1.0)).all():
        return None
    return out
