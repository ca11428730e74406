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
