"""Resampling a clip to another frame rate: slerp for rotations, lerp for translations."""
from __future__ import annotations

import numpy as np

from . import quat
from .clip import Clip


def resample(clip: Clip, fps: float) -> Clip:
    """The clip at ``fps`` over the same time span. A key lands on the nearest new frame."""
    if abs(clip.fps - fps) < 1e-6 or clip.num_frames < 2:
        return clip.copy(fps=float(fps))
    duration = (clip.num_frames - 1) / clip.fps
    n = int(np.floor(duration * fps + 1e-6)) + 1
    t = np.arange(n) / fps * clip.fps                      # positions on the old frame axis
    i0 = np.minimum(np.floor(t).astype(int), clip.num_frames - 2)
    w = (t - i0)[:, None]
    rot = quat.slerp(clip.rotations[i0], clip.rotations[i0 + 1], w)
    pos = (1 - w[..., None]) * clip.positions[i0] + w[..., None] * clip.positions[i0 + 1]
    keys = np.zeros(n, dtype=bool)
    old = np.flatnonzero(clip.keys)
    keys[np.clip(np.rint(old / clip.fps * fps).astype(int), 0, n - 1)] = True
    return clip.copy(rotations=quat.unroll(rot), positions=pos, fps=float(fps), keys=keys)
