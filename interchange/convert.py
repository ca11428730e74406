"""Converting clips and whole datasets between rigs (BVH folder trees or .tar.xz archives)."""
from __future__ import annotations

import os
import tarfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .bvh import read_bvh, write_bvh
from .clip import Clip
from .errors import UsdInbetweenError
from .progress import Progress
from .rigmap import RigMap


def to_rig(clip: Clip, rig: str | None, fps: float | None = None) -> tuple[Clip, RigMap | None]:
    """Carry a clip onto LaFAN1 (``rig`` None or "lafan1"): the rig map is chosen from
    the clip's joint names, and the clip is resampled to ``fps`` (LaFAN1: 30) when given.
    A clip already on LaFAN1 with ``rig`` naming another preset is refused: carrying it
    onto a rig needs that rig's skeleton."""
    from .resample import resample
    from .skeleton import LAFAN1_FPS, lafan1_clip_mismatch
    on_lafan = lafan1_clip_mismatch(clip) is None
    if rig in (None, "lafan1", "auto"):
        fps = LAFAN1_FPS if fps is None else fps
        if on_lafan:
            return resample(clip, fps), None
        rm = RigMap.build(clip.skeleton, None, calibration_pose=clip.rotations[0], source_name=clip.source)
        return resample(rm.to_lafan1(clip), fps), rm
    if on_lafan:
        raise UsdInbetweenError(f"{clip.source}: carrying a LaFAN1 clip onto rig {rig!r} needs that rig's skeleton; "
                                "pass a file on that rig with --template FILE")
    rm = RigMap.build(clip.skeleton, rig, calibration_pose=clip.rotations[0], source_name=clip.source)
    fps = LAFAN1_FPS if fps is None else fps     # onto LaFAN1 at its rate, as without a preset (it kept the source's)
    return resample(rm.to_lafan1(clip), fps), rm


def _joint_steps(clip: Clip) -> np.ndarray:
    """(T-1,) the largest joint rotation change from each frame to the next (radians)."""
    from . import quat
    r = clip.rotations
    return quat.angle(r[1:], r[:-1]).max(axis=-1)


def leading_rest_frame(clip: Clip, min_jump_deg: float = 10.0, factor: float = 4.0, near_rest_deg: float = 3.0) -> bool:
    """True when frame 0 is a reference pose prepended to the capture (the cgspeed CMU
    release starts every file with a T-pose; many DCC exports put the bind pose at frame 0):
    frame 0 is within ``near_rest_deg`` (mean over joints) of the rig's rest pose, and the
    jump from frame 0 to frame 1 is far larger than the clip's usual frame-to-frame change
    (``factor`` times the median of the largest joint change per frame, and at least
    ``min_jump_deg`` degrees)."""
    if clip.num_frames < 4:
        return False
    from . import quat
    r = clip.rotations
    step = _joint_steps(clip)
    if step[0] < max(np.radians(min_jump_deg), factor * float(np.median(step[1:]))):
        return False
    return float(np.degrees(quat.angle(r[0], clip.skeleton.rest_rotations).mean())) < near_rest_deg


def leading_reference_frames(clip: Clip, min_step_deg: float = 5.0, factor: float = 3.0, ahead: int = 10,
                             max_seconds: float = 0.25) -> int:
    """How many leading frames are not capture: 0, or the reference pose of frame 0
    (:func:`leading_rest_frame`) and the blend out of it that follows. The cgspeed CMU
    files ease from the T-pose into the first captured frame over four more frames at
    120 fps (up to 26 deg per frame and 30 m/s at the hands, against 1-5 deg in the
    capture); at 30 fps that blend survives as a first frame 55-75 cm off. A frame after
    the reference is part of the blend while its change to the next frame exceeds both
    ``min_step_deg`` and ``factor`` times the median change over the ``ahead`` frames
    after it; at most ``max_seconds`` of frames are dropped."""
    if not leading_rest_frame(clip):
        return 0
    step = _joint_steps(clip)
    n, limit = 1, max(1, int(np.ceil(max_seconds * clip.fps)))
    while n < min(limit, len(step) - ahead):
        after = float(np.median(step[n + 1:n + 1 + ahead]))
        if step[n] <= max(np.radians(min_step_deg), factor * after):
            break
        n += 1
    return n


@dataclass
class DatasetSummary:
    files: int = 0
    frames: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)
    dropped_first: int = 0        # files whose leading reference-pose frame was dropped
    dropped_blend: int = 0        # ... of them, those whose blend out of it was dropped too

    def text(self) -> str:
        s = f"converted {self.files} files, {self.frames} frames"
        if self.dropped_first:
            s += (f" ({self.dropped_first} files started with a reference pose (T-pose) frame, dropped"
                  + (f"; {self.dropped_blend} of them with the blend out of it" if self.dropped_blend else "") + ")")
        if self.skipped:
            s += f"; skipped {len(self.skipped)}:\n" + "\n".join(f"  {p}: {why}" for p, why in self.skipped)
        return s


def _members(src: Path):
    """(relative path, loader) for every BVH in a folder tree or in .tar.xz archives, and every
    (binary) FBX in a folder tree (its first take)."""
    items = []
    archives = [src] if src.is_file() else sorted(q for q in src.rglob("*") if q.name.lower().endswith(
        (".tar.xz", ".tar", ".tar.gz", ".tgz")) and q.is_file())
    if src.is_dir():   # .bvh in any case (a .BVH was skipped without a word)
        for p in sorted(q for q in src.rglob("*") if q.suffix.lower() in (".bvh", ".fbx") and q.is_file()):
            items.append((str(p.relative_to(src)), ("file", str(p), None)))
    for a in archives:
        if not str(a).endswith((".tar.xz", ".tar", ".tar.gz", ".tgz")):
            continue
        with tarfile.open(a) as tf:
            for m in tf.getmembers():
                if m.isfile() and m.name.lower().endswith(".bvh"):
                    items.append((os.path.normpath(m.name).lstrip("/"), ("tar", str(a), m.name)))
    return items


def _convert_one(args):
    rel, (kind, where, _member), out_dir, rig, texts, keep_first = args
    try:
        if kind == "file" and where.lower().endswith(".fbx"):
            from .fbx import read_fbx
            clip = read_fbx(where)
        elif kind == "file":
            clip = read_bvh(where)
        else:
            clip = read_bvh(f"{where}:{rel}", text=texts)
        n = 0 if keep_first else leading_reference_frames(clip)
        dropped = n
        if dropped:
            clip = clip.copy(rotations=clip.rotations[n:], positions=clip.positions[n:], keys=clip.keys[n:])
        out, _ = to_rig(clip, rig)
        dst = Path(out_dir) / Path(rel).with_suffix(".bvh")
        if kind == "file" and dst.exists() and dst.resolve() == Path(where).resolve():
            return rel, 0, f"{dst}: the output would overwrite this input file; choose another output folder", 0
        dst.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(out, dst)
        return rel, out.num_frames, None, dropped
    except UsdInbetweenError as e:
        return rel, 0, str(e), 0
    except Exception as e:  # a bad file must not stop a dataset run; it is reported
        return rel, 0, f"{type(e).__name__}: {e}", 0


def _jobs(items, out_dir, rig, keep_first=False):
    open_tars: dict[str, tarfile.TarFile] = {}
    try:
        for rel, (kind, where, member) in items:
            text = None
            if kind == "tar":
                tf = open_tars.get(where)
                if tf is None:
                    for t in open_tars.values():
                        t.close()
                    open_tars.clear()
                    tf = open_tars[where] = tarfile.open(where)
                text = tf.extractfile(tf.getmember(member)).read().decode("utf-8", "replace")
            yield rel, (kind, where, member), str(out_dir), rig, text, keep_first
    finally:
        for t in open_tars.values():
            t.close()


def convert_dataset(src, out_dir, rig: str | None = "lafan1", workers: int | None = None, progress: bool | None = None,
                    keep_first: bool = False) -> DatasetSummary:
    """Convert every BVH under ``src`` (a folder, or .tar.xz archives in it) and every binary
    FBX in the folder (its first take) and write
    ``out_dir/<same relative path>.bvh``, in parallel over the cores. A leading
    reference-pose frame and the blend out of it (:func:`leading_reference_frames`) are
    dropped unless ``keep_first``."""
    src, out_dir = Path(src), Path(out_dir)
    if not src.exists():
        raise UsdInbetweenError(f"{src}: no such file or folder")
    if src.is_dir() and out_dir.exists() and out_dir.resolve() == src.resolve():
        raise UsdInbetweenError(f"{out_dir}: the output folder is the input folder; its BVH files would be overwritten")
    if src.is_dir() and src.resolve() in out_dir.resolve().parents:
        raise UsdInbetweenError(f"{out_dir}: the output folder is inside the input folder {src}; the next run would "
                                "convert its own output again: write it elsewhere")
    items = _members(src)
    if not items:
        raise UsdInbetweenError(f"{src}: no .bvh or .fbx files (or .tar.xz archives of BVH) found")
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = DatasetSummary()
    workers = workers or os.cpu_count() or 1
    with Progress(len(items), "convert", enabled=progress) as bar, ProcessPoolExecutor(workers) as ex:
        for rel, frames, err, dropped in ex.map(_convert_one, _jobs(items, out_dir, rig, keep_first), chunksize=4):
            if err:
                summary.skipped.append((rel, err))
            else:
                summary.files += 1
                summary.frames += frames
                summary.dropped_first += dropped > 0
                summary.dropped_blend += dropped > 1
            bar.update(1)
    return summary
