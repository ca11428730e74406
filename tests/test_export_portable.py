"""The portable model (``export --portable`` / ``--from-onnx``): standard ONNX operators only,
the same contract, and the same transition in onnx's own reference evaluator (independent of
onnxruntime) as in onnxruntime."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.runtime.stepper import INPUTS, OUTPUTS, Stepper

onnx = pytest.importorskip("onnx")
pytest.importorskip("torch")


def _export(tiny_model, path, **kw):
    from usdinbetween.train.export import export_onnx, metadata
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # the TorchScript exporter's notices
        export_onnx(tiny_model.generator, path, metadata(tiny_model.generator, extra={"weights": "test"}), **kw)
    return path


@pytest.fixture(scope="module")
def int8_model(tiny_model, tmp_path_factory):
    return _export(tiny_model, tmp_path_factory.mktemp("int8") / "tiny-int8.onnx", int8_lstm=True)


def _ops(path):
    m = onnx.load(str(path))
    return {(n.domain, n.op_type) for n in m.graph.node}, {o.domain: o.version for o in m.opset_import}


def _reference_transition(path, stepper, rot, root, n):
    """Step one transition twice from the same start: in onnxruntime (the Stepper) and in
    ``onnx.reference.ReferenceEvaluator``, feeding each one's outputs back as the contract
    says (prev_root <- root, root <- next_root, ..., tta - 1). Worst difference per step."""
    from onnx.reference import ReferenceEvaluator
    h = stepper.start(rot[:10], root[:10], rot[-1], root[-1], n, sigma=0.5, seed=2)
    x = {k: np.array(v, dtype=np.float32) for k, v in stepper.save(h).items() if k in stepper._inputs}
    ref = ReferenceEvaluator(onnx.load(str(path)))
    worst = []
    for _ in range(n):
        stepper._advance(h)
        o = dict(zip(OUTPUTS, ref.run(None, x)))
        worst.append(max(float(np.abs(o[a] - getattr(h, b)).max()) for a, b in (
            ("next_rot", "rot"), ("next_root", "root"), ("next_contacts", "contacts"), ("h_out", "h"), ("c_out", "c"))))
        if "prev_rot" in x:
            x["prev_rot"] = x["rot"]
        x.update(prev_root=x["root"], root=o["next_root"], rot=o["next_rot"], contacts=o["next_contacts"],
                 h=o["h_out"], c=o["c_out"], tta=x["tta"] - 1.0)
    return np.array(worst), h


@pytest.mark.parametrize("which", ["tiny_model", "tiny_velocity_model"])
def test_portable_export_from_checkpoint(which, request, make_motion, tmp_path):
    import torch
    from usdinbetween.runtime.stepper import CONTRACTS
    tiny_model = request.getfixturevalue(which)
    from usdinbetween.train.export import PORTABLE_OPSET, main
    from usdinbetween.train.model import FEATURE_LAYOUT_VERSION
    ck = tmp_path / "tiny-train.pt"          # a training-style checkpoint, as `train` writes it
    gen = tiny_model.generator
    torch.save({"generator": gen.state_dict(), "model_config": gen.cfg.to_dict(), "config": {"model": gen.cfg.to_dict()},
                "feature_layout": FEATURE_LAYOUT_VERSION, "it": 7}, ck)
    path = tmp_path / "p.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # the TorchScript exporter's notices
        assert main([str(ck), "-o", str(path), "--portable"]) == 0
    ops, opsets = _ops(path)
    assert opsets == {"": PORTABLE_OPSET} and PORTABLE_OPSET <= 15          # Sentis reads opsets 7-15
    assert ("", "LSTM") in ops and all(d == "" for d, _ in ops)
    onnx.checker.check_model(onnx.load(str(path)), full_check=True)
    st = Stepper(path)                       # the contract check of the runtime passes
    want = CONTRACTS[2] if gen.uses_prev_rot else INPUTS       # contract 2: prev_rot as well
    assert [i.name for i in st._sess.get_inputs()] == list(want) and st.contract == (2 if gen.uses_prev_rot else 1)
    assert [o.name for o in st._sess.get_outputs()] == list(OUTPUTS)
    rot, root = make_motion(41, 5)
    worst, _ = _reference_transition(path, st, rot, root, 20)
    assert worst.max() < 1e-4, worst
    # the portable graph computes what the default (opset 17) export computes
    a, b = Stepper(tiny_model.path), Stepper(path)
    out = [s.generate(s.start(rot[:10], root[:10], rot[40], root[40], 20)) for s in (a, b)]
    assert np.abs(out[0][0] - out[1][0]).max() < 1e-5 and np.abs(out[0][1] - out[1][1]).max() < 1e-4


def test_from_onnx_replaces_the_int8_lstm_and_keeps_the_contract(tiny_model, int8_model, make_motion, tmp_path):
    from usdinbetween.train.export import PORTABLE_FROM_INT8, main
    ops8, _ = _ops(int8_model)
    assert ("com.microsoft", "DynamicQuantizeLSTM") in ops8
    dst = tmp_path / "tiny-portable.onnx"
    assert main(["--from-onnx", str(int8_model), "-o", str(dst)]) == 0
    ops, opsets = _ops(dst)
    assert opsets == {"": 15} and ("", "LSTM") in ops and all(d == "" for d, _ in ops)
    m = onnx.load(str(dst))
    onnx.checker.check_model(m, full_check=True)
    assert {i.data_type for i in m.graph.initializer} <= {onnx.TensorProto.FLOAT, onnx.TensorProto.INT64}
    meta8 = json.loads({p.key: p.value for p in onnx.load(str(int8_model)).metadata_props}["usdinbetween"])
    meta = json.loads({p.key: p.value for p in m.metadata_props}["usdinbetween"])
    assert meta["weights"] == PORTABLE_FROM_INT8
    assert {k: v for k, v in meta.items() if k not in ("weights", "portable")} == \
        {k: v for k, v in meta8.items() if k != "weights"}
    s8, sp = Stepper(int8_model), Stepper(dst)
    assert [(i.name, i.shape, i.type) for i in s8._sess.get_inputs()] == \
        [(i.name, i.shape, i.type) for i in sp._sess.get_inputs()]
    assert [(o.name, o.shape, o.type) for o in s8._sess.get_outputs()] == \
        [(o.name, o.shape, o.type) for o in sp._sess.get_outputs()]
    rot, root = make_motion(41, 6)
    worst, _ = _reference_transition(dst, sp, rot, root, 20)
    assert worst.max() < 1e-4, worst
    # same weights as the int8 model: it differs only by the int8 rounding of the activations
    # (the int8 model itself is 1e-2 from the float32 one, see test_stepper)
    q8 = s8.generate(s8.start(rot[:10], root[:10], rot[40], root[40], 20))[0]
    qp = sp.generate(sp.start(rot[:10], root[:10], rot[40], root[40], 20))[0]
    qf = Stepper(tiny_model.path).generate(Stepper(tiny_model.path).start(rot[:10], root[:10], rot[40], root[40], 20))[0]
    assert np.abs(qp - q8).max() < 2e-2
    assert np.abs(qp - qf).max() > 0          # int8-rounded weights, not the float32 originals
    # the weights are the dequantised int8 ones: (q - zero_point) * scale, by hand
    from onnx import numpy_helper
    i8 = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(int8_model)).graph.initializer}
    ip = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    node8 = next(n for n in onnx.load(str(int8_model)).graph.node if n.op_type == "DynamicQuantizeLSTM")
    nodep = next(n for n in m.graph.node if n.op_type == "LSTM")
    W = ip[nodep.input[1]]
    Wq = i8[node8.input[1]].astype(np.float32)
    want = (Wq - i8[node8.input[9]].astype(np.float32)) * i8[node8.input[8]]
    np.testing.assert_array_equal(W, want.transpose(0, 2, 1))


def test_portable_refusals(tiny_model, int8_model, tmp_path):
    from usdinbetween.train.export import check_portable, main
    with pytest.raises(ModelError, match="DynamicQuantizeLSTM"):
        check_portable(onnx.load(str(int8_model)), "tiny-int8.onnx")
    with pytest.raises(ModelError, match="opset 17"):
        check_portable(onnx.load(str(tiny_model.path)), "tiny.onnx")
    with pytest.raises(InputError, match="exclude each other"):
        main([str(tiny_model.checkpoint), "-o", str(tmp_path / "x.onnx"), "--portable", "--int8-lstm"])
    with pytest.raises(InputError, match="overwrite"):
        main(["--from-onnx", str(int8_model), "-o", str(int8_model)])
    with pytest.raises(ModelError, match="no such model file"):
        main(["--from-onnx", str(tmp_path / "missing.onnx"), "-o", str(tmp_path / "y.onnx")])
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="not a readable ONNX model"):
        main(["--from-onnx", str(bad), "-o", str(tmp_path / "z.onnx")])
    assert not (tmp_path / "y.onnx").exists() and not (tmp_path / "z.onnx").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.onnx"]      # no temporary files left


def test_shipped_portable_model_matches_the_int8_default(make_motion):
    from usdinbetween.runtime.stepper import default_model_path
    d = default_model_path()
    p = d.with_name("default-portable.onnx")
    if not (d.is_file() and p.is_file()):
        pytest.skip("runtime/models/default.onnx or default-portable.onnx is not installed")
    ops, opsets = _ops(p)
    assert opsets == {"": 15} and all(dom == "" for dom, _ in ops)
    s8, sp = Stepper(d), Stepper(p)
    assert {k: v for k, v in sp.meta.items() if k not in ("weights", "portable")} == \
        {k: v for k, v in s8.meta.items() if k != "weights"}
    rot, root = make_motion(41, 7)
    out = [s.generate(s.start(rot[:10], root[:10], rot[40], root[40], 30)) for s in (s8, sp)]
    assert np.abs(out[0][0] - out[1][0]).max() < 5e-3          # quaternion components (measured 6.5e-4)
    assert np.abs(out[0][1] - out[1][1]).max() < 0.5           # root, cm, after 30 frames (measured 0.05)


def test_the_readme_lists_the_portable_models_operators():
    """An engine host checks op support against the README's list; it missed 8 of the graph's
    26 operators (found by QA). The list is the graph's."""
    import re
    from pathlib import Path
    onnx = pytest.importorskip("onnx")
    repo = Path(__file__).resolve().parents[1]
    p = repo / "runtime" / "models" / "default-portable.onnx"
    if not p.is_file():
        pytest.skip("runtime/models/default-portable.onnx is not installed")
    text = (repo / "README.md").read_text()
    listed = text[text.index("standard operators only, read from the graph:"):].split(").", 1)[0]
    readme_ops = set(re.findall(r"`([A-Za-z0-9]+)`", listed))
    assert readme_ops == {n.op_type for n in onnx.load(str(p)).graph.node}
