"""``python -m usdinbetween.train.report --model M.onnx --data DIR --split bandai --out DIR``:
the model checks of the model card beyond the benchmark table.

- sampling: with sigma 0.5 and 8 seeds, the spread of generated global positions (cm, mean
  over joints and windows) at mid-transition and at the last generated frame;
- longer than trained: 45- and 60-frame transitions stay stable: largest joint speed
  (cm/frame) against the ground truth's, lowest foot height against the data's floor;
- a PNG strip of one test transition (ground truth, interpolation, model) at a few frames.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from . import baselines, data
from .metrics import global_fk

FEET = [3, 4, 7, 8]


def spread(gen_factory, w, n=30, seeds=8, sigma=0.5, batch=256):
    idx = np.arange(min(len(w), batch))
    rot, root = w.rot[idx], w.root[idx]
    outs = []
    for s in range(seeds):
        g = gen_factory(sigma, s)
        r, p = g(rot[:, :10], root[:, :10], rot[:, 10 + n], root[:, 10 + n], n)
        outs.append(global_fk(r, p, w.offsets, w.parents)[1])
    P = np.stack(outs)                         # (S, B, n, J, 3)
    sd = np.linalg.norm(P - P.mean(0), axis=-1).mean(axis=(0, 1, 3))
    return {"mid_cm": float(sd[n // 2]), "last_cm": float(sd[-1]), "per_frame_cm": sd.round(3).tolist()}


def stability(gen, w, n, batch=512):
    lengths_ok = w.rot.shape[1] >= 10 + n + 1
    if not lengths_ok:
        return None
    idx = np.arange(min(len(w), batch))
    rot, root = w.rot[idx], w.root[idx]
    r, p = gen(rot[:, :10], root[:, :10], rot[:, 10 + n], root[:, 10 + n], n)
    gp = global_fk(r, p, w.offsets, w.parents)[1]
    gt = global_fk(rot[:, 10:10 + n], root[:, 10:10 + n], w.offsets, w.parents)[1]
    sp = np.linalg.norm(np.diff(gp, axis=1), axis=-1)
    sp_gt = np.linalg.norm(np.diff(gt, axis=1), axis=-1)
    floor = np.percentile(gt[..., FEET, 1], 1)
    return {"frames": n, "windows": len(idx), "finite": bool(np.isfinite(gp).all()),
            "max_joint_speed_cm": float(sp.max()), "gt_max_joint_speed_cm": float(sp_gt.max()),
            "p99_joint_speed_cm": float(np.percentile(sp, 99)), "gt_p99_joint_speed_cm": float(np.percentile(sp_gt, 99)),
            "lowest_foot_cm": float(gp[..., FEET, 1].min()), "gt_floor_p1_cm": float(floor),
            "feet_below_floor_minus_5cm": float((gp[..., FEET, 1] < floor - 5).mean())}


def strip(gen, w, png, n=30, k=0):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rot, root = w.rot[k:k + 1], w.root[k:k + 1]
    rows = {"ground truth": (rot[:, 10:10 + n], root[:, 10:10 + n]),
            "interpolation": baselines.interpolation(rot[:, :10], root[:, :10], rot[:, 10 + n], root[:, 10 + n], n),
            "model": gen(rot[:, :10], root[:, :10], rot[:, 10 + n], root[:, 10 + n], n)}
    frames = np.linspace(0, n - 1, 6).astype(int)
    fig, axes = plt.subplots(len(rows), len(frames), figsize=(2.2 * len(frames), 2.6 * len(rows)))
    for i, (name, (r, p)) in enumerate(rows.items()):
        gp = global_fk(r, p, w.offsets, w.parents)[1][0]
        for jx, f in enumerate(frames):
            ax = axes[i, jx]
            q = gp[f]
            for j, pj in enumerate(w.parents):
                if pj >= 0:
                    ax.plot([q[j, 0], q[pj, 0]], [q[j, 1], q[pj, 1]], color=["k", "tab:gray", "tab:blue"][i], lw=1.6)
            ax.set_xlim(q[0, 0] - 90, q[0, 0] + 90)
            ax.set_ylim(-5, 190)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"frame {10 + f}", fontsize=9)
            if jx == 0:
                ax.set_ylabel(name)
    fig.suptitle(f"test window {w.files[k]} @ {w.starts[k]}: {n}-frame transition (side view)", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=80)
    plt.close(fig)


def main(argv=None) -> int:
    from usdinbetween.runtime.inbetween import onnx_generator
    from usdinbetween.runtime.stepper import Stepper
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", required=True, help="folder for report.json and strip.png")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    st = Stepper(a.model, threads=0)
    gen = onnx_generator(stepper=st)

    def noisy(sigma, seed):
        def g(cr, cp, tr, tp, n):
            h = st.start_batch(cr, cp, tr, tp, n, sigma=sigma, seed=seed)
            r, p, _ = st.generate(h)
            return r, p
        return g

    w = data.load_windows(a.data, a.split, "test", cache_dir=a.cache, progress=False)
    rep = {"sampling_sigma_0.5": spread(noisy, w)}
    # longer than trained: 65-frame test windows hold at most 54 transition frames; 60 needs
    # longer windows (75 frames, stride 40)
    w75 = data.load_windows(a.data, a.split, "test", cache_dir=a.cache, progress=False, window=75, stride=40)
    rep["long"] = [stability(gen, w, 45), stability(gen, w75, 60)]
    strip(gen, w, out / "strip.png")
    (out / "report.json").write_text(json.dumps(rep, indent=2))
    json.dump(rep, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
