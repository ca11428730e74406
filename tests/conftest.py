"""Shared fixtures.

- ``make_motion(T, seed)`` / ``make_clip(T, seed, keys)``: smooth synthetic motion on the
  LaFAN1 skeleton (numpy only);
- ``tiny_model``: a small randomly initialised generator (hidden 64) with perturbed
  normalisation statistics, so that its steps move the pose noticeably, exported to ONNX
  with the model contract metadata, plus a training-style checkpoint of it. Needs torch and
  onnx: tests that use it are skipped without them. ``tiny_onnx`` is its path;
- ``contract_model``: a factory of tiny hand-built ONNX graphs with the contract's input
  and output names (identity steps), for model-validation tests; needs only onnx.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.skeleton import lafan1

J = 22


def synthetic_motion(T: int, seed: int = 0, speed: float = 60.0):
    """(rot (T, 22, 4), root (T, 3)): smooth joint oscillations, a turning, moving root."""
    r = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    ang = r.uniform(0.1, 0.5, (J, 3)) * np.sin(
        2 * np.pi * r.uniform(0.2, 1.5, (J, 3)) * t[:, None, None] + r.uniform(0, 6, (J, 3)))
    ang[:, 0, 1] += r.uniform(-1, 1) * t
    root = np.stack([speed * t * r.uniform(-2, 2), 90 + 3 * np.sin(4 * t), speed * t * r.uniform(-2, 2)], -1)
    return quat.from_euler(ang, "zyx"), root


@pytest.fixture(scope="session")
def make_motion():
    return synthetic_motion


@pytest.fixture(scope="session")
def make_clip():
    def make(T: int, seed: int = 0, keys=None, fps: float = 30.0) -> Clip:
        rot, root = synthetic_motion(T, seed)
        clip = Clip.from_root(lafan1(), rot, root, fps=fps)
        if keys is not None:
            k = np.zeros(T, dtype=bool)
            k[np.asarray(keys)] = True
            clip.keys = k
        return clip
    return make


@dataclass
class TinyModel:
    path: Path          # the exported ONNX step graph
    checkpoint: Path    # {"generator": state_dict, "model_config": ...}
    generator: object   # the torch Generator (eval mode)


def _tiny_model(tmp_path_factory, name: str = "tiny", **config) -> TinyModel:
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import warnings

    from usdinbetween.train.export import export_onnx, metadata
    from usdinbetween.train.model import OFFSET_DIM, OUT_DIM, STATE_DIM, TARGET_DIM, Generator, ModelConfig

    torch.manual_seed(0)
    sk = lafan1()
    cfg = ModelConfig(hidden=64, enc_hidden=64, emb=32, dec_hidden=(64, 64), **config)
    gen = Generator(cfg, sk.offsets, sk.parents)
    if cfg.delta_interp:         # random corrections, not the zeroed start: the test must see the network
        torch.nn.init.normal_(gen.decoder[-1].weight, std=0.05)
    r = np.random.default_rng(0)
    stats = {}
    for name, dim in (("state", STATE_DIM), ("offset", OFFSET_DIM), ("target", TARGET_DIM), ("out", OUT_DIM - 4)):
        stats[f"{name}_mean"] = r.normal(0.0, 0.1, dim)
        stats[f"{name}_std"] = r.uniform(0.5, 2.0, dim)
    stats["out_mean"][:] = 0.0
    stats["out_std"][:J * 4] *= 0.05     # quaternion steps of a few degrees, root steps of ~1 cm
    gen.set_stats(stats)
    gen.eval()
    d = tmp_path_factory.mktemp(name)
    path = d / f"{name}.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        export_onnx(gen, path, metadata(gen))
    ck = d / f"{name}.pt"
    torch.save({"generator": gen.state_dict(), "model_config": cfg.to_dict()}, ck)
    return TinyModel(path=path, checkpoint=ck, generator=gen)


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory) -> TinyModel:
    """A small random generator of the paper's kind (contract 1)."""
    return _tiny_model(tmp_path_factory)


@pytest.fixture(scope="session")
def tiny_velocity_model(tmp_path_factory) -> TinyModel:
    """A small random generator correcting the velocity base step (contract 2: prev_rot input)."""
    return _tiny_model(tmp_path_factory, "tiny_velocity", delta_interp=True, delta_base="velocity")


@pytest.fixture(scope="session")
def tiny_onnx(tiny_model) -> Path:
    return tiny_model.path


CONTRACT_INPUTS = ("rot", "root", "prev_root", "contacts", "target_rot", "target_root", "tta", "noise", "h", "c")
CONTRACT_OUTPUTS = ("next_rot", "next_root", "next_contacts", "h_out", "c_out")


def contract_meta(hidden: int = 8, noise_dim: int = 4, **changes) -> dict:
    sk = lafan1()
    meta = {"contract_version": 1, "feature_layout": 1, "inputs": list(CONTRACT_INPUTS),
            "outputs": list(CONTRACT_OUTPUTS),
            "skeleton": {"name": "LaFAN1", "joints": sk.names, "parents": [int(p) for p in sk.parents],
                         "offsets": sk.offsets.tolist(), "units": "centimeters", "up_axis": "Y"},
            "fps": 30, "context_frames": 10, "min_context_frames": 10, "max_transition": 30, "tta_clamp": 25,
            "hidden": hidden, "noise_dim": noise_dim}
    meta.update(changes)
    return meta


@pytest.fixture(scope="session")
def contract_model(tmp_path_factory):
    """``contract_model(name, meta=..., shapes={input: tail}, rename={old: new},
    root_step=(dx, dy, dz), nan=False) -> Path``: an ONNX graph with the contract's names whose
    step returns the input pose (the root moved by ``root_step``; NaN roots with ``nan``);
    ``meta=None`` writes no metadata."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    d = tmp_path_factory.mktemp("contract_models")

    def build(name: str, meta: dict | str | None = "default", shapes: dict | None = None,
              rename: dict | None = None, root_step=(1.0, 0.0, 0.0), nan: bool = False,
              hidden: int = 8, noise_dim: int = 4) -> Path:
        tails = {"rot": [J, 4], "root": [3], "prev_root": [3], "contacts": [4], "target_rot": [J, 4],
                 "target_root": [3], "tta": [], "noise": [noise_dim], "h": [hidden], "c": [hidden]}
        tails.update(shapes or {})
        ren = rename or {}
        ins = [helper.make_tensor_value_info(ren.get(n, n), TensorProto.FLOAT, ["batch"] + list(tails[n]))
               for n in CONTRACT_INPUTS]
        out_src = {"next_rot": "rot", "next_root": "root", "next_contacts": "contacts", "h_out": "h", "c_out": "c"}
        outs = [helper.make_tensor_value_info(o, TensorProto.FLOAT, ["batch"] + list(tails[out_src[o]]))
                for o in CONTRACT_OUTPUTS]
        step = np.array([np.nan] * 3 if nan else root_step, dtype=np.float32)
        nodes = [helper.make_node("Constant", [], ["step"], value=helper.make_tensor(
                     "step_v", TensorProto.FLOAT, [3], step.tolist())),
                 helper.make_node("Add", [ren.get("root", "root"), "step"], ["next_root"])]
        for o in ("next_rot", "next_contacts", "h_out", "c_out"):
            nodes.append(helper.make_node("Identity", [ren.get(out_src[o], out_src[o])], [o]))
        g = helper.make_graph(nodes, "contract", ins, outs)
        m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
        m.ir_version = 8
        if meta is not None:
            md = contract_meta(hidden, noise_dim) if meta == "default" else meta
            p = m.metadata_props.add()
            p.key, p.value = "usdinbetween", md if isinstance(md, str) else json.dumps(md)
        path = d / f"{name}.onnx"
        onnx.save(m, path)
        return path

    return build
