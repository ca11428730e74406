"""The paper's Table 3 progression on one short budget each: reconstruction losses only,
+ time-to-arrival, + target noise, + adversarial critics. Each variant trains for
``--minutes`` of wall time from scratch, is exported and benchmarked on the same split;
the table (markdown) and JSON go to ``--out``:

    python scripts/ablation.py --data ~/.cache/usdinbetween/bandai-lafan1 --runs ~/runs/ablation \
        --minutes 20 --out train/results/ablation.json

Runs resume when interrupted (each run directory keeps its checkpoint).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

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
    ap.add_argument("--out", default="train/results/ablation.json")
    a = ap.parse_args()
    py = sys.executable
    cache = ["--cache", a.cache] if a.cache else []
    results = {}
    for name, flags in VARIANTS:
        run = Path(a.runs) / name.replace(" ", "_").replace("(", "").replace(")", "").replace("+", "plus-")
        subprocess.run([py, "-m", "usdinbetween.train", "train", "--data", a.data, "--split", a.split, "--run-dir", str(run),
                        "--minutes", str(a.minutes), "--hidden", str(a.hidden), "--past-min", "1", *cache, *flags], check=True)
        onnx = run / "model.onnx"
        subprocess.run([py, "-m", "usdinbetween.train", "export", str(run / "checkpoint.pt"), "-o", str(onnx)], check=True)
        res = run / "bench.json"
        subprocess.run([py, "-m", "usdinbetween.train", "bench", "--data", a.data, "--split", a.split, "--model", str(onnx),
                        "--out", str(res), "--no-progress", *cache], check=True)
        r = json.loads(res.read_text())
        results[name] = r["model"]
        results.setdefault("interp", r["interp"])
    Path(a.out).write_text(json.dumps(results, indent=2))
    lines = ["| variant | L2Q 5/15/30/45 | L2P 5/15/30/45 | NPSS 5/15/30/45 |", "|---|---|---|---|"]
    for name, r in results.items():
        cells = [" / ".join(f"{r[m][k]:.3f}" if m != "npss" else f"{r[m][k]:.4f}" for k in ("5", "15", "30", "45"))
                 for m in ("l2q", "l2p", "npss")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
