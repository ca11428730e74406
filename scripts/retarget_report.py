"""Retargeting quality on real capture: Bandai Namco clips carried onto LaFAN1.

For each clip: end-joint (hands, feet, head) global positions of source and target,
each divided by its skeleton's leg length, compared frame by frame; foot contacts of
the source (feet slow and low) against those of the target; and the time to read all
BVH files. Writes JSON and a PNG of source and retargeted skeletons side by side:

    python scripts/retarget_report.py /path/to/bandai-namco --out docs/retarget.json --png docs/retarget.png
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import tarfile
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import RigMap
from usdinbetween.interchange.rigmap.rigmap import _leg_length

END = ["Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot"]
FEET = ["LeftFoot", "LeftToe", "RightFoot", "RightToe"]


def contacts(gpos, leg, ground):
    """Slow and low: speed below 2% of leg length per frame, height below 15% of leg length above the clip's ground."""
    v = np.zeros(gpos.shape[:2])
    v[:-1] = np.linalg.norm(gpos[1:] - gpos[:-1], axis=-1)
    v[-1] = v[-2]
    return (v < 0.02 * leg) & (gpos[..., 1] - ground < 0.15 * leg)


def analyse(path):
    c = read_bvh(path)
    rm = RigMap.build(c.skeleton, None, calibration_pose=c.rotations[0])
    l = rm.to_lafan1(c)
    _, ps = clip_fk(c)
    _, pl = clip_fk(l)
    m = rm.mapping
    src_leg = _leg_length(ps[0], m)
    tgt_leg = _leg_length(pl[0], {n: i for i, n in enumerate(l.skeleton.names)})
    names = l.skeleton.names
    err = {}
    for j in END:
        a = ps[:, m[j]] / src_leg
        b = pl[:, names.index(j)] / tgt_leg
        err[j] = np.linalg.norm(a - b, axis=-1)
    sidx = [m[j] for j in FEET]
    tidx = [names.index(j) for j in FEET]
    cs = contacts(ps[:, sidx], src_leg, ps[:, sidx, 1].min())
    ct = contacts(pl[:, tidx], tgt_leg, pl[:, tidx, 1].min())
    kept = (cs & ct).sum() / max(cs.sum(), 1)
    return {"file": os.path.basename(path), "err": {k: (float(v.mean()), float(v.max())) for k, v in err.items()},
            "contacts_src": int(cs.sum()), "contacts_kept": float(kept), "frames": c.num_frames}


def draw(path, png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    c = read_bvh(path)
    rm = RigMap.build(c.skeleton, None, calibration_pose=c.rotations[0])
    l = rm.to_lafan1(c)
    _, ps = clip_fk(c)
    _, pl = clip_fk(l)
    frames = np.linspace(0, c.num_frames - 1, 5).astype(int)
    fig, axes = plt.subplots(1, len(frames), figsize=(3.0 * len(frames), 4.2))
    for ax, f in zip(axes, frames):
        for p, par, col, dx, lab in ((ps[f], c.skeleton.parents, "tab:blue", -60, "Bandai (source)"),
                                     (pl[f], l.skeleton.parents, "tab:orange", 60, "LaFAN1 (retargeted)")):
            ctr = p[:, [0, 2]].mean(0)
            for j, pj in enumerate(par):
                if pj >= 0:
                    ax.plot([p[j, 0] - ctr[0] + dx, p[pj, 0] - ctr[0] + dx], [p[j, 1], p[pj, 1]], color=col, lw=2)
            ax.scatter(p[:, 0] - ctr[0] + dx, p[:, 1], s=6, color=col, label=lab)
        ax.set_title(f"frame {f}")
        ax.set_aspect("equal")
        ax.set_xlim(-130, 130)
        ax.set_ylim(-5, 190)
        ax.axhline(0, color="gray", lw=0.5)
    axes[0].legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{c.name}: source and retargeted skeletons (front view, X-Y)")
    fig.tight_layout()
    fig.savefig(png, dpi=90)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bandai", help="the bandai-namco folder (with the .tar.xz archives)")
    ap.add_argument("--out", default="docs/retarget.json")
    ap.add_argument("--png", default="docs/retarget.png")
    ap.add_argument("--sample", type=int, default=200, help="clips analysed (every k-th file)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for arch in sorted(glob.glob(os.path.join(a.bandai, "*.tar.xz"))):
            with tarfile.open(arch) as tf:
                tf.extractall(tmp, filter="data")
        files = sorted(glob.glob(os.path.join(tmp, "**", "*.bvh"), recursive=True))
        size = sum(os.path.getsize(f) for f in files)
        t0 = time.time()
        with ProcessPoolExecutor() as ex:
            frames = sum(ex.map(lambda_frames, files, chunksize=8))
        read_s = time.time() - t0
        pick = files[:: max(1, len(files) // a.sample)]
        with ProcessPoolExecutor() as ex:
            rows = list(ex.map(analyse, pick, chunksize=4))
        draw(next(f for f in files if "walk_normal" in f), a.png)
    summary = {
        "read_all": {"files": len(files), "frames": frames, "megabytes": round(size / 1e6, 1), "seconds": round(read_s, 2),
                     "workers": os.cpu_count(), "machine": f"{platform.machine()} {os.cpu_count()} cores"},
        "clips_analysed": len(rows),
        "end_joint_error_leg_lengths": {j: {"mean": float(np.mean([r["err"][j][0] for r in rows])),
                                            "max": float(np.max([r["err"][j][1] for r in rows]))} for j in END},
        "foot_contacts_kept": float(np.sum([r["contacts_kept"] * r["contacts_src"] for r in rows]) / max(1, sum(r["contacts_src"] for r in rows))),
    }
    Path(a.out).write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


def lambda_frames(p):
    return read_bvh(p).num_frames


if __name__ == "__main__":
    main()
