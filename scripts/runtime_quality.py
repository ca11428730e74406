"""Arrival and contact quality of filled transitions, as a user gets them (the in-betweener
with its residual blend and foot lock): each test window becomes a LaFAN1 clip with its 10
context frames, a 30-frame gap and the key (plus the frame after it, so the key's
acceleration is defined), and is filled by ``Inbetweener.fill``.

- arrival: the mean joint acceleration (cm/frame^2, world positions) of the last two generated
  frames and the key frame, for the model, the interpolation baseline and the ground truth (the
  frame after the key is authored, so the blend also matches the key's velocity;
  ``--no-velocity-match``: as for a key whose next frame is not; ``--lone-key``: the frames after
  the key, up to the window's last frame, are generated too, as in a clip keyed every so often);
- foot sliding: horizontal foot travel per frame on the model's predicted contacts after the
  foot lock, against the ground truth's on its own contacts; and the travel of the model's
  (and interpolation's) feet on the frames where the ground truth's feet are planted.

    python scripts/runtime_quality.py --data BANDAI_LAFAN1 --split bandai [--in-place] [--windows 300] --out X.json
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.features import foot_contacts
from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.progress import Progress
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime.footik import foot_sliding
from usdinbetween.runtime.inbetween import Inbetweener
from usdinbetween.train import baselines
from usdinbetween.train.bench import in_place_windows
from usdinbetween.train.data import load_windows

N_PAST, N = 10, 30
KEY = N_PAST + N


def arrival_acceleration(gpos) -> float:
    """Mean |p[i+1] - 2 p[i] + p[i-1]| over joints at i = KEY-2, KEY-1, KEY (cm/frame^2)."""
    i = np.arange(KEY - 2, KEY + 1)
    acc = gpos[i + 1] - 2 * gpos[i] + gpos[i - 1]
    return float(np.linalg.norm(acc, axis=-1).mean())


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--model", default=None)
    ap.add_argument("--windows", type=int, default=300)
    ap.add_argument("--in-place", action="store_true")
    ap.add_argument("--no-velocity-match", action="store_true",
                    help="blend the arrival residual only, as for a key whose next frame is not authored")
    ap.add_argument("--lone-key", action="store_true",
                    help="the key stands alone: the frames after it up to the window's last frame (a second key) "
                         "are generated too, as in a clip keyed every so many frames")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    w = load_windows(a.data, a.split, "test", cache_dir=a.cache, progress=False)
    if a.in_place:
        w = in_place_windows(w)
    ib = Inbetweener(a.model, match_velocity=not a.no_velocity_match)
    sk = lafan1()
    idx = np.linspace(0, len(w) - 1, min(a.windows, len(w))).astype(int)
    acc = {"model": [], "interp": [], "ground_truth": []}
    slide_model, slide_gt, slide_model_gtc, slide_interp_gtc = [], [], [], []
    T = w.rot.shape[1] if a.lone_key else KEY + 2
    keys = np.zeros(T, bool)
    keys[:N_PAST] = True
    keys[KEY:] = True
    if a.lone_key:                 # the key, then a gap to the window's last frame, the next key
        keys[KEY + 1:T - 1] = False
    with Progress(len(idx), "fill") as bar:
        for i in idx:
            rot, root = w.rot[i, :T], w.root[i, :T]
            gt = Clip.from_root(sk, rot, root, fps=30, keys=keys)
            filled, rep = ib.fill(gt, foot_ik=True)
            ir, iroot = baselines.interpolation(rot[None, :N_PAST], root[None, :N_PAST], rot[None, KEY], root[None, KEY], N)
            interp = gt.copy(rotations=np.concatenate([rot[:N_PAST], ir[0], rot[KEY:]]))
            interp.positions[N_PAST:KEY, 0] = iroot[0]
            if a.lone_key:             # interpolation on to the next key as well
                m = T - 1 - KEY - 1
                ir2, iroot2 = baselines.interpolation(rot[None, KEY - N_PAST + 1:KEY + 1], root[None, KEY - N_PAST + 1:KEY + 1],
                                                      rot[None, T - 1], root[None, T - 1], m)
                interp.rotations[KEY + 1:T - 1] = ir2[0]
                interp.positions[KEY + 1:T - 1, 0] = iroot2[0]
            gp = {"model": clip_fk(filled)[1], "interp": clip_fk(interp)[1], "ground_truth": clip_fk(gt)[1]}
            for k, p in gp.items():
                acc[k].append(arrival_acceleration(p))
            g = rep.gaps[0]
            slide_model.append(g.sliding_after_cm)
            gap = np.zeros(T, bool)
            gap[N_PAST:KEY] = True
            gt_con = foot_contacts(gp["ground_truth"])
            slide_gt.append(foot_sliding(gp["ground_truth"], gt_con, frames=gap))
            slide_model_gtc.append(foot_sliding(gp["model"], gt_con, frames=gap))     # where the real foot was planted
            slide_interp_gtc.append(foot_sliding(gp["interp"], gt_con, frames=gap))
            bar.update(1)
    res = {"windows": len(idx), "split": a.split, "in_place": a.in_place, "transition": N,
           "velocity_match": not a.no_velocity_match, "lone_key": a.lone_key,
           "model": a.model or "default",
           "arrival_acceleration_cm_per_frame2": {k: float(np.mean(v)) for k, v in acc.items()},
           "arrival_ratio_to_ground_truth": {k: float(np.mean(v) / np.mean(acc["ground_truth"])) for k, v in acc.items()},
           "foot_sliding_cm_per_contact_frame": {"model_after_foot_lock": float(np.nanmean(slide_model)),
                                                  "ground_truth": float(np.mean(slide_gt))},
           "foot_sliding_on_ground_truth_contacts_cm": {"model_after_foot_lock": float(np.mean(slide_model_gtc)),
                                                        "interp": float(np.mean(slide_interp_gtc)),
                                                        "ground_truth": float(np.mean(slide_gt))}}
    with atomic_open(a.out) as f:
        json.dump(res, f, indent=2)
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
