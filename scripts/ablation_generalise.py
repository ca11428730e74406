"""Ablation of the methods for unseen motion (issue 11) on one budget: each variant's
checkpoint is exported and benchmarked on the Bandai test split, ``cmu-test`` and the
in-place versions of both (horizontal root motion removed from every window); the JSON
and a markdown table of L2P / L2Q ratios to interpolation go to ``--out``.

    python scripts/ablation_generalise.py --bandai BANDAI_LAFAN1 --cmu CMU_LAFAN1 --cache CACHE \\
        --variant "full=RUN/checkpoint-400.pt" --variant "no delta=RUN2/checkpoint.pt" ... \\
        --out train/results/ablation-generalise.json

A variant whose exported ``.onnx`` and bench JSONs exist is not exported or benchmarked again.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from usdinbetween.interchange.fileio import atomic_open

LENGTHS = ("5", "15", "30", "45")


def test_sets(a):
    return [("bandai", a.bandai, "bandai", False), ("cmu-test", a.cmu, "cmu", False),
            ("bandai in place", a.bandai, "bandai", True), ("cmu-test in place", a.cmu, "cmu", True)]


def bench(py, model, data, split, in_place, out, cache, threads):
    if Path(out).exists():
        return json.loads(Path(out).read_text())
    cmd = [py, "-m", "usdinbetween.train", "bench", "--data", data, "--split", split, "--model", str(model),
           "--out", str(out), "--no-progress", "--threads", str(threads)] + (["--cache", cache] if cache else [])
    if in_place:
        cmd.append("--in-place")
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads(Path(out).read_text())


def ratios(r, key):
    return [r["model"][key][n] / r["interp"][key][n] for n in LENGTHS]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bandai", required=True)
    ap.add_argument("--cmu", required=True)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--variant", action="append", required=True, help="LABEL=CHECKPOINT (repeat)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="train/results/ablation-generalise.json")
    a = ap.parse_args()
    py = sys.executable
    results = {}
    for v in a.variant:
        label, _, ck = v.partition("=")
        ck = Path(ck)
        onnx = ck.with_suffix(".onnx")
        if not onnx.exists():
            subprocess.run([py, "-m", "usdinbetween.train", "export", str(ck), "-o", str(onnx)], check=True,
                           stdout=subprocess.DEVNULL)
        meta = json.loads(subprocess.run([py, "-c", "import torch,json,sys; c=torch.load(sys.argv[1],weights_only=False);"
                                          "print(json.dumps({'it':c['it'],'minutes':round(c['elapsed']/60,1),"
                                          "'config':{k:c['config'][k] for k in ('split','inplace_p','batch','bf16','lr')},"
                                          "'delta_interp':c['model_config'].get('delta_interp',False)}))", str(ck)],
                                         capture_output=True, text=True, check=True).stdout)
        results[label] = {"checkpoint": str(ck), **meta, "tests": {}}
        for name, data, split, ip in test_sets(a):
            out = ck.with_name(ck.stem + "-" + name.replace(" ", "-") + ".json")
            r = bench(py, onnx, data, split, ip, out, a.cache, a.threads)
            results[label]["tests"][name] = {"l2p_ratio": ratios(r, "l2p"), "l2q_ratio": ratios(r, "l2q"),
                                             "npss_ratio": ratios(r, "npss"), "model": r["model"], "interp": r["interp"]}
        with atomic_open(a.out) as f:
            json.dump(results, f, indent=2)
    lines = ["| variant | its | " + " | ".join(f"{n} L2P" for n, *_ in test_sets(a)) + " |",
             "|---|---|" + "---|" * len(test_sets(a))]
    for label, r in results.items():
        cells = [" / ".join(f"{x:.2f}" for x in r["tests"][n]["l2p_ratio"]) for n, *_ in test_sets(a)]
        lines.append(f"| {label} | {r['it']} | " + " | ".join(cells) + " |")
    lines += ["", "| variant | " + " | ".join(f"{n} L2Q" for n, *_ in test_sets(a)) + " |", "|---|" + "---|" * len(test_sets(a))]
    for label, r in results.items():
        cells = [" / ".join(f"{x:.2f}" for x in r["tests"][n]["l2q_ratio"]) for n, *_ in test_sets(a)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    print("\n".join(lines))
    Path(a.out).with_suffix(".md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
