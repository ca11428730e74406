"""Joints beside the body that copy a body joint: IK targets between keys.

Engine rigs carry bones outside the body's chain that copy a body joint's world transform:
UE's ``ik_foot_l`` / ``ik_foot_r`` follow the feet, ``ik_hand_gun`` the right hand,
``ik_hand_l`` / ``ik_hand_r`` the hands; an engine reads them for foot and hand IK. The
model moves the body; such a joint, left to its own parent between keys, lags up to a metre
behind the foot it should sit on. A joint outside the body (neither below the hips nor
above them) that lies on one body joint (within ``tol`` of the body's size) at both keys of
a gap follows that joint through the gap, at the relative transform interpolated between
the keys' relative transforms; a gap where a key has it elsewhere is left alone (one key
off switched the following off for the whole clip, found by QA). Small pure numpy functions.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .kinematics import fk
from .skeleton import ancestors, descendants


def find_targets(keyed_rot, keyed_pos, parents, hips: int, body: set[int], tol: float = 0.015) -> dict:
    """``{joint: (body joint it copies, on (K,) bool)}``: joints neither below nor above
    ``hips`` that lie within ``tol`` times the body's size of one joint of ``body`` at some
    of the given (key) frames; ``on`` says at which."""
    parents = np.asarray(parents)
    below = descendants(parents, hips)
    above = set(ancestors(parents, hips))
    _, P = fk(keyed_rot, keyed_pos, parents)
    cand = [j for j in range(len(parents)) if j not in below and j not in above and j != hips]
    body = sorted(b for b in body if b in below or b == hips)
    if not cand or not body:
        return {}
    size = float(np.max(np.ptp(P[:, body], axis=1)))
    out = {}
    for j in cand:
        d = np.linalg.norm(P[:, j][:, None] - P[:, body], axis=-1)           # (K, len(body))
        k = int(np.argmin(np.median(d, axis=0)))
        on = d[:, k] <= tol * size
        if on.any():
            out[j] = (body[k], on)
    return out


def follow_targets(rotations, positions, keyed_rot, keyed_pos, keys, parents, targets: dict[int, int]):
    """Local ``(rotations, positions)`` with each joint of ``targets`` (:func:`find_targets`)
    following its body joint through the gaps between ``keys`` whose both keys have it on
    that joint (held on the nearest key outside them): its transform relative to the body
    joint is interpolated between the keys' (slerp, lerp)."""
    rot, pos = np.array(rotations, dtype=np.float64), np.array(positions, dtype=np.float64)
    kidx = np.flatnonzero(keys)
    if not targets or len(kidx) == 0:
        return rot, pos
    parents = np.asarray(parents)
    T = rot.shape[0]
    G, P = fk(rot, pos, parents)
    Gk, Pk = fk(keyed_rot[kidx], keyed_pos[kidx], parents)
    # where each key frame sits among the frames: frame t lies between keys i(t) and i(t) + 1
    t = np.arange(T)
    i = np.clip(np.searchsorted(kidx, t, side="right") - 1, 0, len(kidx) - 1)
    i1 = np.minimum(i + 1, len(kidx) - 1)
    span = np.maximum(kidx[i1] - kidx[i], 1)
    s = np.where(i1 > i, np.clip((t - kidx[i]) / span, 0.0, 1.0), 0.0)
    s = np.where(t < kidx[0], 0.0, s)
    want_r, want_p = G.copy(), P.copy()
    follows = {}
    for j, (b, on) in targets.items():
        # between two keys that both have it on the joint (outside the keys: the nearest one)
        f = on[i] & on[i1]
        rel_r = quat.inv_mul(Gk[:, b], Gk[:, j])                       # (K, 4)
        rel_p = quat.inv_rotate(Gk[:, b], Pk[:, j] - Pk[:, b])          # (K, 3)
        r = quat.slerp(rel_r[i], rel_r[i1], s)
        p = rel_p[i] + s[:, None] * (rel_p[i1] - rel_p[i])
        want_r[f, j] = quat.mul(G[f, b], r[f])
        want_p[f, j] = P[f, b] + quat.rotate(G[f, b], p[f])
        follows[j] = f
    for j in sorted(targets, key=lambda j: len(ancestors(parents, j))):          # parents first
        p, f = parents[j], follows[j]
        if p < 0:
            rot[f, j], pos[f, j] = want_r[f, j], want_p[f, j]
        else:
            rot[f, j] = quat.inv_mul(want_r[f, p], want_r[f, j])
            pos[f, j] = quat.inv_rotate(want_r[f, p], want_p[f, j] - want_p[f, p])
    return rot, pos
