"""L2Q / L2P / NPSS and the two baselines, against hand computations."""
from __future__ import annotations

import numpy as np
import pytest

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.train import baselines, metrics
from usdinbetween.train.data import Windows

J = 22


def _yaw(theta):
    return np.array([np.cos(theta / 2), 0.0, np.sin(theta / 2), 0.0])


def _still_windows(N=3, W=65, root=(0.0, 90.0, 0.0)):
    """N windows of W frames of the zero pose standing still."""
    sk = lafan1()
    rot = np.zeros((N, W, J, 4))
    rot[..., 0] = 1.0
    r = np.broadcast_to(np.asarray(root, dtype=float), (N, W, 3)).copy()
    return Windows(rot=rot, root=r, contacts=np.zeros((N, W, 4), bool), offsets=sk.offsets.copy(),
                   parents=sk.parents.copy(), files=["x.bvh"] * N, starts=np.zeros(N, int), window=W, stride=40)


def _unit_stats(offsets):
    return np.zeros((1, 66, 1)), np.ones((1, 66, 1)), offsets


def test_l2q_of_a_known_root_rotation():
    w = _still_windows()
    theta = np.pi / 2

    def gen(ctx_rot, ctx_root, target_rot, target_root, n):
        rot = np.repeat(target_rot[:, None], n, axis=1).copy()
        rot[:, :, 0] = _yaw(theta)         # every global quaternion becomes the yaw
        return rot, np.repeat(target_root[:, None], n, axis=1)

    res = metrics.evaluate(gen, w, _unit_stats(w.offsets), lengths=(5,))
    # By hand: each of the 22 global quaternions differs from identity by
    # (cos45° - 1, 0, sin45°, 0): squared norm (0.70711 - 1)² + 0.70711² = 0.585786.
    expected = np.sqrt(22 * 0.5857864376269049)
    assert res["l2q"]["5"] == pytest.approx(expected, abs=1e-9)
    assert expected == pytest.approx(3.58988, abs=1e-5)


def test_l2p_of_a_known_translation():
    w = _still_windows()
    d = 3.0

    def gen(ctx_rot, ctx_root, target_rot, target_root, n):
        root = np.repeat(target_root[:, None], n, axis=1).copy()
        root[..., 0] += d
        return np.repeat(target_rot[:, None], n, axis=1), root

    x_std = np.ones((1, 66, 1))
    x_std[0, 0::3] = 2.0                   # std of every X coordinate
    res = metrics.evaluate(gen, w, (np.zeros((1, 66, 1)), x_std, w.offsets), lengths=(15,))
    # Every joint moves by d along X: z-scored difference d / 2 in each of 22 coordinates.
    assert res["l2p"]["15"] == pytest.approx(np.sqrt(22 * (d / 2) ** 2), abs=1e-9)
    assert res["l2q"]["15"] == pytest.approx(0.0, abs=1e-12)


def _moving_windows(N=4, W=65, seed=0):
    rng = np.random.default_rng(seed)
    sk = lafan1()
    t = np.arange(W)[None, :, None] / 30.0
    amp = rng.uniform(0.1, 0.5, (N, 1, J))
    ang = amp * np.sin(2 * np.pi * rng.uniform(0.3, 2, (N, 1, J)) * t + rng.uniform(0, 6, (N, 1, J)))
    axis = rng.normal(size=(N, 1, J, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    rot = np.concatenate([np.cos(ang / 2)[..., None], np.sin(ang / 2)[..., None] * axis], axis=-1)
    tt = np.broadcast_to(t, (N, W, 1))
    root = np.concatenate([100 * tt + rng.normal(size=(N, 1, 1)), 90 + 0 * tt, -50 * tt], axis=-1)
    return Windows(rot=rot, root=root, contacts=np.zeros((N, W, 4), bool), offsets=sk.offsets.copy(),
                   parents=sk.parents.copy(), files=["x.bvh"] * N, starts=np.zeros(N, int), window=W, stride=40)


def test_identical_sequences_give_zero():
    w = _moving_windows()

    def oracle(ctx_rot, ctx_root, target_rot, target_root, n):
        return w.rot[:, 10:10 + n], w.root[:, 10:10 + n]

    stats = (np.zeros((1, 66, 1)), np.full((1, 66, 1), 7.0), w.offsets)
    res, curves = metrics.evaluate_detailed(oracle, w, stats, batch_size=None)
    for m in ("l2q", "l2p", "npss"):
        for n in ("5", "15", "30", "45"):
            assert res[m][n] == pytest.approx(0.0, abs=1e-12), (m, n)
    assert curves["30"]["l2p"].shape == (30,)
    assert np.allclose(curves["30"]["l2q"], 0.0)


def test_npss_time_shift_of_sinusoids_by_hand():
    T = 16
    t = np.arange(T)
    gt = np.cos(2 * np.pi * t / T) + np.cos(2 * np.pi * 3 * t / T)
    pred = np.cos(2 * np.pi * (t - 1) / T) + np.cos(2 * np.pi * 3 * (t - 1) / T)
    # Real DFT parts: gt has T/2 at bins 1, 3, 13, 15 (normalised power 1/4 each); the shifted
    # one has (T/2)cos(pi/8) at 1, 15 and (T/2)cos(3pi/8) at 3, 13: normalised powers
    # cos²(pi/8)/2 and sin²(pi/8)/2. The CDFs differ by cos(pi/4)/4 on bins 1, 2, 13, 14:
    # EMD = 4 * cos(pi/4) / 4 = 1/sqrt(2).
    assert metrics.npss(gt[None, :, None], pred[None, :, None]) == pytest.approx(1 / np.sqrt(2), abs=1e-12)
    # A pure shift of one sinusoid keeps the shape of its real power spectrum: NPSS 0.
    one = np.cos(2 * np.pi * 2 * t / T)
    shifted = np.cos(2 * np.pi * 2 * (t - 1) / T)
    assert metrics.npss(one[None, :, None], shifted[None, :, None]) == pytest.approx(0.0, abs=1e-12)


def _npss_loops(gt, pred):
    """Independent NPSS: explicit cosine sums instead of an FFT, plain loops."""
    B, T, D = gt.shape
    num, den = 0.0, 0.0
    c = np.cos(2 * np.pi * np.outer(np.arange(T), np.arange(T)) / T)
    for b in range(B):
        for d in range(D):
            pg = (c @ gt[b, :, d]) ** 2
            pp = (c @ pred[b, :, d]) ** 2
            cg = np.cumsum(pg / pg.sum())
            cp = np.cumsum(pp / pp.sum())
            emd = sum(abs(cp[k] - cg[k]) for k in range(T))
            num += pg.sum() * emd
            den += pg.sum()
    return num / den


def test_npss_matches_an_independent_computation():
    rng = np.random.default_rng(3)
    t = np.arange(20)[None, :, None]
    gt = np.sin(0.3 * t + rng.uniform(0, 6, (3, 1, 5))) * rng.uniform(0.5, 2, (3, 1, 5)) + 0.1
    pred = np.roll(gt, 2, axis=1) + 0.05 * rng.normal(size=gt.shape)
    assert metrics.npss(gt, pred) == pytest.approx(_npss_loops(gt, pred), rel=1e-10)


def test_interpolation_weights_are_the_official_ones():
    for n in (1, 5, 15, 30, 45):
        w = baselines.interp_weights(n)
        assert w.shape == (n,)
        assert np.allclose(w, np.arange(1, n + 1) / (n + 1), atol=1e-7)
        assert np.array_equal(w, np.linspace(0, 1, n + 2, dtype=np.float32)[1:-1].astype(np.float64))


def test_interpolation_reaches_the_target_after_the_last_frame():
    rng = np.random.default_rng(1)
    B, n = 2, 7
    ctx_root = rng.normal(size=(B, 10, 3)) * 50
    target_root = rng.normal(size=(B, 3)) * 50
    ctx_rot = np.zeros((B, 10, J, 4))
    ctx_rot[..., 0] = 1.0
    angle = 2.0                                        # large: true SLERP branch
    target_rot = np.zeros((B, J, 4))
    target_rot[...] = _yaw(angle)
    target_rot[:, 3] = -_yaw(0.1)                      # small and sign-flipped: linear branch
    rot, root = baselines.interpolation(ctx_rot, ctx_root, target_rot, target_root, n)
    assert rot.shape == (B, n, J, 4) and root.shape == (B, n, 3)
    start = ctx_root[:, -1]
    for k in range(n):
        assert np.allclose(root[:, k], start + (k + 1) / (n + 1) * (target_root - start), atol=1e-5)
    # One more constant step after the last transition frame lands on the target.
    assert np.allclose(2 * root[:, -1] - root[:, -2], target_root, atol=1e-4)
    # SLERP branch: constant angular steps about Y, the next one is the target itself.
    ang = 2 * np.arctan2(rot[:, :, 1, 2], rot[:, :, 1, 0])
    assert np.allclose(ang, angle * np.arange(1, n + 1) / (n + 1), atol=1e-6)
    assert np.allclose(ang[:, -1] + angle / (n + 1), angle, atol=1e-6)
    # Linear branch (|dot| > 0.99), shortest arc: normalised lerp towards +yaw(0.1).
    q1 = _yaw(0.1)
    for k in range(n):
        wk = (k + 1) / (n + 1)
        e = (1 - wk) * np.array([1.0, 0, 0, 0]) + wk * q1
        assert np.allclose(rot[:, k, 3], e / np.linalg.norm(e), atol=1e-6)
    # Weight 1 gives the target itself (on the start's hemisphere: the start is identity).
    assert np.allclose(baselines.slerp(ctx_rot[:, -1], target_rot, 1.0),
                       target_rot * np.sign(target_rot[..., :1]), atol=1e-7)


def test_zero_velocity_repeats_the_last_context_frame():
    rng = np.random.default_rng(2)
    ctx_rot = rng.normal(size=(2, 10, J, 4))
    ctx_root = rng.normal(size=(2, 10, 3))
    rot, root = baselines.zero_velocity(ctx_rot, ctx_root, None, None, 4)
    assert rot.shape == (2, 4, J, 4)
    assert np.array_equal(rot, np.repeat(ctx_rot[:, -1:], 4, axis=1))
    assert np.array_equal(root, np.repeat(ctx_root[:, -1:], 4, axis=1))


def test_past_passes_only_the_last_frames_and_checks_outputs():
    w = _moving_windows(N=2)
    seen = {}

    def gen(ctx_rot, ctx_root, target_rot, target_root, n):
        seen["ctx"] = ctx_rot.copy()
        seen["target"] = target_rot.copy()
        return baselines.zero_velocity(ctx_rot, ctx_root, target_rot, target_root, n)

    stats = _unit_stats(w.offsets)
    metrics.evaluate(gen, w, stats, lengths=(5,), n_past=3)
    assert seen["ctx"].shape == (2, 3, J, 4)
    assert np.array_equal(seen["ctx"], w.rot[:, 7:10])
    assert np.array_equal(seen["target"], w.rot[:, 15])
    with pytest.raises(InputError):
        metrics.evaluate(gen, w, stats, lengths=(5,), n_past=11)
    with pytest.raises(InputError):
        metrics.evaluate(gen, w, stats, lengths=(60,))

    def bad(ctx_rot, ctx_root, target_rot, target_root, n):
        return np.zeros((ctx_rot.shape[0], n + 1, J, 4)), np.zeros((ctx_rot.shape[0], n, 3))

    with pytest.raises(ModelError):
        metrics.evaluate(bad, w, stats, lengths=(5,))


def test_interpolation_beats_zero_velocity_on_smooth_motion():
    w = _moving_windows(N=6, seed=4)
    stats = (np.zeros((1, 66, 1)), np.full((1, 66, 1), 10.0), w.offsets)
    zv = metrics.evaluate(baselines.zero_velocity, w, stats)
    it = metrics.evaluate(baselines.interpolation, w, stats)
    for n in ("5", "15", "30", "45"):
        assert it["l2p"][n] < zv["l2p"][n]
