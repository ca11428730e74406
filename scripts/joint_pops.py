"""Share of test windows (30-frame gaps, raw model, 10 past frames) in which a generated joint moves faster than
1.5x (and 1.2x) the fastest joint of the captured window: the catch-up pops of the rmi-bandai-cmu-vel card.

    python scripts/joint_pops.py --bandai BANDAI_LAFAN1 --cmu CMU_LAFAN1 --cache CACHE --model rmi-bandai-cmu --model rmi-bandai-cmu-vel
"""
import argparse

import numpy as np

from usdinbetween.runtime.registry import resolve
from usdinbetween.train import baselines, bench, data, metrics

N, P = 30, metrics.N_PAST


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bandai", required=True)
    ap.add_argument("--cmu", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--model", action="append", required=True, help="shipped model name or .onnx path (repeat)")
    a = ap.parse_args()
    for split, d in (("bandai", a.bandai), ("cmu", a.cmu)):
        w = data.load_windows(d, split, "test", cache_dir=a.cache, progress=False)
        off = data.train_stats(d, split, cache_dir=a.cache, progress=False)[2]
        rot, root = np.asarray(w.rot, float), np.asarray(w.root, float)
        _, gt = metrics.global_fk(rot[:, :P + N + 1], root[:, :P + N + 1], off, w.parents)
        gmax = np.linalg.norm(np.diff(gt, axis=1), axis=-1).max(axis=(1, 2))
        gens = [("interp", baselines.interpolation)] + [(m, bench.load_model_generator(resolve(m), 2)) for m in a.model]
        for name, g in gens:
            pr, pt = metrics._predict(g, rot[:, :P], root[:, :P], rot[:, P + N], root[:, P + N], N, 1024)
            seq_r = np.concatenate([rot[:, P - 1:P], pr, rot[:, P + N:P + N + 1]], 1)
            seq_t = np.concatenate([root[:, P - 1:P], pt, root[:, P + N:P + N + 1]], 1)
            _, gp = metrics.global_fk(seq_r, seq_t, off, w.parents)
            r = np.linalg.norm(np.diff(gp, axis=1), axis=-1).max(axis=(1, 2)) / gmax
            print(f"{split} {name}: {len(r)} windows, a joint > 1.5x the capture's fastest in {(r > 1.5).mean():.1%}, "
                  f"> 1.2x in {(r > 1.2).mean():.1%}", flush=True)


if __name__ == "__main__":
    main()
