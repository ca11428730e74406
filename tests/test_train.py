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


def test_nan_loss_stops_naming_iteration_and_checkpoint(dataset, tmp_path, capsys):
    rc = train(dataset, tmp_path / "nan", "--iterations", "200", "--lr", "1e30", "--ckpt-minutes", "0")
    assert rc == 3
    err = capsys.readouterr().err
    assert "non-finite loss at iteration" in err and "checkpoint" in err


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


def test_torchrun_two_processes(dataset, tmp_path):
    run = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
           "-m", "usdinbetween.train", "train", "--data", str(dataset), "--split", "bandai", "--run-dir", str(run),
           "--cache", str(tmp_path / "cache"), "--hidden", "32", "--iterations", "3", "--threads", "1", "--device", "cpu"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    ck = loop.load_checkpoint(run / "checkpoint.pt")
    assert ck["it"] == 3
    assert "world 2" in r.stderr
