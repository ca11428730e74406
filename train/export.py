"""``python -m usdinbetween.train export CHECKPOINT -o model.onnx``: the single-step
ONNX graph of the generator, with the model contract as metadata (DESIGN.md).

Inputs (B = batch, dynamic): rot (B,22,4) local quats w-first, root (B,3), prev_root
(B,3), contacts (B,4), target_rot (B,22,4), target_root (B,3), tta (B,) frames to the
target, noise (B,512) = sigma * N(0, I) drawn once per transition, h and c (B,H).
Outputs: next_rot (B,22,4) unit quats, next_root (B,3), next_contacts (B,4) in [0,1],
h_out, c_out. All in the canonical frame: centred, the root facing +X at the last
context frame, centimetres, Y up, 30 fps.
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
from pathlib import Path

import torch

from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import lafan1

from .model import FEATURE_LAYOUT_VERSION, PLU, Generator, ModelConfig

CONTRACT_VERSION = 1
INPUTS = ["rot", "root", "prev_root", "contacts", "target_rot", "target_root", "tta", "noise", "h", "c"]
OUTPUTS = ["next_rot", "next_root", "next_contacts", "h_out", "c_out"]
LICENSE = ("CC BY-NC 4.0, inherited from the Bandai Namco Research Motion Dataset (Kobayashi et al. 2023, "
           "arXiv:2306.08861): non-commercial use only, with credit")


class ClipPLU(torch.nn.Module):
    """PLU written as ``alpha * x + (1 - alpha) * clip(x, -c, c)``: the same function as
    :class:`PLU` (equal up to float rounding) in 4 graph nodes instead of 8, which matters
    at batch 1 where a step is dominated by per-node overhead besides the LSTM."""

    def __init__(self, plu: PLU):
        super().__init__()
        self.alpha, self.c = plu.alpha, plu.c

    def forward(self, x):
        return self.alpha * x + (1.0 - self.alpha) * torch.clamp(x, -self.c, self.c)


class StepModule(torch.nn.Module):
    """One generator step for export, on a copy of the generator. The LSTM cell runs as a
    one-step ``nn.LSTM`` with the same weights, so the graph holds a single ONNX LSTM node
    (onnxruntime's fused kernel) instead of a dozen small ops, and each PLU becomes
    :class:`ClipPLU`. Parameter names are unchanged."""

    def __init__(self, gen: Generator):
        super().__init__()
        gen = copy.deepcopy(gen)
        for mod in list(gen.modules()):
            for name, child in list(mod.named_children()):
                if isinstance(child, PLU):
                    setattr(mod, name, ClipPLU(child))
        self.gen = gen
        cell = gen.lstm
        self.seq = torch.nn.LSTM(cell.input_size, cell.hidden_size, num_layers=1)
        with torch.no_grad():
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(self.seq, name + "_l0").copy_(getattr(cell, name))
        seq = self.seq

        def lstm_step(x, h, c):
            _, (h1, c1) = seq(x.unsqueeze(0), (h.unsqueeze(0), c.unsqueeze(0)))
            return h1[0], c1[0]
        gen.lstm_step = lstm_step

    def forward(self, rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c):
        q, r, ct, h, c, _ = self.gen.step(rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c)
        return q, r, ct, h, c


def generator_from_checkpoint(ck: dict) -> Generator:
    sk = lafan1()
    mc = ModelConfig.from_dict(ck.get("model_config") or ck["config"]["model"])
    gen = Generator(mc, sk.offsets, sk.parents)
    try:
        gen.load_state_dict(ck["generator"])
    except RuntimeError as e:
        raise InputError(f"checkpoint does not match its model configuration ({str(e).splitlines()[0]})") from None
    return gen.eval()


def metadata(gen: Generator, ck: dict | None = None, extra: dict | None = None) -> dict:
    sk = lafan1()
    cfg = (ck or {}).get("config", {})
    meta = {
        "contract_version": CONTRACT_VERSION,
        "feature_layout": FEATURE_LAYOUT_VERSION,
        "inputs": INPUTS, "outputs": OUTPUTS,
        "skeleton": {"name": "LaFAN1", "joints": sk.names, "parents": [int(p) for p in sk.parents],
                     "offsets": sk.offsets.round(6).tolist(), "units": "centimeters", "up_axis": "Y"},
        "fps": 30, "context_frames": int(cfg.get("n_past", 10)), "min_context_frames": int(cfg.get("past_min", 10)),
        "max_transition": int(gen.cfg.tta_max_trans), "tta_clamp": int(gen.cfg.tta_clamp),
        "hidden": int(gen.cfg.hidden), "noise_dim": int(2 * gen.cfg.emb),
        "canonical_frame": "root centred (XZ), facing +X at the last context frame, cm, Y up",
        "tta": "target_index - input_frame_index (last context frame: L+1)",
        "model_config": gen.cfg.to_dict(),
        "training": {"data": cfg.get("data", ""), "split": cfg.get("split", ""), "iterations": int((ck or {}).get("it", 0)),
                     "wall_clock_s": round(float((ck or {}).get("elapsed", 0.0)), 1), "git": (ck or {}).get("git", "")},
        "license": LICENSE,
    }
    if extra:
        meta.update(extra)
    return meta


INT8_LSTM = "int8 LSTM weights (per-tensor symmetric, onnxruntime DynamicQuantizeLSTM); the rest float32"


def quantize_lstm(src, dst) -> None:
    """Rewrite the graph's LSTM node with int8 weights (``DynamicQuantizeLSTM``). The LSTM
    holds about 80 % of the weights, and at batch 1 a step is bound by reading them."""
    import logging

    from onnxruntime.quantization import QuantType, quantize_dynamic
    logging.getLogger().setLevel(logging.ERROR)      # its "run pre-processing first" advice
    quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8, op_types_to_quantize=["LSTM"],
                     per_channel=False)


def keep_contract_inputs(m, args) -> None:
    """Declare every contract input, in contract order. The exporter drops inputs the graph
    does not read (``tta`` without the time-to-arrival embedding, ``noise`` without target
    noise, as in the ablation variants); the contract keeps them, unused."""
    from onnx import TensorProto, helper
    have = {i.name: i for i in m.graph.input}
    ordered = []
    for name, a in zip(INPUTS, args):
        ordered.append(have.get(name) or helper.make_tensor_value_info(
            name, TensorProto.FLOAT, ["batch"] + list(a.shape[1:])))
    ordered += [i for n, i in have.items() if n not in INPUTS]
    del m.graph.input[:]
    m.graph.input.extend(ordered)


def export_onnx(gen: Generator, path, meta: dict, opset: int = 17, int8_lstm: bool = False) -> None:
    import onnx
    gen = gen.eval()
    B, H = 2, gen.cfg.hidden
    q = torch.zeros(B, 22, 4)
    q[..., 0] = 1
    args = (q, torch.zeros(B, 3), torch.zeros(B, 3), torch.zeros(B, 4), q.clone(), torch.ones(B, 3),
            torch.full((B,), 10.0), torch.zeros(B, 2 * gen.cfg.emb), torch.zeros(B, H), torch.zeros(B, H))
    dyn = {n: {0: "batch"} for n in INPUTS + OUTPUTS}
    path = Path(path)
    fd, tmp = tempfile.mkstemp(suffix=".onnx", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        with torch.no_grad():
            torch.onnx.export(StepModule(gen), args, tmp, input_names=INPUTS, output_names=OUTPUTS,
                              dynamic_axes=dyn, opset_version=opset, dynamo=False)
        m = onnx.load(tmp)
        keep_contract_inputs(m, args)
        del m.metadata_props[:]
        for k, v in {"usdinbetween": json.dumps(meta), "license": meta["license"]}.items():
            p = m.metadata_props.add()
            p.key, p.value = k, v
        m.producer_name = "usdinbetween"
        onnx.checker.check_model(m)
        onnx.save(m, tmp)
        if int8_lstm:
            quantize_lstm(tmp, tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(argv=None) -> int:
    from .loop import load_checkpoint
    ap = argparse.ArgumentParser(prog="python -m usdinbetween.train export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--hidden", type=int, default=None, help="refuse the export unless the checkpoint has this LSTM width")
    ap.add_argument("--int8-lstm", action="store_true",
                    help="store the LSTM weights as int8 (about 2x faster steps; measure quality with bench)")
    a = ap.parse_args(argv)
    ck = load_checkpoint(a.checkpoint)
    gen = generator_from_checkpoint(ck)
    if a.hidden is not None and a.hidden != gen.cfg.hidden:
        raise InputError(f"{a.checkpoint}: checkpoint has LSTM width {gen.cfg.hidden}, --hidden asked for {a.hidden}")
    if Path(a.output).resolve() == Path(a.checkpoint).resolve():
        raise InputError(f"{a.output}: output would overwrite the checkpoint")
    extra = {"weights": INT8_LSTM} if a.int8_lstm else {"weights": "float32"}
    export_onnx(gen, a.output, metadata(gen, ck, extra), int8_lstm=a.int8_lstm)
    print(f"{a.checkpoint} (iteration {ck.get('it', 0)}) -> {a.output}", file=sys.stderr)
    return 0
