"""Training: a tiny run writes a checkpoint, metrics and curves and resumes exactly;
NaN losses stop with the iteration and the last good checkpoint; export refuses bad
checkpoints; torchrun with 2 processes (gloo) works."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.train import export, loop


def walk(T, seed):
    rng = np.random.default_rng(seed)
    sk = lafan1()
    t = np.arange(T)[:, None, None] / 30.0
    aa = 0.3 * np.sin(2 * np.pi * 1.1 * t + rng.uniform(0, 6, (1, 22, 3))) * rng.uniform(0.2, 1, (1, 22, 3))
    rot = quat.from_scaled_angle_axis(aa)
    rot[:, 0] = quat.mul(quat.from_angle_axis(-np.pi / 2, [0, 0, 1.0]), rot[:, 0])
    root = np.stack([np.arange(T) * 3.0, 90 + 2 * np.sin(np.arange(T) / 5), np.zeros(T)], -1)
    return Clip.from_root(sk, quat.unroll(rot), root, fps=30)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    d = tmp_path_factory.mktemp("bandai-lafan1")
    for i, style in enumerate(["active", "elderly", "normal", "youthful"]):
        write_bvh(walk(120, i), d / f"dataset-2_walk_{style}_00{i}.bvh")
    return d


def train(dataset, run, *extra):
    return loop.main(["--data", str(dataset), "--split", "bandai", "--run", str(run), "--cache", str(run.parent / "cache"),
                      "--hidden", "32", "--log-every", "2", "--threads", "1", *extra])


def test_tiny_run_checkpoints_and_resumes_exactly(dataset, tmp_path):
    assert train(dataset, tmp_path / "a", "--iterations", "6") == 0
    for f in ("checkpoint.pt", "config.json", "metrics.jsonl", "curves.png"):
        assert (tmp_path / "a" / f).is_file(), f
    assert train(dataset, tmp_path / "b", "--iterations", "3") == 0
    assert loop.load_checkpoint(tmp_path / "b" / "checkpoint.pt")["it"] == 3
    assert train(dataset, tmp_path / "b", "--iterations", "6") == 0       # a second sitting
    a = loop.load_checkpoint(tmp_path / "a" / "checkpoint.pt")
    b = loop.load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert a["it"] == b["it"] == 6
    for k in a["generator"]:
        assert torch.allclose(a["generator"][k], b["generator"][k], atol=1e-6), k


def test_copied_run_resumes_into_its_own_directory_with_lr_decay(dataset, tmp_path):
    import shutil
    assert train(dataset, tmp_path / "orig", "--iterations", "3") == 0
    before = (tmp_path / "orig" / "checkpoint.pt").read_bytes()
    shutil.copytree(tmp_path / "orig", tmp_path / "copy")
    assert train(dataset, tmp_path / "copy", "--iterations", "5", "--lr-decay-it", "4", "--lr-decay", "0.1",
                 "--trans-max", "20") == 0
    assert (tmp_path / "orig" / "checkpoint.pt").read_bytes() == before      # the original is left alone
    ck = loop.load_checkpoint(tmp_path / "copy" / "checkpoint.pt")
    assert ck["it"] == 5 and ck["config"]["run"] == str(tmp_path / "copy")
    assert ck["config"]["lr_decay_it"] == 4 and ck["config"]["trans_max"] == 20
    assert loop.load_checkpoint(tmp_path / "orig" / "checkpoint.pt")["config"]["trans_max"] == 30
    for opt in ("opt_g", "opt_d"):
        assert ck[opt]["param_groups"][0]["lr"] == pytest.approx(1e-4)       # 1e-3 x 0.1 from iteration 4


def test_nan_loss_stops_naming_iteration_and_a_finite_checkpoint(dataset, tmp_path, capsys):
    """A NaN stop names the iteration and the last good checkpoint (saved periodically, here
    every iteration), which loads and holds finite weights from before the NaN."""
    import re
    run = tmp_path / "nan"
    rc = train(dataset, run, "--iterations", "200", "--lr", "1e30", "--ckpt-minutes", "0")
    assert rc == 3
    err = capsys.readouterr().err
    m = re.search(r"non-finite loss at iteration (\d+) .*the last good checkpoint is (\S+)", err)
    assert m, err[-2000:]
    it = int(m.group(1))
    assert Path(m.group(2)) == run / "checkpoint.pt" and it >= 1
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["it"] == it
    for k, v in {**ck["generator"], **ck["critics"]}.items():
        if torch.is_tensor(v) and v.is_floating_point():
            assert torch.isfinite(v).all(), k


def test_interrupted_run_saves_and_resumes_with_clean_metrics(dataset, tmp_path, monkeypatch, capsys):
    """Ctrl-C (or SIGTERM) in the middle of a run saves the checkpoint at the iteration reached
    and says so (it lost up to ckpt-minutes of work); the metrics rows logged after the
    checkpoint a run resumes from are dropped (they came twice, backwards)."""
    run = tmp_path / "int"
    real = loop.Trainer.train_step

    def step(self):
        if self.it == 4:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(loop.Trainer, "train_step", step)
    with pytest.raises(KeyboardInterrupt):
        train(dataset, run, "--iterations", "50", "--ckpt-minutes", "100")
    assert loop.load_checkpoint(run / "checkpoint.pt")["it"] == 4
    assert "interrupted at iteration 4; checkpoint" in capsys.readouterr().err
    monkeypatch.setattr(loop.Trainer, "train_step", real)
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"it": 40, "time": 1.0}\n{"it": 4')          # rows past the checkpoint, one cut short
    assert train(dataset, run, "--iterations", "8") == 0
    import json
    its = [json.loads(r)["it"] for r in (run / "metrics.jsonl").read_text().splitlines()]
    assert its == [2, 4, 6, 8]


def test_ctrl_c_during_an_iteration_resumes_exactly(dataset, tmp_path, monkeypatch):
    """A real Ctrl-C (SIGINT) arriving while an iteration runs: the loop finishes that
    iteration and saves its whole state; the resumed run ends with the weights of an
    uninterrupted one, to the bit. The checkpoint used to be saved mid-iteration, its random
    states already moved on: 0.02 off after 30 iterations (found by QA)."""
    import os
    import signal
    args = ("--iterations", "8", "--ckpt-minutes", "100", "--batch", "4", "--hidden", "32")
    assert train(dataset, tmp_path / "straight", *args) == 0
    real = loop.Trainer.train_step

    def step(self):
        out = real(self)
        if self.it == 4:
            os.kill(os.getpid(), signal.SIGINT)        # arrives before the iteration is booked
        return out

    monkeypatch.setattr(loop.Trainer, "train_step", step)
    with pytest.raises(KeyboardInterrupt):
        train(dataset, tmp_path / "cut", *args)
    ck = loop.load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    assert ck["it"] == 5 and ck["run_avg"]
    monkeypatch.setattr(loop.Trainer, "train_step", real)
    assert train(dataset, tmp_path / "cut", *args) == 0
    a = loop.load_checkpoint(tmp_path / "straight" / "checkpoint.pt")
    b = loop.load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    assert a["it"] == b["it"] == 8
    for part in ("generator", "critics"):
        for k, v in a[part].items():
            assert torch.equal(v, b[part][k]), (part, k)


@pytest.mark.parametrize("args, match", [
    (["--batch", "0"], "--batch must be at least 1"),
    (["--hidden", "0"], "--hidden must be at least 1"),
    (["--lr", "-1"], "--lr must be 0 or more"),
])
def test_bad_numbers_are_refused_before_a_run_exists(dataset, tmp_path, args, match):
    with pytest.raises(InputError, match=match):
        loop.main(["--data", str(dataset), "--split", "bandai", "--run", str(tmp_path / "r"), *args])
    assert not (tmp_path / "r").exists()


def test_abbreviated_options_are_not_taken(dataset, tmp_path):
    """`--sig 0.3` was expanded to --sigma by argparse but not seen by the resume check: the
    change was silently ignored. Only whole option names are taken."""
    with pytest.raises(SystemExit):
        train(dataset, tmp_path / "r", "--iterations", "1", "--sig", "0.3")


def test_export_and_bad_checkpoints(dataset, tmp_path):
    assert train(dataset, tmp_path / "e", "--iterations", "2") == 0
    ck = tmp_path / "e" / "checkpoint.pt"
    out = tmp_path / "m.onnx"
    assert export.main([str(ck), "-o", str(out)]) == 0
    import onnx
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert "usdinbetween" in meta and "CC BY-NC" in meta["license"]
    with pytest.raises(InputError, match="not found"):
        export.main([str(tmp_path / "missing.pt"), "-o", str(out)])
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        export.main([str(bad), "-o", str(tmp_path / "x.onnx")])
    assert not (tmp_path / "x.onnx").exists()
    with pytest.raises(InputError, match="LSTM width"):
        export.main([str(ck), "-o", str(tmp_path / "y.onnx"), "--hidden", "1024"])
    assert not (tmp_path / "y.onnx").exists()
    before = ck.read_bytes()
    with pytest.raises(InputError, match="overwrite"):
        export.main([str(ck), "-o", str(ck)])
    assert ck.read_bytes() == before


DDP_WORKER = """
import sys, torch
from usdinbetween.train import loop
out = sys.argv[1]
fit = loop.Trainer.fit
def fit_and_dump(self):
    fit(self)
    torch.save({"it": self.it, "generator": self.gen.state_dict(), "critics": self.critics.state_dict()},
               f"{out}/rank{self.rank}.pt")
loop.Trainer.fit = fit_and_dump
sys.exit(loop.main(sys.argv[2:]))
"""


def test_torchrun_two_ranks_hold_identical_weights(dataset, tmp_path):
    """Under torchrun each rank samples its own batches; gradient averaging (DDP) must keep
    the two ranks' weights identical, and moved from the initial ones."""
    run = tmp_path / "ddp"
    worker = tmp_path / "worker.py"
    worker.write_text(DDP_WORKER)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
           str(worker), str(tmp_path), "--data", str(dataset), "--split", "bandai", "--run-dir", str(run),
           "--cache", str(tmp_path / "cache"), "--hidden", "32", "--iterations", "3", "--threads", "1", "--device", "cpu"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    assert "world 2" in r.stderr
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["it"] == 3
    a, b = (torch.load(tmp_path / f"rank{i}.pt", weights_only=False) for i in (0, 1))
    assert a["it"] == b["it"] == 3
    for part in ("generator", "critics"):
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), (part, k)
    # a step was taken: the weights differ from a fresh build with the same seed
    train(dataset, tmp_path / "fresh", "--iterations", "0")
    fresh = loop.load_checkpoint(tmp_path / "fresh" / "checkpoint.pt")["generator"]
    moved = [k for k in fresh if fresh[k].is_floating_point() and not torch.equal(fresh[k], a["generator"][k])]
    assert len(moved) > 5


# ------------------------------------------------------------ real windows, hand-computed losses

WALK = Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh"


@pytest.fixture(scope="module")
def real_dataset(tmp_path_factory):
    """The shipped real walk (Bandai capture on LaFAN1), cut into training-split files."""
    from usdinbetween.interchange.bvh import read_bvh
    d = tmp_path_factory.mktemp("real")
    w = read_bvh(WALK)
    n = w.num_frames // 3
    for i, style in enumerate(["active", "elderly", "happy"]):
        write_bvh(w.slice(i * n, (i + 1) * n), d / f"dataset-2_walk_{style}_00{i}.bvh")
    return d


def test_losses_go_down_on_real_windows(real_dataset, tmp_path):
    import json
    run = tmp_path / "fit"
    assert train(real_dataset, run, "--iterations", "25", "--log-every", "5", "--trans-min", "8", "--trans-max", "8",
                 "--batch", "8") == 0
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 5
    first, last = rows[0], rows[-1]
    print({k: (first[k], last[k]) for k in ("quat", "root", "pos", "contact", "total")})
    for k, f in (("quat", 0.97), ("root", 0.8), ("pos", 0.8), ("contact", 0.8), ("total", 0.6)):
        assert last[k] < f * first[k], (k, first[k], last[k])


class _Fixed(torch.nn.Module):
    """A stand-in generator returning the ground truth moved by known amounts."""

    def forward(self, r, p, c, n_past, L, target_index, noise):
        gt_q, gt_r, gt_c = r[:, n_past:n_past + L], p[:, n_past:n_past + L], c[:, n_past:n_past + L]
        q_raw = gt_q + gt_q.new_tensor([0.0, 0.01, 0.0, 0.0])
        return gt_q, q_raw, gt_r + gt_r.new_tensor([1.0, -2.0, 3.0]), gt_c + 0.25


def test_each_loss_term_against_a_hand_computed_case(real_dataset, tmp_path):
    """Every joint's quaternion off by 0.01 in one component, the root (so every joint) by
    (1, -2, 3) cm, every contact by 0.25: per frame the L1 terms are 22 x 0.01, 6, 22 x 6 and
    4 x 0.25, whatever the batch or the transition length."""
    from usdinbetween.train.data import load_windows
    cfg = loop.TrainConfig(data=str(real_dataset), run=str(tmp_path / "r"), batch=4, adversarial=False, threads=1,
                           cache=str(tmp_path / "cache"), model={**loop.TrainConfig().model, "hidden": 32})
    tr = loop.Trainer(cfg)
    tr.load_data(load_windows(str(real_dataset), split="bandai", part="train", progress=False))
    tr.build()
    tr.gen_ddp = _Fixed()
    r, p, c, n_past, L = tr.sample()
    terms, _, _ = tr.losses(r, p, c, n_past, L)
    assert float(terms["quat"]) == pytest.approx(0.22, rel=1e-4)
    assert float(terms["root"]) == pytest.approx(6.0, rel=1e-5)
    assert float(terms["pos"]) == pytest.approx(132.0, rel=1e-4)
    assert float(terms["contact"]) == pytest.approx(1.0, rel=1e-5)


def test_mirroring_is_the_reflected_motion(real_dataset):
    """Mirrored windows are the motion seen in a mirror: FK of the mirrored window equals
    FK of the original with z negated and left and right joints exchanged; contacts swap
    feet."""
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.kinematics import fk
    clip = read_bvh(WALK).slice(0, 30)
    sk = lafan1()
    rot = torch.from_numpy(clip.rotations[None]).float()
    root = torch.from_numpy(clip.positions[None, :, 0]).float()
    con = torch.rand(1, 30, 4)
    mr, mp, mc = loop.mirror_batch(rot, root, con, loop.mirror_joints())
    pos = np.repeat(sk.offsets[None], 30, 0)
    pos[:, 0] = clip.positions[:, 0]
    _, g = fk(clip.rotations, pos, sk.parents)
    mpos = pos.copy()
    mpos[:, 0] = mp[0].numpy()
    _, gm = fk(mr[0].numpy().astype(float), mpos, sk.parents)
    swap = [sk.names.index(n.replace("Left", "#").replace("Right", "Left").replace("#", "Right")) for n in sk.names]
    expected = g[:, swap] * np.array([1.0, 1.0, -1.0])
    assert np.abs(gm - expected).max() < 1e-3
    # contacts [LeftFoot, LeftToe, RightFoot, RightToe]: in the mirror each foot's is the other one's
    assert torch.equal(mc[..., 0], con[..., 2]) and torch.equal(mc[..., 1], con[..., 3])
    assert torch.equal(mc[..., 2], con[..., 0]) and torch.equal(mc[..., 3], con[..., 1])


def test_training_on_a_users_own_folder(dataset, tmp_path):
    """`--split folder-train`: every clip of the folder trains, whatever its name (a user's
    own data had no way in: `folder` is test-only and the named splits want their naming,
    found by QA); bench on other clips with `--split folder --stats-split folder-train`."""
    import shutil
    own = tmp_path / "own"
    own.mkdir()
    for i, f in enumerate(sorted(dataset.glob("*.bvh"))):
        shutil.copy(f, own / f"studio_take_{i}.bvh")
    assert loop.main(["--data", str(own), "--split", "folder-train", "--run", str(tmp_path / "r"), "--cache",
                      str(tmp_path / "cache"), "--hidden", "32", "--iterations", "2", "--threads", "1"]) == 0
    ck = loop.load_checkpoint(tmp_path / "r" / "checkpoint.pt")
    assert ck["it"] == 2 and ck["n_windows"] > 0


def test_a_second_ctrl_c_stops_at_once_and_saves_nothing_half_done(dataset, tmp_path, monkeypatch, capsys):
    """Two Ctrl-C in one iteration: the run stops at once and leaves the last checkpoint
    saved as it was (a half-stepped state was saved as a whole iteration, found by QA)."""
    import os
    import signal
    args = ("--iterations", "8", "--ckpt-minutes", "0", "--batch", "4", "--hidden", "32")
    real = loop.Trainer.train_step

    def step(self):
        if self.it == 4:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)       # the second: at once
        return real(self)

    monkeypatch.setattr(loop.Trainer, "train_step", step)
    with pytest.raises(KeyboardInterrupt):
        train(dataset, tmp_path / "r", *args)
    assert loop.load_checkpoint(tmp_path / "r" / "checkpoint.pt")["it"] == 4        # saved after iteration 4
    assert "stopped at once" in capsys.readouterr().err
