"""Convert every file of ../shared/data/cmu onto LaFAN1 with no rig map given (the map is
found from the files' structure) and draw a CMU source pose beside its LaFAN1 result.

    python scripts/cmu_rigmap.py [--archive ../shared/data/cmu/cmu-daz-subjects-01-14.tar.xz]

Writes docs/cmu-rigmap.json (files, frames, the map found, seconds) and docs/cmu-rigmap.png.
Needs matplotlib for the picture.
"""
from __future__ import annotations

import argparse
import json
import tarfile
import time
from pathlib import Path

import numpy as np

from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.convert import to_rig
from usdinbetween.interchange.fileio import atomic_open, atomic_path
from usdinbetween.interchange.kinematics import clip_fk

ROOT = Path(__file__).resolve().parents[1]
ARCHIVE = ROOT.parent / "shared" / "data" / "cmu" / "cmu-daz-subjects-01-14.tar.xz"


def _draw(ax, clip, frame, title):
    _, p = clip_fk(clip)
    p = p[frame] - p[frame, 0] * np.array([1, 0, 1])
    sk = clip.skeleton
    for j, par in enumerate(sk.parents):
        if par < 0:
            continue
        n = sk.names[j]
        side = "Left" in n or n.startswith("l") and n[1:2].isupper()
        right = "Right" in n or n.startswith("r") and n[1:2].isupper()
        c = "#d62728" if side else "#1f77b4" if right else "#333333"
        ax.plot([p[par, 0], p[j, 0]], [p[par, 1], p[j, 1]], "-o", color=c, ms=2.5, lw=2)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlabel("X (cm): the character's left is +X")
    ax.grid(alpha=0.3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--archive", default=str(ARCHIVE))
    ap.add_argument("--picture", default="009/09_12.bvh", help="the file drawn")
    ap.add_argument("--frame", type=int, default=240, help="source frame drawn (120 fps)")
    ap.add_argument("--picture-only", action="store_true", help="only draw the picture (reads one file)")
    a = ap.parse_args(argv)
    if a.picture_only:
        with tarfile.open(a.archive) as tf:
            clip = read_bvh(a.picture, text=tf.extractfile(a.picture).read().decode("utf-8", "replace"))
        return _picture(a, *(clip, to_rig(clip, None)[1]))
    t0 = time.time()
    rows, maps, failed = [], {}, []
    with tarfile.open(a.archive) as tf:
        for m in tf.getmembers():
            if not (m.isfile() and m.name.endswith(".bvh")):
                continue
            clip = read_bvh(m.name, text=tf.extractfile(m).read().decode("utf-8", "replace"))
            try:
                out, rm = to_rig(clip, None)
            except Exception as e:  # noqa: BLE001 - reported
                failed.append((m.name, str(e)))
                continue
            key = json.dumps(rm.to_json()["joints"], sort_keys=True)
            maps.setdefault(key, []).append(m.name)
            rows.append((m.name, clip.num_frames, out.num_frames))
            if m.name.endswith(a.picture):
                pic = (clip, rm)
    secs = time.time() - t0
    result = {"archive": Path(a.archive).name, "files": len(rows), "failed": failed,
              "source_frames": int(sum(r[1] for r in rows)), "lafan1_frames_30fps": int(sum(r[2] for r in rows)),
              "distinct_maps": len(maps), "map": json.loads(next(iter(maps))) if maps else None,
              "seconds": round(secs, 1), "machine": "2-core x86_64, no GPU (shared with a training run)"}
    with atomic_open(ROOT / "docs" / "cmu-rigmap.json") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
    print(json.dumps({k: v for k, v in result.items() if k != "map"}, indent=2))
    return _picture(a, *pic)


def _picture(a, clip, rm) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fr = min(a.frame, clip.num_frames - 1)
    lf = rm.to_lafan1(clip.slice(fr, fr + 1))
    fig, axes = plt.subplots(1, 2, figsize=(9, 5.5), sharey=True)
    _draw(axes[0], clip, fr, f"CMU {a.picture} frame {fr}: Daz rig ({len(clip.skeleton)} joints)")
    _draw(axes[1], lf, 0, f"on LaFAN1 (22 joints), map found by structure ({rm.preset})")
    axes[0].set_ylabel("Y (cm), up")
    fig.suptitle("Front view (camera on +Z facing the character: its left, red, on the picture's right; right side blue)", fontsize=10)
    # seen from the front (camera on +Z), +X, the character's left, is on the picture's right
    fig.tight_layout()
    with atomic_path(ROOT / "docs" / "cmu-rigmap.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
