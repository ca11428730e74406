"""The PyTorch generator behind the benchmark's generator interface, for checking a
checkpoint during training without exporting it:

    python -m usdinbetween.train.torch_eval RUN/checkpoint.pt --data DIR --split bandai
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
import torch

from usdinbetween.interchange.features import foot_contacts
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.skeleton import lafan1

from .loop import hemisphere_rule


def torch_generator(gen, sigma: float = 0.0, seed: int = 0):
    """``generator(ctx_rot, ctx_root, target_rot, target_root, n) -> (rot, root)``;
    context contacts come from the context positions by the LaFAN1 rule."""
    sk = lafan1()
    g = torch.Generator().manual_seed(seed)

    def run(ctx_rot, ctx_root, target_rot, target_root, n):
        B, P = ctx_rot.shape[:2]
        _, gp = fk(ctx_rot, np.concatenate([ctx_root[:, :, None], np.broadcast_to(sk.offsets[1:], (B, P, 21, 3))], axis=2), sk.parents)
        con = foot_contacts(gp) if P > 1 else np.zeros((B, 1, 4), bool)
        F = P + n + 1
        rot = np.zeros((B, F, 22, 4), np.float32)
        root = np.zeros((B, F, 3), np.float32)
        c = np.zeros((B, F, 4), np.float32)
        rot[:, :P], root[:, :P], c[:, :P] = ctx_rot, ctx_root, con
        rot[:, P + n], root[:, P + n] = target_rot, target_root
        noise = sigma * torch.randn(B, 2 * gen.cfg.emb, generator=g) if sigma > 0 else None
        sign = np.where(rot[:, P - 1, :, :1] < 0, -1.0, 1.0).astype(np.float32)   # (B, J, 1)
        trot = hemisphere_rule(torch.from_numpy(rot), P, P + n)
        with torch.no_grad():
            q, _, r, _ = gen.rollout(trot, torch.from_numpy(root), torch.from_numpy(c), P, n, P + n, noise)
        return q.numpy().astype(np.float64) * sign[:, None], r.numpy().astype(np.float64)

    return run


def main(argv=None) -> int:
    from .data import load_windows, train_stats
    from .export import generator_from_checkpoint
    from .loop import load_checkpoint
    from .metrics import evaluate
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("checkpoint")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--past", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    gen = generator_from_checkpoint(load_checkpoint(a.checkpoint))
    w = load_windows(a.data, a.split, "test", cache_dir=a.cache, progress=False)
    stats = train_stats(a.data, a.split, cache_dir=a.cache, progress=False)
    res = evaluate(torch_generator(gen), w, stats, n_past=a.past)
    json.dump(res, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
