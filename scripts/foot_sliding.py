"""Foot sliding (cm of horizontal foot travel per predicted-contact frame) on benchmark
windows, before and after the runtime's contact IK: each test window becomes a LaFAN1 clip
with its 10 context frames and the key 30 frames later, filled with blend on.

    python scripts/foot_sliding.py --data BANDAI_LAFAN1 --split bandai [--windows 200] --out docs/foot-sliding.json
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime.inbetween import Inbetweener
from usdinbetween.train.data import load_windows


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--model", default=None)
    ap.add_argument("--windows", type=int, default=200)
    ap.add_argument("--out", default="docs/foot-sliding.json")
    a = ap.parse_args()
    w = load_windows(a.data, a.split, "test", cache_dir=a.cache, progress=False)
    ib = Inbetweener(a.model)
    sk = lafan1()
    idx = np.linspace(0, len(w) - 1, min(a.windows, len(w))).astype(int)
    before, after = [], []
    for i in idx:
        keys = np.zeros(41, bool)
        keys[:10] = True
        keys[40] = True
        clip = Clip.from_root(sk, w.rot[i, :41], w.root[i, :41], fps=30, keys=keys)
        _, rep = ib.fill(clip, foot_ik=True)
        g = rep.gaps[0]
        before.append(g.sliding_before_cm)
        after.append(g.sliding_after_cm)
    res = {"windows": len(idx), "transition": 30, "sliding_before_cm_per_contact_frame": float(np.nanmean(before)),
           "sliding_after_cm_per_contact_frame": float(np.nanmean(after))}
    with atomic_open(a.out) as f:
        json.dump(res, f, indent=2)
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
