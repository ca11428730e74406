"""The ``usdinbetween`` command line.

    usdinbetween FILE [-o OUT] [--model ONNX] [--rig-map JSON] [--sigma S] [--seed N] [--variations K]
    usdinbetween transition CLIP_A[:ANIM] CLIP_B[:ANIM] --frames N [-o OUT]
    usdinbetween convert IN OUT [--rig lafan1|PRESET|JSON]
    usdinbetween convert-dataset SRC OUT [--rig lafan1] [--workers N]
    usdinbetween info FILE [--animation NAME]
    usdinbetween preview FILE -o out.png [--animation NAME]

Every command reading a clip takes ``--animation NAME`` (``transition``: ``FILE:NAME``);
clips at any frame rate are filled at the model's 30 fps and written at their own rate.

Bad input exits with status 2 and one line naming the file and the problem.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from usdinbetween.interchange.errors import UsdInbetweenError

COMMANDS = ("fill", "transition", "convert", "convert-dataset", "info", "preview", "rigmap", "models")


def _read(path, **kw):
    from usdinbetween.interchange import formats
    return formats.read_clip(path, **kw)


def _write(clip, path, **kw):
    from usdinbetween.interchange import formats
    formats.write_clip(clip, path, **kw)


def parse_keys(spec: str, n_frames: int, where: str):
    """``--keys``: a stride (``30``: every 30th frame and the last) or a list of frames and
    ranges (``0-9,40,70``)."""
    import re
    import numpy as np
    from usdinbetween.interchange.errors import InputError
    keys = np.zeros(n_frames, dtype=bool)
    spec = re.sub(r"\s+", "", spec)                          # "0, 40" as "0,40"
    if not spec:
        raise InputError(f"{where}: --keys is empty; give a stride (30) or frames (0-9,40,70)")
    if not re.fullmatch(r"[0-9]+(-[0-9]+)?(,[0-9]+(-[0-9]+)?)*", spec, re.ASCII):
        # '+30' was one key at 30 and '1-' one key at 1: the rest of the capture silently held (QA)
        raise InputError(f"{where}: --keys {spec!r} is neither a stride nor a list like 0-9,40,70 "
                         "(digits, commas and ranges a-b only)")
    if spec.isdigit():
        stride = int(spec)
        if stride < 1:
            raise InputError(f"{where}: --keys {spec}: a stride is at least 1 (a lone number is a stride: --keys 30 "
                             f"keys every 30th frame; keys at frames are a list: --keys 0,40)")
        keys[::stride] = True
        keys[-1] = True
        return keys
    last = -1
    for part in spec.split(","):
        a, _, b = part.partition("-")
        lo, hi = int(a), int(b) if b else int(a)
        if lo > hi:
            raise InputError(f"{where}: --keys range {part!r} is out of order")
        if hi >= n_frames:
            raise InputError(f"{where}: --keys frame {part!r} is outside the clip's {n_frames} frames")
        if lo <= last:
            raise InputError(f"{where}: --keys {part!r} repeats or comes before frame {last}; "
                             f"list key frames once, in increasing order")
        keys[lo:hi + 1] = True
        last = hi
    return keys


def _file_safe(name: str) -> str:
    """A take or animation name as part of a file name on any system ('Armature|Walk' ->
    'Armature_Walk': Windows refuses | : * ? " < > in names)."""
    import re
    return re.sub(r'[<>:"/\\|?*\x00-\x1f]+', "_", str(name)).strip(" .") or "clip"


def _default_out(path, suffix=".inbetween"):
    """``<stem>.inbetween.<ext>`` beside the input; a .usdz package (read-only here) gets a
    .usda layer that sublayers it, an FBX file (read only) a .glb."""
    p = Path(path)
    ext = {".usdz": ".usda", ".fbx": ".glb"}.get(p.suffix.lower(), p.suffix)
    return p.with_name(p.stem + suffix + ext)


def _to_lafan(clip, rig_map, where):
    from usdinbetween.interchange.rigmap import RigMap
    from usdinbetween.interchange.skeleton import lafan1_clip_mismatch
    if lafan1_clip_mismatch(clip) is None:
        return clip, None
    first_key = int(clip.keys.nonzero()[0][0]) if clip.keys.any() else 0
    rm = RigMap.build(clip.skeleton, rig_map, calibration_pose=clip.rotations[first_key], source_name=where)
    return rm.to_lafan1(clip), rm


def _read_input(a):
    opts = {}
    if getattr(a, "skeleton", None):
        opts["skeleton_path"] = a.skeleton
    if getattr(a, "animation", None):
        opts["animation"] = a.animation
    return _read(a.file, **opts)


def _read_spec(spec, animation=None, **opts):
    """Read ``FILE`` or ``FILE:ANIMATION``; ``animation`` applies when the spec names none.
    Returns (path, clip)."""
    from usdinbetween.interchange.formats import split_animation
    path, name = split_animation(spec)
    name = name if name is not None else animation
    if name is not None:
        opts["animation"] = name
    return path, _read(path, **opts)


def every_frame_hint(path) -> str:
    """What to do with a clip keyed on every frame: most exporters bake (sample) animation."""
    ext = Path(str(path)).suffix.lower()
    if ext == ".bvh":
        return "a BVH has a pose on every frame: choose the keys with --keys FRAMES or --keys STRIDE"
    if ext == ".fbx":
        return ("the exporter baked the animation on every frame, as Blender's FBX export always does and Maya's, "
                "MotionBuilder's and Unreal's with 'Bake Animation': export the keys only, or choose them here with "
                "--keys FRAMES (0-9,40,70) or --keys STRIDE")
    return ("the exporter sampled the animation on every frame, as Blender's USD export always does and its glTF "
            "export unless 'Always Sample Animations' is off: export the keys only, or choose them here with "
            "--keys FRAMES (0-9,40,70) or --keys STRIDE")


def cmd_fill(a) -> int:
    from usdinbetween.interchange.fileio import check_not_input
    from usdinbetween.runtime.inbetween import Inbetweener, gaps_of
    t0 = time.time()
    out_path = Path(a.output) if a.output else _default_out(a.file)
    check_not_input(out_path, a.file)
    from usdinbetween.interchange.formats import check_variations
    check_variations(out_path, a.variations or 1)   # before the work (it was a traceback after it; found by QA)
    clip = _read_input(a)
    if a.keys is not None:
        keys = parse_keys(a.keys, clip.num_frames, a.file)
        if not clip.keys.all() and (keys != clip.keys).any():
            # the file's own keys: other ones would drop or move what the animator authored (found by QA)
            from usdinbetween.interchange.errors import InputError
            raise InputError(f"{a.file}: has keys of its own ({int(clip.keys.sum())} of {clip.num_frames} frames), "
                             f"not those of --keys {a.keys}; --keys chooses keys only in a clip keyed on every frame "
                             "(BVH, a baked glTF or USD): leave it out to fill between the file's keys")
        clip.keys = keys
    if clip.meta.get("animation_in_instance") and out_path.suffix.lower() in (".usd", ".usda", ".usdc"):
        from usdinbetween.interchange.errors import InputError   # refused before the work, not after it (QA)
        raise InputError(f"{a.file}: the animation {clip.meta.get('animation_path')} is inside an instanceable prim, "
                         "where no layer may author: make the prim not instanceable, or bind an animation outside "
                         "the instance (or write another format with -o)")
    gaps = gaps_of(clip.keys)
    if not gaps and clip.keys.all():
        print(f"{a.file}: every frame is a key; nothing to fill ({every_frame_hint(a.file)})")
        return 0
    # keys with no frame between them still leave the frames outside them: held, and said so
    lafan, rm = _to_lafan(clip, a.rig_map, a.file)
    ib = Inbetweener(a.model)
    variations = max(int(a.variations or 1), 1)
    results = []
    from usdinbetween.interchange.progress import Progress
    from usdinbetween.interchange.rigmap import onto_rig
    with Progress(len(gaps) * variations, "fill") as bar:
        for k in range(variations):
            seed = None if a.seed is None and variations == 1 else (a.seed or 0) + k
            sigma = a.sigma if (a.sigma or variations == 1) else 0.5
            filled, report = ib.fill(lafan, sigma=sigma, seed=seed, blend=not a.no_blend, foot_ik=not a.no_foot_ik,
                                     progress=bar)
            results.append((onto_rig(filled, rm, clip), report))
    from usdinbetween.interchange.formats import family
    # the input as the output's template where both are one family (USD, glTF): else a standalone file
    template = a.file if family(a.file) in ("usd", "gltf") and family(a.file) == family(out_path) else None
    # another format: a new file whose animation keeps the source animation's name
    kw = {"template": template, "replace": True} if template else (
        {"animation_name": clip.name or Path(a.file).stem} if out_path.suffix.lower() != ".bvh" else {})
    if variations > 1:
        kw["variations"] = [c for c, _ in results]
    _write(results[0][0], out_path, **kw)
    rep = results[0][1]
    generated = sum(g.frames for g in rep.gaps)
    print(f"{a.file} -> {out_path}")
    print(f"  rig: {rm.preset if rm else 'LaFAN1'}; model: {Path(str(rep.model)).name}; sigma {rep.sigma:g}"
          + (f"; {variations} variations" if variations > 1 else ""))
    print(f"  {'gap':>11} {'frames':>6} {'context':>7} {'junction cm':>11} {'(unblended)':>11} {'typical cm/frame':>16}")
    for g in rep.gaps:
        print(f"  {g.start:>5}-{g.key - 1:<5} {g.frames:>6} {g.context:>7} {g.junction_pos_cm:>11.2f} {g.junction_pos_cm_unblended:>11.2f} {g.typical_pos_cm:>16.2f}")
    for line in rep.extra_lines():
        print(line)
    print(f"  gaps filled: {len(rep.gaps)}, frames generated: {generated * variations}, time: {time.time() - t0:.2f} s")
    return 0


def cmd_transition(a) -> int:
    from usdinbetween.interchange.errors import InputError
    from usdinbetween.interchange.fileio import check_not_input
    from usdinbetween.runtime.inbetween import Inbetweener
    t0 = time.time()
    if a.frames < 1:
        raise InputError(f"--frames must be at least 1 (got {a.frames})")
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.resample import resample
    sa, A = _read_spec(a.clip_a)
    sb, B = _read_spec(a.clip_b)
    pa, pb = Path(sa), Path(sb)
    out_path = Path(a.output) if a.output else _default_out(
        pa.with_name(f"{pa.stem}_to_{pb.stem if pb != pa else _file_safe(B.name)}{pa.suffix}"), suffix="")
    check_not_input(out_path, pa, pb)
    if A.skeleton.names != B.skeleton.names:
        raise InputError(f"{pb}: its skeleton differs from {pa}'s; both clips must be on the same rig")
    _check_same_bones(A.skeleton, B.skeleton, pa, pb)
    if abs(A.fps - B.fps) > 1e-6 * A.fps:   # B joins A at A's rate
        B = resample(B, A.fps)
    n = a.frames
    name = f"{A.name or pa.stem}_to_{B.name or pb.stem}"
    meta = {k: v for k, v in A.meta.items() if k not in ("animation", "animation_name", "animation_path", "inbetween")}
    out = transition_clip(A, B, n, Inbetweener(a.model), rig_map=a.rig_map, align=not a.no_align, name=name,
                          source=str(pa), meta=meta, sigma=a.sigma, seed=a.seed, blend=not a.no_blend,
                          foot_ik=not a.no_foot_ik)
    if a.only_transition:
        out = out.slice(len(A) - 1, len(A) + n + 1)
    out.meta = {**out.meta, **meta}
    kw = {}
    if formats.family(pa) in ("usd", "gltf") and formats.family(pa) == formats.family(out_path):
        # keep A's file (meshes, materials, its other animations); the transition is added
        kw = {"template": str(pa), "animation_name": name}
    _write(out, out_path, **kw)
    print(f"{pa} + {n} frames + {pb} -> {out_path} ({out.num_frames} frames, {time.time() - t0:.2f} s)")
    return 0


def _check_same_bones(a, b, pa, pb) -> None:
    """Same joint names but other units or axes (one clip Z up in metres, the other Y up in
    cm) were taken for one rig and refused later as a wrong rig map (found by QA)."""
    import numpy as np
    from usdinbetween.interchange.errors import InputError
    oa, ob = np.asarray(a.offsets[1:], float), np.asarray(b.offsets[1:], float)
    la, lb = np.linalg.norm(oa, axis=1), np.linalg.norm(ob, axis=1)
    m = la > 1e-6 * max(float(la.max()), 1e-12)              # A's bones (B's zero-length ones count as 0x)
    if not m.any():
        return
    ratio = float(np.median(lb[m] / la[m]))
    if abs(ratio - 1.0) > 0.02:
        raise InputError(f"{pb}: its bones are {ratio:.3g}x as long as {pa}'s (other units?); convert both clips to "
                         "the same units first (usdinbetween convert)")
    cos = np.sum(oa[m] * ob[m], axis=1) / (la[m] * np.maximum(lb[m], 1e-12))
    if float(np.median(cos)) < 0.98:
        raise InputError(f"{pb}: its bones point other ways than {pa}'s (another up axis or joint axes?); both clips "
                         "must be on the same rig, as exported by one tool")


def transition_clip(A, B, n: int, inbetweener, rig_map=None, align: bool = True, name: str = "", source: str = "",
                    meta=None, **fill):
    """A, ``n`` generated frames, then B, on A's rig (the clips at one frame rate, on the
    same rig): both carried onto LaFAN1, B moved and turned to continue A (``align``), the gap
    filled by ``inbetweener.fill(joined, **fill)`` and the result carried back onto the rig,
    B as it was joined. Shared by ``usdinbetween transition`` and the Blender extension."""
    import numpy as np
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.clip import Clip
    meta = dict(meta or {})
    la, rm = _to_lafan(A, rig_map, source)
    lb = rm.to_lafan1(B) if rm else B
    if align:
        lb = _align_start(la, lb, n)
    held = lambda a, b: np.concatenate([a, np.repeat(a[-1:], n, 0), b])
    keys = np.concatenate([np.ones(len(la), bool), np.zeros(n, bool), np.ones(len(lb), bool)])
    joined = Clip(la.skeleton, quat.unroll(held(la.rotations, lb.rotations)), held(la.positions, lb.positions),
                  fps=la.fps, keys=keys, name=name, source=source, meta=meta)
    filled, _ = inbetweener.fill(joined, **fill)
    if rm is None:
        original = joined
    else:   # on the source rig, B as it is joined: moved to continue A (carried back from LaFAN1), or as authored
        b_src = rm.from_lafan1(lb, like=B) if align else B
        original = Clip(A.skeleton, held(A.rotations, b_src.rotations), held(A.positions, b_src.positions),
                        fps=A.fps, keys=keys, name=name, source=source, meta=meta)
    from usdinbetween.interchange.rigmap import onto_rig
    return onto_rig(filled, rm, original)


def _align_start(la, lb, n):
    """Move clip B (on LaFAN1) so it starts where A, continuing at A's last speed for
    ``n + 1`` frames, would be, turned to A's last heading."""
    import numpy as np
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.features import facing_yaw
    ya, yb = facing_yaw(la.rotations[-1, 0]), facing_yaw(lb.rotations[0, 0])
    turn = quat.mul(ya, quat.inv(yb))
    vel = la.positions[-1, 0] - la.positions[-2, 0] if len(la) > 1 else np.zeros(3)
    start = la.positions[-1, 0] + vel * (n + 1)
    rel = lb.positions[:, 0] - lb.positions[0, 0]
    out = lb.copy()
    out.positions[:, 0] = quat.rotate(turn, rel) + start
    out.positions[:, 0, 1] = lb.positions[:, 0, 1]
    out.rotations[:, 0] = quat.mul(turn, lb.rotations[:, 0])
    return out


def cmd_preview(a) -> int:
    from usdinbetween.runtime.preview import cmd_preview as run_preview
    return run_preview(a) or 0


def cmd_convert(a) -> int:
    from usdinbetween.interchange.convert import to_rig
    from usdinbetween.interchange.fileio import check_not_input
    check_not_input(a.output, a.input)
    _, clip = _read_spec(a.input, getattr(a, "animation", None))
    fps = getattr(a, "fps", None)
    if fps is not None and not (fps > 0 and fps < float("inf")):
        from usdinbetween.interchange.errors import InputError
        raise InputError(f"{a.input}: --fps {fps} is not a positive frame rate")
    rate = fps if fps is not None else clip.fps               # the source's own rate unless told
    template = getattr(a, "template", None)
    if not template:
        out, rm = to_rig(clip, a.rig, fps=rate)
        _write(out, a.output)
        print(f"{a.input} -> {a.output}: {out.num_frames} frames on {out.skeleton.name}"
              + (f" (rig map {rm.preset}, scale {rm.scale:.3f})" if rm else ""))
        return 0
    # onto the template's rig: the clip onto LaFAN1 (its own map), then LaFAN1 onto the template's
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.rigmap import RigMap
    from usdinbetween.interchange.skeleton import lafan1_clip_mismatch
    check_not_input(a.output, template)
    source_rig = a.rig if a.rig not in ("lafan1", "auto") or lafan1_clip_mismatch(clip) is not None else None
    lafan, rm = to_rig(clip, None if source_rig in (None, "lafan1", "auto") else source_rig, fps=rate)
    tpath, tclip = _read_spec(template)
    rmt = RigMap.build(tclip.skeleton, None, calibration_pose=tclip.rotations[0], source_name=tpath)
    out = rmt.from_lafan1(lafan, like=tclip)
    out.keys[:] = True
    out.name, out.source = clip.name or Path(a.input).stem, str(a.input)
    same = formats.family(tpath) == formats.family(a.output) and formats.family(tpath) in ("usd", "gltf")
    kw = {"template": tpath} if same else {}
    if formats.family(a.output) != "bvh":
        kw["animation_name"] = out.name                      # the input's name, not "inbetween" (QA)
    _write(out, a.output, **kw)
    print(f"{a.input} -> {a.output}: {out.num_frames} frames on {tpath}'s rig {tclip.skeleton.name!r}"
          f" (rig map {rmt.preset})")
    return 0


def cmd_convert_dataset(a) -> int:
    from usdinbetween.interchange.convert import convert_dataset
    t0 = time.time()
    s = convert_dataset(a.src, a.out, rig=a.rig, workers=a.workers, progress=None if not a.progress else True,
                        keep_first=a.keep_first_frame)
    print(s.text())
    print(f"wrote {a.out} in {time.time() - t0:.1f} s")
    return 0 if s.files else 2


def cmd_models(a) -> int:
    """The shipped models: name, file, training data, license, one benchmark line."""
    from usdinbetween.runtime import registry
    d = registry.default_name()
    for name, e in registry.index()["models"].items():
        path = registry.models_dir() / e["file"]
        size = f"{path.stat().st_size / 1e6:.1f} MB" if path.is_file() else "not installed"
        print(f"{name}{' (default)' if name == d else ''}: {e['file']}, {size}")
        for k in ("description", "data", "license", "benchmark"):
            if e.get(k):
                print(f"  {k}: {e[k]}")
    return 0


def _file_space(clip) -> str:
    """The file's own units and up axis (clips are read into centimetres, Y up: `info` said
    that for a metre, Z-up USD; found by QA)."""
    m = clip.meta
    mpu = {"usd": m.get("metersPerUnit"), "fbx": (m.get("unit_cm") or 0) / 100.0}.get(m.get("format"))
    if mpu:      # USD metersPerUnit, FBX UnitScaleFactor (cm per unit)
        mpu = float(mpu)
        unit = {1.0: "metres", 0.01: "centimetres", 0.001: "millimetres", 0.0254: "inches"}.get(
            round(mpu, 6), f"{mpu:g} m per unit")
        return f"{unit}, {m.get('upAxis') or m.get('up_axis') or 'Y'} up"
    if m.get("format") == "gltf":
        return "metres, Y up"
    return f"{clip.skeleton.units.replace('meters', 'metres')}, {clip.skeleton.up_axis} up"


def cmd_info(a) -> int:
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.rigmap import RigMap
    from usdinbetween.interchange.skeleton import lafan1, lafan1_clip_mismatch
    from usdinbetween.interchange.errors import AmbiguousInputError
    try:
        path, clip = _read_spec(a.file, getattr(a, "animation", None))
    except AmbiguousInputError as e:   # a stage with several characters: list them all, then say how to pick
        path = formats.split_animation(a.file)[0]
        names, _ = formats.list_animations(path)
        print(f"{path}: several characters; animations: {len(names)}")
        for k, n in enumerate(names):
            print(f"  {k:3d} {n}")
        print(f"  {' '.join(str(e).split())[len(str(path)) + 2:]}")
        return 0
    names, default = formats.list_animations(path)
    sk = clip.skeleton
    print(f"{path}: {clip.num_frames} frames at {clip.fps:g} fps, {len(sk)} joints ({_file_space(clip)})")
    chosen = clip.meta.get("animation_path") or clip.meta.get("animation_name") or clip.name
    print(f"animations: {len(names)}")
    for k, n in enumerate(names):
        read = n == chosen or clip.meta.get("animation") == k or len(names) == 1
        tags = [t for t, on in (("read", read), ("default", k == default)) if on]
        print(f"  {k:3d} {n}" + (f"  ({', '.join(tags)})" if tags else ""))
    for j, n in enumerate(sk.names):
        p = sk.parents[j]
        print(f"  {j:3d} {n:<28} parent {sk.names[p] if p >= 0 else '-'}")
    keys = [int(i) for i in clip.keys.nonzero()[0]]
    gaps = [(keys[i], keys[i + 1]) for i in range(len(keys) - 1) if keys[i + 1] - keys[i] > 1]
    print(f"keys: {len(keys)} authored frames; gaps to fill: {len(gaps)}"
          + (": " + ", ".join(f"{s + 1}-{e - 1}" for s, e in gaps[:20]) + (" ..." if len(gaps) > 20 else "") if gaps else
             f" (every frame is a key: {every_frame_hint(a.file)})" if len(keys) == clip.num_frames > 1 else ""))
    why = lafan1_clip_mismatch(clip)
    if why is None:
        print("rig: LaFAN1 (no mapping needed)")
    else:
        if sk.same_topology(lafan1()):
            print(f"rig: {why}: mapped like any other rig")
        rm = RigMap.build(sk, a.rig_map, calibration_pose=clip.rotations[0], source_name=path)
        print(rm.describe())
    return 0


def _check_options(a) -> None:
    """Numeric options in range before any work (a negative seed, a million variations)."""
    from usdinbetween.interchange import limits
    from usdinbetween.interchange.errors import InputError
    if getattr(a, "seed", None) is not None and not 0 <= a.seed < 2 ** 63:
        raise InputError(f"--seed must be a non-negative integer (got {a.seed})")
    if getattr(a, "variations", None) is not None and not 1 <= a.variations <= 100:
        raise InputError(f"--variations must be 1 to 100 (got {a.variations})")
    if getattr(a, "sigma", None) is not None and not (0 <= a.sigma <= 10):
        raise InputError(f"--sigma must be a number from 0 to 10 (got {a.sigma})")
    if getattr(a, "frames", None) is not None and a.func is cmd_transition:
        limits.check_frames("--frames", a.frames)


def cmd_rigmap(a) -> int:
    """The rig map found for FILE: LaFAN1 joint, rig joint, confidence and reason, the
    joints skipped and why; ``-o`` writes it as the editable JSON that --rig-map takes."""
    import json
    from usdinbetween.interchange.fileio import atomic_open, check_not_input
    from usdinbetween.interchange.rigmap import RigMap
    if a.output:
        check_not_input(a.output, a.file)
    clip = _read_input(a)
    rm = RigMap.build(clip.skeleton, a.rig_map, calibration_pose=clip.rotations[0], source_name=a.file)
    print(f"{a.file}: {len(clip.skeleton)} joints")
    print(rm.table())
    if a.output:
        with atomic_open(a.output) as f:
            json.dump(rm.to_json(), f, indent=2)
            f.write("\n")
        print(f"wrote {a.output}: edit it and pass it with --rig-map {a.output}")
    return 0


def _model_options(p):
    p.add_argument("--model", default=None, help="a shipped model's name (usdinbetween models) or an ONNX file (default: the default shipped model)")
    p.add_argument("--rig-map", default=None, help="preset name or JSON map (default: found from the rig's structure, "
                   "joint names as hints)")
    p.add_argument("--sigma", type=float, default=0.0, help="target noise for variety (paper: 0.5; 0 = deterministic)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--no-blend", action="store_true", help="do not blend into the keys (neither the residual at each key nor its velocity)")
    p.add_argument("--no-foot-ik", action="store_true", help="do not lock feet during predicted contacts")


class _Parser(argparse.ArgumentParser):
    """Bad options are one line, like every other bad input (argparse prints its whole usage
    first), exit status 2."""

    def error(self, message):
        hint = ""
        if "expected one argument" in message and any(a.startswith("-") and a[1:2].isdigit() for a in sys.argv[1:]):
            hint = " (a value starting with '-' goes after '=': --keys=-1,5)"
        self.exit(2, f"{self.prog}: error: {message}{hint}; see {self.prog} --help\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="usdinbetween", description="Learned motion in-betweening for UsdSkel, glTF, BVH and FBX (read).")
    sub = p.add_subparsers(dest="command")
    f = sub.add_parser("fill", help="fill every gap between keys (the default command: usdinbetween FILE)")
    f.add_argument("file")
    f.add_argument("-o", "--output", default=None, help="output file (default: <stem>.inbetween.<ext> beside the input)")
    _model_options(f)
    f.add_argument("--variations", type=int, default=1, help="write K alternatives (USD variant set / glTF animations)")
    f.add_argument("--keys", default=None, help="key frames of a clip keyed on every frame (BVH, baked glTF / USD): "
                   "a stride (30) or a list (0-9,40,70)")
    f.add_argument("--skeleton", default=None, help="USD: the Skeleton prim path when the stage has several")
    f.add_argument("--animation", default=None, help="the animation to fill (glTF name or #index, USD SkelAnimation "
                   "name or path; default: the first / the bound one); see `usdinbetween info`")
    f.set_defaults(func=cmd_fill)
    t = sub.add_parser("transition", help="a transition from the end of clip A to the start of clip B")
    t.add_argument("clip_a", help="FILE or FILE:ANIMATION (e.g. walk.glb:Walk)")
    t.add_argument("clip_b", help="FILE or FILE:ANIMATION (e.g. walk.glb:Run, from the same file or another)")
    t.add_argument("--frames", type=int, required=True)
    t.add_argument("-o", "--output", default=None)
    t.add_argument("--only-transition", action="store_true", help="write the last frame of A, the transition and the first of B only")
    t.add_argument("--no-align", action="store_true", help="keep B where it is instead of continuing from A")
    _model_options(t)
    t.set_defaults(func=cmd_transition)
    v = sub.add_parser("preview", help="draw the skeleton at sampled frames, keys highlighted")
    v.add_argument("file")
    v.add_argument("-o", "--output", required=True, help="out.png or out.gif")
    v.add_argument("--frames", type=int, default=None, help="number of frames drawn")
    v.add_argument("--animation", default=None, help="the animation to draw (see `usdinbetween info`)")
    v.set_defaults(func=cmd_preview)
    c = sub.add_parser("convert", help="carry a clip onto LaFAN1 (or another rig) and write it")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--rig", default="lafan1", help="the input's rig map: lafan1 / detected (default), a preset name, "
                   "or a JSON map")
    c.add_argument("--template", default=None, metavar="FILE",
                   help="carry the clip onto this file's rig (USD / glTF: written into a copy of it) instead of LaFAN1")
    c.add_argument("--animation", default=None, help="the animation to convert (see `usdinbetween info`)")
    c.add_argument("--fps", type=float, default=None, help="resample to this frame rate (default: the source's own)")
    c.set_defaults(func=cmd_convert)
    d = sub.add_parser("convert-dataset", help="convert a folder tree of BVH or FBX files (or .tar.xz archives of BVH) onto LaFAN1")
    d.add_argument("src")
    d.add_argument("out")
    d.add_argument("--rig", default="lafan1", help="the input files' rig map: lafan1 / detected per file (default), a "
                   "preset name, or a JSON map; the output is always LaFAN1 at 30 fps")
    d.add_argument("--workers", type=int, default=None, help="processes (default: one per core)")
    d.add_argument("--progress", action="store_true", help="show the progress bar even when not on a terminal")
    d.add_argument("--keep-first-frame", action="store_true",
                   help="keep a leading reference-pose (T-pose) frame; by default it is detected and dropped")
    d.set_defaults(func=cmd_convert_dataset)
    mo = sub.add_parser("models", help="the shipped models (names for --model): data, license, benchmark")
    mo.set_defaults(func=cmd_models)
    i = sub.add_parser("info", help="skeleton, detected rig map, keys and gaps")
    i.add_argument("file")
    i.add_argument("--rig-map", default=None)
    i.add_argument("--animation", default=None, help="the animation whose frames and keys are shown")
    i.set_defaults(func=cmd_info)
    r = sub.add_parser("rigmap", help="the detected rig map: confidence and reason per joint; -o writes the editable JSON")
    r.add_argument("file")
    r.add_argument("-o", "--output", default=None, help="write the map as JSON (for --rig-map)")
    r.add_argument("--rig-map", default=None, help="check a preset name or JSON map instead of detecting one")
    r.add_argument("--skeleton", default=None, help="USD: the Skeleton prim path when the stage has several")
    r.add_argument("--animation", default=None, help="the animation (name or index) whose first frame is a fallback standing pose")
    r.set_defaults(func=cmd_rigmap)
    return p


def _user_file(a) -> str:
    for k in ("file", "input", "clip_a", "src"):
        v = getattr(a, k, None)
        if v:
            return str(v)
    return ""


def _one_line(msg: str, a) -> str:
    """The error as one line that names the user's file."""
    msg = " ".join(str(msg).split())
    where = _user_file(a)
    named = [getattr(a, k, None) for k in ("file", "input", "output", "clip_a", "clip_b", "src", "out", "model", "rig_map", "rig")]
    if where and not any(isinstance(v, str) and v and v in msg for v in named):
        msg = f"{where}: {msg}"
    return msg


def main(argv=None) -> int:
    import warnings
    from usdinbetween.interchange import fileio
    from usdinbetween.interchange.diagnostics import tf_message, usd_quiet
    argv = list(sys.argv[1:] if argv is None else argv)
    fileio.set_sandbox("--sandbox" in argv)  # --sandbox anywhere (or USDINBETWEEN_SANDBOX=1)
    argv = [x for x in argv if x != "--sandbox"]
    if argv and argv[0] not in COMMANDS and not argv[0].startswith("-"):
        argv = ["fill"] + argv
    parser = build_parser()
    a = parser.parse_args(argv)
    if not getattr(a, "func", None):
        parser.print_help()
        return 2
    fileio.cleanup_on_sigterm()
    caught: list = []
    try:
        with warnings.catch_warnings(record=True) as caught, usd_quiet(), fileio.quiet_stderr():
            warnings.simplefilter("always")
            _check_options(a)
            rc = a.func(a)
        for w in caught:  # after success only: an error exit prints its one line alone
            print(f"usdinbetween: warning: {' '.join(str(w.message).split())}", file=sys.stderr)
        return rc
    except UsdInbetweenError as e:
        print(f"usdinbetween: error: {_one_line(e, a)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `usdinbetween info FILE | head`: the reader left; not the input's fault
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())     # so the interpreter's last flush does not fail again
        return 141                                # 128 + SIGPIPE, as a shell reports a piped command cut off
    except OSError as e:  # disk full, permissions, ...: the previous output is left intact
        where = e.filename or ""
        print(f"usdinbetween: error: {_one_line((where + ': ' if where else '') + str(e.strerror or e), a)}",
              file=sys.stderr)
        return 2
    except MemoryError:
        print(f"usdinbetween: error: {_one_line('out of memory', a)}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - USD's own errors (Tf.ErrorException) that no reader caught
        if type(e).__name__ != "ErrorException":
            raise
        print(f"usdinbetween: error: {_one_line('USD: ' + tf_message(e), a)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("usdinbetween: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
