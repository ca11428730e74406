"""BVH reader and writer: any hierarchy, 3 or 6 channels per joint, any Euler order
per joint (read from each CHANNELS line), End Sites kept, frame time -> fps."""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from . import quat
from .clip import Clip
from .errors import InputError
from .fileio import atomic_open
from .skeleton import Skeleton

_ROT = {"xrotation": "x", "yrotation": "y", "zrotation": "z"}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}
LAFAN1_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
LAFAN1_JOINT_CHANNELS = ["Zrotation", "Yrotation", "Xrotation"]


class _Tokens:
    def __init__(self, text: str, path: str):
        self.path = path
        self.items = [(m.group(0), text.count("\n", 0, m.start()) + 1) for m in re.finditer(r"\S+", text)]
        self.i = 0

    def next(self, what: str) -> tuple[str, int]:
        if self.i >= len(self.items):
            raise InputError(f"{self.path}: unexpected end of file in the HIERARCHY (expected {what}); is MOTION missing?")
        tok = self.items[self.i]
        self.i += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(word)
        if tok.upper() != word.upper():
            raise InputError(f"{self.path}:{line}: expected {word!r}, found {tok!r}")
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise InputError(f"{self.path}:{line}: expected a number for {what}, found {tok!r}") from None


def _parse_hierarchy(text: str, path: str):
    toks = _Tokens(text, path)
    toks.expect("HIERARCHY")
    names, parents, offsets, channels, end_sites = [], [], [], [], {}

    def joint(parent: int, keyword_line: int):
        name, line = toks.next("a joint name")
        if name in names:
            raise InputError(f"{path}:{line}: duplicate joint name {name!r}")
        j = len(names)
        names.append(name)
        parents.append(parent)
        toks.expect("{")
        toks.expect("OFFSET")
        offsets.append([toks.number(f"the OFFSET of {name}") for _ in range(3)])
        line = toks.expect("CHANNELS")
        count = toks.number(f"the channel count of {name}")
        if count not in (0, 3, 6) and not (1 <= count <= 9 and count == int(count)):
            raise InputError(f"{path}:{line}: joint {name!r} has {count} channels")
        chans = [toks.next(f"a channel name of {name}")[0] for _ in range(int(count))]
        for c in chans:
            if c.lower() not in _ROT and c.lower() not in _POS:
                raise InputError(f"{path}:{line}: joint {name!r} has unknown channel {c!r}")
        if sum(c.lower() in _ROT for c in chans) not in (0, 3):
            raise InputError(f"{path}:{line}: joint {name!r} needs 0 or 3 rotation channels, has {chans}")
        channels.append(chans)
        while True:
            tok, line = toks.next(f"JOINT, End Site or '}}' in {name}")
            up = tok.upper()
            if up == "}":
                return
            if up == "JOINT":
                joint(j, line)
            elif up == "END":
                toks.expect("Site")
                toks.expect("{")
                toks.expect("OFFSET")
                end_sites.setdefault(j, []).append(np.array([toks.number("an End Site OFFSET") for _ in range(3)]))
                toks.expect("}")
            else:
                raise InputError(f"{path}:{line}: unexpected {tok!r} in joint {name!r}")

    line = toks.expect("ROOT")
    joint(-1, line)
    while toks.i < len(toks.items) and toks.items[toks.i][0].upper() == "ROOT":
        raise InputError(f"{path}:{toks.items[toks.i][1]}: several ROOT hierarchies are not supported")
    return names, parents, offsets, channels, end_sites


def _parse_motion(body: str, path: str, first_line: int, n_channels: int):
    lines = body.split("\n")
    header = []
    i = 0
    while len(header) < 2 and i < len(lines):
        if lines[i].strip():
            header.append((lines[i].strip(), first_line + i))
        i += 1
    if len(header) < 2:
        raise InputError(f"{path}: MOTION section lacks 'Frames:' and 'Frame Time:' lines")
    (fr, fr_line), (ft, ft_line) = header
    m = re.fullmatch(r"Frames:\s*(\S+)", fr, re.I)
    if not m or not m.group(1).isdigit():
        raise InputError(f"{path}:{fr_line}: expected 'Frames: N', found {fr[:40]!r}")
    n_frames = int(m.group(1))
    m = re.fullmatch(r"Frame\s+Time:\s*(\S+)", ft, re.I)
    try:
        frame_time = float(m.group(1)) if m else float("nan")
    except ValueError:
        frame_time = float("nan")
    if not (frame_time > 0):
        raise InputError(f"{path}:{ft_line}: expected a positive 'Frame Time: seconds', found {ft[:40]!r}")
    if n_frames == 0:
        raise InputError(f"{path}: the BVH has zero frames")
    data_start = i
    rows = lines[data_start:]
    while rows and not rows[-1].strip():
        rows.pop()
    try:
        values = np.loadtxt(io.StringIO("\n".join(rows)), dtype=np.float64, ndmin=2) if rows else np.zeros((0, n_channels))
        ok = values.shape[1] == n_channels if values.size else n_channels == 0
    except ValueError:
        ok = False
    if not ok:
        for k, row in enumerate(rows):
            parts = row.split()
            lineno = first_line + data_start + k
            if not parts:
                raise InputError(f"{path}:{lineno}: empty line inside the frame data")
            if len(parts) != n_channels:
                raise InputError(f"{path}:{lineno}: frame line has {len(parts)} values, the hierarchy declares {n_channels} channels")
            for p in parts:
                try:
                    float(p)
                except ValueError:
                    raise InputError(f"{path}:{lineno}: non-numeric value {p!r} in frame data") from None
        raise InputError(f"{path}: cannot parse the frame data")
    if values.shape[0] != n_frames:
        raise InputError(f"{path}: header says {n_frames} frames but {values.shape[0]} frame lines follow (truncated file?)")
    if not np.isfinite(values).all():
        r, c = np.argwhere(~np.isfinite(values))[0]
        raise InputError(f"{path}:{first_line + data_start + r}: non-finite value in channel {c + 1}")
    return values, frame_time


def read_bvh(path, text: str | None = None) -> Clip:
    """Read a BVH file into a Clip (rotations w-first, translations in file units)."""
    path = str(path)
    if text is None:
        try:
            raw = Path(path).read_bytes()
        except OSError as e:
            raise InputError(f"{path}: cannot read ({e.strerror})") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    m = re.search(r"^\s*MOTION\s*$", text, re.M)
    if not m:
        if not text.lstrip().upper().startswith("HIERARCHY"):
            raise InputError(f"{path}: not a BVH file (no HIERARCHY at the start)")
        raise InputError(f"{path}: no MOTION section (truncated BVH?)")
    names, parents, offsets, channels, end_sites = _parse_hierarchy(text[:m.start()], path)
    motion_line = text.count("\n", 0, m.end()) + 1  # line of "MOTION"; the body starts with its newline
    n_ch = sum(len(c) for c in channels)
    values, frame_time = _parse_motion(text[m.end():], path, motion_line, n_ch)
    T, J = values.shape[0], len(names)
    offsets = np.array(offsets, dtype=np.float64)
    rot = np.empty((T, J, 4))
    pos = np.repeat(offsets[None], T, axis=0)
    col = 0
    for j, chans in enumerate(channels):
        rcols, order = [], ""
        for k, c in enumerate(chans):
            lc = c.lower()
            if lc in _POS:
                pos[:, j, _POS[lc]] = values[:, col + k]
            else:
                rcols.append(col + k)
                order += _ROT[lc]
        if order:
            rot[:, j] = quat.from_euler(values[:, rcols], order, degrees=True)
        else:
            rot[:, j] = [1.0, 0.0, 0.0, 0.0]
        col += len(chans)
    skel = Skeleton(names=names, parents=parents, offsets=offsets, name=Path(path).stem,
                    end_sites=end_sites, channels=channels)
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) < 1e-3 * fps:
        fps = float(round(fps))
    return Clip(skel, quat.unroll(rot, axis=0), pos, fps=fps, name=Path(path).stem, source=path)


def _default_channels(skeleton: Skeleton) -> list[list[str]]:
    return [list(LAFAN1_ROOT_CHANNELS) if j == 0 else list(LAFAN1_JOINT_CHANNELS) for j in range(len(skeleton))]


def bvh_text(clip: Clip, channels: list[list[str]] | None = None, precision: int = 6) -> str:
    skel = clip.skeleton
    if channels is None and skel.channels is None:
        channels = _default_channels(skel)
        # Joints whose translation is animated need position channels to keep it.
        for j in range(1, len(skel)):
            if not np.allclose(clip.positions[:, j], skel.offsets[j], atol=1e-7):
                channels[j] = LAFAN1_ROOT_CHANNELS[:3] + channels[j]
    channels = channels or skel.channels
    if len(channels) != len(skel):
        raise InputError(f"{clip.source or 'clip'}: {len(channels)} channel lists for {len(skel)} joints")
    clip.check_finite()
    out = ["HIERARCHY"]
    children = [[] for _ in skel.names]
    for j, p in enumerate(skel.parents):
        if p >= 0:
            children[p].append(j)
    fmt = f"{{:.{precision}f}}"

    def emit(j: int, depth: int):
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skel.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET " + " ".join(fmt.format(v) for v in skel.offsets[j]))
        out.append(f"{ind}\tCHANNELS {len(channels[j])} " + " ".join(channels[j]))
        for c in children[j]:
            emit(c, depth + 1)
        for es in skel.end_sites.get(j, []):
            out.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET " + " ".join(fmt.format(v) for v in es), f"{ind}\t}}"])
        out.append(f"{ind}}}")

    emit(0, 0)
    T = clip.num_frames
    cols = []
    for j, chans in enumerate(channels):
        order = "".join(_ROT[c.lower()] for c in chans if c.lower() in _ROT)
        eul = quat.to_euler(clip.rotations[:, j], order, degrees=True) if order else None
        r = 0
        for c in chans:
            lc = c.lower()
            if lc in _POS:
                cols.append(clip.positions[:, j, _POS[lc]])
            else:
                cols.append(eul[:, r])
                r += 1
    data = np.stack(cols, axis=1) if cols else np.zeros((T, 0))
    out.append("MOTION")
    out.append(f"Frames: {T}")
    out.append(f"Frame Time: {1.0 / clip.fps:.8f}")
    buf = io.StringIO()
    np.savetxt(buf, data, fmt=f"%.{precision}f", delimiter=" ")
    return "\n".join(out) + "\n" + buf.getvalue()


def write_bvh(clip: Clip, path, channels: list[list[str]] | None = None, precision: int = 6) -> None:
    """Write a Clip as BVH (atomically). Channels default to the skeleton's own (when it
    was read from BVH), else LaFAN1's layout: root XYZ position + ZYX rotation, joints ZYX."""
    text = bvh_text(clip, channels, precision)
    with atomic_open(path, "w", newline="\n") as f:
        f.write(text)
