"""Fingerprints of a filled clip's frames, written beside its key list.

A file this tool wrote stores its key frames (the frames are all sampled, so the samples no
longer say which were authored). A tool that keeps that list (USD customData in Houdini or
Omniverse) may also let the animator change a pose between the keys; filled again, that pose
would be generated over. Each frame's CRC-32 of its samples as written (float32, the
attribute's own order) is stored too: a frame whose samples no longer match was edited, and
is read as a key.
"""
from __future__ import annotations

import zlib

import numpy as np


def frame_digests(*arrays: np.ndarray) -> np.ndarray:
    """(T,) int64: the CRC-32 of frame f's float32 values of every array (each (T, ...))."""
    T = len(arrays[0])
    return np.array([zlib.crc32(b"".join(np.ascontiguousarray(a[f], dtype=np.float32).tobytes() for a in arrays))
                     for f in range(T)], dtype=np.int64)


def edited_frames(stored, *arrays: np.ndarray) -> np.ndarray | None:
    """Boolean (T,) of the frames whose samples differ from the stored digests, or None where
    no usable digests are stored (another tool's file, or one resampled to another length)."""
    try:
        d = np.asarray(list(stored), dtype=np.int64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if not len(arrays) or d.size != len(arrays[0]):
        return None
    return frame_digests(*arrays) != d


def keep_edited(keys: np.ndarray, edited: np.ndarray | None, what: str, label) -> str | None:
    """Mark the edited frames that are not keys as keys (in place); the warning that says so,
    naming them as ``what`` ('time codes', 'frames') with ``label(frame)``, or None."""
    if edited is None or not (edited & ~keys).any():
        return None
    e = np.flatnonzero(edited & ~keys)
    keys[e] = True
    shown = ", ".join(label(int(f)) for f in e[:10]) + (" ..." if len(e) > 10 else "")
    return (f"{len(e)} frame(s) between the keys usdinbetween stored were edited since it wrote them ({what} {shown}): "
            "kept as keys")
