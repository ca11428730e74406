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


def check_crate_bytes(data: bytes, where: str) -> None:
    """InputError unless ``data`` (a whole crate file) has a table of contents inside it and a
    TOKENS section whose counts fit it. No-op for data that is not a crate file."""
    if not data.startswith(MAGIC):
        return
    n = len(data)

    def bad(why: str):
        raise InputError(f"{where}: damaged USD binary (crate) file: {why}")

    if n < BOOTSTRAP + 8:
        bad(f"{n} bytes, shorter than its header")
    toc = struct.unpack_from("<q", data, 16)[0]
    if not BOOTSTRAP <= toc <= n - 8:
        bad(f"the table of contents is at byte {toc}, outside the file's {n} bytes")
    count = struct.unpack_from("<Q", data, toc)[0]
    if count > MAX_SECTIONS or toc + 8 + 32 * count > n:
        bad(f"the table of contents claims {count} sections")
    for i in range(count):
        o = toc + 8 + 32 * i
        name = data[o:o + 16].split(b"\0", 1)[0].decode("ascii", "replace")
        start, size = struct.unpack_from("<qq", data, o + 16)
        if start < BOOTSTRAP or size < 0 or start + size > toc:
            bad(f"section {name!r} claims bytes {start} to {start + size}, outside the data before the table of contents")
        if name == "TOKENS" and size >= 24 and data[9] >= 4:       # version 0.4+: compressed tokens
            num, raw, packed = struct.unpack_from("<QQQ", data, start)
            if packed > size - 24 or raw > LZ4_MAX_RATIO * packed + 64 or num > raw:
                bad(f"the TOKENS section claims {num} tokens in {raw} bytes from {packed} compressed bytes in a "
                    f"{size}-byte section")


def check_crate_file(path) -> None:
    """:func:`check_crate_bytes` for a .usdc / .usd file, or for every crate layer in a
    .usdz package. Unreadable or unzippable files are left to the reader to report."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
            if head != MAGIC and not (p.suffix.lower() == ".usdz" and head.startswith(b"PK\x03\x04")):
                return
            f.seek(0)
            data = f.read()
    except OSError:
        return
    if data.startswith(MAGIC):
        check_crate_bytes(data, str(path))
        return
    for name, member in _stored_members(data):
        if name.lower().endswith((".usdc", ".usd")):
            check_crate_bytes(member, f"{path}[{name}]")


def _stored_members(data: bytes):
    """(name, bytes) of a .usdz package's files, read the way USD reads them: local file
    headers one after the other from the start (a .usdz is an uncompressed zip; the CRCs and
    the central directory are not consulted, so a damaged package is checked, not skipped)."""
    off = 0
    while data[off:off + 4] == b"PK\x03\x04" and off + 30 <= len(data):
        _, _, _, _, _, _, csize, _, nlen, xlen = struct.unpack_from("<HHHHHIIIHH", data, off + 4)
        name = data[off + 30:off + 30 + nlen].decode("utf-8", "replace")
        start = off + 30 + nlen + xlen
        yield name, data[start:start + csize]
        off = start + csize
