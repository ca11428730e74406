"""Resampling motion in time: slerp for rotations, lerp for translations.

Positions on a clip's frame axis are fractional frame indices (``x = t * fps``): a whole
number copies that frame exactly (bit for bit), anything else interpolates between the
two frames around it. :func:`gap_plan` lays a model-rate grid (30 fps) over the gap
between two keys so both keys land exactly on it; :func:`resample` converts a whole clip.
"""
from __future__ import annotations

import numpy as np

from . import quat
from .clip import Clip
from .errors import InputError


def _pyramid(p0, p1, p2, p3, u, lerp):
    """Uniform Catmull-Rom between ``p1`` and ``p2`` at ``u`` in (0, 1) as the Barry-Goldman
    pyramid of linear interpolations ``lerp(a, b, t)`` (slerp for rotations)."""
    a1 = lerp(p0, p1, u + 1.0)
    a2 = lerp(p1, p2, u)
    a3 = lerp(p2, p3, u - 1.0)
    b1 = lerp(a1, a2, (u + 1.0) / 2.0)
    b2 = lerp(a2, a3, u / 2.0)
    return lerp(b1, b2, u)


def _lerp(a, b, t):
    t = np.asarray(t)[..., None]
    return a + t * (b - a)


def sample_frames(rot, pos, x, cubic: bool = True):
    """Rotations ``(T, J, 4)`` and translations ``(T, J, 3)`` at fractional frame positions
    ``x`` ``(N,)`` in ``[0, T - 1]``: ``(rot (N, J, 4), pos (N, J, 3))``. A whole-number
    position is a copy of that frame. Between frames: uniform Catmull-Rom through the four
    frames around ``x`` (one frame extrapolated beyond each end of the clip), built from slerps for
    rotations and lerps for translations; ``cubic=False``: one slerp / lerp between the two
    frames around ``x``. The cubic keeps resampling there and back (24 -> 30 -> 24 fps)
    within a fraction of a millimetre on captured motion, where linear interpolation
    smooths it by a few millimetres."""
    rot = np.asarray(rot, dtype=np.float64)
    pos = np.asarray(pos, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    T = rot.shape[0]
    if x.size and (not np.isfinite(x).all() or x.min() < -1e-9 or x.max() > T - 1 + 1e-9):
        raise InputError(f"frame positions {x.min():g}..{x.max():g} lie outside the {T} frames")
    x = np.clip(x, 0.0, T - 1)
    i1 = np.minimum(np.floor(x).astype(np.int64), max(T - 2, 0))
    w = x - i1
    i2 = np.minimum(i1 + 1, T - 1)
    out_r = rot[i1].copy()
    out_p = pos[i1].copy()
    exact_hi = w >= 1.0                       # only at the last frame
    out_r[exact_hi], out_p[exact_hi] = rot[i2[exact_hi]], pos[i2[exact_hi]]
    m = (w > 0.0) & ~exact_hi
    if m.any():
        wm, a, b = w[m][:, None], i1[m], i2[m]
        if cubic:
            # one frame extrapolated at each end, so the motion keeps its speed into the last frame
            rp = np.concatenate([quat.slerp(rot[1:2], rot[:1], 2.0), rot, quat.slerp(rot[-2:-1], rot[-1:], 2.0)])
            pp = np.concatenate([2 * pos[:1] - pos[1:2], pos, 2 * pos[-1:] - pos[-2:-1]])
            out_r[m] = _pyramid(rp[a], rp[a + 1], rp[b + 1], rp[b + 2], wm, quat.slerp)
            out_p[m] = _pyramid(pp[a], pp[a + 1], pp[b + 1], pp[b + 2], wm, _lerp)
        else:
            out_r[m] = quat.slerp(rot[a], rot[b], wm)
            out_p[m] = _lerp(pos[a], pos[b], wm)
    return out_r, out_p


def nearest_frames(x, n_frames: int) -> np.ndarray:
    """The frame nearest to each fractional position ``x``, within ``0 .. n_frames - 1``."""
    return np.clip(np.rint(np.asarray(x, dtype=np.float64)), 0, n_frames - 1).astype(np.int64)


def gap_plan(a: int, b: int, fps: float, model_fps: float = 30.0) -> tuple[int, float]:
    """The model-rate grid of the gap between keys at source frames ``a < b`` of a clip at
    ``fps``: ``(n, step)`` with ``n = round((t_b - t_a) * model_fps) - 1`` (at least 0)
    frames generated between the keys, and ``step = (b - a) / (n + 1)`` source frames per
    model frame, so that both keys lie exactly on the grid (the grid is stretched by at most
    half a model frame over the gap)."""
    if not b > a:
        raise InputError(f"key frames {a} and {b} are not in increasing order")
    if not (np.isfinite(fps) and fps > 0 and np.isfinite(model_fps) and model_fps > 0):
        raise InputError(f"frame rate {fps} (model {model_fps}) is not positive")
    n = max(int(np.floor((b - a) / fps * model_fps + 0.5)) - 1, 0)
    return n, (b - a) / (n + 1)


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at ``fps`` over the same time span. A key lands on the nearest new frame."""
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"{clip.source or 'clip'}: cannot resample to a frame rate of {fps}")
    if abs(clip.fps - fps) < 1e-6 or clip.num_frames < 2:
        return clip.copy(fps=float(fps))
    duration = (clip.num_frames - 1) / clip.fps
    from .limits import check_duration, check_frames
    check_duration(clip.source or "clip", duration)
    n = check_frames(f"{clip.source or 'clip'}: resampled to {fps:g} fps", np.floor(duration * fps + 1e-6) + 1,
                     clip.skeleton.num_joints)
    x = np.minimum(np.arange(n) / fps * clip.fps, clip.num_frames - 1)   # positions on the old frame axis
    rot, pos = sample_frames(clip.rotations, clip.positions, x)
    keys = np.zeros(n, dtype=bool)
    old = np.flatnonzero(clip.keys)
    keys[nearest_frames(old / clip.fps * fps, n)] = True
    return clip.copy(rotations=quat.unroll(rot), positions=pos, fps=float(fps), keys=keys)
