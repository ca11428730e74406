"""Input limits, in one place: every reader (BVH, glTF, USD) and resampling check them
*before* allocating, so a tiny hostile file cannot ask for gigabytes or hours.

Over a limit: :class:`~usdinbetween.interchange.errors.InputError` naming the file, the
value and the limit (the command line prints it as one line, exit status 2). The numbers
are far above any real capture (the longest Bandai / CMU clips are minutes, under 100
joints) and keep the peak memory of one clip well under 2 GB.
"""
from __future__ import annotations

import math

from .errors import InputError

MAX_FILE_BYTES = 512 * 1024 * 1024       # an input file (BVH text, glTF JSON, GLB, USD layer)
MAX_BUFFER_BYTES = 512 * 1024 * 1024     # one glTF buffer (declared byteLength or file)
MAX_JOINTS = 1024                        # joints of one skeleton
MAX_NODES = 100_000                      # glTF nodes / USD prims walked to find the skeleton
MAX_DEPTH = 256                          # joint (or node) hierarchy depth
MAX_FRAMES = 100_000                     # frames of one clip (55 min at 30 fps)
MAX_SAMPLES = 3_000_000                  # frames x joints of one clip (e.g. 100,000 x 30; 170 MB of float64)
MAX_DURATION_S = 3 * 3600.0              # seconds from the first to the last frame
MIN_FPS, MAX_FPS = 0.1, 1000.0           # frame rates (BVH 1 / Frame Time, USD timeCodesPerSecond, glTF)
MAX_ABS_VALUE = 1e7                      # a translation / offset / BVH channel value, in file units
MAX_TIME_CODE = 1e9                      # |USD startTimeCode / endTimeCode / sublayer offset|

TABLE = (
    ("input file size", f"{MAX_FILE_BYTES // 2**20} MiB"),
    ("glTF buffer size", f"{MAX_BUFFER_BYTES // 2**20} MiB"),
    ("joints per skeleton", f"{MAX_JOINTS:,}"),
    ("glTF nodes / USD prims", f"{MAX_NODES:,}"),
    ("hierarchy depth", f"{MAX_DEPTH}"),
    ("frames per clip", f"{MAX_FRAMES:,}"),
    ("frames x joints per clip", f"{MAX_SAMPLES:,}"),
    ("animation duration", f"{MAX_DURATION_S / 3600:g} h"),
    ("frame rate", f"{MIN_FPS:g} to {MAX_FPS:g} fps"),
    ("a translation or channel value", f"+-{MAX_ABS_VALUE:g} (file units, and cm in the clip read)"),
    ("USD time codes and sublayer offsets", f"+-{MAX_TIME_CODE:g}; sublayer scale 0.001 to 1000"),
)


def check_file_size(where, size: int) -> None:
    if size > MAX_FILE_BYTES:
        raise InputError(f"{where}: {size:,} bytes; the limit is {MAX_FILE_BYTES:,} bytes per input file")


def check_buffer_size(where, size, what: str = "buffer") -> None:
    if size > MAX_BUFFER_BYTES:
        raise InputError(f"{where}: {what} of {size:,} bytes; the limit is {MAX_BUFFER_BYTES:,} bytes")


def check_joints(where, joints: int) -> None:
    if joints > MAX_JOINTS:
        raise InputError(f"{where}: {joints:,} joints; the limit is {MAX_JOINTS:,} joints per skeleton")


def check_nodes(where, nodes: int, what: str = "nodes") -> None:
    if nodes > MAX_NODES:
        raise InputError(f"{where}: {nodes:,} {what}; the limit is {MAX_NODES:,}")


def check_depth(where, depth: int, what: str = "joint hierarchy") -> None:
    if depth > MAX_DEPTH:
        raise InputError(f"{where}: the {what} is more than {MAX_DEPTH} levels deep (the limit)")


def check_values(where, arr, what: str = "value") -> None:
    """Refuse non-finite values or values beyond +-MAX_ABS_VALUE (they overflow later)."""
    import numpy as np
    a = np.asarray(arr, dtype=np.float64)
    bad = ~np.isfinite(a) | (np.abs(a) > MAX_ABS_VALUE)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"{where}: {what} {a[idx]:g} at index {idx} is beyond +-{MAX_ABS_VALUE:g} (the limit)")


def check_fps(where, fps) -> float:
    """``fps`` as a float inside [MIN_FPS, MAX_FPS], else InputError."""
    try:
        f = float(fps)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}: frame rate {fps!r} is not a number") from None
    if not (math.isfinite(f) and MIN_FPS <= f <= MAX_FPS):
        raise InputError(f"{where}: frame rate {f:g} fps is outside {MIN_FPS:g} to {MAX_FPS:g} fps")
    return f


def check_duration(where, seconds) -> None:
    s = float(seconds)
    if not math.isfinite(s) or s > MAX_DURATION_S:
        raise InputError(f"{where}: the animation lasts {s:g} s; the limit is {MAX_DURATION_S:g} s")


def check_frames(where, frames, joints: int = 1, fps=None) -> int:
    """Refuse a clip of ``frames`` x ``joints`` (and, with ``fps``, its duration) over the
    limits; returns ``frames`` as an int. Call it before allocating the clip's arrays."""
    try:
        n = float(frames)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{where}: frame count {frames!r} is not a number") from None
    if not math.isfinite(n) or n > MAX_FRAMES:
        raise InputError(f"{where}: {n:,.0f} frames; the limit is {MAX_FRAMES:,} frames per clip")
    n = int(n)
    if n * max(int(joints), 1) > MAX_SAMPLES:
        raise InputError(f"{where}: {n:,} frames x {joints} joints; the limit is {MAX_SAMPLES:,} joint samples per clip")
    if fps is not None and n > 1:
        check_duration(where, (n - 1) / float(fps))
    return n
