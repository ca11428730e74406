"""Training options for motion the model never saw (issue 11): delta-interpolation starts
as the benchmark's interpolation baseline (an independent numpy implementation), in-place
windows have no horizontal root motion and contacts that follow the in-place feet, the CMU
split follows the data set's README, resumes with changed options or data are refused, and
the bf16 trainer runs."""
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from usdinbetween.interchange import quat
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.train import baselines, loop, splits
from usdinbetween.train.model import Generator, ModelConfig

from test_train import dataset, train as _train  # noqa: F401  (the same tiny data set and run helper)


def _motion(B=3, F=26, seed=0):
    rng = np.random.default_rng(seed)
    rot = quat.normalize(quat.from_scaled_angle_axis(rng.normal(0, 0.6, (B, F, 22, 3))))
    rot = quat.unroll(rot, axis=1)
    root = np.cumsum(rng.normal(0, 3, (B, F, 3)), axis=1) + [0, 90, 0]
    return rot, root


@pytest.mark.parametrize("n", [1, 5, 15])
def test_untrained_delta_generator_is_the_interpolation_baseline(n):
    sk = lafan1()
    gen = Generator(ModelConfig(hidden=16, delta_interp=True), sk.offsets, sk.parents)
    rot, root = _motion(F=10 + n + 1)
    rot[:, 10 + n] *= np.where(quat.dot(rot[:, 10 + n], rot[:, 9]) < 0, -1, 1)[..., None]  # nearest hemisphere
    t = lambda x: torch.from_numpy(np.asarray(x, np.float32))
    with torch.no_grad():
        q, _, r, _ = gen.rollout(t(rot), t(root), torch.zeros(rot.shape[0], rot.shape[1], 4), 10, n, 10 + n)
    ref_q, ref_r = baselines.interpolation(rot[:, :10], root[:, :10], rot[:, 10 + n], root[:, 10 + n], n)
    sign = np.where(quat.dot(q.numpy(), ref_q) < 0, -1.0, 1.0)[..., None]
    assert np.abs(q.numpy() * sign - ref_q).max() < 2e-4
    assert np.abs(r.numpy() - ref_r).max() < 1e-3          # cm


def test_plain_generator_is_not_interpolation():
    """Guards the test above: without delta_interp an untrained step does not interpolate."""
    sk = lafan1()
    gen = Generator(ModelConfig(hidden=16), sk.offsets, sk.parents)
    gen.decoder[-1].weight.data.zero_()
    gen.decoder[-1].bias.data.zero_()
    rot, root = _motion(F=26)
    t = lambda x: torch.from_numpy(np.asarray(x, np.float32))
    with torch.no_grad():
        _, _, r, _ = gen.rollout(t(rot), t(root), torch.zeros(3, 26, 4), 10, 15, 25)
    _, ref_r = baselines.interpolation(rot[:, :10], root[:, :10], rot[:, 25], root[:, 25], 15)
    assert np.abs(r.numpy() - ref_r).max() > 1.0


def test_in_place_windows_hold_the_root_and_recompute_contacts():
    sk = lafan1()
    T = 20
    rot = np.tile(quat.identity((1, 1, 22)), (1, T, 1, 1))
    root = np.zeros((1, T, 3))
    root[0, :, 0] = np.arange(T) * 2.0        # a glide of 2 cm per frame: feet move with the root
    root[0, :, 1] = 90.0
    ip_root, ip_con = loop.in_place(rot.astype(np.float32), root.astype(np.float32), sk.offsets, sk.parents)
    assert np.all(ip_root[..., [0, 2]] == 0) and np.allclose(ip_root[..., 1], 90)
    # held in place, the feet do not move: every foot joint is in contact (0.02 cm^2 rule)
    assert ip_con.all()


def test_cmu_split_follows_the_readme(tmp_path):
    for stem in ("06_01", "09_12", "12_03", "14_37", "01_01", "13_29", "04_01"):
        (tmp_path / f"{stem}.bvh").write_text("x")
    part = {p.stem: splits.classify(p, "cmu") for p in tmp_path.glob("*.bvh")}
    assert part == {"06_01": "test", "09_12": "test", "12_03": "test", "14_37": "test",
                    "01_01": "train", "13_29": "train", "04_01": None}
    assert splits.classify("dataset-1_walk_normal_001.bvh", "bandai+cmu") == "test"
    assert splits.classify("dataset-2_walk_active_001.bvh", "bandai+cmu") == "train"
    assert splits.classify("14_02.bvh", "bandai+cmu") == "test"
    with pytest.raises(InputError, match="unknown split"):
        splits.check_split("cmu-test")


def test_symlinked_data_sets_are_found(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "01_01.bvh").write_text("x")
    both = tmp_path / "both"
    both.mkdir()
    (both / "cmu").symlink_to(real)
    (both / "loop").symlink_to(both)           # a cycle must not hang
    assert [p.name for p in splits.find_bvh(both)] == ["01_01.bvh"]


def test_delta_inplace_bf16_run_trains_and_refuses_changed_resume(dataset, tmp_path):
    run = tmp_path / "r"
    assert _train(dataset, run, "--iterations", "4", "--delta-interp", "--inplace-p", "0.5", "--bf16", "true") == 0
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["model_config"]["delta_interp"] is True and ck["config"]["inplace_p"] == 0.5
    assert all(torch.isfinite(v).all() for v in ck["generator"].values())
    with pytest.raises(InputError, match="--sigma 0.2"):
        _train(dataset, run, "--iterations", "6", "--delta-interp", "--sigma", "0.2")
    with pytest.raises(InputError, match="--hidden 64"):
        loop.main(["--data", str(dataset), "--split", "bandai", "--run", str(run), "--hidden", "64", "--iterations", "6"])
    with pytest.raises(InputError, match="--split"):
        loop.main(["--data", str(dataset), "--split", "lafan1", "--run", str(run), "--hidden", "32", "--iterations", "6"])
    # the budget may change: this resumes
    assert _train(dataset, run, "--iterations", "6", "--delta-interp", "--inplace-p", "0.5") == 0
    assert loop.load_checkpoint(run / "checkpoint.pt")["it"] == 6


def test_init_from_a_plain_run_starts_a_delta_run_at_interpolation(dataset, tmp_path):
    assert _train(dataset, tmp_path / "plain", "--iterations", "2") == 0
    assert _train(dataset, tmp_path / "delta", "--iterations", "1", "--delta-interp", "--lr", "0",
                  "--init", str(tmp_path / "plain" / "checkpoint.pt")) == 0
    ck = loop.load_checkpoint(tmp_path / "delta" / "checkpoint.pt")
    last = sorted(k for k in ck["generator"] if k.startswith("decoder.") and k.endswith(".weight"))[-1]
    assert float(ck["generator"][last].abs().max()) == 0.0      # lr 0: still the zeroed output layer


def test_balance_weights_share_between_data_sets():
    files = ["bandai/dataset-1/a.bvh"] * 90 + ["cmu/001/01_01.bvh"] * 10
    assert np.isclose(loop.balance_weights(files, 0.0)[-10:].sum(), 0.10)      # uniform over windows
    assert np.isclose(loop.balance_weights(files, 1.0)[-10:].sum(), 0.50)      # each data set equally often
    assert np.isclose(loop.balance_weights(files, 0.5)[-10:].sum(), 10 ** 0.5 / (10 ** 0.5 + 90 ** 0.5))


# ------------------------------------------------------------------ the velocity base step

def test_velocity_step_by_hand():
    """``next = s + f (v - (s - x))`` with s the interpolation step, v = x - prev and
    f = 0.75 (1 - 1/tta): values worked out on paper."""
    from usdinbetween.train.model import velocity_step
    q = torch.tensor([[[1.0, 0.0, 0.0, 0.0]] * 22])
    t = lambda *v: torch.tensor([v], dtype=torch.float32)
    # root at x = 10 moving +2 per frame, target 20 five frames ahead: the interpolation step
    # is +2 as well, so the velocity adds nothing -> 12
    _, r = velocity_step(q, q, t(10.0, 0, 0), t(8.0, 0, 0), q, t(20.0, 0, 0), torch.tensor([5.0]), 0.75)
    assert r[0, 0].item() == pytest.approx(12.0)
    # moving +1 per frame: f = 0.75 * 4/5 = 0.6, next = 12 + 0.6 * (1 - 2) = 11.4
    _, r = velocity_step(q, q, t(10.0, 0, 0), t(9.0, 0, 0), q, t(20.0, 0, 0), torch.tensor([5.0]), 0.75)
    assert r[0, 0].item() == pytest.approx(11.4)
    # moving backwards (-3 per frame), tta 2: f = 0.375, next = 15 + 0.375 * (-3 - 5) = 12
    _, r = velocity_step(q, q, t(10.0, 0, 0), t(13.0, 0, 0), q, t(20.0, 0, 0), torch.tensor([2.0]), 0.75)
    assert r[0, 0].item() == pytest.approx(12.0)
    # one frame to the target: the target itself, whatever the velocity
    _, r = velocity_step(q, q, t(10.0, 0, 0), t(-50.0, 0, 0), q, t(20.0, 3, 4), torch.tensor([1.0]), 0.75)
    assert r[0].tolist() == pytest.approx([20.0, 3.0, 4.0])
    # rotations: a joint turning 2 deg / frame about Y, target 10 deg further 3 frames ahead
    # (slerp step 10/3 deg), kept velocity f = 0.5: 10/3 + 0.5 (2 - 10/3) = 2.6667 deg
    # (component-wise, so to first order in the small angles)
    def about_y(deg):
        a = np.radians(deg) / 2
        return torch.tensor([[[np.cos(a), 0.0, np.sin(a), 0.0]] * 22], dtype=torch.float32)
    root = t(0.0, 0, 0)
    qn, _ = velocity_step(about_y(20), about_y(18), root, root, about_y(30), root, torch.tensor([3.0]), 0.75)
    ang = np.degrees(2 * np.arctan2(qn[0, 0, 2].item(), qn[0, 0, 0].item()))
    assert ang == pytest.approx(20 + 2.6667, abs=2e-3)
    # the previous rotation given in the other hemisphere (-q is the same rotation): same result
    qm, _ = velocity_step(about_y(20), -about_y(18), root, root, about_y(30), root, torch.tensor([3.0]), 0.75)
    assert torch.allclose(qm, qn, atol=1e-6)


def test_untrained_velocity_generator_is_its_base_loop():
    """A zeroed velocity-base generator rolls out exactly the base step applied frame by
    frame from the last two context frames (an independent numpy loop)."""
    sk = lafan1()
    gen = Generator(ModelConfig(hidden=16, delta_interp=True, delta_base="velocity", base_decay=0.75),
                    sk.offsets, sk.parents)
    n = 12
    rot, root = _motion(F=10 + n + 1, seed=3)
    rot[:, 10 + n] *= np.where(quat.dot(rot[:, 10 + n], rot[:, 9]) < 0, -1, 1)[..., None]
    t = lambda x: torch.from_numpy(np.asarray(x, np.float32))
    with torch.no_grad():
        q, _, r, _ = gen.rollout(t(rot), t(root), torch.zeros(rot.shape[0], rot.shape[1], 4), 10, n, 10 + n)
    x, xp, qc, qp = root[:, 9], root[:, 8], rot[:, 9], rot[:, 8]
    tq, tr = rot[:, 10 + n], root[:, 10 + n]
    for i in range(n):
        T = n + 1 - i
        f = 0.75 * (1 - 1 / T)
        s = quat.slerp(qc, tq, np.full(qc.shape[:-1], 1.0 / T))
        qp = qp * np.where(quat.dot(qp, qc) < 0, -1.0, 1.0)[..., None]
        nq = quat.normalize(s + f * (qc - qp - (s - qc)))
        sr = x + (tr - x) / T
        nx = sr + f * (x - xp - (sr - x))
        xp, x, qp, qc = x, nx, qc, nq
        sign = np.where(quat.dot(q.numpy()[:, i], nq) < 0, -1.0, 1.0)[..., None]
        assert np.abs(q.numpy()[:, i] * sign - nq).max() < 2e-4
        assert np.abs(r.numpy()[:, i] - nx).max() < 2e-3          # cm
    # and it is not the plain interpolation (the velocity matters on this motion)
    _, ref_r = baselines.interpolation(rot[:, :10], root[:, :10], tq, tr, n)
    assert np.abs(r.numpy() - ref_r).max() > 1.0


def test_velocity_base_options_and_resume(dataset, tmp_path):
    with pytest.raises(InputError, match="--delta-base velocity needs --delta-interp"):
        _train(dataset, tmp_path / "x", "--iterations", "1", "--delta-base", "velocity")
    with pytest.raises(InputError, match="--base-decay must be in"):
        _train(dataset, tmp_path / "y", "--iterations", "1", "--delta-interp", "--delta-base", "velocity",
               "--base-decay", "1.5")
    run = tmp_path / "v"
    assert _train(dataset, run, "--iterations", "2", "--delta-interp", "--delta-base", "velocity") == 0
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["model_config"]["delta_base"] == "velocity" and ck["model_config"]["base_decay"] == 0.75
    with pytest.raises(InputError, match="--delta-base linear"):
        _train(dataset, run, "--iterations", "3", "--delta-interp", "--delta-base", "linear")
    # a linear-base delta run initialised from it gets a zeroed output layer (a new base)
    assert _train(dataset, tmp_path / "lin", "--iterations", "1", "--delta-interp", "--lr", "0",
                  "--init", str(run / "checkpoint.pt")) == 0
    ck = loop.load_checkpoint(tmp_path / "lin" / "checkpoint.pt")
    last = sorted(k for k in ck["generator"] if k.startswith("decoder.") and k.endswith(".weight"))[-1]
    assert float(ck["generator"][last].abs().max()) == 0.0


def test_longer_windows_train_longer_transitions_and_the_model_says_so(dataset, tmp_path):
    from usdinbetween.train.export import generator_from_checkpoint, metadata
    with pytest.raises(InputError, match="give --window 56 or more"):
        _train(dataset, tmp_path / "short", "--iterations", "1", "--trans-max", "45")
    run = tmp_path / "long"
    assert _train(dataset, run, "--iterations", "2", "--window", "60", "--trans-max", "45",
                  "--curriculum-epochs", "0") == 0
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["config"]["window"] == 60
    # the exported metadata gives the longest trained transition
    assert metadata(generator_from_checkpoint(ck), ck)["max_transition"] == 45
    with pytest.raises(InputError, match="--window 50"):
        _train(dataset, run, "--iterations", "3", "--window", "50", "--trans-max", "39")


def test_feet_speed_by_hand():
    # LeftFoot (joint 3) steps 3 cm along x, then 10 cm up and 4 cm along z, while the root moves 5 cm
    # per frame along x: relative to the root it steps (-2, 0) then (-5, 4) horizontally (the lift is not
    # travel); RightFoot moves with the root: no travel of its own
    x = torch.zeros(1, 3, 22, 3)
    x[0, 1, 3, 0] = 3.0
    x[0, 2, 3] = torch.tensor([3.0, 10.0, 4.0])
    x[0, :, 7, 0] = torch.tensor([0.0, 5.0, 10.0])    # RightFoot moving with the root
    x[0, :, 0, 0] = torch.tensor([0.0, 5.0, 10.0])
    s = loop.feet_speed(x)
    assert s.shape == (1, 2)
    # root moves 5 cm/frame in x: LeftFoot relative to it steps (-2, 0) then (-5, 4)
    assert float(s[0, 0]) == pytest.approx((2.0 + np.hypot(5.0, 4.0)) / 2, abs=1e-3)
    assert float(s[0, 1]) == pytest.approx(0.0, abs=1e-3)


def test_foot_speed_loss_is_trained_and_fixed_for_the_run(dataset, tmp_path):
    run = tmp_path / "fs"
    assert _train(dataset, run, "--iterations", "2", "--delta-interp", "--w-foot-speed", "0.5") == 0
    import json
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(r["foot_speed"] > 0 for r in rows if "foot_speed" in r) and any("foot_speed" in r for r in rows)
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert "foot_speed" in ck["loss_scale"] and ck["config"]["w_foot_speed"] == 0.5
    with pytest.raises(InputError, match="--w-foot-speed 0.0"):
        _train(dataset, run, "--iterations", "3", "--delta-interp", "--w-foot-speed", "0.0")
    assert _train(dataset, tmp_path / "plain", "--iterations", "2", "--delta-interp") == 0
    rows = [json.loads(x) for x in (tmp_path / "plain" / "metrics.jsonl").read_text().splitlines()]
    assert not any("foot_speed" in r for r in rows)
    # the same seed and data: the weights differ only through the term's gradient
    w0 = loop.load_checkpoint(tmp_path / "plain" / "checkpoint.pt")["generator"]
    w1 = ck["generator"]
    assert max(float((w0[k] - w1[k]).abs().max()) for k in w0 if w0[k].is_floating_point()) > 0


def test_time_warp_samples_between_frames():
    # a ramp is reproduced exactly at fractional frames; the last frame is reachable
    a = torch.arange(10.0).reshape(1, 10, 1).repeat(2, 1, 3)
    out = loop.time_warp(a, np.array([0.0, 1.5, 8.25, 9.0]))
    assert out.shape == (2, 4, 3)
    np.testing.assert_allclose(out[0, :, 0].numpy(), [0.0, 1.5, 8.25, 9.0], atol=1e-6)


def test_time_warped_batches_are_valid_motion(dataset, tmp_path):
    t = loop.Trainer(loop.TrainConfig(data=str(dataset), split="bandai", run=str(tmp_path / "tw"),
                                      cache=str(tmp_path / "cache"), batch=8, timewarp_p=1.0, timewarp_max=3.0,
                                      window=60, trans_min=41, trans_max=47, curriculum_epochs=0, mirror=False,
                                      threads=1, model=ModelConfig(hidden=16).to_dict()))
    t.load_data()
    t.build()
    W = t.data[0].shape[1]
    for _ in range(40):            # speeds up to 3x: long spans are cut to fit the window (52 and 58 of 60
                                   # frames leave -1e-14 of room after the cut: must still sample)
        r, p, c, n_past, L = t.sample()
        assert r.shape[1] == n_past + L + 1 <= W
        np.testing.assert_allclose(r.norm(dim=-1).numpy(), 1.0, atol=1e-5)
        assert set(np.unique(c.numpy())) <= {0.0, 1.0}
        # played back at another speed: no row is a plain slice of any window (roots: no sign rule, no mirror)
        root = t.data[1]
        span = r.shape[1]
        plain = torch.stack([root[:, s:s + span] for s in range(W - span + 1)], 1)      # (N, starts, span, 3)
        off = (p[:, None, None] - plain[None]).abs().amax(dim=(-1, -2)).flatten(1).amin(1)
        assert float(off.min()) > 1e-3
    assert torch.isfinite(p).all()


def _standing_step(g, B: int, tta: float):
    """Arguments of ``g.step`` for B characters in the zero pose at the origin, the target
    50 cm along +X in the same pose, ``tta`` frames ahead, no noise, a fresh LSTM state."""
    import torch
    q = torch.zeros(B, 22, 4)
    q[..., 0] = 1.0
    H = g.cfg.hidden
    return (q, torch.zeros(B, 3), torch.zeros(B, 3), torch.zeros(B, 4), q, torch.tensor([[50.0, 0.0, 0.0]] * B),
            torch.full((B,), float(tta)), torch.zeros(B, 2 * g.cfg.emb), torch.zeros(B, H), torch.zeros(B, H))


def test_tta_clamp_option_reaches_the_embedding_the_metadata_and_resume(dataset, tmp_path):
    import torch
    from usdinbetween.train.export import generator_from_checkpoint, metadata
    from usdinbetween.train.model import tta_embedding
    # the paper's clamp (25): 30 and 40 frames ahead look the same; with 48 they differ
    t = torch.tensor([30.0, 40.0])
    assert torch.equal(*tta_embedding(t, 16, 25.0))
    assert not torch.allclose(*tta_embedding(t, 16, 48.0))
    with pytest.raises(InputError, match="--tta-clamp must be at least 1"):
        _train(dataset, tmp_path / "bad", "--iterations", "1", "--tta-clamp", "0")
    run = tmp_path / "c48"
    assert _train(dataset, run, "--iterations", "2", "--tta-clamp", "48") == 0
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["model_config"]["tta_clamp"] == 48
    assert metadata(generator_from_checkpoint(ck), ck)["tta_clamp"] == 48
    # the generator's step reads it: 40 frames ahead differs from the same weights clamped at 25, 20 ahead does not
    import copy
    g48 = generator_from_checkpoint(ck)
    g25 = copy.deepcopy(g48)
    g25.cfg.tta_clamp = 25
    q = _standing_step(g48, 1, 0.0)[0]
    args = lambda t: _standing_step(g48, 1, t)
    with torch.no_grad():
        h48, h25 = (g.step(*args(40.0), prev_rot=q)[3] for g in (g48, g25))
        n48, n25 = (g.step(*args(20.0), prev_rot=q)[3] for g in (g48, g25))
    assert not torch.allclose(h48, h25) and torch.equal(n48, n25)
    with pytest.raises(InputError, match="--tta-clamp 25"):
        _train(dataset, run, "--iterations", "3", "--tta-clamp", "25")


def test_dropout_acts_while_training_only_and_is_kept_by_resume(dataset, tmp_path):
    import copy
    import torch
    from usdinbetween.train.export import generator_from_checkpoint
    with pytest.raises(InputError, match=r"--dropout must be in \[0, 1\)"):
        _train(dataset, tmp_path / "bad", "--iterations", "1", "--dropout", "1.0")
    run = tmp_path / "d30"
    assert _train(dataset, run, "--iterations", "2", "--delta-interp", "--dropout", "0.3") == 0
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["model_config"]["dropout"] == 0.3
    g = generator_from_checkpoint(ck)
    g0 = copy.deepcopy(g)
    g0.cfg.dropout = 0.0
    args = _standing_step(g, 4, 20.0)
    with torch.no_grad():
        g.train(), g0.train()
        torch.manual_seed(0)
        a = g.step(*args)[3]
        b = g.step(*args)[3]
        ref = g0.step(*args)[3]
        # training mode: each call drops other units, and the same weights without dropout differ from both
        assert not torch.allclose(a, b) and not torch.allclose(a, ref)
        g.eval()
        # inference (and so every export): the step is the network without dropout, exactly
        assert torch.equal(g.step(*args)[3], ref)
    with pytest.raises(InputError, match="--dropout 0.0 \\(the run has 0.3\\)"):
        _train(dataset, run, "--iterations", "3", "--delta-interp", "--dropout", "0.0")


def test_posture_jitter_turns_the_upper_body_of_chosen_windows_only():
    names = lafan1().names
    upper = loop.upper_body_joints()
    assert [names[j] for j in upper] == ["Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
                                         "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
                                         "RightHand"]
    g = torch.Generator().manual_seed(3)
    rot = torch.nn.functional.normalize(torch.randn(6, 9, 22, 4, generator=g), dim=-1)
    sel = torch.tensor([True, False, True, True, False, True])
    out = loop.posture_jitter(rot, sel, upper, 12.0, g)
    legs = [j for j in range(22) if j not in upper]
    assert torch.equal(out[:, :, legs], rot[:, :, legs])          # root and legs: contacts stay true
    assert torch.equal(out[~sel], rot[~sel])
    # the turn d = out * inv(rot): one rotation per window and joint, the same on every frame, at most 12 degrees
    inv = rot * rot.new_tensor((1.0, -1.0, -1.0, -1.0))
    from usdinbetween.train.model import quat_mul
    d = quat_mul(out, inv)[:, :, upper]
    d = d * torch.sign(d[..., :1])
    np.testing.assert_allclose(d[sel].numpy(), d[sel][:, :1].expand_as(d[sel]).numpy(), atol=1e-5)
    angle = np.degrees(2 * np.arccos(np.clip(d[sel][..., 0].numpy(), -1, 1)))
    assert angle.max() <= 12.0 + 1e-3 and angle.max() > 6.0
    np.testing.assert_allclose(out.norm(dim=-1).numpy(), 1.0, atol=1e-5)


def test_reversed_windows_are_real_windows_played_backwards(dataset, tmp_path):
    t = loop.Trainer(loop.TrainConfig(data=str(dataset), split="bandai", run=str(tmp_path / "rev"),
                                      cache=str(tmp_path / "cache"), batch=16, reverse_p=0.5, window=50,
                                      trans_min=20, trans_max=30, curriculum_epochs=0, mirror=False,
                                      threads=1, model=ModelConfig(hidden=16).to_dict()))
    t.load_data()
    t.build()
    root, con = t.data[1], t.data[2]
    W = root.shape[1]
    n_fwd = n_rev = 0
    for _ in range(6):
        r, p, c, n_past, L = t.sample()
        span = p.shape[1]
        starts = range(W - span + 1)
        plain = torch.stack([root[:, s:s + span] for s in starts], 1)            # (N, starts, span, 3)
        fwd = (p[:, None, None] - plain[None]).abs().amax(dim=(-1, -2)).flatten(1).amin(1) < 1e-6
        rev = (p.flip(1)[:, None, None] - plain[None]).abs().amax(dim=(-1, -2)).flatten(1).amin(1) < 1e-6
        assert bool((fwd | rev).all())                  # every row is a window, forwards or backwards
        n_fwd, n_rev = n_fwd + int(fwd.sum()), n_rev + int((rev & ~fwd).sum())
        # a reversed row's contacts are its window's, reversed with it
        for i in torch.nonzero(rev & ~fwd).flatten().tolist():
            k = int(((p[i].flip(0)[None, None] - plain).abs().amax(dim=(-1, -2)) < 1e-6).nonzero()[0][0])
            s = int(((p[i].flip(0)[None] - plain[k]).abs().amax(dim=(-1, -2)) < 1e-6).nonzero()[0][0])
            assert torch.equal(c[i].flip(0), con[k, s:s + span])
            dots = (r[i].flip(0) * t.data[0][k, s:s + span]).sum(-1).abs()        # the same rotations, either sign
            np.testing.assert_allclose(dots.numpy(), 1.0, atol=1e-5)
    assert n_fwd > 10 and n_rev > 10
