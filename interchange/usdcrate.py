"""A plausibility check of USD's binary "crate" layers (.usdc, and the .usdc inside a .usdz)
before USD opens them.

USD sizes its buffers from counts stored in the file and checks them against the file's
length only afterwards, so a 25 KB file whose table of contents claims 57 million sections
makes it allocate 1.8 GB before it reports "Read out-of-bounds". This reads the fixed
layout (pxr/usd/sdf/crateFile.cpp: an 88-byte bootstrap with the table of contents'
offset; the table: a section count, then per section a 16-byte name, start and size) and
the TOKENS section's header, and refuses what cannot be a crate file. Pure Python.
"""
from __future__ import annotations

import struct
from pathlib import Path

from .errors import InputError

MAGIC = b"PXR-USDC"
BOOTSTRAP = 88
MAX_SECTIONS = 64            # USD writes 6 (TOKENS, STRINGS, FIELDS, FIELDSETS, PATHS, SPECS)
LZ4_MAX_RATIO = 255          # the most an LZ4 block can expand


class _View:
    """``length`` bytes of an open file from ``base``, read on demand (a crate file is checked
    from its header, table of contents and TOKENS header only, not read whole)."""

    def __init__(self, f, base: int, length: int):
        self.f, self.base, self.length = f, base, length

    def read(self, off: int, n: int) -> bytes:
        if off < 0 or off + n > self.length:
            return b""
        self.f.seek(self.base + off)
        return self.f.read(n)


def _check_crate(v: _View, where: str) -> None:
    """InputError unless the crate file in ``v`` has a table of contents inside it and a
    TOKENS section whose counts fit it. No-op for data that is not a crate file."""
    if v.read(0, len(MAGIC)) != MAGIC:
        return
    n = v.length

    def bad(why: str):
        raise InputError(f"{where}: damaged USD binary (crate) file: {why}")

    if n < BOOTSTRAP + 8:
        bad(f"{n} bytes, shorter than its header")
    head = v.read(0, 24)
    toc = struct.unpack_from("<q", head, 16)[0]
    if not BOOTSTRAP <= toc <= n - 8:
        bad(f"the table of contents is at byte {toc}, outside the file's {n} bytes")
    count = struct.unpack_from("<Q", v.read(toc, 8))[0]
    if count > MAX_SECTIONS or toc + 8 + 32 * count > n:
        bad(f"the table of contents claims {count} sections")
    table = v.read(toc + 8, 32 * count)
    for i in range(count):
        name = table[32 * i:32 * i + 16].split(b"\0", 1)[0].decode("ascii", "replace")
        start, size = struct.unpack_from("<qq", table, 32 * i + 16)
        if start < BOOTSTRAP or size < 0 or start + size > toc:
            bad(f"section {name!r} claims bytes {start} to {start + size}, outside the data before the table of contents")
        if name == "TOKENS" and size >= 24 and head[9] >= 4:       # version 0.4+: compressed tokens
            num, raw, packed = struct.unpack_from("<QQQ", v.read(start, 24))
            if packed > size - 24 or raw > LZ4_MAX_RATIO * packed + 64 or num > raw:
                bad(f"the TOKENS section claims {num} tokens in {raw} bytes from {packed} compressed bytes in a "
                    f"{size}-byte section")


def check_crate_file(path) -> None:
    """The crate check for a .usdc / .usd file, or for every crate layer in a
    .usdz package (its members found the way USD finds them: local headers one after the
    other from the start; a .usdz is an uncompressed zip, and neither the CRCs nor the
    central directory are consulted, so a damaged package is checked, not skipped).
    Unreadable files are left to the reader to report."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            size = f.seek(0, 2)
            whole = _View(f, 0, size)
            head = whole.read(0, len(MAGIC))
            if head == MAGIC:
                _check_crate(whole, str(path))
            elif p.suffix.lower() == ".usdz" and head.startswith(b"PK\x03\x04"):
                off = 0
                while off + 30 <= size and whole.read(off, 4) == b"PK\x03\x04":
                    _, _, _, _, _, _, csize, _, nlen, xlen = struct.unpack_from("<HHHHHIIIHH", whole.read(off + 4, 26))
                    name = whole.read(off + 30, nlen).decode("utf-8", "replace")
                    start = off + 30 + nlen + xlen
                    if name.lower().endswith((".usdc", ".usd")):
                        _check_crate(_View(f, start, max(0, min(csize, size - start))), f"{path}[{name}]")
                    off = start + csize
    except OSError:
        return
