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


def _ascii_value(code: str, v) -> str:
    if code in "SR":
        s = v if isinstance(v, str) else v.decode("latin-1")
        if "\x00\x01" in s:                                  # binary 'Name\0\1Class' -> ASCII 'Class::Name'
            name, cls = s.split("\x00\x01", 1)
            s = f"{cls}::{name}"
        return '"' + s.replace('"', "&quot;") + '"'
    if code in "FD":
        return repr(float(v))
    if code == "C":
        return "T" if v else "F"
    return str(int(v))


def write_ascii(root: Node, version: int = 7400, wrap: int = 12) -> str:
    """The node tree as ASCII FBX text (arrays over several lines, ``wrap`` values a line, as
    the SDK writes long ones)."""
    out = [f"; FBX {version // 1000}.{version % 1000 // 100}.0 project file", "; written by the usdinbetween tests", ""]

    def emit(n: Node, depth: int):
        tab = "\t" * depth
        scalars = [_ascii_value(c, v) for c, v in zip(n.codes, n.props) if c not in "fdlib"]
        arrays = [(c, v) for c, v in zip(n.codes, n.props) if c in "fdlib"]
        head = f"{tab}{n.name}: " + ", ".join(scalars)
        if arrays:
            c, v = arrays[0]
            vals = [repr(float(x)) if c in "fd" else str(int(x)) for x in np.asarray(v).ravel()]
            rows = [",".join(vals[k:k + wrap]) for k in range(0, len(vals), wrap)] or [""]
            out.append(f"{head}*{len(vals)} {{")
            out.append(f"{tab}\ta: " + (",\n" + tab + "\t").join(rows))
            out.append(f"{tab}}}")
            return
        if n.children or not n.props:
            out.append(head.rstrip() + " {")
            for c in n.children:
                emit(c, depth + 1)
            out.append(f"{tab}}}")
        else:
            out.append(head)

    for c in root.children:
        emit(c, 0)
    return "\n".join(out) + "\n"
