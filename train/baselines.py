"""The two naive baselines of the LaFAN1 benchmark, as generators.

Both follow ``lafan1/benchmarks.py`` / ``utils.interpolate_local`` of the official
ubisoft-laforge-animation-dataset (``shared/docs/method.md`` §7):

- zero-velocity: every transition frame repeats the last context frame (local quaternions
  and root position);
- interpolation: LERP of the root position and SLERP of the local quaternions between the
  last context frame and the target, with ``n + 2`` evenly spaced weights (float32, as the
  official ``np.linspace(..., dtype=np.float32)``) of which the two endpoints are dropped;
  the SLERP is the official one: normalised inputs, shortest arc, linear blend when
  ``1 - |dot| < 0.01``, normalised output.

A generator is any callable
``generator(ctx_rot (B, P, J, 4), ctx_root (B, P, 3), target_rot (B, J, 4), target_root (B, 3), n)
-> (rot (B, n, J, 4), root (B, n, 3))`` in the canonical frame of the window.
"""
from __future__ import annotations

import numpy as np


def _normalize(q: np.ndarray, eps: float = 1e-8) -> np.ndarray:
    """The official ``quat_normalize``: q / (|q| + eps)."""
    return q / (np.linalg.norm(q, axis=-1, keepdims=True) + eps)


def interp_weights(n: int) -> np.ndarray:
    """The n interpolation weights of an n-frame transition: ``linspace(0, 1, n + 2)`` in
    float32 without its endpoints, as float64."""
    return np.linspace(0.0, 1.0, num=n + 2, dtype=np.float32)[1:-1].astype(np.float64)


def slerp(a: np.ndarray, b: np.ndarray, w) -> np.ndarray:
    """The official SLERP: shortest arc, linear blend when 1 - |dot| < 0.01, normalised.
    ``a``, ``b`` (..., 4); ``w`` broadcasts against ``a[..., 0]``."""
    a = _normalize(np.asarray(a, dtype=np.float64))
    b = _normalize(np.asarray(b, dtype=np.float64))
    d = np.sum(a * b, axis=-1)
    b = np.where((d < 0.0)[..., None], -b, b)
    d = np.abs(d)
    w = np.zeros_like(d) + np.asarray(w, dtype=np.float64)
    linear = (1.0 - d) < 0.01
    omega = np.arccos(np.clip(d, -1.0, 1.0))
    sin_omega = np.where(linear, 1.0, np.sin(omega))
    w0 = np.where(linear, 1.0 - w, np.sin((1.0 - w) * omega) / sin_omega)
    w1 = np.where(linear, w, np.sin(w * omega) / sin_omega)
    return _normalize(w0[..., None] * a + w1[..., None] * b)


def zero_velocity(ctx_rot, ctx_root, target_rot, target_root, n: int):
    """Repeat the last context frame for every transition frame."""
    ctx_rot = np.asarray(ctx_rot, dtype=np.float64)
    ctx_root = np.asarray(ctx_root, dtype=np.float64)
    rot = np.repeat(ctx_rot[:, -1:], n, axis=1)
    root = np.repeat(ctx_root[:, -1:], n, axis=1)
    return rot, root


def interpolation(ctx_rot, ctx_root, target_rot, target_root, n: int):
    """LERP the root and SLERP the local quaternions from the last context frame to the target."""
    start_q = np.asarray(ctx_rot, dtype=np.float64)[:, -1]          # (B, J, 4)
    start_r = np.asarray(ctx_root, dtype=np.float64)[:, -1]         # (B, 3)
    end_q = np.asarray(target_rot, dtype=np.float64)
    end_r = np.asarray(target_root, dtype=np.float64)
    w = interp_weights(n)
    root = start_r[:, None, :] + w[None, :, None] * (end_r - start_r)[:, None, :]
    rot = np.stack([slerp(start_q, end_q, wi) for wi in w], axis=1)
    return rot, root


BASELINES = {"zerov": zero_velocity, "interp": interpolation}
LABELS = {"zerov": "Zero-Vel", "interp": "Interp", "model": "Model"}
