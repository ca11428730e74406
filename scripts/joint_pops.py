"""Share of test windows (30-frame gaps, raw model) in which a generated joint moves faster than 1.5x (and 1.2x)
the fastest joint of the captured window: the catch-up pops of the rmi-bandai-cmu-vel card. Paths are this
machine's converted data (edit them for yours)."""
import sys, numpy as np

from usdinbetween.train import data, metrics, baselines, bench
n = 30; P = 10
for split, d in (('bandai', '/work/data/bandai-lafan1'), ('cmu', '/work/data/cmu-lafan1')):
    w = data.load_windows(d, split, 'test', cache_dir='/work/cache', progress=False)
    off = data.train_stats(d, split, cache_dir='/work/cache', progress=False)[2]
    rot, root = np.asarray(w.rot, float), np.asarray(w.root, float)
    _, gt = metrics.global_fk(rot[:, :P + n + 1], root[:, :P + n + 1], off, w.parents)
    gmax = np.linalg.norm(np.diff(gt, axis=1), axis=-1).max(axis=(1, 2))
    for name, path in (('interp', None), ('rmi-bandai-cmu', 'runtime/models/default.onnx'), ('rmi-bandai-cmu-vel', 'runtime/models/rmi-bandai-cmu-vel.onnx')):
        g = baselines.interpolation if path is None else bench.load_model_generator(path, 2)
        pr, pt = metrics._predict(g, rot[:, :P], root[:, :P], rot[:, P + n], root[:, P + n], n, 1024)
        seq_r = np.concatenate([rot[:, P - 1:P], pr, rot[:, P + n:P + n + 1]], 1)
        seq_t = np.concatenate([root[:, P - 1:P], pt, root[:, P + n:P + n + 1]], 1)
        _, gp = metrics.global_fk(seq_r, seq_t, off, w.parents)
        mmax = np.linalg.norm(np.diff(gp, axis=1), axis=-1).max(axis=(1, 2))
        r = mmax / gmax
        print(split, name, 'windows', len(r), 'share with a joint > 1.5x the capture max: %.3f; > 1.2x: %.3f; median ratio %.2f' % ((r > 1.5).mean(), (r > 1.2).mean(), np.median(r)), flush=True)
