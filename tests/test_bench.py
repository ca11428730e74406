"""The bench command end to end on synthetic data, its errors, and (when LAFAN1_DIR is
set) the official LaFAN1 baseline numbers."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.train import baselines, bench, data, metrics
from usdinbetween.train.__main__ import main as train_main

J = 22
NAMES = [
    ("dataset-1/dataset-1_walk-back_normal_001.bvh", 220),
    ("dataset-1/dataset-1_walk_happy_001.bvh", 180),
    ("dataset-2/dataset-2_raise-up-both-hands_youthful_001.bvh", 260),
    ("dataset-2/dataset-2_run_active_002.bvh", 200),
    ("dataset-2/dataset-2_walk_youthful_009.bvh", 40),      # too short: skipped
]


def _clip(T, seed):
    r = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    ang = r.uniform(0.1, 0.5, (J, 3)) * np.sin(2 * np.pi * r.uniform(0.2, 1.5, (J, 3)) * t[:, None, None] + r.uniform(0, 6, (J, 3)))
    ang[:, 0, 1] += r.uniform(-1, 1) * t
    root = np.stack([60 * t * r.uniform(-2, 2), 90 + 3 * np.sin(4 * t), 60 * t * r.uniform(-2, 2)], -1)
    return Clip.from_root(lafan1(), quat.from_euler(ang, "zyx"), root, fps=30)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("USDINBETWEEN_CACHE", str(tmp_path / "default-cache"))


@pytest.fixture(scope="module")
def bandai_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("bandai")
    for i, (name, T) in enumerate(NAMES):
        (d / name).parent.mkdir(parents=True, exist_ok=True)
        write_bvh(_clip(T, i), d / name)
    return d


def test_bench_writes_table_json_and_plot(bandai_dir, tmp_path, capsys):
    out = tmp_path / "r" / "results.json"
    png = tmp_path / "r" / "curves.png"
    rc = bench.main(["--data", str(bandai_dir), "--split", "bandai", "--out", str(out), "--plot", str(png),
                     "--cache", str(tmp_path / "cache"), "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "Zero-Vel" in text and "Interp" in text and "L2Q" in text and "NPSS" in text
    assert "1 clips shorter than 66 frames skipped" in text
    res = json.loads(out.read_text())
    assert set(res) == {"zerov", "interp", "meta"}
    for m in ("zerov", "interp"):
        assert {"l2q", "l2p", "npss"} <= set(res[m])
        for k in res[m].values():
            assert set(k) == {"5", "15", "30", "45"} and all(np.isfinite(list(k.values())))
    n_test = len(data.window_starts(220, 65, 40)) + len(data.window_starts(260, 65, 40))
    assert res["meta"]["windows"] == n_test and res["meta"]["split"] == "bandai"
    assert res["meta"]["skipped_short"] == 1 and res["meta"]["machine"]
    assert res["meta"]["skipped_files"] == ["dataset-2/dataset-2_walk_youthful_009.bvh"]
    assert "(dataset-2/dataset-2_walk_youthful_009.bvh)" in text          # named, not only counted
    for n in ("5", "15", "30", "45"):
        assert res["interp"]["l2p"][n] < res["zerov"]["l2p"][n]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(res["meta"]["curves_30"]["interp"]["l2p"]) == 30


def test_bench_model_row_of_a_hold_still_model_is_zero_velocity(bandai_dir, tmp_path, capsys, contract_model):
    """A real ONNX model through the runtime's generator: a graph whose every step returns
    its input pose holds the last context frame, which is the Zero-Vel baseline by
    definition, so its row must equal Zero-Vel's (and differ from interpolation's)."""
    hold = contract_model("hold", root_step=(0.0, 0.0, 0.0))
    out = tmp_path / "r.json"
    assert bench.main(["--data", str(bandai_dir), "--split", "bandai", "--model", str(hold), "--out", str(out),
                       "--cache", str(tmp_path / "cache"), "--no-progress", "--past", "4"]) == 0
    res = json.loads(out.read_text())
    assert res["meta"]["past"] == 4 and "Model" in capsys.readouterr().out
    for m in ("l2q", "l2p", "npss"):
        for n in ("5", "15", "30", "45"):
            assert res["model"][m][n] == pytest.approx(res["zerov"][m][n], rel=1e-4, abs=1e-6), (m, n)
    assert res["model"]["l2p"]["15"] > 1.2 * res["interp"]["l2p"]["15"]


def test_bench_tiny_model_row(bandai_dir, tmp_path, tiny_onnx):
    """The tiny exported generator: finite numbers, different from both baselines."""
    out = tmp_path / "r.json"
    assert bench.main(["--data", str(bandai_dir), "--split", "bandai", "--model", str(tiny_onnx), "--out", str(out),
                       "--cache", str(tmp_path / "cache"), "--no-progress"]) == 0
    res = json.loads(out.read_text())
    for base in ("zerov", "interp"):
        assert res["model"]["l2p"]["30"] != pytest.approx(res[base]["l2p"]["30"], rel=1e-3)
    assert all(np.isfinite(v) for k in res["model"].values() for v in k.values())


def test_bench_model_errors(bandai_dir, tmp_path, monkeypatch):
    args = ["--data", str(bandai_dir), "--split", "bandai", "--out", str(tmp_path / "r.json"), "--no-progress"]
    with pytest.raises(ModelError, match="no such model file; pass a shipped model's name"):
        bench.main(args + ["--model", str(tmp_path / "missing.onnx")])
    fake = tmp_path / "m.onnx"
    fake.write_bytes(b"x")
    monkeypatch.setitem(sys.modules, "usdinbetween.runtime.inbetween", None)   # import fails
    with pytest.raises(ModelError, match="onnx_generator"):
        bench.main(args + ["--model", str(fake)])


def test_bench_takes_shipped_model_names(tmp_path):
    """`bench --model NAME` resolves a shipped model's name as `usdinbetween --model` does;
    an unknown name is refused with the names."""
    from usdinbetween.runtime.registry import names
    g = bench.load_model_generator("rmi-bandai", 1)
    assert Path(g.stepper.path).name == "rmi-bandai.onnx"
    with pytest.raises(ModelError, match="no shipped model is named 'nosuch'; the shipped models are " + names()[0]):
        bench.load_model_generator("nosuch")


def test_bench_output_that_is_a_folder_is_refused_first(tmp_path, bandai_dir, monkeypatch):
    monkeypatch.setattr(bench.data, "load_windows", lambda *a, **k: pytest.fail("ran before checking --out"))
    with pytest.raises(InputError, match="--out is a folder"):
        bench.main(["--data", str(bandai_dir), "--split", "bandai", "--out", str(tmp_path), "--no-progress"])


def test_bench_bad_input_exits_2(tmp_path, bandai_dir, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = str(tmp_path / "r.json")
    assert train_main(["bench", "--data", str(empty), "--split", "bandai", "--out", out]) == 2
    assert "no .bvh files" in capsys.readouterr().err
    assert train_main(["bench", "--data", str(bandai_dir), "--split", "lafan1", "--out", out]) == 2
    assert "selects no" in capsys.readouterr().err
    assert train_main(["bench", "--data", str(bandai_dir), "--split", "bandai", "--out", out,
                       "--past", "0", "--no-progress"]) == 2
    assert not Path(out).exists()


# --- the official LaFAN1 numbers ----------------------------------------------------

# [low, high) ranges of the official evaluate_test.py (ubisoft-laforge-animation-dataset).
OFFICIAL = {
    "zerov": {"l2q": [(0.550, 0.565), (1.095, 1.105), (1.505, 1.515), (1.805, 1.815)],
              "l2p": [(1.52295, 1.52305), (3.69435, 3.69445), (6.60015, 6.60025), (9.32885, 9.32895)],
              "npss": [(0.00525, 0.00535), (0.05215, 0.05225), (0.23175, 0.23185), (0.49175, 0.49185)]},
    "interp": {"l2q": [(0.215, 0.225), (0.615, 0.625), (0.975, 0.985), (1.245, 1.255)],
               "l2p": [(0.37285, 0.37295), (1.24875, 1.24885), (2.31575, 2.31585), (3.44685, 3.44695)],
               "npss": [(0.00225, 0.00235), (0.03905, 0.03915), (0.20125, 0.20135), (0.44925, 0.44935)]},
}


@pytest.mark.slow
def test_official_lafan1_baselines(tmp_path):
    root = os.environ.get("LAFAN1_DIR")
    if not root or not Path(root).is_dir():
        pytest.skip("set LAFAN1_DIR to a folder of the extracted LaFAN1 BVH files (lafan1.zip) to "
                    "check the official baseline numbers")
    cache = os.environ.get("LAFAN1_CACHE") or tmp_path
    test = data.load_windows(root, "lafan1", "test", cache_dir=cache, progress=False)
    assert len(test) == 2232
    stats = data.train_stats(root, "lafan1", cache_dir=cache, progress=False)
    for name, gen in baselines.BASELINES.items():
        res = metrics.evaluate(gen, test, stats)
        for m, ranges in OFFICIAL[name].items():
            for n, (lo, hi) in zip(("5", "15", "30", "45"), ranges):
                assert lo <= res[m][n] < hi, (name, m, n, res[m][n])
