"""The paper's Table 3 progression on one short budget each: reconstruction losses only,
+ time-to-arrival, + target noise, + adversarial critics. Each variant trains for
``--minutes`` of wall time from scratch, is exported and benchmarked on the same split;
the table (markdown) and JSON go to ``--out``:

    python scripts/ablation.py --data ~/.cache/usdinbetween/bandai-lafan1 --runs ~/runs/ablation \
        --minutes 20 --out train/results/ablation.json

Runs resume when interrupted (each run directory keeps its checkpoint); a variant whose
run directory already holds ``bench.json`` is not trained again. ``--only`` picks variants
(by number, 1-4) so that two processes with ``--threads 1`` can share a 2-core machine;
the table is built from every variant benchmarked so far:

    python scripts/ablation.py ... --threads 1 --only 1,2 &
    python scripts/ablation.py ... --threads 1 --only 3,4; wait
    python scripts/ablation.py ...        # nothing left to train: writes the whole table
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from usdinbetween.interchange.fileio import atomic_open

VARIANTS = [
    ("rec", ["--adversarial", "false", "--no-tta", "--no-noise"]),
    ("+tta", ["--adversarial", "false", "--no-noise"]),
    ("+noise", ["--adversarial", "false"]),
    ("+adv (complete)", []),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="bandai")
    ap.add_argument("--runs", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--hidden", type=int, default=768)
    ap.add_argument("--threads", type=int, default=2, help="torch / onnxruntime threads per process")
    ap.add_argument("--only", default="", help="comma-separated variant numbers (1-4); default all")
    ap.add_argument("--out", default="train/results/ablation.json")
    a = ap.parse_args()
    only = {int(x) for x in a.only.split(",") if x.strip()} or set(range(1, len(VARIANTS) + 1))
    py = sys.executable
    cache = ["--cache", a.cache] if a.cache else []
    results = {}
    for i, (name, flags) in enumerate(VARIANTS, 1):
        run = Path(a.runs) / name.replace(" ", "_").replace("(", "").replace(")", "").replace("+", "plus-")
        res = run / "bench.json"
        if i in only and not res.exists():
            subprocess.run([py, "-m", "usdinbetween.train", "train", "--data", a.data, "--split", a.split,
                            "--run-dir", str(run), "--minutes", str(a.minutes), "--hidden", str(a.hidden),
                            "--past-min", "1", "--threads", str(a.threads), *cache, *flags], check=True)
            onnx = run / "model.onnx"
            subprocess.run([py, "-m", "usdinbetween.train", "export", str(run / "checkpoint.pt"), "-o", str(onnx)],
                           check=True)
            subprocess.run([py, "-m", "usdinbetween.train", "bench", "--data", a.data, "--split", a.split,
                            "--model", str(onnx), "--out", str(res), "--no-progress", "--threads", str(a.threads),
                            *cache], check=True)
        if not res.exists():
            continue
        r = json.loads(res.read_text())
        ck = json.loads((run / "config.json").read_text()) if (run / "config.json").exists() else {}
        results[name] = {**r["model"], "minutes": a.minutes, "threads": ck.get("threads", a.threads)}
        results.setdefault("interp", r["interp"])
    with atomic_open(a.out) as f:
        json.dump(results, f, indent=2)
    lines = ["| variant | L2Q 5/15/30/45 | L2P 5/15/30/45 | NPSS 5/15/30/45 |", "|---|---|---|---|"]
    for name, r in results.items():
        cells = [" / ".join(f"{r[m][k]:.3f}" if m != "npss" else f"{r[m][k]:.4f}" for k in ("5", "15", "30", "45"))
                 for m in ("l2q", "l2p", "npss")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
