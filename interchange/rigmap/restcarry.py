"""LaFAN1's skeleton inside another rig, carried exactly through its rest pose.

A rig made from LaFAN1 (its BVH imported into Blender, Maya or MotionBuilder and written
out again) has LaFAN1's 22 joints in LaFAN1's hierarchy, maybe under extra joints above
the hips (Blender's armature object, a ``Reference`` or ``Bip01`` root) and with extra
leaves, and its rest pose is LaFAN1's zero pose: the same joint positions, turned and scaled
as a whole. Each joint has its own axes (Blender gives every bone its own rest orientation),
so the local rotations differ joint by joint from LaFAN1's, but by constant turns that the
rest pose gives exactly: with ``R`` the turn and ``s`` the scale of the rest positions onto
LaFAN1's (rig = s R LaFAN1) and ``G`` world rotations,

    G_lafan(t) = R^-1 G_rig(t) C,     C = G_rig_rest^-1 R G_lafan_zero,

per joint. No calibration pose is chosen, so nothing is guessed: calibrated through a
canonical T-pose instead, such a rig came out with toes, head and forearm turned about 90
deg and its fill up to 60 cm from the same keys on LaFAN1 (found by QA on Blender). Small
pure numpy functions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import quat, upaxis
from ..clip import Clip
from ..kinematics import fk, local_from_global_rotations


@dataclass
class RestCarry:
    R: np.ndarray          # (4,) rig world = s R LaFAN1 world
    s: float
    C: np.ndarray          # (22, 4) per-joint turn: G_lafan = R^-1 G_rig C
    idx: np.ndarray        # (22,) the rig joint of each LaFAN1 joint


def find(skeleton, mapping: dict, lafan, tol: float = 0.02) -> RestCarry | None:
    """The carry when every LaFAN1 joint is mapped, each one's rig parent is its LaFAN1
    parent's joint, and the rig's rest pose puts them where LaFAN1's zero pose does (one turn
    and scale, within ``tol`` of each bone's length); else None."""
    idx = [mapping.get(n) for n in lafan.names]
    if any(i is None for i in idx):
        return None
    idx = np.asarray(idx, dtype=np.int64)
    lp = np.asarray(lafan.parents)
    if any(skeleton.parents[idx[j]] != idx[lp[j]] for j in range(1, len(lp))):
        return None
    Gr, Pr = fk(skeleton.rest_rotations, skeleton.offsets, skeleton.parents)
    Gl, Pl = fk(lafan.rest_rotations, lafan.offsets, lafan.parents)
    vr = np.zeros((len(idx), 3))
    vl = np.zeros((len(idx), 3))
    vr[1:] = Pr[idx[1:]] - Pr[idx[lp[1:]]]
    vl[1:] = Pl[1:] - Pl[lp[1:]]
    fit = upaxis.bone_frame_rotation(vr, vl, tol=tol, allow_identity=True)
    if fit is None:
        return None
    R, s = fit
    C = quat.mul(quat.inv_mul(Gr[idx], np.broadcast_to(R, (len(idx), 4))), Gl)
    return RestCarry(R=np.asarray(R, float), s=float(s), C=quat.normalize(C), idx=idx)


def to_lafan1(carry: RestCarry, clip: Clip, target) -> Clip:
    """The rig's clip on the LaFAN1 skeleton (cm), the extra joints above the hips composed in."""
    G, P = fk(clip.rotations, clip.positions, clip.skeleton.parents)
    Ri = quat.inv(carry.R)
    GL = quat.mul(quat.mul(np.broadcast_to(Ri, G[:, carry.idx].shape), G[:, carry.idx]), carry.C[None])
    root = quat.rotate(Ri, P[:, carry.idx[0]]) / carry.s
    local = quat.unroll(local_from_global_rotations(GL, target.parents))
    return Clip.from_root(target, local, root, fps=clip.fps, keys=clip.keys.copy(), name=clip.name,
                          source=clip.source, meta=dict(clip.meta))


def from_lafan1(carry: RestCarry, clip: Clip, source, like: Clip | None = None) -> Clip:
    """A LaFAN1 clip on the rig: the 22 joints turned back; joints above the hips and
    extra leaves keep ``like``'s first frame (else the rest pose), the hips placed under them."""
    T = clip.num_frames
    GL, PL = fk(clip.rotations, clip.positions, clip.skeleton.parents)
    Ci = quat.inv(carry.C)
    G = quat.mul(np.broadcast_to(carry.R, GL.shape), quat.mul(GL, Ci[None]))
    hips_p = carry.s * quat.rotate(np.broadcast_to(carry.R, (T, 4)), PL[:, 0])
    base = like if like is not None and like.skeleton.same_topology(source) else None
    rot = np.repeat((base.rotations[:1] if base is not None else source.rest_rotations[None]), T, axis=0).copy()
    pos = np.repeat((base.positions[:1] if base is not None else source.offsets[None]), T, axis=0).copy()
    parents = np.asarray(source.parents)
    h = int(carry.idx[0])
    p = parents[h]
    if p >= 0:
        Gp, Pp = fk(rot, pos, parents)
        rot[:, h] = quat.inv_mul(Gp[:, p], G[:, 0])
        pos[:, h] = quat.inv_rotate(Gp[:, p], hips_p - Pp[:, p])
    else:
        rot[:, h], pos[:, h] = G[:, 0], hips_p
    lp = np.asarray(clip.skeleton.parents)
    for j in range(1, len(carry.idx)):
        rot[:, carry.idx[j]] = quat.inv_mul(G[:, lp[j]], G[:, j])
    return Clip(source, quat.unroll(quat.normalize(rot)), pos, fps=clip.fps, keys=clip.keys.copy(), name=clip.name,
                source=clip.source, meta=dict(clip.meta))
