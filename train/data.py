"""Training and test windows from a folder of LaFAN1-skeleton BVH files.

This is the official LaFAN1 extraction (``lafan1/extract.py`` of
ubisoft-laforge-animation-dataset; ``shared/docs/method.md`` §1), in numpy only:

- each file is read with hemisphere-continuous local quaternions (over the whole file);
- sliding windows of ``window`` frames every ``stride`` frames, ``while start + window < T``
  (training 50/20, test 65/40); a clip that yields no window is skipped and counted;
- foot contacts [LeftFoot, LeftToe, RightFoot, RightToe] from the FK positions of the raw
  window: squared displacement t -> t+1 below ``velfactor`` = 0.02 cm², the last frame
  copies the previous label;
- centering: the mean root X and Z over the whole window is subtracted from the root;
- facing: the window is rotated about +Y so that the root faces +X at frame 9 (the last
  past-context frame). The facing vector is the root's global rotation applied to local
  +Y, projected on XZ; the yaw is the rotation taking +X onto it, and its inverse is applied
  to the global rotations and positions, after which IK gives the local values back;
- statistics: per-coordinate mean and population std of the global joint positions of the
  (centered, rotated) windows, shape (1, 66, 1), pooled over windows and frames.

The one deliberate difference from the official code: the yaw quaternion is normalised
exactly (the official ``q / (|q| + 1e-8)`` leaves it non-unit by up to ~1e-7, which moves
the benchmark numbers by about 1e-7 relative).

Extracted windows are cached as ``.npz`` files keyed by the file list (paths, sizes,
modification times), the window parameters and :data:`FEATURE_LAYOUT_VERSION`.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.features import VELFACTOR, facing_yaw, foot_contacts
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.fileio import atomic_path
from usdinbetween.interchange.kinematics import fk, ik
from usdinbetween.interchange.skeleton import lafan1

from . import splits as _splits

#: Bump whenever the meaning or layout of the cached arrays changes.
FEATURE_LAYOUT_VERSION = 1

N_PAST = 10
FACING_FRAME = N_PAST - 1   # the root faces +X on this frame of every window
FPS = 30.0

CONVERT_HINT = "convert them first with `usdinbetween convert-dataset SRC OUT --rig lafan1`"


@dataclass
class Windows:
    """Windows in the canonical frame of each window (centered, facing +X at frame 9).

    ``rot`` (N, W, 22, 4) local quaternions (w, x, y, z), hemisphere-continuous over time;
    ``root`` (N, W, 3) root positions; ``contacts`` (N, W, 4) booleans
    [LeftFoot, LeftToe, RightFoot, RightToe]; ``offsets`` (22, 3) the bone offsets (the
    first file's; row 0 unused); ``files`` / ``starts`` the source file (relative to the
    data folder) and first frame of each window. ``gpos`` (N, W, 22, 3) and ``grot``
    (N, W, 22, 4) are the FK of ``rot``/``root`` with ``offsets``, computed on first use.
    """

    rot: np.ndarray
    root: np.ndarray
    contacts: np.ndarray
    offsets: np.ndarray
    parents: np.ndarray
    files: list
    starts: np.ndarray
    window: int = 0
    stride: int = 0
    skipped: list = field(default_factory=list)   # files too short for one window
    n_files: int = 0
    data_dir: str = ""
    split: str = ""
    part: str = ""
    _fk: tuple | None = field(default=None, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.rot.shape[0])

    def _ensure_fk(self):
        if self._fk is None:
            self._fk = window_fk(self.rot, self.root, self.offsets, self.parents)
        return self._fk

    @property
    def grot(self) -> np.ndarray:
        return self._ensure_fk()[0]

    @property
    def gpos(self) -> np.ndarray:
        return self._ensure_fk()[1]

    def subset(self, idx) -> "Windows":
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.nonzero(idx)[0]
        return Windows(rot=self.rot[idx], root=self.root[idx], contacts=self.contacts[idx],
                       offsets=self.offsets, parents=self.parents, files=[self.files[i] for i in idx],
                       starts=self.starts[idx], window=self.window, stride=self.stride,
                       skipped=list(self.skipped), n_files=self.n_files, data_dir=self.data_dir,
                       split=self.split, part=self.part)


def window_fk(rot, root, offsets, parents):
    """Global rotations and positions of windows from local rotations, root positions and
    the constant bone offsets, as the official benchmark computes them."""
    rot = np.asarray(rot, dtype=np.float64)
    lpos = np.broadcast_to(np.asarray(offsets, dtype=np.float64), rot.shape[:-1] + (3,)).copy()
    lpos[..., 0, :] = root
    return fk(rot, lpos, parents)


# --- extraction of one clip ---------------------------------------------------------

def window_starts(n_frames: int, window: int, stride: int) -> np.ndarray:
    """First frames of the windows of a clip: ``while start + window < n_frames``."""
    return np.arange(0, max(n_frames - window, 0), stride, dtype=np.int64)


def canonicalize(rot: np.ndarray, lpos: np.ndarray, parents, facing_frame: int = FACING_FRAME):
    """Centre (mean root XZ over each window) and rotate windows (N, W, J, ...) so that the
    root faces +X at ``facing_frame``. Returns local rotations and local positions."""
    lpos = np.array(lpos, dtype=np.float64, copy=True)
    xz = lpos[:, :, 0, [0, 2]].mean(axis=1, keepdims=True)        # (N, 1, 2)
    lpos[:, :, 0, 0] -= xz[..., 0]
    lpos[:, :, 0, 2] -= xz[..., 1]
    grot, gpos = fk(rot, lpos, parents)
    yrot = facing_yaw(grot[:, facing_frame:facing_frame + 1, 0:1, :])  # (N, 1, 1, 4)
    inv = quat.inv(yrot)
    grot = quat.mul(inv, grot)
    gpos = quat.rotate(inv, gpos)
    return ik(grot, gpos, parents)


def extract_clip(clip, window: int, stride: int, facing_frame: int = FACING_FRAME,
                 velfactor: float = VELFACTOR):
    """Windows of one clip: (starts, rot, root, contacts, gpos) in the canonical frame,
    with gpos the FK of the canonical windows using the clip's own local positions."""
    starts = window_starts(clip.num_frames, window, stride)
    if len(starts) == 0:
        return None
    parents = clip.skeleton.parents
    idx = starts[:, None] + np.arange(window)[None, :]
    wrot = clip.rotations[idx]                 # (N, W, J, 4), continuous over the file
    wpos = clip.positions[idx]
    _, raw_gpos = fk(wrot, wpos, parents)
    contacts = foot_contacts(raw_gpos, velfactor=velfactor)
    lrot, lpos = canonicalize(wrot, wpos, parents, facing_frame)
    lrot = quat.unroll(lrot, axis=1)
    _, gpos = fk(lrot, lpos, parents)
    return starts, lrot, lpos[:, :, 0, :], contacts, gpos


# --- files --------------------------------------------------------------------------

def read_lafan1_bvh(path):
    """Read a BVH file and check that it is on the LaFAN1 skeleton at 30 fps."""
    clip = read_bvh(path)
    ref = lafan1()
    sk = clip.skeleton
    if sk.names != ref.names or not np.array_equal(sk.parents, ref.parents):
        raise InputError(
            f"{path}: not on the LaFAN1 skeleton ({sk.num_joints} joints, root {sk.names[0]!r}; "
            f"expected the 22 LaFAN1 joints from 'Hips'); {CONVERT_HINT}")
    if abs(clip.fps - FPS) > 0.01:
        raise InputError(f"{path}: {clip.fps:g} fps; the benchmark needs 30 fps, {CONVERT_HINT} (it resamples)")
    clip.check_finite()
    return clip


class _Moments:
    """Chan et al. parallel mean/variance over rows."""

    def __init__(self, dim: int):
        self.n = 0
        self.mean = np.zeros(dim)
        self.m2 = np.zeros(dim)

    def add(self, x: np.ndarray):
        x = x.reshape(-1, x.shape[-1])
        nb = x.shape[0]
        if nb == 0:
            return
        mb = x.mean(axis=0)
        m2b = ((x - mb) ** 2).sum(axis=0)
        n = self.n + nb
        d = mb - self.mean
        self.mean = self.mean + d * nb / n
        self.m2 = self.m2 + m2b + d ** 2 * self.n * nb / n
        self.n = n

    def std(self):
        return np.sqrt(self.m2 / max(self.n, 1))


def _progress(items, enabled: bool, desc: str):
    if not enabled:
        return items
    try:
        from tqdm import tqdm
        return tqdm(items, desc=desc, unit="file", file=sys.stderr, leave=False)
    except Exception:
        return _PlainProgress(items, desc)


class _PlainProgress:
    def __init__(self, items, desc):
        self.items, self.desc = list(items), desc

    def __iter__(self):
        n = len(self.items)
        step = max(1, n // 20)
        for i, x in enumerate(self.items):
            if i % step == 0 or i == n - 1:
                print(f"{self.desc}: {i + 1}/{n} files", file=sys.stderr, flush=True)
            yield x


def extract_files(files, root_dir=None, window: int = 65, stride: int = 40,
                  facing_frame: int = FACING_FRAME, velfactor: float = VELFACTOR,
                  progress: bool = True, desc: str = "reading BVH", dtype=np.float64):
    """Extract the windows of a list of LaFAN1-skeleton BVH files into a dict of arrays
    (the cache layout). Statistics of the global positions are computed in float64."""
    files = [Path(f) for f in files]
    if not files:
        raise InputError("no BVH files to read")
    root_dir = Path(root_dir) if root_dir is not None else None
    rels = [str(f.relative_to(root_dir)) if root_dir is not None else str(f) for f in files]
    out = {k: [] for k in ("rot", "root", "contacts", "starts", "file_index")}
    moments = _Moments(22 * 3)
    skipped, offsets, parents = [], None, None
    max_offset_dev = 0.0
    store = np.dtype(dtype)
    show = progress and len(files) > 1
    for i, f in enumerate(_progress(files, show, desc)):
        clip = read_lafan1_bvh(f)
        if offsets is None:
            offsets = clip.skeleton.offsets.copy()
            parents = clip.skeleton.parents.copy()
        else:
            max_offset_dev = max(max_offset_dev, float(np.abs(clip.skeleton.offsets[1:] - offsets[1:]).max()))
        ex = extract_clip(clip, window, stride, facing_frame, velfactor)
        if ex is None:
            skipped.append(rels[i])
            continue
        starts, rot, rootpos, contacts, gpos = ex
        moments.add(gpos.reshape(gpos.shape[0] * gpos.shape[1], -1))
        out["rot"].append(rot.astype(store))
        out["root"].append(rootpos.astype(store))
        out["contacts"].append(contacts)
        out["starts"].append(starts)
        out["file_index"].append(np.full(len(starts), i, dtype=np.int64))
    if max_offset_dev > 0.01:
        print(f"warning: bone offsets differ between files by up to {max_offset_dev:.3f} cm; the "
              f"benchmark uses the first file's ({rels[0]})", file=sys.stderr)
    if not out["rot"]:
        raise InputError(
            f"{root_dir or 'input'}: all {len(files)} clips are shorter than one window "
            f"({window + 1} frames needed); nothing to extract")
    arrays = {k: np.concatenate(v, axis=0) for k, v in out.items()}
    arrays.update(
        offsets=offsets, parents=parents, sources=np.array(rels), skipped=np.array(skipped, dtype=str),
        x_mean=moments.mean.reshape(1, -1, 1), x_std=moments.std().reshape(1, -1, 1),
        meta=np.array(json.dumps({"layout_version": FEATURE_LAYOUT_VERSION, "window": window, "stride": stride,
                                  "facing_frame": facing_frame, "velfactor": velfactor,
                                  "n_files": len(files), "max_offset_deviation_cm": max_offset_dev})),
    )
    return arrays


def _cache_key(files, root_dir, window, stride, facing_frame, velfactor, split, part) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"v": FEATURE_LAYOUT_VERSION, "window": window, "stride": stride,
                         "facing": facing_frame, "velfactor": velfactor, "split": split, "part": part}).encode())
    for f in files:
        st = f.stat()
        rel = str(f.relative_to(root_dir)) if root_dir is not None else str(f.resolve())
        h.update(f"\n{rel}\t{st.st_size}\t{st.st_mtime_ns}".encode())
    return h.hexdigest()[:20]


def default_cache_dir() -> Path:
    env = os.environ.get("USDINBETWEEN_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "usdinbetween" / "windows"


def _read_cache(path: Path, keys=None) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("layout_version") != FEATURE_LAYOUT_VERSION:
                raise InputError(f"{path}: window cache has feature layout {meta.get('layout_version')}, this code "
                                 f"expects {FEATURE_LAYOUT_VERSION}; delete the file (it is rebuilt) or pass another --cache")
            return {k: z[k] for k in (z.files if keys is None else keys)}
    except InputError:
        raise
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        print(f"note: unreadable window cache {path} ({e}); rebuilding", file=sys.stderr)
        return None


def _load_arrays(files, root_dir, window, stride, split, part, cache_dir, progress,
                 facing_frame=FACING_FRAME, velfactor=VELFACTOR, keys=None) -> dict:
    dtype = np.float32 if part == "train" else np.float64
    if cache_dir is False:
        return extract_files(files, root_dir, window, stride, facing_frame, velfactor, progress,
                             desc=f"reading {part} BVH", dtype=dtype)
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    key = _cache_key(files, root_dir, window, stride, facing_frame, velfactor, split, part)
    path = cache_dir / f"windows-{split or 'folder'}-{part or 'all'}-{window}x{stride}-{key}.npz"
    if path.is_file():
        arrays = _read_cache(path, keys)
        if arrays is not None:
            return arrays
    arrays = extract_files(files, root_dir, window, stride, facing_frame, velfactor, progress,
                           desc=f"reading {part} BVH", dtype=dtype)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
            os.chmod(tmp, 0o644)
    except OSError as e:
        print(f"warning: cannot write the window cache {path} ({e})", file=sys.stderr)
    return arrays


def _to_windows(a: dict, data_dir, split, part) -> Windows:
    meta = json.loads(str(a["meta"]))
    sources = [str(s) for s in a["sources"]]
    return Windows(rot=a["rot"], root=a["root"], contacts=a["contacts"].astype(bool),
                   offsets=a["offsets"], parents=a["parents"],
                   files=[sources[i] for i in a["file_index"]], starts=a["starts"],
                   window=int(meta["window"]), stride=int(meta["stride"]),
                   skipped=[str(s) for s in a["skipped"]], n_files=int(meta["n_files"]),
                   data_dir=str(data_dir), split=split, part=part)


def _window_params(part, window, stride):
    w, s = _splits.WINDOWS[part]
    return (w if window is None else int(window)), (s if stride is None else int(stride))


def load_windows(data_dir, split: str = "bandai", part: str = "test", cache_dir=None,
                 progress: bool = True, window: int | None = None, stride: int | None = None) -> Windows:
    """Windows of one part of a split (train: 50 frames stride 20, test: 65 stride 40).

    ``cache_dir``: folder of the ``.npz`` cache (None: ``$USDINBETWEEN_CACHE`` or
    ``~/.cache/usdinbetween/windows``; False: no cache). Training windows are stored as
    float32, test windows as float64.
    """
    _splits.check_split(split)
    _splits.check_part(part)
    window, stride = _window_params(part, window, stride)
    files = _splits.split_files(data_dir, split, part)
    a = _load_arrays(files, Path(data_dir), window, stride, split, part, cache_dir, progress)
    return _to_windows(a, data_dir, split, part)


def load_folder(data_dir, window: int = 65, stride: int = 40, cache_dir=None, progress: bool = True) -> Windows:
    """Windows of every BVH file under a folder, no split."""
    files = _splits.find_bvh(data_dir)
    a = _load_arrays(files, Path(data_dir), window, stride, "folder", "all", cache_dir, progress)
    return _to_windows(a, data_dir, "", "")


def train_stats(data_dir, split: str = "bandai", cache_dir=None, progress: bool = True):
    """``(x_mean, x_std, offsets)`` of the training part (50/20 windows): per-coordinate mean
    and population std (1, 66, 1) of the canonical global joint positions, and the bone
    offsets (22, 3) (row 0, the root's, unused)."""
    _splits.check_split(split)
    window, stride = _splits.WINDOWS["train"]
    files = _splits.split_files(data_dir, split, "train")
    a = _load_arrays(files, Path(data_dir), window, stride, split, "train", cache_dir, progress,
                     keys=("x_mean", "x_std", "offsets", "meta"))
    return a["x_mean"].astype(np.float64), a["x_std"].astype(np.float64), a["offsets"].astype(np.float64)
