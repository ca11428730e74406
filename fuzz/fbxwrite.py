"""A binary FBX writer for tests and the fuzzer: serialises an ``interchange.fbxbinary`` node
tree (as read, then edited) back to FBX 7.4, so a test can give Blender's FBX importer (the
reference) and the reader the same edited file, and the fuzzer can mutate a file's structure.
Not part of the package: the tool does not write FBX."""
from __future__ import annotations

import struct
import zlib

import numpy as np

from usdinbetween.interchange.fbxbinary import MAGIC, Node

_SCALAR = {"Y": "<h", "C": "<?", "I": "<i", "F": "<f", "D": "<d", "L": "<q"}
_ARRAY = {"f": "<f4", "d": "<f8", "l": "<i8", "i": "<i4", "b": "u1"}


def _prop(code: str, v) -> bytes:
    if code in _SCALAR:
        return code.encode() + struct.pack(_SCALAR[code], v)
    if code in _ARRAY:
        a = np.ascontiguousarray(np.asarray(v, dtype=_ARRAY[code])).tobytes()
        z = zlib.compress(a)
        return code.encode() + struct.pack("<III", len(v), 1, len(z)) + z
    b = v.encode("utf-8") if code == "S" else bytes(v)
    return code.encode() + struct.pack("<I", len(b)) + b


def _node(n: Node, off: int) -> bytes:
    name = n.name.encode()
    props = b"".join(_prop(c, v) for c, v in zip(n.codes, n.props))
    head_len = 13 + len(name)
    body, p = b"", off + head_len + len(props)
    for c in n.children:
        b = _node(c, p)
        body, p = body + b, p + len(b)
    if n.children or not n.props:
        body += b"\0" * 13
    end = off + head_len + len(props) + len(body)
    return struct.pack("<IIIB", end, len(n.props), len(props), len(name)) + name + props + body


def write(root: Node, version: int = 7400) -> bytes:
    out = bytearray(MAGIC + b"\x1a\x00" + struct.pack("<I", version))
    for c in root.children:
        out += _node(c, len(out))
    out += b"\0" * 13
    return bytes(out)


_LABELS = {"Vector3D": "Vector", "int": "Integer", "double": "Number", "enum": "", "bool": ""}


def p70(name: str, kind: str, values, codes: str) -> Node:
    """A Properties70 ``P`` record as FBX writes one: name, type, label, flags, values."""
    return Node("P", [name, kind, _LABELS.get(kind, ""), "", *values], codes="SSSS" + codes)


def set_p70(node: Node, rec: Node) -> None:
    props = node.find("Properties70")
    if props is None:
        props = Node("Properties70", [], codes="")
        node.children.append(props)
    props.children = [c for c in props.children if not (c.props and c.props[0] == rec.props[0])] + [rec]
