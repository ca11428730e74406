"""The shipped models by name (runtime/models/index.json): every entry loads under its name,
the default is default.onnx, a name that does not exist is refused with the list of names
(exit 2 from the command line), `usdinbetween models` lists each with its data and license,
and each entry's benchmark line is the one its results JSON holds."""
import json
import re
from pathlib import Path

import pytest

from usdinbetween.interchange.errors import ModelError
from usdinbetween.runtime import registry
from usdinbetween.runtime.cli import main
from usdinbetween.runtime.stepper import Stepper

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "train" / "results"


def _installed():
    missing = [n for n, e in registry.index()["models"].items() if not (registry.models_dir() / e["file"]).is_file()]
    if missing:
        pytest.skip(f"shipped models not installed: {missing}")


def test_every_shipped_name_loads_and_the_default_is_default_onnx():
    _installed()
    idx = registry.index()
    assert idx["default"] in idx["models"]
    assert registry.resolve(None).name == "default.onnx" == idx["models"][idx["default"]]["file"]
    for name, e in idx["models"].items():
        st = Stepper(name)
        assert st.path.name == e["file"]
        lic = st.meta["license"]
        assert "CC BY-NC 4.0" in lic
        # a model trained on CMU carries CMU's acknowledgement, word for word
        trained_on_cmu = "cmu" in st.meta["training"]["split"]
        listed = e["license"]
        if listed.startswith("as "):              # a twin's entry points at its model's
            listed = idx["models"][listed[3:]]["license"]
        assert ("NSF EIA-0196217" in lic) == trained_on_cmu == ("NSF EIA-0196217" in listed), name


def test_unknown_model_name_lists_the_names(tmp_path, capsys):
    with pytest.raises(ModelError) as e:
        Stepper("no-such-model")
    msg = str(e.value)
    assert all(n in msg for n in registry.names())
    out = tmp_path / "out.usda"
    assert main([str(REPO / "samples" / "stage.usda"), "--model", "no-such-model", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-model" in err[0] and registry.default_name() in err[0]
    assert not out.exists()


def test_models_command_lists_data_and_license(capsys):
    _installed()
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for name in registry.names():
        assert re.search(rf"^{re.escape(name)}( \(default\))?: ", out, re.M), name
    assert f"{registry.default_name()} (default)" in out
    assert out.count("license: ") == len(registry.names())


def test_default_benchmark_line_is_its_results_json():
    """The index's one-line benchmark of the default is the ratio in train/results/*-model.json
    (one place for each number: the line is checked, not trusted)."""
    e = registry.index()["models"][registry.default_name()]
    line = e["benchmark"]
    for label, f in (("Bandai test", "bandai-model.json"), ("cmu-test", "cmu-model.json")):
        r = json.loads((RESULTS / f).read_text())
        want = "/".join(f"{r['model']['l2p'][n] / r['interp']['l2p'][n]:.2f}" for n in ("5", "15", "30", "45"))
        assert f"{label} {want}" in line, (label, want, line)
