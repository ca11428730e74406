"""The ``usdinbetween`` command line.

    usdinbetween FILE [-o OUT] [--model ONNX] [--rig-map JSON] [--sigma S] [--seed N] [--variations K]
    usdinbetween transition CLIP_A CLIP_B --frames N [-o OUT]
    usdinbetween convert IN OUT [--rig lafan1|PRESET|JSON]
    usdinbetween convert-dataset SRC OUT [--rig lafan1] [--workers N]
    usdinbetween info FILE
    usdinbetween preview FILE -o out.png

Bad input exits with status 2 and one line naming the file and the problem.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from usdinbetween.interchange.errors import UsdInbetweenError

COMMANDS = ("fill", "transition", "convert", "convert-dataset", "info", "preview")


def _read(path, **kw):
    from usdinbetween.interchange import formats
    return formats.read_clip(path, **kw)


def _write(clip, path, **kw):
    from usdinbetween.interchange import formats
    formats.write_clip(clip, path, **kw)


def cmd_convert(a) -> int:
    from usdinbetween.interchange.convert import to_rig
    from usdinbetween.interchange.fileio import check_not_input
    check_not_input(a.output, a.input)
    clip = _read(a.input)
    out, rm = to_rig(clip, a.rig)
    _write(out, a.output)
    print(f"{a.input} -> {a.output}: {out.num_frames} frames on {out.skeleton.name}"
          + (f" (rig map {rm.preset}, scale {rm.scale:.3f})" if rm else ""))
    return 0


def cmd_convert_dataset(a) -> int:
    from usdinbetween.interchange.convert import convert_dataset
    t0 = time.time()
    s = convert_dataset(a.src, a.out, rig=a.rig, workers=a.workers, progress=None if not a.progress else True)
    print(s.text())
    print(f"wrote {a.out} in {time.time() - t0:.1f} s")
    return 0 if s.files else 2


def cmd_info(a) -> int:
    from usdinbetween.interchange.rigmap import RigMap
    from usdinbetween.interchange.skeleton import lafan1
    clip = _read(a.file)
    sk = clip.skeleton
    print(f"{a.file}: {clip.num_frames} frames at {clip.fps:g} fps, {len(sk)} joints ({sk.units}, {sk.up_axis} up)")
    for j, n in enumerate(sk.names):
        p = sk.parents[j]
        print(f"  {j:3d} {n:<28} parent {sk.names[p] if p >= 0 else '-'}")
    keys = [int(i) for i in clip.keys.nonzero()[0]]
    gaps = [(keys[i], keys[i + 1]) for i in range(len(keys) - 1) if keys[i + 1] - keys[i] > 1]
    print(f"keys: {len(keys)} authored frames; gaps to fill: {len(gaps)}"
          + (": " + ", ".join(f"{s + 1}-{e - 1}" for s, e in gaps[:20]) + (" ..." if len(gaps) > 20 else "") if gaps else ""))
    if sk.same_topology(lafan1()):
        print("rig: LaFAN1 (no mapping needed)")
    else:
        rm = RigMap.build(sk, a.rig_map, calibration_pose=clip.rotations[0], source_name=a.file)
        print(rm.describe())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="usdinbetween", description="Learned motion in-betweening for UsdSkel, glTF and BVH.")
    sub = p.add_subparsers(dest="command")
    c = sub.add_parser("convert", help="carry a clip onto LaFAN1 (or another rig) and write it")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--rig", default="lafan1", help="lafan1 (default), a preset name, or a JSON map")
    c.set_defaults(func=cmd_convert)
    d = sub.add_parser("convert-dataset", help="convert a folder tree of BVH files (or .tar.xz archives) onto LaFAN1")
    d.add_argument("src")
    d.add_argument("out")
    d.add_argument("--rig", default="lafan1")
    d.add_argument("--workers", type=int, default=None)
    d.add_argument("--progress", action="store_true", help="show the progress bar even when not on a terminal")
    d.set_defaults(func=cmd_convert_dataset)
    i = sub.add_parser("info", help="skeleton, detected rig map, keys and gaps")
    i.add_argument("file")
    i.add_argument("--rig-map", default=None)
    i.set_defaults(func=cmd_info)
    return p


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] not in COMMANDS and not argv[0].startswith("-"):
        argv = ["fill"] + argv
    parser = build_parser()
    a = parser.parse_args(argv)
    if not getattr(a, "func", None):
        parser.print_help()
        return 2
    try:
        return a.func(a)
    except UsdInbetweenError as e:
        print(f"usdinbetween: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("usdinbetween: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
