"""``python -m usdinbetween.train export CHECKPOINT -o model.onnx``: the single-step
ONNX graph of the generator, with the model contract as metadata (DESIGN.md).

Inputs (B = batch, dynamic): rot (B,22,4) local quats w-first, root (B,3), prev_root
(B,3), contacts (B,4), target_rot (B,22,4), target_root (B,3), tta (B,) frames to the
target, noise (B,512) = sigma * N(0, I) drawn once per transition, h and c (B,H) (H = 2x the LSTM's for a
``--mirror-average`` model: two streams).
Outputs: next_rot (B,22,4) unit quats, next_root (B,3), next_contacts (B,4) in [0,1],
h_out, c_out. A model whose base step carries on the current velocity (``--delta-base
velocity``) has contract version 2: one more input, prev_rot (B,22,4), the previous input
frame's rotations (as prev_root is its root). All in the canonical frame: centred, the root facing +X at the last
context frame, centimetres, Y up, 30 fps.

``--portable`` writes the same contract with standard ONNX operators only (the standard
``LSTM`` op, float32 weights, opset 15), for runtimes other than onnxruntime (Unity Sentis /
Inference Engine, which reads opsets 7-15 and no contrib or integer-quantised ops):

    python -m usdinbetween.train export CKPT -o model-portable.onnx --portable
    python -m usdinbetween.train export --from-onnx runtime/models/default.onnx -o runtime/models/default-portable.onnx

``--from-onnx`` converts an exported model without its checkpoint: the int8
``DynamicQuantizeLSTM`` node becomes a standard ``LSTM`` with the dequantised float32
weights (the same weights the int8 model multiplies with; only the activations are no
longer rounded to 8 bits), the opset becomes 15, and the metadata is kept (``weights``
says what was done).
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import sys
import tempfile
from pathlib import Path

import torch

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.skeleton import lafan1

from usdinbetween.runtime import stepper

from .model import (FEATURE_LAYOUT_VERSION, MIRROR_CONTACTS, MIRROR_POS_SIGN, MIRROR_QUAT_SIGN, NJ, PLU, Generator,
                    ModelConfig, mirror_joints)

# the contract's names are the runtime's (one place): contract 2 adds prev_rot for the velocity base step
CONTRACT_VERSION = 1
CONTRACT_INPUTS = {v: list(names) for v, names in stepper.CONTRACTS.items()}
INPUTS = CONTRACT_INPUTS[CONTRACT_VERSION]
OUTPUTS = list(stepper.OUTPUTS)
LICENSE = ("CC BY-NC 4.0, inherited from the Bandai Namco Research Motion Dataset (Kobayashi et al. 2023, "
           "arXiv:2306.08861): non-commercial use only, with credit")
CMU_ACKNOWLEDGEMENT = ("The data used in this project was obtained from mocap.cs.cmu.edu. The database was created "
                       "with funding from NSF EIA-0196217.")


DATASETS = {"bandai": "Bandai Namco Research Motion Dataset, training split (all but dataset-2 'youthful' and dataset-1 'normal')",
            "cmu": "CMU Graphics Lab Motion Capture Database, cmu-train (subjects 1, 2, 3, 5, 7, 8, 10, 11, 13)",
            "lafan1": "Ubisoft La Forge LaFAN1, subjects 1-4"}


def datasets_of(split: str) -> list[str]:
    return [DATASETS[p] for p in str(split).split("+") if p in DATASETS]


def license_of(split: str) -> str:
    """The license text of a model trained on ``split`` (the CMU terms add an acknowledgement)."""
    text = LICENSE
    if "cmu" in str(split):
        text += ("; also trained on the CMU Graphics Lab Motion Capture Database (cgspeed Daz-friendly BVH release, "
                 "free for all uses, not for resale): " + CMU_ACKNOWLEDGEMENT)
    return text


def contract_of(gen: Generator) -> int:
    """The contract version of ``gen``'s step graph: 2 when its base step reads prev_rot."""
    return 2 if gen.uses_prev_rot else CONTRACT_VERSION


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

        def lstm_step(x, h, c):       # self.seq looked up per call: a dynamically quantised copy replaces it in place
            _, (h1, c1) = self.seq(x.unsqueeze(0), (h.unsqueeze(0), c.unsqueeze(0)))
            return h1[0], c1[0]
        gen.lstm_step = lstm_step

    def forward(self, rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c, prev_rot=None):
        q, r, ct, h, c, _ = self.gen.step(rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c,
                                          prev_rot=prev_rot)
        return q, r, ct, h, c


class MirrorStepModule(StepModule):
    """The step of a mirror-averaged model (``export --mirror-average``, not in the paper): the
    generator steps the frame and its mirror image (reflected across the canonical XY plane,
    left and right swapped: the training's mirror augmentation) as two LSTM streams, and the
    step's output is the mean of the two predictions, the second mirrored back (quaternions
    sign-aligned and renormalised, contacts with the feet swapped back). The host feeds the
    mean back, so both streams go on from the same frame; ``h`` / ``c`` hold both streams
    side by side, (B, 2H), and the metadata's ``hidden`` says 2H. The output is exactly
    mirror-symmetric: a mirrored input gives the mirrored output."""

    def __init__(self, gen: Generator):
        super().__init__(gen)
        self.register_buffer("swap", torch.tensor(mirror_joints(), dtype=torch.long))
        self.register_buffer("qsign", torch.tensor(MIRROR_QUAT_SIGN))
        self.register_buffer("psign", torch.tensor(MIRROR_POS_SIGN))
        self.register_buffer("cswap", torch.tensor(MIRROR_CONTACTS, dtype=torch.long))

    def _mq(self, q):
        return q.index_select(1, self.swap) * self.qsign

    def forward(self, rot, root, prev_root, contacts, target_rot, target_root, tta, noise, h, c, prev_rot=None):
        H = self.gen.cfg.hidden
        both = lambda a, b: torch.cat([a, b], 0)
        hs, cs = h.reshape(-1, 2, H), c.reshape(-1, 2, H)
        q, r, ct, h2, c2, _ = self.gen.step(
            both(rot, self._mq(rot)), both(root, root * self.psign), both(prev_root, prev_root * self.psign),
            both(contacts, contacts.index_select(1, self.cswap)), both(target_rot, self._mq(target_rot)),
            both(target_root, target_root * self.psign), both(tta, tta), both(noise, noise),
            both(hs[:, 0], hs[:, 1]), both(cs[:, 0], cs[:, 1]),
            prev_rot=None if prev_rot is None else both(prev_rot, self._mq(prev_rot)))
        q, r, ct = q.reshape(2, -1, NJ, 4), r.reshape(2, -1, 3), ct.reshape(2, -1, 4)
        q1, q2 = q[0], self._mq(q[1])
        q2 = torch.where((q1 * q2).sum(-1, keepdim=True) < 0, -q2, q2)
        qm = q1 + q2
        qm = qm / torch.linalg.norm(qm, dim=-1, keepdim=True).clamp_min(1e-8)
        # in the input frame's hemisphere (a reflection keeps dot products): stream 1's own sign would make the
        # mirrored input's output -mirror(output) where the streams' signs disagree, and the next step differ
        qm = torch.where((qm * rot).sum(-1, keepdim=True) < 0, -qm, qm)
        rm = 0.5 * (r[0] + r[1] * self.psign)
        cm = 0.5 * (ct[0] + ct[1].index_select(1, self.cswap))
        h2, c2 = h2.reshape(2, -1, H), c2.reshape(2, -1, H)
        return (qm, rm, cm, torch.stack([h2[0], h2[1]], 1).reshape(-1, 2 * H),
                torch.stack([c2[0], c2[1]], 1).reshape(-1, 2 * H))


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
        "contract_version": contract_of(gen),
        "feature_layout": FEATURE_LAYOUT_VERSION,
        "inputs": CONTRACT_INPUTS[contract_of(gen)], "outputs": OUTPUTS,
        "skeleton": {"name": "LaFAN1", "joints": sk.names, "parents": [int(p) for p in sk.parents],
                     "offsets": sk.offsets.round(6).tolist(), "units": "centimeters", "up_axis": "Y"},
        "fps": 30, "context_frames": int(cfg.get("n_past", 10)), "min_context_frames": int(cfg.get("past_min", 10)),
        "max_transition": int(cfg.get("trans_max", gen.cfg.tta_max_trans)), "tta_clamp": int(gen.cfg.tta_clamp),
        "hidden": int(gen.cfg.hidden), "noise_dim": int(2 * gen.cfg.emb),
        "canonical_frame": "root centred (XZ), facing +X at the last context frame, cm, Y up",
        "tta": "target_index - input_frame_index (last context frame: L+1)",
        "model_config": gen.cfg.to_dict(),
        "training": {"data": cfg.get("data", ""), "split": cfg.get("split", ""),
                     "datasets": datasets_of(cfg.get("split", "")), "iterations": int((ck or {}).get("it", 0)),
                     "wall_clock_s": round(float((ck or {}).get("elapsed", 0.0)), 1), "git": (ck or {}).get("git", "")},
        "license": license_of(cfg.get("split", "")),
    }
    if extra:
        meta.update(extra)
    return meta


MIRROR_AVERAGE = ("each step is the mean of the generator's prediction and its prediction for the mirror image "
                  "(left and right swapped), mirrored back; h and c hold the two LSTM streams side by side")
INT8_LSTM = "int8 LSTM weights (per-tensor symmetric, onnxruntime DynamicQuantizeLSTM); the rest float32"


def quantize_lstm(src, dst) -> None:
    """Rewrite the graph's LSTM node with int8 weights (``DynamicQuantizeLSTM``). The LSTM
    holds about 80 % of the weights, and at batch 1 a step is bound by reading them."""
    import logging

    from onnxruntime.quantization import QuantType, quantize_dynamic
    logging.getLogger().setLevel(logging.ERROR)      # its "run pre-processing first" advice
    quantize_dynamic(str(src), str(dst), weight_type=QuantType.QInt8, op_types_to_quantize=["LSTM"],
                     per_channel=False)


def keep_contract_inputs(m, args, names=INPUTS) -> None:
    """Declare every contract input, in contract order. The exporter drops inputs the graph
    does not read (``tta`` without the time-to-arrival embedding, ``noise`` without target
    noise, as in the ablation variants); the contract keeps them, unused."""
    from onnx import TensorProto, helper
    have = {i.name: i for i in m.graph.input}
    ordered = []
    for name, a in zip(names, args):
        ordered.append(have.get(name) or helper.make_tensor_value_info(
            name, TensorProto.FLOAT, ["batch"] + list(a.shape[1:])))
    ordered += [i for n, i in have.items() if n not in names]
    del m.graph.input[:]
    m.graph.input.extend(ordered)


PORTABLE_OPSET = 15         # Unity Sentis / Inference Engine reads opsets 7-15
PORTABLE_FROM_INT8 = ("float32 (standard ONNX LSTM, opset 15), the int8 LSTM weights of the source model dequantised: "
                      "the same weights, float activations")


def check_portable(m, what: str = "model") -> None:
    """Raise ModelError unless ``m`` (an onnx ModelProto) uses only standard ONNX operators
    (the default domain), an opset no newer than :data:`PORTABLE_OPSET` and float32/float16
    initializers, and passes ``onnx.checker`` with the full check (shape inference)."""
    import onnx
    from onnx import TensorProto

    bad = sorted({f"{n.domain}::{n.op_type}" for n in m.graph.node if n.domain not in ("", "ai.onnx")})
    if bad:
        raise ModelError(f"{what}: non-standard operators {bad}; a portable model uses the default ONNX domain only")
    ops = {o.domain: o.version for o in m.opset_import}
    extra = sorted(d for d in ops if d not in ("", "ai.onnx"))
    if extra:
        raise ModelError(f"{what}: imports operator sets {extra}; a portable model imports the default domain only")
    if ops.get("", ops.get("ai.onnx", 0)) > PORTABLE_OPSET:
        raise ModelError(f"{what}: opset {ops.get('', ops.get('ai.onnx'))}; a portable model uses opset <= {PORTABLE_OPSET}")
    floats = (TensorProto.FLOAT, TensorProto.FLOAT16, TensorProto.INT64)   # int64: shapes and indices
    odd = sorted(i.name for i in m.graph.initializer if i.data_type not in floats)
    if odd:
        raise ModelError(f"{what}: initializers {odd[:4]} are not float32/float16 (quantised weights?)")
    onnx.checker.check_model(m, full_check=True)


@contextlib.contextmanager
def _temp_onnx(path):
    """A temporary ``.onnx`` file beside ``path``, renamed onto it (with the umask's
    permissions) when the block succeeds and removed when it fails: nothing half-written."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(suffix=".onnx", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _write_model(m, path) -> None:
    """Save ``m`` to ``path`` through a temporary file in the same folder (nothing half-written)."""
    import onnx
    with _temp_onnx(path) as tmp:
        onnx.save(m, tmp)


def _set_meta(m, meta: dict) -> None:
    del m.metadata_props[:]
    for k, v in {"usdinbetween": json.dumps(meta), "license": meta.get("license", LICENSE)}.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v


def portable_from_onnx(src, dst) -> dict:
    """Convert an exported step graph (int8 ``DynamicQuantizeLSTM`` or float ``LSTM``, any
    opset) into a portable one at ``dst``: standard ``LSTM`` with float32 weights, opset
    :data:`PORTABLE_OPSET`, the same inputs, outputs and metadata (``weights`` updated).
    Returns the new metadata."""
    import numpy as np
    import onnx
    from onnx import helper, numpy_helper, version_converter

    src, dst = Path(src), Path(dst)
    if not src.is_file():
        raise ModelError(f"{src}: no such model file")
    if src.resolve() == dst.resolve():
        raise InputError(f"{dst}: output would overwrite the input model")
    try:
        m = onnx.load(str(src))
    except Exception as e:
        raise ModelError(f"{src}: not a readable ONNX model ({type(e).__name__}: {str(e)[:200]})") from None
    props = {p.key: p.value for p in m.metadata_props}
    try:
        meta = json.loads(props["usdinbetween"])
    except (KeyError, ValueError):
        raise ModelError(f"{src}: no 'usdinbetween' metadata; export the model with "
                         f"`python -m usdinbetween.train export` first") from None
    inits = {i.name: i for i in m.graph.initializer}
    quantized = False
    for idx, node in enumerate(list(m.graph.node)):
        if node.op_type != "DynamicQuantizeLSTM":
            continue
        quantized = True
        ins = list(node.input) + [""] * (12 - len(node.input))

        def deq(q, scale, zp):
            a = numpy_helper.to_array(inits[q]).astype(np.float32)
            s = numpy_helper.to_array(inits[scale]).astype(np.float32)
            z = numpy_helper.to_array(inits[zp]).astype(np.float32)
            if s.size != 1:            # per-gate scales: one per output column of (dirs, in, 4H)
                s, z = s.reshape(s.shape[0], 1, -1), z.reshape(z.shape[0], 1, -1)
            return np.ascontiguousarray(((a - z) * s).transpose(0, 2, 1))   # (dirs, 4H, in) as LSTM wants
        W = numpy_helper.from_array(deq(ins[1], ins[8], ins[9]), ins[1].replace("_quantized", ""))
        R = numpy_helper.from_array(deq(ins[2], ins[10], ins[11]), ins[2].replace("_quantized", ""))
        for name in (ins[1], ins[2]) + tuple(ins[8:12]):
            used = sum(name in n.input for n in m.graph.node)
            if used == 1 and name in inits:
                m.graph.initializer.remove(inits.pop(name))
        m.graph.initializer.extend([W, R])
        new = helper.make_node("LSTM", [ins[0], W.name, R.name] + ins[3:8], list(node.output), name=node.name or "lstm")
        new.attribute.extend(node.attribute)
        while new.input and not new.input[-1]:
            new.input.pop()
        m.graph.node.remove(node)
        m.graph.node.insert(idx, new)
    keep = [(o.domain, o.version) for o in m.opset_import if o.domain in ("", "ai.onnx")]
    version = keep[0][1] if keep else PORTABLE_OPSET
    del m.opset_import[:]
    m.opset_import.append(helper.make_opsetid("", version))
    if version != PORTABLE_OPSET:
        if version > PORTABLE_OPSET and _same_ops_down_to(m, PORTABLE_OPSET):
            m.opset_import[0].version = PORTABLE_OPSET       # nothing it uses changed since opset 15
        else:
            m = version_converter.convert_version(m, PORTABLE_OPSET)
    meta = dict(meta)
    meta["weights"] = PORTABLE_FROM_INT8 if quantized else f"float32 (standard ONNX LSTM, opset {PORTABLE_OPSET})"
    meta["portable"] = {"opset": PORTABLE_OPSET, "source": src.name}
    _set_meta(m, meta)
    m.producer_name = "usdinbetween"
    check_portable(m, str(dst))
    _write_model(m, dst)
    return meta


def _same_ops_down_to(m, opset: int) -> bool:
    """Whether every operator of ``m`` has the same definition at ``opset`` as at the
    model's own opset (then lowering the opset number is exact, without rewriting)."""
    from onnx import defs
    have = {o.domain: o.version for o in m.opset_import}.get("", 0)
    for op in {n.op_type for n in m.graph.node}:
        try:
            if defs.get_schema(op, have).since_version != defs.get_schema(op, opset).since_version:
                return False
        except Exception:
            return False
    return True


def export_onnx(gen: Generator, path, meta: dict, opset: int = 17, int8_lstm: bool = False,
                portable: bool = False, mirror_average: bool = False) -> None:
    """Export the step graph of ``gen`` to ``path``. ``portable``: standard operators only,
    float32, opset :data:`PORTABLE_OPSET` (checked by :func:`check_portable`). ``mirror_average``:
    the :class:`MirrorStepModule` step, and the metadata says so (``hidden`` 2H, ``mirror_average``)."""
    import onnx
    if portable and int8_lstm:
        raise InputError("--portable and --int8-lstm exclude each other: a portable model has float weights")
    if portable:
        opset = PORTABLE_OPSET
        meta = dict(meta, portable={"opset": PORTABLE_OPSET, "source": "checkpoint"})
    if mirror_average:      # the state a host allocates holds both streams
        meta = dict(meta, hidden=2 * gen.cfg.hidden, mirror_average=MIRROR_AVERAGE)
    gen = gen.eval()
    B, H = 2, gen.cfg.hidden * (2 if mirror_average else 1)
    q = torch.zeros(B, 22, 4)
    q[..., 0] = 1
    args = (q, torch.zeros(B, 3), torch.zeros(B, 3), torch.zeros(B, 4), q.clone(), torch.ones(B, 3),
            torch.full((B,), 10.0), torch.zeros(B, 2 * gen.cfg.emb), torch.zeros(B, H), torch.zeros(B, H))
    names = CONTRACT_INPUTS[contract_of(gen)]
    if gen.uses_prev_rot:
        args = args + (q.clone(),)
    dyn = {n: {0: "batch"} for n in names + OUTPUTS}
    path = Path(path)
    with _temp_onnx(path) as tmp:
        with torch.no_grad():
            torch.onnx.export((MirrorStepModule if mirror_average else StepModule)(gen), args, tmp, input_names=names, output_names=OUTPUTS,
                              dynamic_axes=dyn, opset_version=opset, dynamo=False)
        m = onnx.load(tmp)
        keep_contract_inputs(m, args, names)
        del m.metadata_props[:]
        for k, v in {"usdinbetween": json.dumps(meta), "license": meta["license"]}.items():
            p = m.metadata_props.add()
            p.key, p.value = k, v
        m.producer_name = "usdinbetween"
        onnx.checker.check_model(m)
        if portable:
            check_portable(m, str(path))
        onnx.save(m, tmp)
        if int8_lstm:
            quantize_lstm(tmp, tmp)


def main(argv=None) -> int:
    from .loop import load_checkpoint
    ap = argparse.ArgumentParser(allow_abbrev=False, prog="python -m usdinbetween.train export", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", nargs="?", help="training checkpoint (not with --from-onnx)")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--portable", action="store_true",
                    help=f"standard ONNX operators only (LSTM op, float32, opset {PORTABLE_OPSET}): for Unity "
                         f"Sentis and other runtimes without onnxruntime's contrib ops")
    ap.add_argument("--from-onnx", metavar="MODEL.onnx", default=None,
                    help="convert this exported model (e.g. the int8 default) to a portable one, "
                         "without its checkpoint (implies --portable)")
    ap.add_argument("--hidden", type=int, default=None, help="refuse the export unless the checkpoint has this LSTM width")
    ap.add_argument("--mirror-average", action="store_true",
                    help="each step averages the prediction with the mirror image's (two LSTM streams, state "
                         "width 2x the LSTM's; exactly left-right symmetric; not in the paper)")
    ap.add_argument("--int8-lstm", action="store_true",
                    help="store the LSTM weights as int8 (about 2x faster steps; measure quality with bench)")
    a = ap.parse_args(argv)
    if a.from_onnx:
        if a.checkpoint or a.int8_lstm or a.mirror_average:
            raise InputError("--from-onnx converts an exported model as it is: give no checkpoint, no --int8-lstm and "
                             "no --mirror-average (export the checkpoint with --mirror-average --portable instead)")
        meta = portable_from_onnx(a.from_onnx, a.output)
        print(f"{a.from_onnx} -> {a.output} (portable: {meta['weights']})", file=sys.stderr)
        return 0
    if not a.checkpoint:
        raise InputError("give a checkpoint to export (or --from-onnx MODEL.onnx to convert an exported model)")
    if a.portable and a.int8_lstm:
        raise InputError("--portable and --int8-lstm exclude each other: a portable model has float weights")
    ck = load_checkpoint(a.checkpoint)
    gen = generator_from_checkpoint(ck)
    if a.hidden is not None and a.hidden != gen.cfg.hidden:
        raise InputError(f"{a.checkpoint}: checkpoint has LSTM width {gen.cfg.hidden}, --hidden asked for {a.hidden}")
    if Path(a.output).resolve() == Path(a.checkpoint).resolve():
        raise InputError(f"{a.output}: output would overwrite the checkpoint")
    extra = {"weights": INT8_LSTM} if a.int8_lstm else {
        "weights": f"float32 (standard ONNX LSTM, opset {PORTABLE_OPSET})" if a.portable else "float32"}
    export_onnx(gen, a.output, metadata(gen, ck, extra), int8_lstm=a.int8_lstm, portable=a.portable,
                mirror_average=a.mirror_average)
    print(f"{a.checkpoint} (iteration {ck.get('it', 0)}) -> {a.output}", file=sys.stderr)
    return 0
