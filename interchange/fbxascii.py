"""The node tree of an ASCII FBX file (version 7), the same tree :mod:`fbxbinary` reads.

An ASCII FBX is ``; comment`` lines and records ``Name: value, value, ... { children }``;
values are numbers, ``"strings"`` and bare words (``Shading: Y``); an array is
``*N { a: v, v, ... }``, its values running over as many lines as it needs. Object names are
written ``"Class::Name"`` where the binary form has ``"Name\\x00\\x01Class"``: they are turned into
the binary form, so one scene reader serves both.
"""
from __future__ import annotations

import re

import numpy as np

from . import limits
from .errors import InputError
from .fbxbinary import MAX_NESTING, Node

_TOKEN = re.compile(r"""
    (?P<space>[ \t\r]+) | (?P<newline>\n) | (?P<comment>;[^\n]*) |
    (?P<key>[A-Za-z_][\w|.\-]*)[ \t]*: |
    (?P<string>"[^"\n]*") |
    (?P<number>[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|inf|nan)) |
    (?P<star>\*\d+) | (?P<open>\{) | (?P<close>\}) | (?P<comma>,) |
    (?P<word>[A-Za-z_][\w.\-]*)
""", re.VERBOSE)
_CLASS_NAME = re.compile(r"^([A-Za-z]+)::(.*)$", re.DOTALL)
_INT = re.compile(r"^[-+]?\d+$")


def is_ascii_fbx(head: bytes) -> bool:
    return head.lstrip(b"\xef\xbb\xbf").lstrip().startswith(b"; FBX")


def _value(kind: str, text: str):
    if kind == "string":
        s = text[1:-1].replace("&quot;", '"')
        m = _CLASS_NAME.match(s)
        return (f"{m.group(2)}\x00\x01{m.group(1)}" if m else s), "S"
    if kind == "number":
        if _INT.match(text):
            return int(text), "L"
        return float(text), "D"
    return text, "S"          # a bare word: Y, T, W ...


def parse(text: str, where) -> tuple[int, Node]:
    """(version, root node) of an ASCII FBX document; InputError naming the line otherwise."""
    tokens = []
    pos, line = 0, 1
    for m in _TOKEN.finditer(text):
        if m.start() != pos:
            break
        pos = m.end()
        kind = m.lastgroup
        if kind == "newline":
            line += 1
        elif kind not in ("space", "comment"):
            tokens.append((kind, m.group("key") if kind == "key" else m.group(0), line))
    if pos != len(text):
        bad = text[pos:pos + 20].splitlines()[0] if text[pos:pos + 20] else ""
        raise InputError(f"{where}:{line}: not ASCII FBX syntax at {bad!r}")
    root = Node("", [])
    stack = [root]
    i, n = 0, len(tokens)

    def fail(k, what):
        raise InputError(f"{where}:{tokens[min(k, n - 1)][2] if n else 1}: {what}")

    while i < n:
        kind, tok, ln = tokens[i]
        if kind == "close":
            if len(stack) == 1:
                fail(i, "a '}' that closes nothing")
            stack.pop()
            i += 1
            continue
        if kind != "key":
            fail(i, f"a value {tok!r} where a record name was expected")
        node = Node(tok, [])
        codes = []
        i += 1
        while i < n and tokens[i][0] in ("string", "number", "word", "comma", "star"):
            k2, t2, _ = tokens[i]
            if k2 == "star":                       # *N { a: v, ... }
                count = int(t2[1:])
                limits.check_buffer_size(where, count * 8, f"an FBX array of {count:,} values")
                if i + 2 >= n or tokens[i + 1][0] != "open" or tokens[i + 2][:2] != ("key", "a"):
                    fail(i, f"array {tok!r}: '*{count}' not followed by '{{ a:'")
                i += 3
                vals = []
                while i < n and tokens[i][0] in ("number", "comma"):
                    if tokens[i][0] == "number":
                        vals.append(tokens[i][1])
                    i += 1
                if i >= n or tokens[i][0] != "close":
                    fail(i, f"array {tok!r} is not closed by '}}'")
                i += 1
                if len(vals) != count:
                    fail(i - 1, f"array {tok!r} says {count} values and holds {len(vals)}")
                ints = all(_INT.match(v) for v in vals)
                arr = None
                if ints:
                    try:
                        arr = np.array([int(v) for v in vals], dtype=np.int64)
                    except OverflowError:        # past int64: read as floats (and refused where ids are meant)
                        arr = None
                node.props.append(arr if arr is not None else np.array([float(v) for v in vals], dtype=np.float64))
                codes.append("l" if arr is not None else "d")
                continue
            if k2 != "comma":
                v, c = _value(k2, t2)
                node.props.append(v)
                codes.append(c)
            i += 1
        node.codes = "".join(codes)
        stack[-1].children.append(node)
        if i < n and tokens[i][0] == "open":
            if len(stack) > MAX_NESTING:
                fail(i, f"records nested more than {MAX_NESTING} deep")
            stack.append(node)
            i += 1
    if len(stack) != 1:
        raise InputError(f"{where}: record {stack[-1].name!r} is not closed (the file is cut short?)")
    head = text.lstrip("\ufeff").lstrip().splitlines()[0] if text.strip() else ""
    m = re.match(r";\s*FBX\s+(\d+)\.(\d+)", head)
    version = int(m.group(1)) * 1000 + int(m.group(2)) * 100 if m else 0
    hdr = root.find("FBXHeaderExtension")
    fv = hdr.find("FBXVersion") if hdr is not None else None
    if fv is not None and fv.props and isinstance(fv.props[0], int):
        version = fv.props[0]
    return version, root
