"""Where the `cmu-test` gap comes from: a learning curve over one run's checkpoints and the
best any per-window switch to interpolation could do.

1. Learning curve: each model (``ITERATION=MODEL.onnx``, checkpoints of one training run
   exported with ``python -m usdinbetween.train export RUN/checkpoint-N.pt -o mN.onnx
   --int8-lstm``) benchmarked like ``bench`` (10 past frames, no noise) on the Bandai test
   split, ``cmu-test`` and the ``cmu-train`` windows (cut like test windows, 65 frames stride
   40, so every length fits; evenly thinned to ``--train-windows``). If the training
   windows' ratio keeps falling while ``cmu-test``'s stays, the run is fitting its own
   performers and more of the same training will not close the gap.
2. Switch bound: for the last model, the per-window better of model and interpolation
   (an oracle no runtime has), and a switch on a rule a runtime could apply (interpolate
   when the context and the key move less than T cm/frame), on each set.

    python scripts/generalisation_gap.py --bandai BANDAI_LAFAN1 --cmu CMU_LAFAN1 --cache CACHE \\
        500=m500.onnx 1000=m1000.onnx ... 3142=runtime/models/default.onnx \\
        --out train/results/generalisation-gap.json --plot train/results/generalisation-gap.png
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from usdinbetween.interchange.fileio import atomic_open, atomic_path
from usdinbetween.interchange.progress import Progress
from usdinbetween.train import baselines, data, metrics
from usdinbetween.train.bench import load_model_generator

LENGTHS = (5, 15, 30, 45)
THRESHOLDS = (0.3, 0.5, 0.7, 1.0)


def sets(bandai, cmu, cache, train_windows):
    """(name, windows, stats) of the three sets."""
    out = []
    for name, d, split, part in (("bandai-test", bandai, "bandai", "test"), ("cmu-test", cmu, "cmu", "test"),
                                 ("cmu-train", cmu, "cmu", "train")):
        if part == "train":
            w = data.load_windows(d, split, part, cache_dir=cache, progress=False, window=65, stride=40)
            w = w.subset(np.unique(np.linspace(0, len(w) - 1, min(train_windows, len(w))).astype(int)))
        else:
            w = data.load_windows(d, split, part, cache_dir=cache, progress=False)
        out.append((name, w, data.train_stats(d, split, cache_dir=cache, progress=False)))
    return out


def ratios(gen, w, stats, ref):
    res = metrics.evaluate(gen, w, stats, lengths=LENGTHS)
    return {k: [res[k][str(n)] / ref[k][str(n)] for n in LENGTHS] for k in ("l2p", "l2q")}


def per_window_l2p(gen, w, stats, n):
    """(N,) mean L2P over an n-frame transition of each window, and the (N,) motion measure of
    the switch rule: the larger of the context's mean joint speed and the mean joint displacement
    per frame from the last context frame to the key (cm/frame)."""
    x_mean, x_std, offsets = stats
    rot, root = np.asarray(w.rot, np.float64), np.asarray(w.root, np.float64)
    P = metrics.N_PAST
    pr, pt = gen(rot[:, :P], root[:, :P], rot[:, P + n], root[:, P + n], n)
    _, gt = metrics.global_fk(rot[:, P:P + n], root[:, P:P + n], offsets, w.parents)
    _, pp = metrics.global_fk(pr, pt, offsets, w.parents)
    err = metrics.l2p_frames(gt, pp, x_mean, x_std).mean(axis=1)
    _, cp = metrics.global_fk(rot[:, :P + n + 1], root[:, :P + n + 1], offsets, w.parents)
    ctx_speed = np.linalg.norm(np.diff(cp[:, :P], axis=1), axis=-1).mean(axis=(1, 2))
    disp = np.linalg.norm(cp[:, P + n] - cp[:, P - 1], axis=-1).mean(axis=-1) / n
    return err, np.maximum(ctx_speed, disp)


def switch_bound(gen, w, stats):
    row = {"oracle": [], **{f"interpolate below {t} cm/frame": [] for t in THRESHOLDS}, "share switched": {}}
    for n in LENGTHS:
        e_m, motion = per_window_l2p(gen, w, stats, n)
        e_i, _ = per_window_l2p(baselines.interpolation, w, stats, n)
        row["oracle"].append(float(np.minimum(e_m, e_i).mean() / e_i.mean()))
        for t in THRESHOLDS:
            row[f"interpolate below {t} cm/frame"].append(float(np.where(motion < t, e_i, e_m).mean() / e_i.mean()))
            row["share switched"].setdefault(str(t), []).append(float((motion < t).mean()))
    return row


def plot(curve, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = [c["iteration"] for c in curve]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, n in zip(axes, (30, 45)):
        i = LENGTHS.index(n)
        for name in curve[0]["sets"]:
            ax.plot(its, [c["sets"][name]["l2p"][i] for c in curve], marker="o", label=name)
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_title(f"L2P ratio to interpolation, {n}-frame transitions")
        ax.set_xlabel("training iteration")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("model / interpolation")
    axes[0].legend()
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="ITERATION=MODEL.onnx, in training order")
    ap.add_argument("--bandai", required=True)
    ap.add_argument("--cmu", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--train-windows", type=int, default=600)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--out", default="train/results/generalisation-gap.json")
    ap.add_argument("--plot", default="train/results/generalisation-gap.png")
    a = ap.parse_args()
    models = []
    for m in a.models:
        it, sep, path = m.partition("=")
        if not sep or not it.isdigit():
            ap.error(f"{m}: expected ITERATION=MODEL.onnx")
        models.append((int(it), path))
    ss = sets(a.bandai, a.cmu, a.cache, a.train_windows)
    refs = {name: metrics.evaluate(baselines.interpolation, w, st, lengths=LENGTHS) for name, w, st in ss}
    curve = []
    bar = Progress(len(models), desc="checkpoints")
    for it, path in models:
        gen = load_model_generator(path, a.threads)
        row = {"iteration": it, "model": path, "sets": {name: ratios(gen, w, st, refs[name]) for name, w, st in ss}}
        curve.append(row)
        print(f"it {it}: " + " | ".join(f"{name} L2P " + " / ".join(f"{x:.3f}" for x in r["l2p"])
                                        for name, r in row["sets"].items()), flush=True)
        bar.update()
    bar.close()
    last = load_model_generator(models[-1][1], a.threads)
    bound = {name: switch_bound(last, w, st) for name, w, st in ss}
    for name, b in bound.items():
        print(f"{name}: oracle switch " + " / ".join(f"{x:.3f}" for x in b["oracle"]) + "; rule " + " | ".join(
            f"<{t}: " + " / ".join(f"{x:.3f}" for x in b[f"interpolate below {t} cm/frame"]) for t in THRESHOLDS))
    out = {"lengths": list(LENGTHS), "windows": {name: len(w) for name, w, _ in ss},
           "learning_curve": curve, "switch_bound_last_model": bound}
    with atomic_open(a.out, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    plot(curve, a.plot)
    print(f"wrote {a.out} and {a.plot}")


if __name__ == "__main__":
    main()
