"""Speed of ``usdinbetween FILE`` end to end (start-up included), on the shipped sample and
on a long stage: 1,200 frames with 40 gaps (the sample's UE5-style character walking the
held-out Bandai walk over and over, keys one second apart). Writes JSON:

    python scripts/bench_stage.py --out docs/perf-stage.json [--model M.onnx]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from usdinbetween.interchange import formats, quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.interchange.rigmap import RigMap

ROOT = Path(__file__).resolve().parents[1]


def long_walk(walk: Clip, frames: int) -> Clip:
    """Copies of a walk laid end to end, each continuing where the last one ended."""
    rots, pos = [], []
    offset = np.zeros(3)
    while sum(len(r) for r in rots) < frames:
        p = walk.positions.copy()
        p[:, 0, [0, 2]] += offset[[0, 2]] - p[0, 0, [0, 2]]
        rots.append(walk.rotations)
        pos.append(p)
        offset = p[-1, 0] + (p[-1, 0] - p[-2, 0])
    rot = quat.unroll(np.concatenate(rots)[:frames])
    return Clip(walk.skeleton, rot, np.concatenate(pos)[:frames], fps=walk.fps)


def timed(cmd) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout}{r.stderr}")
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/perf-stage.json")
    ap.add_argument("--model", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    exe = [sys.executable, "-m", "usdinbetween.runtime.cli"]
    extra = ["--model", a.model] if a.model else []
    res = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores", "model": a.model or "default"}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        shutil.copy(ROOT / "samples" / "stage.usda", tmp / "stage.usda")
        res["sample_stage_s"] = min(timed(exe + [str(tmp / "stage.usda")] + extra) for _ in range(a.repeats))
        sample = formats.read_clip(tmp / "stage.usda")
        rm = RigMap.build(sample.skeleton, None, calibration_pose=sample.rotations[0])
        clip = rm.from_lafan1(long_walk(read_bvh(ROOT / "samples" / "walk_lafan1.bvh"), 1201), like=sample)
        keys = np.zeros(clip.num_frames, bool)
        keys[::30] = True
        clip.keys = keys
        long = tmp / "long.usdc"
        formats.write_clip(clip, long)
        gaps = int(np.sum(np.diff(np.flatnonzero(keys)) > 1))
        res["long_stage"] = {"frames": clip.num_frames, "gaps": gaps,
                             "seconds": min(timed(exe + [str(long)] + extra) for _ in range(a.repeats))}
        res["startup_info_s"] = min(timed(exe + ["info", str(tmp / "stage.usda")]) for _ in range(a.repeats))
    with atomic_open(a.out) as f:
        json.dump(res, f, indent=2)
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
