"""BVH reader and writer: any hierarchy, 3 or 6 channels per joint, any Euler order
per joint (read from each CHANNELS line), End Sites kept, frame time -> fps.

The reader is linear in the file size (tokens carry their offset; a line number is only
counted for an error message) and walks the hierarchy without recursion; limits
(interchange/limits.py) are checked before the frame data is allocated. A joint's
rotation channels must name three different axes (``Zrotation Zrotation Xrotation`` is
refused: it cannot round-trip), and no position channel may repeat."""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from . import limits, quat
from .clip import Clip
from .errors import InputError
from .fileio import atomic_open
from .skeleton import Skeleton

_ROT = {"xrotation": "x", "yrotation": "y", "zrotation": "z"}
_POS = {"xposition": 0, "yposition": 1, "zposition": 2}
LAFAN1_ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
LAFAN1_JOINT_CHANNELS = ["Zrotation", "Yrotation", "Xrotation"]
_TOKEN = re.compile(r"\S+")


class _Tokens:
    """Whitespace-separated tokens with their offsets; line numbers on demand."""

    def __init__(self, text: str, path: str):
        self.path = path
        self.text = text
        self._it = _TOKEN.finditer(text)
        self._peek = None
        self.pos = 0

    def line(self, pos: int | None = None) -> int:
        return self.text.count("\n", 0, self.pos if pos is None else pos) + 1

    def _pull(self):
        if self._peek is None:
            self._peek = next(self._it, False)
        return self._peek

    def peek(self) -> str | None:
        m = self._pull()
        return m.group(0) if m else None

    def next(self, what: str) -> str:
        m = self._pull()
        if not m:
            raise InputError(f"{self.path}: unexpected end of file in the HIERARCHY (expected {what}); is MOTION missing?")
        self._peek = None
        self.pos = m.start()
        return m.group(0)

    def name(self, what: str) -> str:
        """A joint name: the rest of the line from the next token, so names with spaces
        (3ds Max Biped's ``Bip01 L Thigh``) stay whole; a ``{`` ending the line is left for
        the caller."""
        m = self._pull()
        if not m:
            self.next(what)
        start = m.start()
        end = self.text.find("\n", start)
        end = len(self.text) if end < 0 else end
        name = self.text[start:end].rstrip()
        if name.endswith("{"):
            name = name[:-1].rstrip()
            end = self.text.rindex("{", start, end)
        self.pos = start
        self._it = _TOKEN.finditer(self.text, end)
        self._peek = None
        if not name:
            raise InputError(f"{self.path}:{self.line()}: expected {what}, found '{{'")
        return name

    def expect(self, word: str) -> int:
        tok = self.next(word)
        if tok.upper() != word.upper():
            raise InputError(f"{self.path}:{self.line()}: expected {word!r}, found {tok[:40]!r}")
        return self.pos

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise InputError(f"{self.path}:{self.line()}: expected a number for {what}, found {tok[:40]!r}") from None
        if not np.isfinite(v):
            raise InputError(f"{self.path}:{self.line()}: {what} is {tok[:40]!r}, not a finite number")
        return v


def _check_channels(path: str, name: str, chans: list[str], line: int) -> None:
    rot = [c.lower() for c in chans if c.lower() in _ROT]
    pos = [c.lower() for c in chans if c.lower() in _POS]
    if len(rot) not in (0, 3):
        raise InputError(f"{path}:{line}: joint {name!r} needs 0 or 3 rotation channels, has {chans}")
    if len(set(rot)) != len(rot):
        raise InputError(f"{path}:{line}: joint {name!r} repeats a rotation axis in {chans}; "
                         "the three rotation channels must be X, Y and Z in some order")
    if len(set(pos)) != len(pos):
        raise InputError(f"{path}:{line}: joint {name!r} repeats a position channel in {chans}")


def _parse_hierarchy(text: str, path: str):
    toks = _Tokens(text, path)
    toks.expect("HIERARCHY")
    names, parents, offsets, channels, end_sites = [], [], [], [], {}
    seen: set[str] = set()
    toks.expect("ROOT")
    stack: list[int] = []       # open joints, innermost last (no recursion: any depth is linear)
    parent = -1
    while True:
        # a JOINT/ROOT keyword was just read: the joint's header follows
        name = toks.name("a joint name")
        if name in seen:
            raise InputError(f"{path}:{toks.line()}: duplicate joint name {name[:80]!r}")
        j = len(names)
        limits.check_joints(path, j + 1)
        limits.check_depth(path, len(stack) + 1)
        seen.add(name)
        names.append(name)
        parents.append(parent)
        toks.expect("{")
        toks.expect("OFFSET")
        offsets.append([toks.number(f"the OFFSET of {name[:80]}") for _ in range(3)])
        toks.expect("CHANNELS")
        count = toks.number(f"the channel count of {name[:80]}")
        line_pos = toks.pos
        if count != int(count) or not 0 <= count <= 6:
            raise InputError(f"{path}:{toks.line()}: joint {name[:80]!r} has {count:g} channels (0 to 6 expected)")
        chans = [toks.next(f"a channel name of {name[:80]}") for _ in range(int(count))]
        for c in chans:
            if c.lower() not in _ROT and c.lower() not in _POS:
                raise InputError(f"{path}:{toks.line(line_pos)}: joint {name[:80]!r} has unknown channel {c[:40]!r}")
        _check_channels(path, name, chans, toks.line(line_pos))
        channels.append(chans)
        stack.append(j)
        # the joint's body: children, End Sites, and closing braces
        while True:
            tok = toks.next(f"JOINT, End Site or '}}' in {names[stack[-1]][:80]}")
            up = tok.upper()
            if up == "}":
                stack.pop()
                if not stack:
                    if toks.peek() is not None and toks.peek().upper() == "ROOT":
                        toks.next("ROOT")
                        raise InputError(f"{path}:{toks.line()}: several ROOT hierarchies are not supported")
                    return names, parents, offsets, channels, end_sites
                continue
            if up == "JOINT":
                parent = stack[-1]
                break
            if up == "END":
                toks.expect("Site")
                toks.expect("{")
                toks.expect("OFFSET")
                end_sites.setdefault(stack[-1], []).append(np.array([toks.number("an End Site OFFSET") for _ in range(3)]))
                toks.expect("}")
                continue
            raise InputError(f"{path}:{toks.line()}: unexpected {tok[:40]!r} in joint {names[stack[-1]][:80]!r}")


def _parse_motion(body: str, path: str, first_line: int, n_channels: int, n_joints: int):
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
    if not (frame_time > 0) or not np.isfinite(frame_time):
        raise InputError(f"{path}:{ft_line}: expected a positive 'Frame Time: seconds', found {ft[:40]!r}")
    limits.check_fps(f"{path}:{ft_line}: Frame Time {frame_time:g} s", 1.0 / frame_time)
    if n_frames == 0:
        raise InputError(f"{path}: the BVH has zero frames")
    limits.check_frames(f"{path}:{fr_line}", n_frames, n_joints, 1.0 / frame_time)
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
    big = np.abs(values) > limits.MAX_ABS_VALUE
    if big.any():
        r, c = np.argwhere(big)[0]
        raise InputError(f"{path}:{first_line + data_start + r}: value {values[r, c]:g} in channel {c + 1} is beyond "
                         f"+-{limits.MAX_ABS_VALUE:g} (the limit)")
    return values, frame_time


def read_bvh(path, text: str | None = None) -> Clip:
    """Read a BVH file into a Clip (rotations w-first, translations in file units)."""
    path = str(path)
    if text is None:
        try:
            limits.check_file_size(path, Path(path).stat().st_size)
            raw = Path(path).read_bytes()
        except OSError as e:
            raise InputError(f"{path}: cannot read ({e.strerror})") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
    limits.check_file_size(path, len(text))
    text = text.lstrip("\ufeff")  # a UTF-8 byte order mark
    m = re.search(r"^[ \t]*MOTION[ \t\r]*$", text, re.M)  # no \s: it spans lines (quadratic on blank runs)
    if not m:
        if not text.lstrip().upper().startswith("HIERARCHY"):
            raise InputError(f"{path}: not a BVH file (no HIERARCHY at the start)")
        raise InputError(f"{path}: no MOTION section (truncated BVH?)")
    names, parents, offsets, channels, end_sites = _parse_hierarchy(text[:m.start()], path)
    motion_line = text.count("\n", 0, m.end()) + 1  # line of "MOTION"; the body starts with its newline
    n_ch = sum(len(c) for c in channels)
    values, frame_time = _parse_motion(text[m.end():], path, motion_line, n_ch, len(names))
    T, J = values.shape[0], len(names)
    offsets = np.array(offsets, dtype=np.float64)
    if (np.abs(offsets) > limits.MAX_ABS_VALUE).any():
        j = int(np.argwhere(np.abs(offsets) > limits.MAX_ABS_VALUE)[0][0])
        raise InputError(f"{path}: the OFFSET of joint {names[j][:80]!r} is beyond +-{limits.MAX_ABS_VALUE:g} (the limit)")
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
    else:   # NTSC rates (23.976, 29.97, 59.94) written with a rounded frame time
        for ntsc in (24000 / 1001, 30000 / 1001, 60000 / 1001, 120000 / 1001):
            if abs(fps - ntsc) < 2e-6 * ntsc:
                fps = ntsc
    return Clip(skel, quat.unroll(rot, axis=0), pos, fps=fps, name=Path(path).stem, source=path)


def _default_channels(skeleton: Skeleton) -> list[list[str]]:
    return [list(LAFAN1_ROOT_CHANNELS) if j == 0 else list(LAFAN1_JOINT_CHANNELS) for j in range(len(skeleton))]


def bvh_names(names: list[str]) -> list[str]:
    """Joint names as a BVH line holds them (a name is the rest of its line): line breaks,
    tabs and other control characters and braces become '_', an empty name is ``joint<k>``,
    and names made equal so are told apart (an FBX or glTF name may hold any of these)."""
    out, seen = [], set()
    for k, n in enumerate(names):
        s = re.sub(r"[\x00-\x1f\x7f{}]", "_", str(n)).strip() or f"joint{k}"
        while s in seen:
            s = f"{s}_{k}"
        seen.add(s)
        out.append(s)
    return out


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
    dfs: list[int] = []  # the order the hierarchy is written in: the motion columns follow it
    names = bvh_names(skel.names)

    def emit(j: int, depth: int):
        dfs.append(j)
        ind = "\t" * depth
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {names[j]}")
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
    for j in dfs:
        chans = channels[j]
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
