"""Frame rates from key times: the grid a set of key times (seconds) lies on."""
from __future__ import annotations

import numpy as np

FPS_CANDIDATES = (30.0, 24.0, 25.0, 60.0, 50.0, 48.0, 120.0, 100.0, 90.0, 240.0,
                  30000 / 1001, 60000 / 1001, 24000 / 1001, 15.0, 12.0)
ALIGN_TOL = 0.02   # frames: a key time within this of a frame lies on it


def on_grid(x: np.ndarray) -> bool:
    return bool(np.all(np.abs(x - np.rint(x)) < ALIGN_TOL))


def _nice(r: float) -> float:
    return float(round(r)) if abs(r - round(r)) < 1e-9 else r


def infer_fps(times: np.ndarray) -> tuple[float, str | None]:
    """The frame rate of an animation from its key times alone (glTF and FBX store times, not frames).

    1. The rate whose frames the key times fit best (in seconds; ties: a common rate before
       a fitted one, times from 0 before times from the first key, then 30, 24, 25, 60, ...):
       a common rate, or one within 0.5 % of a common rate. Times from 0: an exporter writes
       frame / fps, so a first key at 0.04 s says 25 fps where the spacings alone would fit
       30; from the first key: a clip cut out of a longer one. Blender writes 29.97 fps
       scenes on a 30.03 fps grid (frame / (fps * fps_base)): the source's own grid is kept
       so the output's frames land where its keys were.
    2. The smallest key spacing as one frame, when that is at least 10 fps (a dense clip at
       an unusual rate); otherwise 30 fps with a warning (sparse keys on no grid found)."""
    rel = times - times[0]
    if not np.any(rel > 0):
        return 30.0, None          # one key time: any rate holds it
    bases = (times, rel) if times[0] > 0 else (rel,)
    found = []                               # (misalignment in seconds, preference, rate)
    for bi, base in enumerate(bases):
        for ri, r in enumerate(FPS_CANDIDATES):
            x = base * r
            if on_grid(x):
                found.append((float(np.abs(x - np.rint(x)).max()) / r, (0, bi, ri), _nice(r)))
            n = np.rint(x)
            fit = float(np.dot(n, base) / np.dot(base, base))     # base has a positive time: rel does
            if abs(fit / r - 1) < 0.005 and abs(fit - r) > 1e-6 * r and on_grid(base * fit):
                xf = base * fit
                found.append((float(np.abs(xf - np.rint(xf)).max()) / fit, (1, bi, ri), float(round(fit, 6))))
    if found:
        best = min(e for e, _, _ in found)
        tie = 1e-6 + 4.0 * float(np.spacing(np.float32(np.abs(times).max())))   # float32 key times' own rounding
        return min((p, r) for e, p, r in found if e <= best + tie)[1], None
    d = np.diff(times)
    d = d[d > 1e-9]
    if d.size:
        dt = d.min()
        if on_grid(rel / dt) and 10.0 <= 1.0 / dt <= 1000.0:
            return float(1.0 / dt), None
    return 30.0, "key times are not on a regular grid of any usual frame rate; sampled at 30 fps"
