"""The PyTorch eager row of the runtime benchmark (``python -m usdinbetween.runtime.bench``):
the same generator stepped in torch, rebuilt from the ONNX initializers or loaded from a
checkpoint and checked against onnxruntime before it is timed."""
from __future__ import annotations

import warnings

import numpy as np
import torch

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.runtime.bench import synthetic_motion
from usdinbetween.runtime.stepper import Stepper

from .model import Generator


def quantize_lstm_cell(gen: Generator) -> Generator:
    """The generator with its LSTMCell dynamically quantised to int8 (per-tensor weights),
    torch's counterpart of the exporter's ``--int8-lstm``."""
    import torch.ao.quantization as tq
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")           # torch.ao.quantization deprecation notices
        return tq.quantize_dynamic(gen, {torch.nn.LSTMCell}, dtype=torch.qint8)


class MirrorTorchStep(torch.nn.Module):
    """``Generator.step``'s signature over the exported mirror-averaged step (:class:`export.MirrorStepModule`):
    the PyTorch twin of a ``--mirror-average`` graph, both streams in one call, its LSTM dynamically quantised to
    int8 when the ONNX model's is."""

    def __init__(self, gen: Generator, int8: bool):
        super().__init__()
        from .export import MirrorStepModule
        self.m = MirrorStepModule(gen).eval()
        if int8:
            import torch.ao.quantization as tq
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tq.quantize_dynamic(self.m, {torch.nn.LSTM}, dtype=torch.qint8, inplace=True)

    def step(self, rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c, prev_rot=None):
        return (*self.m(rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c, prev_rot), None)


def torch_generator(st: Stepper, checkpoint=None):
    """The PyTorch generator of the ONNX model behind ``st`` (for a mirror-averaged model, the
    mirror-averaged step: :class:`MirrorTorchStep`)."""
    if checkpoint:
        from usdinbetween.train.export import generator_from_checkpoint
        try:
            ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
        except Exception as e:
            raise InputError(f"{checkpoint}: not a readable checkpoint ({type(e).__name__}: {e})") from None
        gen = generator_from_checkpoint(ck)
        source = f"checkpoint {checkpoint}"
        quantized = str(st.meta.get("weights", "")).startswith("int8")
    else:
        from .onnx_weights import generator_from_onnx
        try:
            gen, quantized = generator_from_onnx(st.path)
        except ModelError as e:
            raise ModelError(f"{e}; pass --checkpoint for the torch row") from None
        gen.eval()
        source = "rebuilt from the ONNX initializers"
    if st.meta.get("mirror_average"):
        gen = MirrorTorchStep(gen, quantized)
        source += ", mirror-averaged (both streams)" + (", LSTM dynamically quantised to int8 as in the ONNX model"
                                                         if quantized else "")
    elif quantized:
        gen = quantize_lstm_cell(gen)
        source += ", LSTMCell dynamically quantised to int8 as in the ONNX model"
    # check against onnxruntime on a few steps
    rot, root = synthetic_motion(41, seed=3)
    h = st.start(rot[:10], root[:10], rot[40], root[40], 30)
    a = st.save(h)
    st.step(h)
    with torch.no_grad():
        t = {k: torch.from_numpy(np.array(a[k])) for k in ("rot", "root", "prev_root", "contacts", "target_rot",
                                                         "target_root", "tta", "noise", "h", "c", "prev_rot")}
        q, r, *_ = gen.step(t["rot"], t["root"], t["prev_root"], t["contacts"], t["target_rot"], t["target_root"],
                            t["tta"], t["noise"], t["h"], t["c"], prev_rot=t["prev_rot"])
    err = max(float(np.abs(q.numpy() - h.rot).max()), float(np.abs(r.numpy() - h.root).max()))
    if err > (2e-2 if "int8" in source else 1e-3):      # two int8 kernels round differently
        raise ModelError(f"the PyTorch generator ({source}) disagrees with the ONNX model by {err:.3g} on one step; "
                         f"pass the checkpoint this model was exported from")
    return gen, source


def torch_stepper(gen, st: Stepper, batch: int, n_frames: int, threads: int):
    """A zero-argument function that steps ``batch`` characters once with ``Generator.step``
    (no autograd), feeding the outputs back and copying the pose to numpy (the
    counterpart of ``Stepper.step``, which also maps the pose to world space)."""
    torch.set_num_threads(max(1, threads))
    rot, root = synthetic_motion(41)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        h = st.start_batch(np.repeat(rot[None, :10], batch, 0), np.repeat(root[None, :10], batch, 0),
                           np.repeat(rot[None, 40], batch, 0), np.repeat(root[None, 40], batch, 0), n_frames,
                           sigma=0.5, seed=0)
    s = st.save(h)
    x = {k: torch.from_numpy(np.array(s[k])) for k in ("rot", "root", "prev_root", "contacts", "target_rot",
                                                     "target_root", "tta", "noise", "h", "c", "prev_rot")}

    gen.requires_grad_(False)      # no autograd graph, as under no_grad, without a context per call

    def step():
        q, r, ct, hh, cc, _ = gen.step(x["rot"], x["root"], x["prev_root"], x["contacts"], x["target_rot"],
                                       x["target_root"], x["tta"], x["noise"], x["h"], x["c"], prev_rot=x["prev_rot"])
        x["prev_root"], x["prev_rot"] = x["root"], x["rot"]
        x["root"], x["rot"], x["contacts"], x["h"], x["c"] = r, q, ct, hh, cc
        x["tta"] = x["tta"] - 1.0
        return q.numpy().copy(), r.numpy().copy(), ct.numpy().copy()
    return step
