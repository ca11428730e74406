"""Training throughput, old and new trainer settings, measured in one run on the same
windows (alternating blocks, so drift in machine speed hits every setting): the paper's
batch 32 in float32 (the previous trainer), the same with bfloat16 autocast, and batch 64
with bfloat16, each at the longest curriculum transition, with delta-interpolation and
in-place augmentation on for the new settings.

    python scripts/train_throughput.py --data DIR --split bandai+cmu [--threads 2] --out train/results/throughput.json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.train.data import load_windows
from usdinbetween.train.loop import TrainConfig, Trainer
from usdinbetween.train.model import ModelConfig

SETTINGS = [("old: batch 32, float32", dict(batch=32, bf16=False), dict(delta_interp=False), 0.0),
            ("batch 32, bf16 autocast", dict(batch=32, bf16=True), dict(delta_interp=True), 0.25),
            ("new: batch 64, bf16 autocast", dict(batch=64, bf16=True), dict(delta_interp=True), 0.25)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai+cmu")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--blocks", type=int, default=4)
    ap.add_argument("--out", default="train/results/throughput.json")
    a = ap.parse_args()
    w = load_windows(a.data, split=a.split, part="train", cache_dir=a.cache, progress=False)
    trainers = {}
    for name, tcfg, mcfg, ip in SETTINGS:
        cfg = TrainConfig(data=a.data, run="/nonexistent", threads=a.threads, trans_max=39, inplace_p=ip, **tcfg)
        cfg.model = ModelConfig(hidden=768, **mcfg).to_dict()
        tr = Trainer(cfg)
        tr.load_data(w)
        tr.build()
        tr.calibrate_scales()
        tr.it = 10 ** 9                       # the curriculum at its longest transitions
        tr.train_step()
        trainers[name] = tr
    times = {k: [] for k in trainers}
    for _ in range(a.blocks):
        for name, tr in trainers.items():
            t = time.perf_counter()
            for _ in range(3):
                tr.train_step()
            times[name].append((time.perf_counter() - t) / 3)
    old = np.median(times[SETTINGS[0][0]])
    res = {"machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}", "threads": a.threads,
           "windows": len(w), "lstm": 768, "transitions": "5-39 frames (uniform), 10 past frames", "settings": {}}
    for name, tr in trainers.items():
        s = float(np.median(times[name]))
        res["settings"][name] = {"seconds_per_iteration": s, "iterations_per_hour": 3600 / s,
                                 "windows_per_hour": 3600 * tr.cfg.batch / s, "batch": tr.cfg.batch,
                                 "iterations_per_hour_ratio_to_old": old / s,
                                 "windows_per_hour_ratio_to_old": old / s * tr.cfg.batch / 32}
        print(f"{name}: {s:.3f} s/it, {3600 / s:.0f} it/h ({old / s:.2f}x), {3600 * tr.cfg.batch / s:.0f} windows/h "
              f"({old / s * tr.cfg.batch / 32:.2f}x)")
    with atomic_open(a.out) as f:
        json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
