"""Mutation testing of the modules that carry the README's promises, with mutmut 3.

    pip install mutmut
    nice -n 19 python scripts/mutation.py                        # the default subset (see SUBSET)
    nice -n 19 python scripts/mutation.py --mutants 'usdinbetween.runtime.cli.*'   # a whole module
    python scripts/mutation.py --tests-from <git revision> ...   # the same mutants against older tests

mutmut needs an importable package under src/ (its mutants are named by module, and this
repository maps usdinbetween.* onto top-level folders), so the working tree is staged in a
temporary folder as src/usdinbetween/{interchange,runtime,train} with tests/ and samples/,
and ``../shared`` linked beside it; the repository is never mutated. The mutated modules are
interchange/rigmap, interchange/bvh, runtime/cli, runtime/inbetween, runtime/footik and
train/loop; mutmut runs only the tests that cover each mutated function, one mutant at a
time (``--max-children 1``). Prints mutmut's results and the score, and writes them as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = ["interchange/rigmap/*.py", "interchange/bvh.py", "runtime/cli.py", "runtime/inbetween.py",
           "runtime/footik.py", "train/loop.py"]
TESTS = ["tests/test_promises_keys.py", "tests/test_promises_rig.py", "tests/test_promises_io.py",
         "tests/test_rigmap.py", "tests/test_bvh.py", "tests/test_cli.py", "tests/test_inbetween.py",
         "tests/test_train.py", "tests/test_end_to_end.py", "tests/test_structure.py", "tests/test_planted.py"]
# A small default subset: the functions behind the named promises (keys, gaps, strides,
# variations, foot lock, reference frame, mirroring, checkpoints, BVH text).
SUBSET = ["usdinbetween.runtime.cli.x_parse_keys*", "usdinbetween.interchange.rigmap.carryback.x_onto_rig*",
          "usdinbetween.runtime.inbetween.x_gaps_of*", "usdinbetween.interchange.rigmap.reference.x_body_frame*",
          "usdinbetween.train.loop.x_mirror_batch*", "usdinbetween.train.loop.x_save_checkpoint*",
          "usdinbetween.runtime.footik.x_quat_matrices*"]


def stage(dst: Path, tests_from: str | None, selection=None) -> Path:
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    st = dst / "stage"
    pkg = st / "src" / "usdinbetween"
    for f in filter(None, files):
        src = ROOT / f
        if not src.is_file():
            continue
        top = f.split("/")[0]
        if top in ("interchange", "runtime", "train"):
            target = pkg / f
        elif top == "usdinbetween_pkg":
            target = pkg / f.split("/", 1)[1]
        elif top in ("tests", "samples"):
            target = st / f
        else:
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, target)
    if tests_from:   # the tests of another revision, against today's code
        shutil.rmtree(st / "tests")
        out = subprocess.run(["git", "archive", tests_from, "tests"], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(st)], input=out, check=True)
    if (ROOT.parent / "shared").exists():
        os.symlink(ROOT.parent / "shared", st / "shared")      # mutants/tests/../.. is the stage
    tests = [t for t in (selection or TESTS) if (st / t).exists()]
    only = ", ".join(f'"src/usdinbetween/{m}"' for m in MODULES)
    sel = ", ".join(f'"{t}"' for t in tests)
    (st / "pyproject.toml").write_text(f"""[tool.mutmut]
source_paths = ["src"]
only_mutate = [{only}]
also_copy = ["samples"]
pytest_add_cli_args = ["-q", "-p", "no:cacheprovider", "-x"]
pytest_add_cli_args_test_selection = [{sel}]

[tool.pytest.ini_options]
testpaths = ["tests"]
markers = ["slow: slow", "data: needs ../shared/data"]
""")
    return st


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mutants", nargs="*", default=SUBSET, help="mutant name patterns (default: SUBSET)")
    ap.add_argument("--tests-from", default=None, help="use the tests/ of this git revision")
    ap.add_argument("--tests", nargs="*", default=None, help="test files mutmut may run (default: TESTS)")
    ap.add_argument("--out", default="mutation.json")
    ap.add_argument("--keep", action="store_true")
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="usdinbetween-mutmut-"))
    try:
        st = stage(tmp, a.tests_from, a.tests)
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1")
        env.pop("PYTHONPATH", None)
        r = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", "1", *a.mutants], cwd=st, env=env)
        res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=st, env=env,
                             capture_output=True, text=True)
        rows = [l.strip().split(": ") for l in res.stdout.splitlines() if ": " in l]
        status = {}
        for name, s in rows:
            status.setdefault(s, []).append(name)
        total = sum(len(v) for k, v in status.items() if k != "not checked")
        killed = len(status.get("killed", [])) + len(status.get("timeout", []))
        survivors = {}
        for name in status.get("survived", []):
            d = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=st, env=env, capture_output=True, text=True)
            survivors[name] = d.stdout
        report = {"tests_from": a.tests_from or "working tree", "patterns": a.mutants,
                  "counts": {k: len(v) for k, v in status.items()},
                  "score": killed / total if total else None, "survived": survivors}
        Path(a.out).write_text(json.dumps(report, indent=2) + "\n")
        print(json.dumps(report["counts"]), f"score {report['score']}")
        for name, diff in survivors.items():
            print(diff)
        return r.returncode
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
