"""Joints above the hips between keys: the root-motion bone of a game rig.

Engine rigs put a joint above the hips (UE's ``root``, a Biped's ``Bip01``, a
``Reference``) that carries the character's travel over the ground and its turn; an
engine moves the character's capsule with it. The model places the hips in the world;
this module gives the joints above them a path through each gap that stays with the
character, as the capture had it at the keys: over the ground each follows the hips at
an offset interpolated between the two keys' offsets; its height is interpolated between
the keys and its rotation slerped. A joint that stands still between two keys stays
still. Hips that never translate under their parent (a Biped's ``Bip01 Pelvis``) keep
their offset, and the joint above them carries their whole path. The hips' local transform
is then recomputed, so every joint's world transform is the one the fill gave. Small pure
numpy functions.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .kinematics import fk
from .skeleton import ancestors


def follow_between_keys(rotations: np.ndarray, positions: np.ndarray, keyed_rot: np.ndarray, keyed_pos: np.ndarray,
                        keys: np.ndarray, parents, hips: int, up, still_tol: float = 1e-4, hips_offset=None):
    """Local ``(rotations (T, J, 4), positions (T, J, 3))`` with the joints above ``hips``
    carried through the gaps between ``keys`` (and held on the nearest key outside them),
    and the hips' local transform recomputed so that the hips keep their world transform.

    ``rotations``/``positions``: the filled clip (the joints above the hips anywhere);
    ``keyed_rot``/``keyed_pos``: the authored clip, read at the key frames; ``up``: the
    clip's world up (3,); ``still_tol``: a joint whose world position moves less than this
    (in the clip's units, times its distance to the hips) between two keys stands still;
    ``hips_offset``: the hips' rest offset: they count as never translating only when every
    key has them there (a BVH joint with no position channels), not when the keys merely
    agree (a UE pelvis keyed at one height rode the root off the ground, found by review)."""
    rot, pos = np.array(rotations, dtype=np.float64), np.array(positions, dtype=np.float64)
    above = ancestors(parents, hips)
    kidx = np.flatnonzero(keys)
    if not above or len(kidx) == 0:
        return rot, pos
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    T = rot.shape[0]
    G, P = fk(rot, pos, parents)                     # the fill in the world (the hips are right)
    Gk, Pk = fk(keyed_rot[kidx], keyed_pos[kidx], parents)
    hips_g, hips_p = G[:, hips].copy(), P[:, hips].copy()
    ab = above
    wr = np.empty((T, len(ab), 4))
    wp = np.empty((T, len(ab), 3))
    # outside the keys: held on the nearest key
    wr[:kidx[0] + 1], wp[:kidx[0] + 1] = Gk[0, ab], Pk[0, ab]
    wr[kidx[-1]:], wp[kidx[-1]:] = Gk[-1, ab], Pk[-1, ab]
    for i, (a, b) in enumerate(zip(kidx[:-1], kidx[1:])):
        wr[b], wp[b] = Gk[i + 1, ab], Pk[i + 1, ab]
        if b - a < 2:
            continue
        s = ((np.arange(a + 1, b) - a) / (b - a))[:, None]
        wr[a + 1:b] = quat.slerp(Gk[i, ab][None], Gk[i + 1, ab][None], s)
        d0 = Pk[i, ab] - Pk[i, hips]                # (A, 3) offsets from the hips at the keys
        d1 = Pk[i + 1, ab] - Pk[i + 1, hips]
        flat = lambda v: v - (v @ up)[..., None] * up
        follow = flat(hips_p[a + 1:b])[:, None] + flat(d0)[None] + s[..., None] * (flat(d1) - flat(d0))[None]
        height = ((Pk[i, ab] @ up)[None] + s * ((Pk[i + 1, ab] - Pk[i, ab]) @ up)[None])[..., None] * up
        moved = np.linalg.norm(Pk[i + 1, ab] - Pk[i, ab], axis=-1)
        still = moved <= still_tol * np.linalg.norm(d0, axis=-1)
        lerp = Pk[i, ab][None] + s[..., None] * (Pk[i + 1, ab] - Pk[i, ab])[None]
        wp[a + 1:b] = np.where(still[None, :, None], lerp, follow + height)
    top = ab.index(parents[hips])
    fixed = keyed_pos[kidx, hips]
    tol = 1e-6 * max(float(np.abs(fixed).max()), 1.0)
    if np.abs(fixed - fixed[0]).max() <= tol and (hips_offset is None or np.abs(fixed[0] - hips_offset).max() <= tol):
        # hips that never translate under their parent (3ds Max Biped: Bip01 carries the
        # position, Bip01 Pelvis only turns; a BVH joint with no position channels): the
        # joint above them carries the hips' whole path, their height included
        wp[:, top] = hips_p - quat.rotate(wr[:, top], fixed[0][None])
    # world -> local, root first, then the hips under their new parent
    for n, j in enumerate(ab):
        p = parents[j]
        if p < 0:
            rot[:, j], pos[:, j] = wr[:, n], wp[:, n]
        else:
            k = ab.index(p)
            rot[:, j] = quat.inv_mul(wr[:, k], wr[:, n])
            pos[:, j] = quat.inv_rotate(wr[:, k], wp[:, n] - wp[:, k])
    rot[:, hips] = quat.inv_mul(wr[:, top], hips_g)
    pos[:, hips] = quat.inv_rotate(wr[:, top], hips_p - wp[:, top])
    return rot, pos
