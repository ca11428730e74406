"""The mirror-averaged model (``export --mirror-average``): each step is the mean of the
generator's prediction and its prediction for the mirror image, so the transition of a
mirrored motion is the mirrored transition (a physical symmetry the plain generator only
approximates), and the step equals that mean computed by hand from the plain graph."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pytest

from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime.stepper import Stepper

onnx = pytest.importorskip("onnx")
torch = pytest.importorskip("torch")

SK = lafan1()
# left <-> right by the joint names, not by the code under test
SWAP = [SK.names.index(n.replace("Left", "\0").replace("Right", "Left").replace("\0", "Right")) for n in SK.names]
QS = np.array([1.0, -1.0, -1.0, 1.0])       # reflection z -> -z on a rotation: (w, x, y, z) -> (w, -x, -y, z)


def _mirror(rot, root):
    return rot[..., SWAP, :] * QS, root * np.array([1.0, 1.0, -1.0])


def _positions(rot, root):
    lpos = np.broadcast_to(SK.offsets, rot.shape[:-1] + (3,)).copy()
    lpos[..., 0, :] = root
    return fk(rot, lpos, SK.parents)[1]


def _export(model, path, *flags):
    from usdinbetween.train.export import main
    from usdinbetween.train.model import FEATURE_LAYOUT_VERSION
    gen = model.generator
    ck = path.with_suffix(".pt")
    torch.save({"generator": gen.state_dict(), "model_config": gen.cfg.to_dict(), "config": {"model": gen.cfg.to_dict()},
                "feature_layout": FEATURE_LAYOUT_VERSION, "it": 3}, ck)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the TorchScript exporter's notices
        assert main([str(ck), "-o", str(path), *flags]) == 0
    return path


@dataclass
class _Model:
    generator: object


@pytest.fixture(scope="module", params=["tiny_model", "tiny_velocity_model", "wild"])
def models(request, tmp_path_factory):
    """The tiny generators, and a wild one (corrections ~1000x larger) whose two streams often predict a joint in
    opposite hemispheres: the averaged output must take the input frame's sign, not stream 1's."""
    import copy
    if request.param == "wild":
        gen = copy.deepcopy(request.getfixturevalue("tiny_velocity_model").generator)
        with torch.no_grad():
            gen.decoder[-1].weight.mul_(60.0)
            gen.out_std.mul_(20.0)
        model = _Model(gen.eval())
    else:
        model = request.getfixturevalue(request.param)
    d = tmp_path_factory.mktemp("mirror")
    return model, _export(model, d / "plain.onnx"), _export(model, d / "mirror.onnx", "--mirror-average")


def test_the_skeleton_is_mirror_symmetric():
    """The precondition of the mirror: LaFAN1's left bones are its right bones with z negated."""
    off = SK.offsets
    assert np.allclose(off[SWAP] * [1.0, 1.0, -1.0], off, atol=1e-3)      # cm: the capture-derived offsets
    assert SWAP != list(range(len(SWAP)))


def test_a_mirrored_motion_gets_the_mirrored_transition(models, make_motion):
    model, plain, mirror = models
    rot, root = make_motion(60, 3)
    mrot, mroot = _mirror(rot, root)
    # the mirror image is the same motion seen in a mirror: every bone keeps its length and the feet swap sides
    p, mp = _positions(rot, root), _positions(mrot, mroot)
    assert np.allclose(mp[:, SWAP] * [1.0, 1.0, -1.0], p, atol=0.01)
    worst = {}
    for name, path in (("plain", plain), ("mirror", mirror)):
        st = Stepper(path)
        # target noise too (the same draw for both: it is not a left or right thing)
        a = st.generate(st.start(rot[:10], root[:10], rot[45], root[45], 35, sigma=0.5, seed=4))
        b = st.generate(st.start(mrot[:10], mroot[:10], mrot[45], mroot[45], 35, sigma=0.5, seed=4))
        pa, pb = _positions(a[0], a[1]), _positions(b[0], b[1])
        worst[name] = float(np.abs(pb[:, SWAP] * [1.0, 1.0, -1.0] - pa).max())
    assert worst["mirror"] < 0.01, worst          # cm: float32 rounding and the offsets' 1e-3 cm asymmetry
    assert worst["plain"] > 100 * worst["mirror"] and worst["plain"] > 0.01, worst   # the plain generator is not symmetric


def test_one_step_is_the_mean_of_the_plain_graph_on_the_frame_and_its_mirror(models):
    import onnxruntime as ort
    model, plain, mirror = models
    H = model.generator.cfg.hidden
    rng = np.random.default_rng(5)
    B = 3
    f = np.float32

    def quats(*shape):
        q = rng.normal(size=shape + (4,))
        q[..., 0] = np.abs(q[..., 0]) + 2.0        # small rotations, w > 0
        return (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(f)

    x = {"rot": quats(B, 22), "root": rng.normal(0, 20, (B, 3)).astype(f), "prev_root": rng.normal(0, 20, (B, 3)).astype(f),
         "contacts": rng.uniform(0, 1, (B, 4)).astype(f), "target_rot": quats(B, 22),
         "target_root": rng.normal(0, 50, (B, 3)).astype(f), "tta": np.array([12.0, 3.0, 30.0], f),
         "noise": rng.normal(0, 0.5, (B, 2 * model.generator.cfg.emb)).astype(f),    # tta 12: partly on
         "h": rng.normal(0, 0.3, (B, 2 * H)).astype(f), "c": rng.normal(0, 0.3, (B, 2 * H)).astype(f),
         "prev_rot": quats(B, 22)}
    sm, sp = ort.InferenceSession(str(mirror)), ort.InferenceSession(str(plain))
    names = [i.name for i in sp.get_inputs()]
    got = dict(zip([o.name for o in sm.get_outputs()], sm.run(None, {k: x[k] for k in names})))
    # by hand: the plain graph on stream 1 = (frame, h[:, :H]) and on stream 2 = (mirror image, h[:, H:])
    cswap = [2, 3, 0, 1]                             # contacts: left foot, left toe, right foot, right toe
    m = {"rot": x["rot"][:, SWAP] * QS, "prev_rot": x["prev_rot"][:, SWAP] * QS, "target_rot": x["target_rot"][:, SWAP] * QS,
         "root": x["root"] * [1, 1, -1], "prev_root": x["prev_root"] * [1, 1, -1], "target_root": x["target_root"] * [1, 1, -1],
         "contacts": x["contacts"][:, cswap], "tta": x["tta"], "noise": x["noise"], "h": x["h"][:, H:], "c": x["c"][:, H:]}
    one = dict(x, h=x["h"][:, :H], c=x["c"][:, :H])
    o1 = dict(zip([o.name for o in sp.get_outputs()], sp.run(None, {k: np.asarray(one[k], f) for k in names})))
    o2 = dict(zip([o.name for o in sp.get_outputs()], sp.run(None, {k: np.asarray(m[k], f) for k in names})))
    q2 = o2["next_rot"][:, SWAP] * QS
    q2 = np.where((o1["next_rot"] * q2).sum(-1, keepdims=True) < 0, -q2, q2)
    q = o1["next_rot"] + q2
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where((q * x["rot"]).sum(-1, keepdims=True) < 0, -q, q)        # in the input frame's hemisphere
    assert np.allclose(got["next_rot"], q, atol=1e-5)
    assert np.allclose(got["next_root"], (o1["next_root"] + o2["next_root"] * [1, 1, -1]) / 2, atol=1e-4)
    assert np.allclose(got["next_contacts"], (o1["next_contacts"] + o2["next_contacts"][:, cswap]) / 2, atol=1e-5)
    assert np.allclose(got["h_out"], np.concatenate([o1["h_out"], o2["h_out"]], 1), atol=1e-5)
    assert np.allclose(got["c_out"], np.concatenate([o1["c_out"], o2["c_out"]], 1), atol=1e-5)


def test_the_mirror_model_says_so_and_converts(models, make_motion, tmp_path):
    import json

    from usdinbetween.train.export import main
    from usdinbetween.train.onnx_weights import generator_from_onnx
    model, plain, mirror = models
    H = model.generator.cfg.hidden
    st = Stepper(mirror)
    assert st.hidden == 2 * H and "mirror" in st.meta["mirror_average"]
    rot, root = make_motion(40, 1)
    h = st.start(rot[:10], root[:10], rot[30], root[30], 20)
    saved = st.save(h)
    a = st.generate(h)
    b = st.generate(st.restore(saved))
    assert np.array_equal(a[0], b[0])
    # the weights come back as the plain generator's (--init from a mirror-averaged model)
    gen, _ = generator_from_onnx(mirror)
    for k, v in model.generator.state_dict().items():
        assert torch.allclose(gen.state_dict()[k], v), k
    # the portable twin keeps the mirror (and says so) and gives the same transition
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["--from-onnx", str(mirror), "-o", str(tmp_path / "p.onnx")]) == 0
    sp = Stepper(tmp_path / "p.onnx")
    assert sp.hidden == 2 * H and json.loads(json.dumps(sp.meta))["mirror_average"] == st.meta["mirror_average"]
    c = sp.generate(sp.start(rot[:10], root[:10], rot[30], root[30], 20))
    assert np.abs(c[1] - a[1]).max() < 1e-3


def test_the_shipped_default_fills_a_mirrored_walk_with_the_mirrored_fill():
    """The sample walk and its mirror image, 35-frame gaps from three starts: the default's fills are each other's
    mirror images to float rounding (measured 0.0006 cm; the one-stream rmi-bandai-cmu-vel: 7-13 cm apart)."""
    from pathlib import Path

    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.runtime.stepper import default_model_path
    if not default_model_path().is_file():
        pytest.skip("runtime/models/default.onnx is not installed")
    clip = read_bvh(Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh")
    rot, root = clip.rotations, clip.positions[:, 0]
    mrot, mroot = _mirror(rot, root)
    st = Stepper()
    for s in (0, 40, 80):
        a = st.generate(st.start(rot[s:s + 10], root[s:s + 10], rot[s + 45], root[s + 45], 35))
        b = st.generate(st.start(mrot[s:s + 10], mroot[s:s + 10], mrot[s + 45], mroot[s + 45], 35))
        pa, pb = _positions(a[0], a[1]), _positions(b[0], b[1])
        assert np.abs(pb[:, SWAP] * [1.0, 1.0, -1.0] - pa).max() < 0.01


@pytest.mark.parametrize("int8", [False, True])
def test_the_runtime_benchmarks_torch_row_steps_the_mirror_averaged_model(tiny_velocity_model, tmp_path, int8):
    """`python -m usdinbetween.runtime.bench` times PyTorch beside onnxruntime: for a mirror-averaged model it must
    step both streams (it stopped with a hidden-size traceback), and agree with onnxruntime on a step (checked inside
    torch_generator), and step a batch."""
    from usdinbetween.train.torch_bench import torch_generator, torch_stepper
    path = _export(tiny_velocity_model, tmp_path / "m.onnx", "--mirror-average", *(["--int8-lstm"] if int8 else []))
    st = Stepper(path)
    gen, source = torch_generator(st)
    assert "mirror-averaged" in source and (("int8" in source) == int8)
    q, r, c = torch_stepper(gen, st, 3, 20, 1)()
    assert q.shape == (3, 22, 4) and r.shape == (3, 3) and np.isfinite(q).all()
    import torch.ao.nn.quantized.dynamic as qd
    assert isinstance(gen.m.seq, qd.LSTM) == int8          # the int8 row really runs an int8 LSTM


def test_from_onnx_refuses_mirror_average_instead_of_ignoring_it(models, tmp_path):
    from usdinbetween.interchange.errors import InputError
    from usdinbetween.train.export import main
    _, plain, _ = models
    with pytest.raises(InputError, match="--mirror-average"):
        main(["--from-onnx", str(plain), "-o", str(tmp_path / "p.onnx"), "--mirror-average"])
    assert not (tmp_path / "p.onnx").exists()
