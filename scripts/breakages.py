"""Break the code on purpose, one named breakage at a time, and report which tests catch it.

    python scripts/breakages.py                       # every breakage, table + JSON
    python scripts/breakages.py --only ue5_arms_swapped keys_stride_from_1
    python scripts/breakages.py --list
    python scripts/breakages.py --out breakages.json  # default: breakages.json in the temp folder

The working tree (tracked and untracked, not ignored files) is copied once into a temporary
folder; each breakage edits that copy, runs its relevant tests there, and is undone. The
repository itself is never touched. The copy is imported through a small package folder
(``usdinbetween`` -> the copy's usdinbetween_pkg, interchange, runtime, train) put first on
PYTHONPATH, ahead of an editable install; the script checks that the copy is what gets
imported. ``../shared`` is linked beside the copy so tests that need the data run too.

A breakage is caught when its tests fail; the report lists the failing tests. A breakage
whose text is no longer in the file (the code moved on) is reported as "stale", not as
caught. Run it with ``nice -n 19`` on a busy machine.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _json_edit(fn):
    def edit(text: str) -> str:
        d = json.loads(text)
        fn(d)
        return json.dumps(d, indent=2) + "\n"
    return edit


def _negate_bandai_component(d):
    d["calibration_pose"]["UpperArm_L"][1] = -d["calibration_pose"]["UpperArm_L"][1]


@dataclass
class Breakage:
    name: str
    what: str                      # the words
    file: str
    old: str = ""                  # exact text replaced (must occur exactly once) ...
    new: str = ""
    edit: object = None            # ... or a function text -> text
    tests: list = field(default_factory=list)   # pytest arguments (files, node ids, -k ...)


B = Breakage
BREAKAGES = [
    # Since rig matching by structure, a preset's names are hints and the sides are decided
    # in structure._sides: swapping the preset's arm names (the breakage) no longer
    # changes the map, so the side decision itself is broken here.
    B("arms_sides_swapped", "UE5 preset: left and right arm chains swapped (the arms' side decision)",
      "interchange/rigmap/structure.py", 'order["arms"] = arms if d > 0 else arms[::-1]',
      'order["arms"] = arms if d < 0 else arms[::-1]', tests=["tests/test_promises_rig.py"]),
    B("legs_sides_swapped", "legs' sides swapped (left = up x forward negated)", "interchange/rigmap/structure.py",
      'first_left, conf, how = s > 0, 1.0, "feet point forward"', 'first_left, conf, how = s < 0, 1.0, "feet point forward"',
      tests=["tests/test_promises_rig.py"]),
    B("reference_forward_negated", "rig reference frame: forward direction negated", "interchange/rigmap/reference.py",
      "    fwd = np.cross(left, up)\n", "    fwd = -np.cross(left, up)\n", tests=["tests/test_promises_rig.py"]),
    B("bandai_pose_component_negated", "Bandai preset: one component of a stored calibration pose negated",
      "interchange/rigmap/presets/bandai.json", edit=_json_edit(_negate_bandai_component),
      tests=["tests/test_promises_rig.py"]),
    B("gltf_key_times_unchecked", "glTF reader: the 'key times increasing' check removed", "interchange/gltf.py",
      "        if (np.diff(t) <= 0).any():\n", "        if False:\n",
      tests=["tests/test_promises_io.py", "-k", "gltf"]),
    B("torch_in_formats", "`import torch` added to interchange/formats.py", "interchange/formats.py",
      "from __future__ import annotations\n", "from __future__ import annotations\nimport torch  # noqa\n",
      tests=["tests/test_runtime_notorch.py"]),
    B("bvh_writer_in_place", "BVH writer without temp file + rename", "interchange/bvh.py",
      'with atomic_open(path, "w", newline="\\n") as f:', 'with open(path, "w", newline="\\n") as f:',
      tests=["tests/test_promises_io.py", "-k", "bvh"]),
    B("usd_writer_in_place", "USD writer without temp file + rename", "interchange/usd.py",
      "    with atomic_path(path) as tmp:\n", "    with __import__('contextlib').nullcontext(path) as tmp:\n",
      tests=["tests/test_promises_io.py", "-k", "usd"]),
    B("gltf_writer_in_place", "glTF writer without temp file + rename", "interchange/gltf.py",
      'with atomic_open(path, "wb") as f:', 'with open(path, "wb") as f:',
      tests=["tests/test_promises_io.py", "-k", "gltf or glb"]),
    B("keys_translations_plus_1cm", "authored keys: translations +1 cm", "interchange/rigmap/carryback.py",
      "    out.positions[k] = original.positions[k]\n", "    out.positions[k] = original.positions[k] + 1.0\n",
      tests=["tests/test_promises_keys.py", "-k", "bit_for_bit or bvh_fill or transition"]),
    B("keys_rotations_tilted", "authored keys: rotations tilted 0.46 deg", "interchange/rigmap/carryback.py",
      "    out.rotations[k] = original.rotations[k]\n",
      "    out.rotations[k] = quat.normalize(original.rotations[k] + np.array([0.0, 0.004, 0.0, 0.0]))\n",
      tests=["tests/test_promises_keys.py", "-k", "bit_for_bit or bvh_fill or transition"]),
    B("keys_not_copied_back", "authored keys: not copied back", "interchange/rigmap/carryback.py",
      "    out.rotations[k] = original.rotations[k]\n    out.positions[k] = original.positions[k]\n", "",
      tests=["tests/test_promises_keys.py", "-k", "bit_for_bit or bvh_fill or transition"]),
    B("one_frame_gaps_ignored", "one-frame gaps treated as no gap", "runtime/inbetween.py",
      "if b - a > 1]", "if b - a > 2]", tests=["tests/test_promises_keys.py", "-k", "bvh_fill"]),
    B("variations_same_seed", "--variations: the same seed for every variation", "runtime/cli.py",
      "(a.seed or 0) + k", "(a.seed or 0)", tests=["tests/test_promises_keys.py", "-k", "variations"]),
    B("keys_stride_from_1", "--keys stride starting at frame 1", "runtime/cli.py",
      "keys[::stride] = True", "keys[1::stride] = True", tests=["tests/test_promises_keys.py", "-k", "keys_option"]),
    B("preview_no_bones", "preview draws no bones", "runtime/preview.py",
      "for p, j in self.bones:", "for p, j in []:", tests=["tests/test_preview.py"]),
    B("foot_lock_discarded", "foot-lock result thrown away", "runtime/inbetween.py",
      "                w_rot[gen] = fixed.rotations[gen]\n", "                pass\n",
      tests=["tests/test_promises_keys.py", "-k", "foot"]),
    B("periodic_checkpoint_removed", "periodic checkpoint save removed", "train/loop.py",
      "if self.rank == 0 and (time.time() - last_ck > cfg.ckpt_minutes * 60 or self.it >= total or done):",
      "if False:", tests=["tests/test_train.py", "-k", "nan"]),
    B("nan_state_checkpointed", "NaN state written over the checkpoint", "train/loop.py",
      "                raise FloatingPointError(msg)\n",
      "                save_checkpoint(ck_path, self.state())\n                raise FloatingPointError(msg)\n",
      tests=["tests/test_train.py", "-k", "nan"]),
    B("no_ddp_wrapping", "no DistributedDataParallel wrapping under torchrun", "train/loop.py",
      "        if self.distributed:\n            from torch.nn.parallel import DistributedDataParallel as DDP\n",
      "        if False:\n            from torch.nn.parallel import DistributedDataParallel as DDP\n",
      tests=["tests/test_train.py", "-k", "torchrun"]),
    B("mirror_quats_unreflected", "mirroring leaves quaternions unreflected", "train/loop.py",
      "rot = rot[:, :, swap] * rot.new_tensor(MIRROR_QUAT_SIGN)", "rot = rot[:, :, swap]",
      tests=["tests/test_train.py", "-k", "mirror"]),
    B("position_loss_maximised", "position loss maximised", "train/loop.py",
      '+ cfg.w_pos * terms["pos"]', '- cfg.w_pos * terms["pos"]', tests=["tests/test_train.py", "-k", "go_down"]),
    B("checkpoint_in_place", "checkpoint written in place", "train/loop.py",
      '    with atomic_path(path, suffix=".tmp") as tmp:   # a failed save leaves no temporary file\n'
      "        torch.save(state, tmp)\n", "    torch.save(state, path)\n",
      tests=["tests/test_promises_io.py", "-k", "checkpoint"]),
    B("fbx_rotation_active_ignored", "FBX: pre / post rotations applied where RotationActive is not set",
      "interchange/fbx.py", '        active = bool(_num(props, "RotationActive", 0))\n', "        active = True\n",
      tests=["tests/test_fbx.py", "-k", "blenders"]),
    B("fbx_axis_system_ignored", "FBX: the file's axis system (Z up) not turned Y up", "interchange/fbx.py",
      "    return quat.from_matrix(m)\n", "    return quat.identity()\n", tests=["tests/test_fbx.py", "-k", "blenders"]),
    B("fbx_euler_order_reversed", "FBX: Euler angles composed in the reverse order", "interchange/fbx.py",
      "    rev = order[::-1]\n", "    rev = order\n", tests=["tests/test_fbx.py"]),
    B("bind_pose_ignored", "rig map: the bind pose not tried before the rest pose", "interchange/rigmap/rigmap.py",
      '    bind = [] if src.bind_rotations is None else [(src.bind_rotations, "bind pose")]\n', "    bind = []\n",
      tests=["tests/test_usd_engines.py", "tests/test_gltf.py", "-k", "bind"]),
]


def copy_tree(dst: Path) -> Path:
    """The working tree (tracked + untracked, not ignored) copied to ``dst/main``, the
    package folder ``dst/pkg`` and ``dst/shared`` -> the real shared folder."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    main = dst / "main"
    for f in filter(None, files):
        src = ROOT / f
        if src.is_file():
            (main / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, main / f)
    node = ROOT / "tests" / "node_modules"
    if node.is_dir():
        os.symlink(node, main / "tests" / "node_modules")
    shared = ROOT.parent / "shared"
    if shared.exists():
        os.symlink(shared, dst / "shared")
    pkg = dst / "pkg" / "usdinbetween"
    pkg.mkdir(parents=True)
    os.symlink(main / "usdinbetween_pkg" / "__init__.py", pkg / "__init__.py")
    for sub in ("interchange", "runtime", "train"):
        os.symlink(main / sub, pkg / sub)
    return main


def env_for(dst: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(dst / "pkg"), PYTHONDONTWRITEBYTECODE="1")
    blender = ROOT / ".blender-venv" / "bin" / "python"      # not copied: the copy's Blender tests use this one
    if "USDINBETWEEN_BLENDER_PYTHON" not in env and blender.exists():
        env["USDINBETWEEN_BLENDER_PYTHON"] = str(blender)
    return env


def check_import(dst: Path) -> None:
    r = subprocess.run([sys.executable, "-c", "import usdinbetween.interchange.formats as f, usdinbetween.train.loop as l;"
                        "print(f.__file__); print(l.__file__)"], env=env_for(dst), capture_output=True, text=True,
                       cwd=dst / "main")
    paths = r.stdout.split()
    if r.returncode != 0 or len(paths) != 2 or not all(p.startswith(str(dst)) for p in paths):
        raise SystemExit(f"the copy is not what gets imported: {r.stdout} {r.stderr}")


def run_tests(main: Path, env: dict, args: list, timeout: int) -> tuple[bool, list, float, str]:
    t0 = time.time()
    cmd = [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", *args]
    try:
        r = subprocess.run(cmd, cwd=main, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return True, ["(timed out)"], time.time() - t0, "timeout"
    out = r.stdout + r.stderr
    failed = sorted(set(re.findall(r"^(?:FAILED|ERROR) (\S+)", out, re.M)))
    tail = out.strip().splitlines()[-1] if out.strip() else ""
    return r.returncode != 0, failed, time.time() - t0, tail


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="*", default=None, help="names of breakages to run")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--out", default=None, help="JSON report path")
    ap.add_argument("--baseline", action="store_true", help="first run every breakage's tests on the unbroken copy")
    ap.add_argument("--timeout", type=int, default=600)
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    a = ap.parse_args(argv)
    todo = [b for b in BREAKAGES if a.only is None or b.name in a.only]
    if a.list:
        for b in todo:
            print(f"{b.name:<32} {b.file:<40} {b.what}")
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="usdinbetween-breakages-"))
    results = []
    try:
        main_dir = copy_tree(tmp)
        check_import(tmp)
        env = env_for(tmp)
        if a.baseline:
            args = sorted({t for b in todo for t in b.tests if t.startswith("tests/")})
            ok_fail, failed, dt, tail = run_tests(main_dir, env, args, a.timeout)
            print(f"baseline ({', '.join(args)}): {'FAILS ' + ', '.join(failed) if ok_fail else 'passes'} ({dt:.0f} s)")
            if ok_fail:
                print("the unbroken copy fails its tests; results below would mean nothing")
                return 1
        for b in todo:
            path = main_dir / b.file
            original = path.read_text()
            if b.edit is not None:
                broken = b.edit(original)
            elif original.count(b.old) == 1:
                broken = original.replace(b.old, b.new)
            else:
                broken = None
            if broken is None or broken == original:
                res = {"name": b.name, "what": b.what, "file": b.file, "status": "stale", "caught_by": [], "seconds": 0}
            else:
                path.write_text(broken)
                try:
                    caught, failed, dt, tail = run_tests(main_dir, env, b.tests, a.timeout)
                finally:
                    path.write_text(original)
                res = {"name": b.name, "what": b.what, "file": b.file, "status": "caught" if caught else "MISSED",
                       "caught_by": failed, "tests": b.tests, "seconds": round(dt, 1), "summary": tail}
            results.append(res)
            print(f"{res['status']:<7} {b.name:<32} {', '.join(res['caught_by'])[:150]}", flush=True)
        out = Path(a.out) if a.out else tmp / "breakages.json"
        report = {"caught": sum(r["status"] == "caught" for r in results), "missed": sum(r["status"] == "MISSED" for r in results),
                  "stale": sum(r["status"] == "stale" for r in results), "breakages": results}
        tmp_out = out.with_name(f".{out.name}.tmp")
        tmp_out.write_text(json.dumps(report, indent=2) + "\n")
        os.replace(tmp_out, out)
        print()
        print("| breakage | file | caught? | caught by |")
        print("|---|---|---|---|")
        for r in results:
            names = ", ".join(t.split("::")[-1] for t in r["caught_by"][:3]) + (" ..." if len(r["caught_by"]) > 3 else "")
            print(f"| {r['what']} | {r['file']} | {r['status']} | {names} |")
        print(f"\n{report['caught']} caught, {report['missed']} missed, {report['stale']} stale; JSON: {out}")
        return 0 if report["missed"] == 0 and report["stale"] == 0 else 1
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
