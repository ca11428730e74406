"""The node tree of a binary FBX file (versions 7.1 to 7.7), read without the FBX SDK.

A binary FBX is a 27-byte header (``Kaydara FBX Binary  \\0``, 0x1A 0x00, a uint32 version)
and a list of node records. A record is its end offset, property count and property bytes
(uint32 each, uint64 from version 7500), a name, the properties (one type code each: Y C I F
D L scalars, f d l i b arrays, raw or zlib-deflated, S strings, R raw bytes) and, up to its
end offset, its child records closed by a null record. Every size is checked against the
file before it is used, and an array is inflated to no more than its stated length.
"""
from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from . import limits
from .errors import InputError

MAGIC = b"Kaydara FBX Binary  \x00"
MIN_VERSION, MAX_VERSION = 7100, 7700
MAX_NESTING = 64

_SCALARS = {b"Y": "<h", b"C": "<?", b"I": "<i", b"F": "<f", b"D": "<d", b"L": "<q"}
_ARRAYS = {b"f": np.dtype("<f4"), b"d": np.dtype("<f8"), b"l": np.dtype("<i8"), b"i": np.dtype("<i4"),
           b"b": np.dtype("u1")}


@dataclass
class Node:
    name: str
    props: list
    children: list = field(default_factory=list)
    codes: str = ""          # each property's FBX type code, in order (Y C I F D L f d l i b S R)

    def find(self, name: str) -> "Node | None":
        return next((c for c in self.children if c.name == name), None)

    def find_all(self, name: str) -> list:
        return [c for c in self.children if c.name == name]


def is_binary_fbx(head: bytes) -> bool:
    return head.startswith(MAGIC)


def parse(raw: bytes, where) -> tuple[int, Node]:
    """(version, root node whose children are the file's top-level records)."""
    if not raw.startswith(MAGIC) or len(raw) < 27:
        raise InputError(f"{where}: not a binary FBX file (no 'Kaydara FBX Binary' header)")
    version = struct.unpack_from("<I", raw, 23)[0]
    if not MIN_VERSION <= version <= MAX_VERSION:
        raise InputError(f"{where}: FBX version {version / 1000:.1f}; versions {MIN_VERSION / 1000:.1f} to "
                         f"{MAX_VERSION / 1000:.1f} are read (export FBX 2011 or newer)")
    reader = _Reader(raw, version, where)
    root = Node("", [])
    off = 27
    while off < len(raw):
        node, off = reader.node(off, 0)
        if node is None:
            break
        root.children.append(node)
    return version, root


class _Reader:
    def __init__(self, raw: bytes, version: int, where):
        self.raw, self.where = raw, where
        self.wide = version >= 7500
        self.head = struct.Struct("<QQQB" if self.wide else "<IIIB")

    def fail(self, off: int, what: str):
        raise InputError(f"{self.where}: corrupt FBX at byte {off:,}: {what}")

    def node(self, off: int, depth: int):
        raw = self.raw
        if off + self.head.size > len(raw):
            # some writers end the top-level list at the file's end without a null record
            return None, len(raw)
        end, nprops, plen, nlen = self.head.unpack_from(raw, off)
        if end == 0:
            return None, off + self.head.size
        if depth > MAX_NESTING:
            self.fail(off, f"records nested more than {MAX_NESTING} deep")
        p = off + self.head.size
        if not (p + nlen + plen <= end <= len(raw)):
            self.fail(off, f"a record that ends at byte {end:,}, outside its file of {len(raw):,} bytes")
        name = raw[p:p + nlen].decode("utf-8", "replace")
        p += nlen
        stop = p + plen
        props, codes = [], []
        for _ in range(nprops):
            if p >= stop:
                self.fail(p, f"record {name!r} lists more properties than its {plen} bytes hold")
            codes.append(raw[p:p + 1].decode("latin-1"))
            v, p = self.prop(p, stop)
            props.append(v)
        node = Node(name, props, codes="".join(codes))
        p = stop
        while p < end:
            child, p = self.node(p, depth + 1)
            if child is None:
                break
            node.children.append(child)
        return node, end

    def prop(self, p: int, stop: int):
        raw = self.raw
        code = raw[p:p + 1]
        p += 1
        if code in _SCALARS:
            fmt = _SCALARS[code]
            n = struct.calcsize(fmt)
            if p + n > stop:
                self.fail(p, "a property past its record")
            return struct.unpack_from(fmt, raw, p)[0], p + n
        if code in _ARRAYS:
            if p + 12 > stop:
                self.fail(p, "an array property past its record")
            count, encoding, size = struct.unpack_from("<III", raw, p)
            p += 12
            if p + size > stop:
                self.fail(p, f"an array of {size:,} bytes past its record")
            dt = _ARRAYS[code]
            want = count * dt.itemsize
            limits.check_buffer_size(self.where, want, f"an FBX array of {count:,} values")
            data = raw[p:p + size]
            if encoding == 1:
                z = zlib.decompressobj()
                try:
                    data = z.decompress(data, want)
                    if not z.eof and not z.unconsumed_tail:
                        data += z.flush()
                except zlib.error as e:
                    self.fail(p, f"an array that does not inflate ({e})")
                if z.unconsumed_tail or not z.eof:
                    self.fail(p, f"an array that inflates past its {count:,} values")
            elif encoding != 0:
                self.fail(p, f"an array of unknown encoding {encoding}")
            if len(data) != want:
                self.fail(p, f"an array of {count:,} values holding {len(data):,} bytes")
            return np.frombuffer(data, dtype=dt).copy(), p + size
        if code in (b"S", b"R"):
            if p + 4 > stop:
                self.fail(p, "a string property past its record")
            n = struct.unpack_from("<I", raw, p)[0]
            p += 4
            if p + n > stop:
                self.fail(p, f"a string of {n:,} bytes past its record")
            b = raw[p:p + n]
            return (b.decode("utf-8", "replace") if code == b"S" else bytes(b)), p + n
        self.fail(p - 1, f"a property of unknown type {code!r}")
