"""``python -m usdinbetween.runtime.bench [--model FILE] --out perf.json``: runtime speed.

On this machine, for the ONNX model in onnxruntime and (when PyTorch is installed) the same
generator in PyTorch eager, in one run:

- median and p99 latency of one step (ms) and throughput (character-frames per second) for
  batches of 1, 16 and 64 characters. The onnxruntime rows time the public
  ``Stepper.step()`` (the onnxruntime call, the state fed back in place and the pose
  mapped back to world space); the PyTorch rows time ``Generator.step`` under
  ``torch.no_grad()`` with the outputs fed back and copied to numpy;
- ``fill_30_ms``: wall time of ``Inbetweener.fill`` on one 30-frame transition (10 context
  keys, blend and foot IK on), end to end, median of a few runs.

The PyTorch generator comes from ``--checkpoint`` (a training checkpoint), or else is
rebuilt from the ONNX file's initializers: the exporter keeps the parameter names
(``gen.<state-dict key>``), the configuration is in the metadata, and the rebuilt model is
checked against onnxruntime on one step before it is timed; a model whose names do not map
needs ``--checkpoint``. That row lives in ``usdinbetween.train.torch_bench`` and is imported only when torch is
installed; ``usdinbetween.runtime`` itself never imports torch.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import UsdInbetweenError
from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.interchange.skeleton import lafan1

from .inbetween import Inbetweener
from .stepper import Stepper

BATCHES = (1, 16, 64)


def machine(threads: int) -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import onnxruntime as ort
    return (f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} logical CPUs, "
            f"Python {platform.python_version()}, numpy {np.__version__}, onnxruntime {ort.__version__}, "
            f"{threads} intra-op thread(s)")


def synthetic_motion(T: int, seed: int = 0):
    """Smooth LaFAN1 motion: (rot (T, 22, 4), root (T, 3))."""
    r = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    ang = r.uniform(0.05, 0.3, (22, 3)) * np.sin(2 * np.pi * r.uniform(0.2, 1.2, (22, 3)) * t[:, None, None]
                                                 + r.uniform(0, 6, (22, 3)))
    root = np.stack([120 * t, 90 + 2 * np.sin(4 * t), 30 * t], -1)
    return quat.from_euler(ang, "zyx"), root


def step_stats(times_s: np.ndarray, batch: int) -> dict:
    t = np.asarray(times_s) * 1e3
    return {"median_ms": round(float(np.median(t)), 4), "p99_ms": round(float(np.percentile(t, 99)), 4),
            "frames_per_s": round(float(batch * len(t) / (t.sum() / 1e3)), 1)}


def steps_for(batch: int, steps: int) -> int:
    return max(20, int(steps / max(1.0, np.sqrt(batch))))


def bench_onnxruntime(st: Stepper, batches, steps: int, warmup: int = 10) -> dict:
    rot, root = synthetic_motion(41)
    out = {}
    for B in batches:
        n = steps_for(B, steps)
        ctx_r = np.repeat(rot[None, :10], B, axis=0)
        ctx_p = np.repeat(root[None, :10], B, axis=0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")       # long "transitions": we only time steps
            h = st.start_batch(ctx_r, ctx_p, np.repeat(rot[None, 40], B, 0), np.repeat(root[None, 40], B, 0),
                               n + warmup, sigma=0.5, seed=0)
        for _ in range(warmup):
            st.step(h)
        times = np.empty(n)
        clock = time.perf_counter
        for i in range(n):
            t0 = clock()
            st.step(h)
            times[i] = clock() - t0
        out[f"b{B}"] = step_stats(times, B)
    return out


def bench_fill(st: Stepper, repeats: int = 5) -> float:
    rot, root = synthetic_motion(41, seed=1)
    keys = np.zeros(41, dtype=bool)
    keys[:10] = True
    keys[40] = True
    clip = Clip.from_root(lafan1(), rot, root, fps=30, keys=keys)
    ib = Inbetweener(stepper=st)
    ib.fill(clip)   # warm
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ib.fill(clip, blend=True, foot_ik=True)
        t.append(time.perf_counter() - t0)
    return round(float(np.median(t)) * 1e3, 3)


def format_table(res: dict) -> str:
    lines = [f"{'backend':<12} {'batch':>5} {'median ms':>10} {'p99 ms':>9} {'frames/s':>11}"]
    for backend in ("onnxruntime", "torch"):
        if backend not in res or not isinstance(res[backend], dict):
            continue
        for k, v in res[backend].items():
            if not k.startswith("b"):
                continue
            lines.append(f"{backend:<12} {k[1:]:>5} {v['median_ms']:>10.3f} {v['p99_ms']:>9.3f} "
                         f"{v['frames_per_s']:>11.0f}")
    lines.append(f"fill one 30-frame transition (blend + foot IK): {res['fill_30_ms']:.1f} ms")
    return "\n".join(lines)


def run(model=None, out=None, checkpoint=None, threads: int = 1, steps: int = 300, batches=BATCHES,
        torch_row: bool = True, log=print) -> dict:
    st = Stepper(model, threads=threads)
    res = {"onnxruntime": bench_onnxruntime(st, batches, steps)}
    torch_note = None
    if torch_row:
        import importlib.util
        have_torch = importlib.util.find_spec("torch") is not None
        if not have_torch:
            torch_note = "PyTorch is not installed"
        else:
            # the PyTorch row lives in train/ (the only place that imports torch)
            from usdinbetween.train.torch_bench import bench_torch, torch_generator
            gen, source = torch_generator(st, checkpoint)
            res["torch"] = bench_torch(gen, st, batches, steps, threads)
            res["torch"]["source"] = source
    else:
        torch_note = "skipped (--no-torch)"
    res["fill_30_ms"] = bench_fill(st)
    res["model"] = str(st.path)
    res["machine"] = machine(threads)
    res["threads"] = threads
    res["hidden"] = st.hidden
    if torch_note:
        res["torch_note"] = torch_note
    log(format_table(res))
    if torch_note:
        log(f"torch: {torch_note}")
    if out:
        with atomic_open(out, "w") as f:
            json.dump(res, f, indent=2)
            f.write("\n")
        log(f"wrote {out}")
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m usdinbetween.runtime.bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", help="ONNX model (default: the installed runtime/models/default.onnx)")
    p.add_argument("--checkpoint", help="training checkpoint for the PyTorch row (default: rebuilt from the ONNX file)")
    p.add_argument("--out", help="JSON file to write")
    p.add_argument("--threads", type=int, default=1, help="intra-op threads for both backends (default 1)")
    p.add_argument("--steps", type=int, default=300, help="timed steps at batch 1 (fewer for larger batches)")
    p.add_argument("--batches", default=",".join(map(str, BATCHES)), help="comma-separated batch sizes")
    p.add_argument("--no-torch", action="store_true", help="skip the PyTorch row")
    a = p.parse_args(argv)
    try:
        batches = tuple(int(x) for x in a.batches.split(",") if x.strip())
        if not batches or min(batches) < 1:
            raise ValueError
    except ValueError:
        print(f"error: --batches must be positive integers, got {a.batches!r}", file=sys.stderr)
        return 2
    try:
        run(a.model, a.out, a.checkpoint, a.threads, a.steps, batches, not a.no_torch)
    except UsdInbetweenError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
