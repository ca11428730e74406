"""The velocity base step alone (an untrained ``--delta-base velocity`` generator, whose
output layer is zero, so each frame is exactly ``model.velocity_step``), benchmarked like a
model: L2P / L2Q / NPSS ratios to interpolation on the Bandai test split, ``cmu-test``, their
in-place versions and the ``cmu-train`` windows the decay was chosen on (lengths 5 / 15 / 30
there: training windows are 50 frames).

    python scripts/velocity_base.py --bandai BANDAI_LAFAN1 --cmu CMU_LAFAN1 --cache CACHE \\
        [--decay 0.75] --out train/results/velocity-base.json
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from usdinbetween.interchange.fileio import atomic_open
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.train import baselines, data, metrics
from usdinbetween.train.bench import in_place_windows
from usdinbetween.train.model import Generator, ModelConfig


def base_generator(decay: float):
    sk = lafan1()
    gen = Generator(ModelConfig(hidden=8, enc_hidden=8, emb=8, dec_hidden=(8,), delta_interp=True,
                                delta_base="velocity", base_decay=decay), sk.offsets, sk.parents).eval()

    def generate(ctx_rot, ctx_root, target_rot, target_root, n):
        B, P = ctx_rot.shape[:2]
        rot = np.concatenate([ctx_rot] + [target_rot[:, None]] * (n + 1), 1)
        root = np.concatenate([ctx_root] + [target_root[:, None]] * (n + 1), 1)
        f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)
        with torch.no_grad():
            q, _, r, _ = gen.rollout(f(rot), f(root), torch.zeros(B, P + n + 1, 4), P, n, P + n)
        return q.numpy(), r.numpy()
    return generate


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bandai", required=True)
    ap.add_argument("--cmu", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--decay", type=float, default=0.75)
    ap.add_argument("--out", default="train/results/velocity-base.json")
    a = ap.parse_args()
    gen = base_generator(a.decay)
    sets = [("bandai", a.bandai, "bandai", "test", False), ("cmu-test", a.cmu, "cmu", "test", False),
            ("bandai in place", a.bandai, "bandai", "test", True), ("cmu-test in place", a.cmu, "cmu", "test", True),
            ("cmu-train", a.cmu, "cmu", "train", False)]
    out = {"decay": a.decay, "sets": {}}
    for name, d, split, part, ip in sets:
        w = data.load_windows(d, split, part, cache_dir=a.cache, progress=False)
        if ip:
            w = in_place_windows(w)
        stats = data.train_stats(d, split, cache_dir=a.cache, progress=False)
        lengths = metrics.LENGTHS if part == "test" else (5, 15, 30)
        ref = metrics.evaluate(baselines.interpolation, w, stats, lengths=lengths)
        res = metrics.evaluate(gen, w, stats, lengths=lengths)
        row = {k: [res[k][str(n)] / ref[k][str(n)] for n in lengths] for k in ("l2p", "l2q", "npss")}
        out["sets"][name] = {"windows": len(w), "lengths": list(lengths), "ratio": row, "base": res, "interp": ref}
        print(f"{name} ({len(w)} windows): " + " | ".join(
            f"{k.upper()} " + " / ".join(f"{x:.2f}" for x in row[k]) for k in row), flush=True)
    with atomic_open(a.out, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")


if __name__ == "__main__":
    main()
