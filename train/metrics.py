"""L2Q, L2P and NPSS exactly as the official LaFAN1 benchmark (``lafan1/benchmarks.py``;
``shared/docs/method.md`` §7), for any generator behind one interface.

For a transition of ``n`` frames in windows of the test set (65 frames, canonical frame):
the past context is frames ``10 - n_past .. 9``, the target is frame ``10 + n`` and the
metrics are computed on frames ``10 .. 10 + n - 1`` (the target excluded). Ground truth and
prediction both go through FK with the same training bone offsets:

- L2Q: per frame, the L2 norm of the difference of the global quaternions of all joints
  (no normalisation, no sign fix), averaged over frames and windows;
- L2P: per frame, the L2 norm of the difference of the global joint positions z-scored
  with the training ``x_mean`` / ``x_std`` (1, 66, 1), averaged;
- NPSS (Gopalakrishnan et al. 2019, official ``fast_npss``) on the flattened global
  quaternions (B, n, 88): real part of the FFT over time, squared, normalised per
  (window, dimension) by its total; EMD = L1 distance of the cumulative sums; average of
  the EMDs weighted by the ground-truth total power.

A generator is a callable
``generator(ctx_rot (B, P, J, 4), ctx_root (B, P, 3), target_rot (B, J, 4), target_root (B, 3), n)
-> (rot (B, n, J, 4), root (B, n, 3))`` returning local quaternions and root positions in
the canonical frame of the window.
"""
from __future__ import annotations

import numpy as np

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.kinematics import fk

LENGTHS = (5, 15, 30, 45)
N_PAST = 10   # the canonical context length: the target is frame N_PAST + n


def _offsets(offsets, J: int) -> np.ndarray:
    """Bone offsets as (J, 3); also accepts the official (1, 1, J - 1, 3)."""
    o = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    if o.shape[0] == J - 1:
        o = np.concatenate([np.zeros((1, 3)), o], axis=0)
    if o.shape[0] != J:
        raise InputError(f"bone offsets have {o.shape[0]} rows, expected {J}")
    return o


def global_fk(rot, root, offsets, parents):
    """Global quaternions and positions from local quaternions (..., J, 4), root
    positions (..., 3) and the constant bone offsets."""
    rot = np.asarray(rot, dtype=np.float64)
    lpos = np.broadcast_to(_offsets(offsets, rot.shape[-2]), rot.shape[:-1] + (3,)).copy()
    lpos[..., 0, :] = root
    return fk(rot, lpos, parents)


def l2q_frames(gt_grot, pred_grot) -> np.ndarray:
    """(B, n) L2 norms of the global quaternion differences over all joints."""
    d = np.asarray(pred_grot, dtype=np.float64) - np.asarray(gt_grot, dtype=np.float64)
    return np.sqrt(np.sum(d ** 2, axis=(-2, -1)))


def l2p_frames(gt_gpos, pred_gpos, x_mean, x_std) -> np.ndarray:
    """(B, n) L2 norms of the z-scored global position differences (x_mean/x_std (1, 3J, 1))."""
    gt = np.asarray(gt_gpos, dtype=np.float64)
    pr = np.asarray(pred_gpos, dtype=np.float64)
    B, n = gt.shape[:2]
    m = np.asarray(x_mean, dtype=np.float64).reshape(-1)
    s = np.asarray(x_std, dtype=np.float64).reshape(-1)
    zg = (gt.reshape(B, n, -1) - m) / s
    zp = (pr.reshape(B, n, -1) - m) / s
    return np.sqrt(np.sum((zp - zg) ** 2, axis=-1))


def npss(gt_seq, pred_seq) -> float:
    """Normalized Power Spectrum Similarity of (B, T, D) sequences (official fast_npss)."""
    gt_seq = np.asarray(gt_seq, dtype=np.float64)
    pred_seq = np.asarray(pred_seq, dtype=np.float64)
    gt_power = np.square(np.real(np.fft.fft(gt_seq, axis=1)))
    pred_power = np.square(np.real(np.fft.fft(pred_seq, axis=1)))
    gt_total = np.sum(gt_power, axis=1)
    pred_total = np.sum(pred_power, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        # A dimension with no power at all (never on real data; e.g. a component that is
        # exactly 0 in a synthetic clip) has no spectrum: its CDF is taken as 0, and a
        # ground-truth dimension without power has weight 0.
        gt_norm = np.nan_to_num(gt_power / gt_total[:, None, :], nan=0.0, posinf=0.0, neginf=0.0)
        pred_norm = np.nan_to_num(pred_power / pred_total[:, None, :], nan=0.0, posinf=0.0, neginf=0.0)
    gt_cdf = np.cumsum(gt_norm, axis=1)
    pred_cdf = np.cumsum(pred_norm, axis=1)
    emd = np.sum(np.abs(pred_cdf - gt_cdf), axis=1)
    if not np.any(gt_total > 0):
        return float(np.mean(emd))
    return float(np.average(emd, weights=gt_total))


FEET = (3, 7)   # LaFAN1 LeftFoot, RightFoot


def foot_speed(gpos) -> float:
    """Mean horizontal speed (cm per frame) of the feet relative to the root over a
    transition (N, n, J, 3): a stride shows even when the root stays in place."""
    rel = np.asarray(gpos)[:, :, FEET, :] - np.asarray(gpos)[:, :, :1, :]
    if rel.shape[1] < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(rel[..., [0, 2]], axis=1), axis=-1).mean())


def _predict(generator, ctx_rot, ctx_root, target_rot, target_root, n, batch_size):
    B, J = ctx_rot.shape[0], ctx_rot.shape[2]
    rots, roots = [], []
    step = B if not batch_size else int(batch_size)
    for i in range(0, B, step):
        sl = slice(i, i + step)
        out = generator(ctx_rot[sl], ctx_root[sl], target_rot[sl], target_root[sl], n)
        try:
            rot, root = out
            rot = np.asarray(rot, dtype=np.float64)
            root = np.asarray(root, dtype=np.float64)
        except (TypeError, ValueError):
            raise ModelError("the generator must return (rot (B, n, J, 4), root (B, n, 3))") from None
        b = ctx_rot[sl].shape[0]
        if rot.shape != (b, n, J, 4) or root.shape != (b, n, 3):
            raise ModelError(f"the generator returned rot {rot.shape} and root {root.shape}; "
                             f"expected {(b, n, J, 4)} and {(b, n, 3)}")
        if not (np.isfinite(rot).all() and np.isfinite(root).all()):
            raise ModelError(f"the generator returned non-finite values for a {n}-frame transition")
        rots.append(rot)
        roots.append(root)
    return np.concatenate(rots, axis=0), np.concatenate(roots, axis=0)


def _unpack_stats(stats):
    if isinstance(stats, dict):
        return stats["x_mean"], stats["x_std"], stats["offsets"]
    x_mean, x_std, offsets = stats
    return x_mean, x_std, offsets


def evaluate_length(generator, rot, root, stats, parents, n: int, n_past: int = N_PAST,
                    batch_size: int | None = 1024):
    """Metrics of one transition length on canonical windows ``rot`` (N, W, J, 4) and
    ``root`` (N, W, 3). Returns ``({"l2q", "l2p", "npss"}, per-frame {"l2q", "l2p"} (n,))``."""
    x_mean, x_std, offsets = _unpack_stats(stats)
    rot = np.asarray(rot, dtype=np.float64)
    root = np.asarray(root, dtype=np.float64)
    N, W, J = rot.shape[:3]
    if N == 0:
        raise InputError("no test windows to evaluate")
    if not (1 <= n_past <= N_PAST):
        raise InputError(f"--past must be between 1 and {N_PAST} (got {n_past})")
    if W < N_PAST + n + 1:
        raise InputError(f"windows of {W} frames are too short for {n}-frame transitions "
                         f"({N_PAST + n + 1} frames needed)")
    ctx = slice(N_PAST - n_past, N_PAST)
    trans = slice(N_PAST, N_PAST + n)
    pred_rot, pred_root = _predict(generator, rot[:, ctx], root[:, ctx], rot[:, N_PAST + n],
                                   root[:, N_PAST + n], n, batch_size)
    gt_grot, gt_gpos = global_fk(rot[:, trans], root[:, trans], offsets, parents)
    pr_grot, pr_gpos = global_fk(pred_rot, pred_root, offsets, parents)
    q = l2q_frames(gt_grot, pr_grot)
    p = l2p_frames(gt_gpos, pr_gpos, x_mean, x_std)
    s = npss(gt_grot.reshape(N, n, -1), pr_grot.reshape(N, n, -1))
    return ({"l2q": float(q.mean()), "l2p": float(p.mean()), "npss": s,
             "foot_speed": foot_speed(pr_gpos), "foot_speed_gt": foot_speed(gt_gpos)},
            {"l2q": q.mean(axis=0), "l2p": p.mean(axis=0)})


def evaluate_detailed(generator, windows, stats, lengths=LENGTHS, n_past: int = N_PAST,
                      batch_size: int | None = 1024):
    """Like :func:`evaluate`, and also the per-frame error curves
    ``{str(n): {"l2q": (n,), "l2p": (n,)}}`` averaged over windows."""
    res = {"l2q": {}, "l2p": {}, "npss": {}, "foot_speed": {}, "foot_speed_gt": {}}
    curves = {}
    for n in lengths:
        m, c = evaluate_length(generator, windows.rot, windows.root, stats, windows.parents,
                               int(n), n_past, batch_size)
        for k in res:
            res[k][str(n)] = m[k]
        curves[str(n)] = c
    return res, curves


def evaluate(generator, windows, stats, lengths=LENGTHS, n_past: int = N_PAST,
             batch_size: int | None = 1024) -> dict:
    """``{"l2q": {"5": x, ...}, "l2p": {...}, "npss": {...}}`` of a generator on test windows
    (a :class:`usdinbetween.train.data.Windows`), with ``stats = (x_mean, x_std, offsets)``
    from the training part. ``n_past`` < 10 passes only the last ``n_past`` context frames."""
    return evaluate_detailed(generator, windows, stats, lengths, n_past, batch_size)[0]


def error_curve(generator, windows, stats, n: int = 30, n_past: int = N_PAST,
                batch_size: int | None = 1024) -> dict:
    """Per-frame errors ``{"l2q": (n,), "l2p": (n,)}`` across an n-frame transition."""
    return evaluate_length(generator, windows.rot, windows.root, stats, windows.parents, n,
                           n_past, batch_size)[1]
