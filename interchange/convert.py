"""Converting clips and whole datasets between rigs (BVH folder trees or .tar.xz archives)."""
from __future__ import annotations

import os
import tarfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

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
    from .skeleton import LAFAN1_FPS, lafan1
    on_lafan = clip.skeleton.same_topology(lafan1())
    if rig in (None, "lafan1", "auto"):
        fps = LAFAN1_FPS if fps is None else fps
        if on_lafan:
            return resample(clip, fps), None
        rm = RigMap.build(clip.skeleton, None, calibration_pose=clip.rotations[0], source_name=clip.source)
        return resample(rm.to_lafan1(clip), fps), rm
    if on_lafan:
        raise UsdInbetweenError(f"{clip.source}: carrying a LaFAN1 clip onto rig {rig!r} needs that rig's skeleton; "
                                "pass a file on that rig as the template")
    rm = RigMap.build(clip.skeleton, rig, calibration_pose=clip.rotations[0], source_name=clip.source)
    return rm.to_lafan1(clip), rm


@dataclass
class DatasetSummary:
    files: int = 0
    frames: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)

    def text(self) -> str:
        s = f"converted {self.files} files, {self.frames} frames"
        if self.skipped:
            s += f"; skipped {len(self.skipped)}:\n" + "\n".join(f"  {p}: {why}" for p, why in self.skipped)
        return s


def _members(src: Path):
    """(relative path, loader) for every BVH in a folder tree or in .tar.xz archives."""
    items = []
    archives = [src] if src.is_file() else sorted(src.rglob("*.tar.xz"))
    if src.is_dir():
        for p in sorted(src.rglob("*.bvh")):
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
    rel, (kind, where, _member), out_dir, rig, texts = args
    try:
        if kind == "file":
            clip = read_bvh(where)
        else:
            clip = read_bvh(f"{where}:{rel}", text=texts)
        out, _ = to_rig(clip, rig)
        dst = Path(out_dir) / Path(rel).with_suffix(".bvh")
        dst.parent.mkdir(parents=True, exist_ok=True)
        write_bvh(out, dst)
        return rel, out.num_frames, None
    except UsdInbetweenError as e:
        return rel, 0, str(e)
    except Exception as e:  # a bad file must not stop a dataset run; it is reported
        return rel, 0, f"{type(e).__name__}: {e}"


def _jobs(items, out_dir, rig):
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
            yield rel, (kind, where, member), str(out_dir), rig, text
    finally:
        for t in open_tars.values():
            t.close()


def convert_dataset(src, out_dir, rig: str | None = "lafan1", workers: int | None = None, progress: bool | None = None) -> DatasetSummary:
    """Convert every BVH under ``src`` (a folder, or .tar.xz archives in it) and write
    ``out_dir/<same relative path>.bvh``, in parallel over the cores."""
    src, out_dir = Path(src), Path(out_dir)
    if not src.exists():
        raise UsdInbetweenError(f"{src}: no such file or folder")
    items = _members(src)
    if not items:
        raise UsdInbetweenError(f"{src}: no .bvh files (or .tar.xz archives of them) found")
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = DatasetSummary()
    workers = workers or os.cpu_count() or 1
    with Progress(len(items), "convert", enabled=progress) as bar, ProcessPoolExecutor(workers) as ex:
        for rel, frames, err in ex.map(_convert_one, _jobs(items, out_dir, rig), chunksize=4):
            if err:
                summary.skipped.append((rel, err))
            else:
                summary.files += 1
                summary.frames += frames
            bar.update(1)
    return summary
