"""``python -m usdinbetween.runtime.bench [--model FILE] --out perf.json``: runtime speed.

On this machine, for the ONNX model in onnxruntime and (when PyTorch is installed) the same
generator in PyTorch eager, in one run:

- median and p99 latency of one step (ms) and throughput (character-frames per second) for
  batches of 1, 16 and 64 characters. The onnxruntime rows time the public
  ``Stepper.step()`` (the onnxruntime call, the state fed back in place and the pose
  mapped back to world space); the PyTorch rows time ``Generator.step`` without
  autograd, with the outputs fed back and copied to numpy. The two backends are timed in
  alternating blocks, so that drift in the machine's speed during the run hits both;
- ``ratios``: onnxruntime's batch-1 median over PyTorch's, and onnxruntime's batch-64
  throughput over its batch-1 throughput;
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
    return {"median_ms": float(f"{np.median(t):.4g}"), "p99_ms": float(f"{np.percentile(t, 99):.4g}"),
            "frames_per_s": round(float(batch * len(t) / (t.sum() / 1e3)), 1)}


def steps_for(batch: int, steps: int) -> int:
    return max(20, int(steps / max(1.0, np.sqrt(batch))))


def ort_stepper(st: Stepper, batch: int, n_frames: int):
    """A zero-argument function that steps a batch of ``batch`` characters once through
    the public ``Stepper.step()`` (transition of ``n_frames`` frames, sigma 0.5)."""
    rot, root = synthetic_motion(41)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # long "transitions": we only time steps
        h = st.start_batch(np.repeat(rot[None, :10], batch, 0), np.repeat(root[None, :10], batch, 0),
                           np.repeat(rot[None, 40], batch, 0), np.repeat(root[None, 40], batch, 0),
                           n_frames, sigma=0.5, seed=0)
    return lambda: st.step(h)


ROUNDS, SETTLE, WARMUP = 6, 3, 10       # timed blocks per backend, untimed calls per block, warm-up calls


def time_interleaved(fns: dict, n: int, rounds: int = ROUNDS, warmup: int = WARMUP, settle: int = SETTLE,
                     pause_s: float = 0.25) -> dict:
    """Time ``n`` calls of each function, in ``rounds`` alternating blocks, so that a machine
    whose speed drifts during the run (other load, clock frequency) affects every backend
    alike. Between blocks the run pauses ``pause_s`` and makes ``settle`` untimed calls:
    each backend's thread pool spins for a while after its last call, and on a small
    machine those spinning threads would otherwise slow the next backend down. Returns
    {name: per-call seconds}."""
    clock = time.perf_counter
    for f in fns.values():
        for _ in range(warmup):
            f()
    times = {k: [] for k in fns}
    block = max(1, -(-n // rounds))
    for r in range(rounds):
        for k, f in fns.items():
            m = min(block, n - r * block)
            if m <= 0:
                continue
            time.sleep(pause_s)
            for _ in range(settle):
                f()
            for _ in range(m):
                t0 = clock()
                f()
                times[k].append(clock() - t0)
    return {k: np.asarray(v) for k, v in times.items()}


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


def ratios(res: dict) -> dict:
    """The two numbers the runtime is judged by, from one run."""
    out = {}
    o, t = res.get("onnxruntime", {}), res.get("torch", {})
    if "b1" in o and "b1" in t:
        out["b1_median_onnxruntime_over_torch"] = float(f"{o['b1']['median_ms'] / t['b1']['median_ms']:.4g}")
    if "b1" in o and "b64" in o:
        out["b64_over_b1_frames_per_s"] = float(f"{o['b64']['frames_per_s'] / o['b1']['frames_per_s']:.4g}")
    return out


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
    for k, v in res.get("ratios", {}).items():
        lines.append(f"{k}: {v}")
    return "\n".join(lines)


def run(model=None, out=None, checkpoint=None, threads: int = 2, steps: int = 300, batches=BATCHES,
        torch_row: bool = True, log=print, pause_s: float = 0.25) -> dict:
    st = Stepper(model, threads=threads)
    torch_note, torch_step, source = None, None, None
    if torch_row:
        import importlib.util
        if importlib.util.find_spec("torch") is None:
            torch_note = "PyTorch is not installed"
        else:
            # the PyTorch row lives in train/ (the only place that imports torch)
            from usdinbetween.train.torch_bench import torch_generator, torch_stepper
            gen, source = torch_generator(st, checkpoint)
            torch_step = lambda B, n: torch_stepper(gen, st, B, n, threads)  # noqa: E731
    else:
        torch_note = "skipped (--no-torch)"
    res = {"onnxruntime": {}}
    if torch_step:
        res["torch"] = {}
    for B in batches:
        n = steps_for(B, steps)
        frames = n + WARMUP + ROUNDS * SETTLE + 1        # timed, warm-up and settling steps
        fns = {"onnxruntime": ort_stepper(st, B, frames)}
        if torch_step:
            fns["torch"] = torch_step(B, frames)
        for k, t in time_interleaved(fns, n, pause_s=pause_s).items():
            res[k][f"b{B}"] = step_stats(t, B)
    if torch_step:
        res["torch"]["source"] = source
    res["ratios"] = ratios(res)
    res["fill_30_ms"] = bench_fill(st)
    res["model"] = str(st.path)
    res["machine"] = machine(threads)
    res["threads"] = threads
    res["hidden"] = st.hidden
    res["weights"] = str(st.meta.get("weights", "float32"))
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
    p.add_argument("--threads", type=int, default=2, help="intra-op threads for both backends (default 2)")
    p.add_argument("--steps", type=int, default=300, help="timed steps at batch 1 (fewer for larger batches)")
    p.add_argument("--batches", default=",".join(map(str, BATCHES)), help="comma-separated batch sizes")
    p.add_argument("--no-torch", action="store_true", help="skip the PyTorch row")
    p.add_argument("--pause-ms", type=float, default=250.0,
                   help="pause between timed blocks, so the other backend's spinning threads go idle (default 250)")
    a = p.parse_args(argv)
    try:
        batches = tuple(int(x) for x in a.batches.split(",") if x.strip())
        if not batches or min(batches) < 1:
            raise ValueError
    except ValueError:
        print(f"error: --batches must be positive integers, got {a.batches!r}", file=sys.stderr)
        return 2
    try:
        run(a.model, a.out, a.checkpoint, a.threads, a.steps, batches, not a.no_torch, pause_s=a.pause_ms / 1e3)
    except UsdInbetweenError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
