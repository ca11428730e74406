"""``python -m fuzz [--minutes M | --cases N] [--seed S] [--json OUT] [--keep DIR]``: a fuzz
campaign against the command line; prints the counts per family and outcome class and
exits 1 when any case is bad (see fuzz.runner for the classes)."""
from __future__ import annotations

import argparse
import json
import sys
import time

from .runner import BAD, GOOD, campaign


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__)
    p.add_argument("--minutes", type=float, default=None, help="run for this long (round-robin over the families)")
    p.add_argument("--cases", type=int, default=None, help="cases per family (default 100 without --minutes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--families", default="bvh,gltf,usd,fbx")
    p.add_argument("--timeout", type=float, default=10.0, help="per-case limit, CPU seconds")
    p.add_argument("--wall-timeout", type=float, default=600.0, help="per-case watchdog, wall-clock seconds")
    p.add_argument("--json", default=None, help="write counts, stats and the bad cases here")
    p.add_argument("--keep", default=None, help="folder for the files of every bad case")
    a = p.parse_args(argv)
    n = a.cases if a.cases is not None else (None if a.minutes else 100)
    fams = tuple(f for f in a.families.split(",") if f)
    t0 = time.time()

    def progress(i, rec, counts):
        if rec["outcome"] in BAD:
            print(f"[{i}] {rec['family']} {rec['outcome']}: {rec['what']} {rec['argv']} {str(rec.get('detail'))[-300:]}",
                  flush=True)
        if i % 500 == 0:
            print(f"{i} cases, {time.time() - t0:.0f} s: " + json.dumps(counts), flush=True)

    counts, bad, stats = campaign(n, a.minutes, a.seed, fams, a.timeout, progress=progress, keep_failures=a.keep,
                                   wall_timeout=a.wall_timeout)
    cols = GOOD + BAD
    print("family " + " ".join(cols))
    for f in fams:
        print(f"{f} " + " ".join(str(counts[f][c]) for c in cols) + f"  (max {stats[f]['max_seconds']:.2f} s wall, {stats[f]['max_cpu_seconds']:.2f} s CPU, "
              f"{stats[f]['max_peak_mb']:.0f} MB peak, largest input {stats[f]['max_size']:,} bytes)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"seed": a.seed, "seconds": time.time() - t0, "counts": counts, "stats": stats,
                       "bad": [{k: v for k, v in r.items() if k != "files"} for r in bad]}, fh, indent=1)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
