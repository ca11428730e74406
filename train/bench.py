"""``python -m usdinbetween.train bench``: the in-betweening benchmark (method.md §7).

Zero-velocity and interpolation baselines, and optionally an ONNX model, on the test
windows (65 frames, stride 40) of a split, with L2Q / L2P / NPSS at 5 / 15 / 30 / 45 frames
and the L2P normalisation statistics of the split's training windows (50 frames, stride 20).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from usdinbetween.interchange.errors import InputError, ModelError
from usdinbetween.interchange.fileio import atomic_open, atomic_path

from . import baselines, data, metrics

PLOT_LENGTH = 30
METRICS = (("l2q", "L2Q", "{:6.3f}"), ("l2p", "L2P", "{:6.3f}"), ("npss", "NPSS", "{:6.4f}"))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        allow_abbrev=False,
        prog="python -m usdinbetween.train bench",
        description="In-betweening benchmark: L2Q, L2P and NPSS of the zero-velocity and "
                    "interpolation baselines (and an ONNX model) on a split's test windows.")
    p.add_argument("--data", required=True, help="folder of LaFAN1-skeleton BVH files (searched recursively)")
    p.add_argument("--split", required=True, help="split rule: " + ", ".join(sorted(data._splits.SPLITS)))
    p.add_argument("--model", help="ONNX in-betweening model to evaluate besides the baselines")
    p.add_argument("--out", required=True, help="results JSON to write")
    p.add_argument("--plot", help="PNG of the per-frame errors across a 30-frame transition")
    p.add_argument("--cache", help="window cache folder (default: $USDINBETWEEN_CACHE or ~/.cache/usdinbetween/windows)")
    p.add_argument("--past", type=int, default=metrics.N_PAST,
                   help="context frames given to the generator: the last N of the 10 (default 10)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--threads", type=int, default=0, help="onnxruntime threads for the model (0: its default)")
    p.add_argument("--stats-split", default=None,
                   help="take the L2P statistics from this split's training part (default: --split; needed for --split folder)")
    p.add_argument("--stats-data", default=None, help="folder of that training split (default: --data)")
    p.add_argument("--in-place", action="store_true",
                   help="remove the horizontal root motion from every test window (game clips in place)")
    return p


def machine() -> str:
    return (f"{platform.system()} {platform.machine()}, {os.cpu_count()} CPUs, "
            f"Python {platform.python_version()}, numpy {np.__version__}")


def load_model_generator(path, threads: int = 0):
    """The generator of a model given by a shipped model's name or an ONNX path (as
    ``usdinbetween --model`` takes it; an unknown name lists the shipped ones)."""
    from usdinbetween.runtime.registry import resolve
    path = resolve(path)
    try:
        from usdinbetween.runtime.inbetween import onnx_generator
    except ImportError as e:
        raise ModelError(f"{path}: cannot evaluate a model: usdinbetween.runtime.inbetween.onnx_generator "
                         f"is not available ({e})") from None
    return onnx_generator(str(path), threads=threads)


def format_table(results: dict, lengths=metrics.LENGTHS) -> str:
    names = [k for k in ("zerov", "interp", "model") if k in results]
    cols = [str(n) for n in lengths]
    head1 = f"{'':10s}"
    head2 = f"{'length':10s}"
    for _, label, fmt in METRICS:
        w = 7 * len(cols)
        head1 += f" | {label:^{w}s}"
        head2 += " | " + "".join(f"{c:>7s}" for c in cols)
    lines = [head1, head2, "-" * len(head2)]
    for name in names:
        row = f"{baselines.LABELS.get(name, name):10s}"
        for key, _, fmt in METRICS:
            row += " | " + "".join(" " + fmt.format(results[name][key][c]) for c in cols)
        lines.append(row)
    return "\n".join(lines)


def plot_curves(curves: dict, path, title: str = "") -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name, c in curves.items():
        label = baselines.LABELS.get(name, name)
        x = np.arange(1, len(c["l2p"]) + 1)
        axes[0].plot(x, c["l2p"], marker=".", label=label)
        axes[1].plot(x, c["l2q"], marker=".", label=label)
    for ax, what in zip(axes, ("L2P (z-scored global positions)", "L2Q (global quaternions)")):
        ax.set_xlabel(f"transition frame (of {PLOT_LENGTH})")
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _out_path(p) -> Path:
    p = Path(p)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    return p


def in_place_windows(w):
    """Test windows with the horizontal root motion removed from the whole window."""
    root = np.array(w.root, copy=True)
    root[..., 0] = 0.0
    root[..., 2] = 0.0
    out = w.subset(np.arange(len(w)))
    out.root = root
    return out


def _check_output_file(p, what: str) -> None:
    if p and Path(p).is_dir():
        raise InputError(f"{p}: {what} is a folder; give a file name (e.g. {Path(p) / ('bench.json' if what == '--out' else 'bench.png')})")


def run(data_dir, split, out, model=None, plot=None, cache=None, past=metrics.N_PAST,
        progress=True, log=print, threads: int = 0, stats_split=None, stats_data=None, in_place: bool = False) -> dict:
    _check_output_file(out, "--out")
    _check_output_file(plot, "--plot")
    if not (1 <= past <= metrics.N_PAST):
        raise InputError(f"--past must be between 1 and {metrics.N_PAST} (got {past})")
    data._splits.check_split(split)
    stats_split = stats_split or split
    stats_data = stats_data or data_dir
    data._splits.check_split(stats_split)
    if stats_split == "folder":
        raise InputError(f"{data_dir}: --split folder has no training part; give --stats-split (bandai, cmu, ...) "
                         "and --stats-data for the L2P statistics")
    generators = dict(baselines.BASELINES)
    if model:
        generators["model"] = load_model_generator(model, threads)
    t0 = time.perf_counter()
    test = data.load_windows(data_dir, split, "test", cache_dir=cache, progress=progress)
    if in_place:
        test = in_place_windows(test)
    x_mean, x_std, offsets = data.train_stats(stats_data, stats_split, cache_dir=cache, progress=progress)
    if np.any(x_std <= 0):
        raise InputError(f"{data_dir}: the training windows have a coordinate with zero spread; "
                         "cannot z-score positions for L2P")
    msg = f"{split} test set{' (in place)' if in_place else ''}: {len(test)} windows of {test.window} frames from {test.n_files} files"
    if test.skipped:
        msg += (f"; {len(test.skipped)} clips shorter than {test.window + 1} frames skipped ("
                + ", ".join(test.skipped[:5]) + (" ..." if len(test.skipped) > 5 else "") + ")")
    log(msg + f" (loaded in {time.perf_counter() - t0:.1f} s)")
    if past != metrics.N_PAST:
        log(f"context: the last {past} of the {metrics.N_PAST} past frames")
    stats = (x_mean, x_std, offsets)
    results, curves = {}, {}
    for name, gen in generators.items():
        t = time.perf_counter()
        res, cur = metrics.evaluate_detailed(gen, test, stats, metrics.LENGTHS, n_past=past)
        results[name] = res
        curves[name] = {k: [float(v) for v in cur[str(PLOT_LENGTH)][k]] for k in ("l2p", "l2q")}
        log(f"  {baselines.LABELS.get(name, name)}: {time.perf_counter() - t:.1f} s")
    log("")
    log(format_table(results))
    if "model" in results:
        for key, label, _ in METRICS:
            r = [results["model"][key][str(n)] / max(results["interp"][key][str(n)], 1e-12) for n in metrics.LENGTHS]
            log(f"{label} ratio model / interpolation: " + " / ".join(f"{x:.2f}" for x in r))
        fs = [results["model"]["foot_speed"][str(n)] / max(results["model"]["foot_speed_gt"][str(n)], 1e-12)
              for n in metrics.LENGTHS]
        log("feet speed relative to the root, model / ground truth: " + " / ".join(f"{x:.2f}" for x in fs))
    results["meta"] = {
        "windows": len(test), "window": test.window, "stride": test.stride, "files": test.n_files,
        "skipped_short": len(test.skipped), "skipped_files": list(test.skipped), "data": str(data_dir), "split": split, "past": past,
        "stats_split": stats_split, "stats_data": str(stats_data), "in_place": in_place,
        "lengths": list(metrics.LENGTHS), "model": str(model) if model else None,
        "machine": machine(), "feature_layout_version": data.FEATURE_LAYOUT_VERSION,
        f"curves_{PLOT_LENGTH}": curves,
    }
    with atomic_open(_out_path(out), "w") as f:
        json.dump(results, f, indent=2)
        f.write("\n")
    log(f"\nwrote {out}")
    if plot:
        plot_curves(curves, _out_path(plot),
                    title=f"{split} test set, {len(test)} windows, {PLOT_LENGTH}-frame transitions")
        log(f"wrote {plot}")
    return results


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    run(args.data, args.split, args.out, model=args.model, plot=args.plot, cache=args.cache,
        past=args.past, progress=not args.no_progress, threads=args.threads, stats_split=args.stats_split,
        stats_data=args.stats_data, in_place=args.in_place)
    return 0


if __name__ == "__main__":
    sys.exit(main())
