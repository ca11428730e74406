"""Run fuzz cases against the command line, in process, in a worker process.

The parent makes the cases (:mod:`fuzz.mutators`) and watches the clock; the worker
(spawned once, restarted after a hang or a crash) imports the package once, caps its
address space, and for each case writes the files into a fresh folder, calls
``usdinbetween.runtime.cli.main(argv)`` with stdout and stderr captured at the file
descriptor level (USD's C++ prints included), measures the case's peak memory (VmHWM,
reset per case) and checks the outcome.

Outcome classes (the first that applies):

- ``traceback``: main raised (any exception other than the project's one-line exits);
- ``hang``: the case used more than the time limit of CPU (10 s), or ran past the wall-clock
  watchdog (600 s: the machine may be shared, so the limit is on CPU time; the worker is then
  killed);
- ``crash``: the worker died (a C++ abort, a segfault, the kernel's OOM killer);
- ``memory``: MemoryError under the address-space cap, or a peak above the memory limit;
- ``bad-exit``: an exit status other than 0 or 2;
- ``bad-message``: exit 2 without exactly one line, or a line that does not name the input;
- ``raw-output``: exit 0 with stderr lines that are not the CLI's own (e.g. raw USD warnings);
- ``modified-input``: an input file (or the shared file outside the case folder) changed;
- ``leftover``: a file left in the case folder other than the inputs and a successful output;
- ``unreadable-output``: exit 0 but the output cannot be read back;
- ``key-changed``: exit 0 from ``fill`` with an authored key frame changed in the output;
- ``ok`` (exit 0) and ``refused`` (exit 2, one clean line): the good outcomes.
"""
from __future__ import annotations

import hashlib
import multiprocessing as mp
import os
import random
import re
import shutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

BAD = ("traceback", "hang", "crash", "memory", "bad-exit", "bad-message", "raw-output", "modified-input",
       "leftover", "unreadable-output", "key-changed")
GOOD = ("ok", "refused")
FAMILY_OF = {"bvh": "bvh", "gltf": "gltf", "glb": "gltf", "vrma": "gltf", "usda": "usd", "usdc": "usd", "usdz": "usd",
             "usd": "usd", "fbx": "fbx"}
OUT_EXT = {"bvh": (".bvh", ".usda", ".glb"), "gltf": (".gltf", ".glb", ".usda", ".bvh"),
           "usd": (".usda", ".usdc", ".usd", ".gltf", ".bvh"), "fbx": (".glb", ".usda", ".bvh")}


# --------------------------------------------------------------------- worker side

def _hwm_kb() -> int:
    m = re.search(r"VmHWM:\s+(\d+)", Path("/proc/self/status").read_text())
    return int(m.group(1)) if m else 0


def _reset_hwm() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): _sha(p) for p in folder.rglob("*") if p.is_file() or p.is_symlink()}


class _Capture:
    """stdout and stderr redirected to files at the descriptor level."""

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self.files = [tempfile.TemporaryFile(), tempfile.TemporaryFile()]
        self.saved = [os.dup(1), os.dup(2)]
        os.dup2(self.files[0].fileno(), 1)
        os.dup2(self.files[1].fileno(), 2)
        return self

    def __exit__(self, *exc):
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self.saved[0], 1)
        os.dup2(self.saved[1], 2)
        for fd in self.saved:
            os.close(fd)
        out = []
        for f in self.files:
            f.seek(0)
            out.append(f.read().decode("utf-8", "replace"))
            f.close()
        self.stdout, self.stderr = out
        return False


def _pack(folder: Path, name: str, text: bytes, kind: str) -> bytes | None:
    """The usda text as a .usdc layer or a .usdz package (None when USD cannot parse it)."""
    from pxr import Sdf, Tf, UsdUtils
    from usdinbetween.interchange.diagnostics import usd_quiet
    tmp = Path(tempfile.mkdtemp(prefix="pack", dir=folder.parent))
    try:
        src = tmp / "layer.usda"
        src.write_bytes(text)
        with usd_quiet():
            try:
                layer = Sdf.Layer.FindOrOpen(str(src))
                if layer is None:
                    return None
                usdc = tmp / "layer.usdc"
                if not layer.Export(str(usdc)):
                    return None
                if kind == "usdc":
                    return usdc.read_bytes()
                z = tmp / "layer.usdz"
                if not UsdUtils.CreateNewUsdzPackage(str(usdc), str(z)):
                    return None
                return z.read_bytes()
            except Tf.ErrorException:
                return None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _keys_kept(inp: Path, out: Path, argv: list) -> str | None:
    """None when every authored key of the input is unchanged in the output, else why not
    ('unreadable-output: ...' or 'key-changed: ...')."""
    import warnings

    import numpy as np
    from usdinbetween.interchange import formats, quat
    from usdinbetween.interchange.diagnostics import usd_quiet
    from usdinbetween.runtime.cli import parse_keys
    with warnings.catch_warnings(), usd_quiet():
        warnings.simplefilter("ignore")
        try:
            a = formats.read_clip(inp)
        except Exception as e:  # noqa: BLE001
            return f"key-changed: the input read back failed ({type(e).__name__}: {str(e)[:100]})"
        try:
            b = formats.read_clip(out)
        except Exception as e:  # noqa: BLE001
            return f"unreadable-output: {type(e).__name__}: {str(e)[:160]}"
    if "--keys" in argv:
        a.keys = parse_keys(argv[argv.index("--keys") + 1], a.num_frames, str(inp))
    if b.num_frames != a.num_frames:
        return f"key-changed: {a.num_frames} frames in, {b.num_frames} out"
    common = [n for n in a.skeleton.names if n in b.skeleton.names]
    ia = [a.skeleton.names.index(n) for n in common]
    ib = [b.skeleton.names.index(n) for n in common]
    k = np.flatnonzero(a.keys)
    ra, rb = quat.normalize(a.rotations[k][:, ia]), quat.normalize(b.rotations[k][:, ib])
    ang = 2 * np.arccos(np.clip(np.abs((ra * rb).sum(-1)), 0, 1))
    pa, pb = a.positions[k][:, ia], b.positions[k][:, ib]
    dp = np.abs(pa - pb) - (1e-3 + 1e-5 * np.abs(pa))
    if ang.size and ang.max() > 2e-3:
        f, j = np.unravel_index(int(np.argmax(ang)), ang.shape)
        return f"key-changed: rotation of {common[j]} at key frame {k[f]} moved {np.degrees(ang.max()):.3f} deg"
    if dp.size and dp.max() > 0:
        f, j, _ = np.unravel_index(int(np.argmax(dp)), dp.shape)
        return f"key-changed: translation of {common[j]} at key frame {k[f]} moved"
    return None


def run_case(case: dict, outside: Path | None, mem_limit_mb: float, cpu_limit: float = 10.0, ready=None) -> dict:
    """Run one case in this process; returns the outcome record. ``ready()`` is called
    once the case's files are written (packing a mutated layer into .usdc / .usdz is the
    harness's work: the case's clock starts after it)."""
    from usdinbetween.runtime import cli
    folder = Path(case["dir"])
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    files = dict(case["files"])
    if case.get("pack"):
        main = case["main"]
        packed = _pack(folder, main, files[main], case["pack"])
        if packed is None:  # the text mutation broke USD's parser: run the binary seed mutated by bytes
            packed = case["fallback"]
        files[main] = packed
    for name, data in files.items():
        (folder / name).write_bytes(data)
    if ready is not None:
        ready()
    before = _snapshot(folder)
    outside_sha = _sha(outside) if outside and outside.is_file() else None
    argv = [a.replace("{dir}", str(folder)) for a in case["argv"]]
    out_path = Path(case["out"].replace("{dir}", str(folder))) if case.get("out") else None
    inp = folder / case["main"]
    size = sum(len(v) for v in files.values())
    rec = {"id": case["id"], "family": case["family"], "what": case["what"], "argv": case["argv"], "size": size}
    _reset_hwm()
    t0, c0 = time.perf_counter(), time.process_time()
    exc = None
    with _Capture() as cap:
        try:
            rc = cli.main(list(argv))
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
        except MemoryError:
            rc, exc = None, "MemoryError"
        except BaseException:  # noqa: BLE001 - the harness records every escape
            rc, exc = None, traceback.format_exc()
    rec["seconds"] = round(time.perf_counter() - t0, 3)
    rec["cpu_seconds"] = round(time.process_time() - c0, 3)
    rec["peak_mb"] = round(_hwm_kb() / 1024, 1)
    rec["rc"] = rc
    lines = [ln for ln in cap.stderr.splitlines() if ln.strip()]
    rec["stderr"] = cap.stderr[-2000:]
    after = _snapshot(folder)
    outcome, detail = None, ""
    if exc == "MemoryError":
        outcome = "memory"
    elif exc:
        outcome, detail = "traceback", exc[-3000:]
    elif rec["peak_mb"] > mem_limit_mb:
        outcome = "memory"
    elif rec["cpu_seconds"] > cpu_limit:
        outcome, detail = "hang", f"{rec['cpu_seconds']} s of CPU"
    elif rc not in (0, 2):
        outcome, detail = "bad-exit", f"rc {rc}"
    changed = [n for n, h in before.items() if after.get(n) != h]
    if outside_sha is not None and _sha(outside) != outside_sha:
        changed.append(str(outside))
    if outcome is None and changed:
        outcome, detail = "modified-input", ", ".join(changed)
    if outcome is None:
        allowed = set(before) | ({str(out_path.relative_to(folder))} if (rc == 0 and out_path) else set())
        extra = sorted(set(after) - allowed)
        if extra:
            outcome, detail = "leftover", ", ".join(extra)
    if outcome is None and rc == 2:
        if len(lines) != 1 or not lines[0].startswith("usdinbetween: error:") or inp.name not in lines[0]:
            outcome, detail = "bad-message", " | ".join(lines)[:600]
    if outcome is None and rc == 0:
        raw = [ln for ln in lines if not ln.startswith("usdinbetween:")]
        if raw:
            outcome, detail = "raw-output", " | ".join(raw)[:600]
    if outcome is None and rc == 0 and case["command"] == "fill" and out_path and out_path.exists():
        why = _keys_kept(inp, out_path, argv)
        if why:
            outcome, detail = why.split(":", 1)[0], why
    rec["outcome"] = outcome or ("ok" if rc == 0 else "refused")
    rec["detail"] = detail
    if rec["outcome"] in BAD:
        rec["files"] = {k: v.hex() for k, v in files.items() if len(v) < 300_000}
    shutil.rmtree(folder, ignore_errors=True)
    return rec


def worker_main(conn, mem_cap_mb: float, mem_limit_mb: float) -> None:
    import resource
    import warnings
    warnings.simplefilter("ignore")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import usdinbetween.interchange.bvh  # noqa: F401 - import once, before the cap and the clock
    import usdinbetween.interchange.gltf  # noqa: F401
    import usdinbetween.interchange.usd  # noqa: F401
    import usdinbetween.runtime.cli  # noqa: F401
    import usdinbetween.runtime.inbetween  # noqa: F401
    from pxr import Usd, UsdSkel  # noqa: F401
    vm = int(re.search(r"VmSize:\s+(\d+)", Path("/proc/self/status").read_text()).group(1)) * 1024
    cap = vm + int(mem_cap_mb * 2 ** 20)
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    conn.send({"ready": True, "vm_mb": vm / 2 ** 20})
    while True:
        msg = conn.recv()
        if msg is None:
            return
        if "seeds" in msg:
            from .seeds import make_seeds
            conn.send(make_seeds(msg["seeds"]))
            continue
        outside = Path(msg["outside"]) if msg.get("outside") else None
        conn.send(run_case(msg, outside, mem_limit_mb, msg.get("cpu_limit", 10.0),
                           ready=lambda: conn.send({"started": True})))


# --------------------------------------------------------------------- parent side

class Worker:
    def __init__(self, mem_cap_mb: float, mem_limit_mb: float):
        self.args = (mem_cap_mb, mem_limit_mb)
        self.proc = None
        self.start()

    def start(self):
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, args=(child,) + self.args, daemon=True)
        self.proc.start()
        child.close()
        if not self.conn.poll(120):
            raise RuntimeError("fuzz worker did not start")
        self.conn.recv()

    def call(self, msg, timeout: float):
        """(reply, None) or (None, 'hang' | 'crash')."""
        try:
            self.conn.send(msg)
            if "seeds" not in msg:  # the case's files are written first (no clock: harness work)
                if not self.conn.poll(600):
                    raise RuntimeError("the fuzz worker did not write a case's files in 600 s")
                self.conn.recv()
            if self.conn.poll(timeout):
                return self.conn.recv(), None
            why = "hang"
        except (EOFError, BrokenPipeError, ConnectionResetError):
            why = "crash"
        if why == "hang" and not self.proc.is_alive():
            why = "crash"
        self.restart()
        return None, why

    def restart(self):
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(10)
        self.start()

    def close(self):
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(10)
        if self.proc.is_alive():
            self.proc.kill()


def make_case(rng: random.Random, family: str, seeds: dict, seed_dir: Path, work: Path, index: int) -> dict:
    from .mutators import mutate
    seed = rng.choice(seeds[family])
    main = seed[0]
    files = {n: (seed_dir / n).read_bytes() for n in seed}
    ext = main.rsplit(".", 1)[-1].lower()
    text = None
    if ext in ("usdc", "usdz"):
        t = seed_dir / (main.rsplit(".", 1)[0] + ".usda")
        text = t.read_bytes() if t.is_file() else None
    target = main if (len(seed) == 1 or rng.random() < 0.8) else rng.choice(seed[1:])
    data, pack, what = mutate(rng, target, files[target], text if target == main else None)
    case = {"id": index, "family": family, "main": main, "what": f"{main}:{what}", "dir": str(work / f"case{index}"),
            "outside": str(work / "outside.usda")}
    if pack:
        from .mutators import byte_mutate
        case["fallback"] = byte_mutate(rng, files[target])[0]
    files[target] = data
    case["files"] = files
    case["pack"] = pack if target == main else None
    cmd = rng.choices(("fill", "info", "convert"), weights=(5, 3, 2))[0]
    inp = "{dir}/" + main
    r = rng.random()
    if r < 0.1:
        out = "{dir}/" + rng.choice(seed)  # an input, or a file the input reads: must be refused
    elif r < 0.13 and family == "usd":
        out = "{dir}/base.usda" if "base.usda" in seed else "{dir}/" + main
    else:
        out = "{dir}/out" + rng.choice(OUT_EXT[family])
    if cmd == "info":
        argv, out = ["info", inp], None
    elif cmd == "convert":
        argv = ["convert", inp, out]
    else:
        argv = [inp, "-o", out]
        if family in ("bvh", "fbx"):       # keyed on every frame: the keys are chosen
            argv += ["--keys", rng.choice(("8", "0,8,16,24", "0-3,12,24", "5", "30"))]
        if rng.random() < 0.2:
            argv += ["--seed", str(rng.choice((0, 1, 7)))]
    if rng.random() < 0.2:
        argv.insert(0, "--sandbox")
    case.update(argv=argv, out=out, command=cmd)
    return case


def campaign(n_per_family: int | None = None, minutes: float | None = None, seed: int = 0,
             families=("bvh", "gltf", "usd", "fbx"), case_timeout: float = 10.0, mem_cap_mb: float = 3072,
             mem_limit_mb: float = 2048, work: Path | None = None, progress=None, keep_failures: Path | None = None,
             wall_timeout: float = 600.0):
    """Run the campaign; returns (counts {family: {outcome: n}}, records of bad cases,
    stats {family: {"cases", "max_seconds", "max_peak_mb", "max_size"}})."""
    work = Path(work or tempfile.mkdtemp(prefix="usdinbetween-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    seed_dir = work / "seeds"
    w = Worker(mem_cap_mb, mem_limit_mb)
    counts = {f: {k: 0 for k in GOOD + BAD} for f in families}
    stats = {f: {"cases": 0, "max_seconds": 0.0, "max_cpu_seconds": 0.0, "max_peak_mb": 0.0, "max_size": 0}
             for f in families}
    bad = []
    extremes = {}
    try:
        seeds, why = w.call({"seeds": str(seed_dir)}, 300)
        if seeds is None:
            raise RuntimeError(f"making the seed files failed ({why})")
        shutil.copy(seed_dir / "walk.usda", work / "outside.usda")
        deadline = time.time() + 60 * minutes if minutes else None
        i = 0
        while True:
            fam = families[i % len(families)]
            if n_per_family is not None and min(stats[f]["cases"] for f in families) >= n_per_family:
                break
            if deadline is not None and time.time() > deadline:
                break
            rng = random.Random(f"{seed}:{i}")
            case = make_case(rng, fam, seeds, seed_dir, work, i)
            case["cpu_limit"] = case_timeout
            rec, fail = w.call(case, wall_timeout)
            if rec is None:
                rec = {"id": i, "family": fam, "what": case["what"], "argv": case["argv"], "outcome": fail,
                       "seconds": wall_timeout, "peak_mb": None, "detail": fail,
                       "files": {k: v.hex() for k, v in case["files"].items() if len(v) < 300_000}}
                shutil.rmtree(case["dir"], ignore_errors=True)
            counts[fam][rec["outcome"]] += 1
            st = stats[fam]
            st["cases"] += 1
            for key, val in (("max_seconds", rec.get("seconds") or 0.0), ("max_cpu_seconds", rec.get("cpu_seconds") or 0.0),
                             ("max_peak_mb", rec.get("peak_mb") or 0.0)):
                if val > st[key]:           # the case behind each maximum, to look at (and --keep its files)
                    st[key] = val
                    st[key.replace("max_", "case_of_max_")] = {"id": i, "what": case["what"], "argv": case["argv"]}
                    if keep_failures is not None and key != "max_seconds":
                        extremes[(fam, key)] = dict(rec, outcome=key.replace("max_", "largest-"),
                                                    files={k: v.hex() for k, v in case["files"].items()})
            st["max_size"] = max(st["max_size"], rec.get("size") or 0)
            if rec["outcome"] in BAD:
                bad.append(rec)
                if keep_failures is not None:
                    _keep(keep_failures, rec)
            if progress:
                progress(i, rec, counts)
            i += 1
    finally:
        w.close()
        shutil.rmtree(work, ignore_errors=True)
        for rec in extremes.values():
            _keep(keep_failures, rec)
    return counts, bad, stats


def _keep(folder: Path, rec: dict) -> None:
    import json
    d = Path(folder) / f"{rec['family']}-{rec['id']}-{rec['outcome']}"
    d.mkdir(parents=True, exist_ok=True)
    for name, hx in (rec.get("files") or {}).items():
        (d / name).write_bytes(bytes.fromhex(hx))
    meta = {k: v for k, v in rec.items() if k != "files"}
    (d / "case.json").write_text(json.dumps(meta, indent=1))
