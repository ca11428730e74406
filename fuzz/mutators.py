"""Mutations of seed files: byte, token and structural (per format), all driven by one
``random.Random`` so that a case is reproduced from (seed, index) alone.

A mutation returns ``(files, pack, what)``: ``files`` {name: bytes} (the input first),
``pack`` None or "usdc" / "usdz" when the worker must turn the (mutated) text layer into
that binary form before the run, and ``what``, a short description for the report.
"""
from __future__ import annotations

import base64
import json
import random
import re
import struct

import numpy as np

INTERESTING_NUMBERS = ["0", "-0", "1", "-1", "2", "1.5", "1e308", "-1e308", "1e-320", "1e-300", "3e38", "-3e38",
                       "1e6", "1000000", "2000000", "1e9", "1e5", "100000", "4294967296", "2147483648",
                       "-2147483649", "nan", "NaN", "inf", "-inf", "Infinity", "0.000001", "99999999999999999999",
                       "1e400", "0x10", "7", "255", "65536"]
INTERESTING_FLOATS = [float("nan"), float("inf"), -float("inf"), 3e38, -3e38, 1e5, 1e9, 1e-40, 0.0, -0.0, 1.0,
                      -1.0, 2.0, 1e30]
INTERESTING_INTS = [0, 1, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0xFFFF, 0x10000, 12, 20, 1 << 24]
HOSTILE_STRINGS = ["", "x", "../outside.bin", "../../etc/passwd", "/etc/passwd", "http://example.invalid/a.bin",
                   "file:///etc/passwd", "data:application/octet-stream;base64,@@@", "data:,abc", "a\x00b.bin",
                   "%2e%2e/outside.bin", "C:\\\\x.bin", "\udcff", "\u202e", "ext.bin", "walk.usda"]
NON_UTF8 = [b"\xff", b"\xfe\xfe", b"\xc3\x28", b"\x80", b"\xed\xa0\x80", b"\x00"]
_TOKEN = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\w+|[^\w\s]")


# --------------------------------------------------------------------- generic

def byte_mutate(rng: random.Random, data: bytes, n_ops: int | None = None) -> tuple[bytes, str]:
    b = bytearray(data)
    ops = []
    for _ in range(n_ops or rng.randint(1, 4)):
        op = rng.choice(("flip", "insert", "delete", "dup", "truncate", "int32", "nonutf8"))
        if not b:
            b.extend(b"\x00")
        i = rng.randrange(len(b))
        if op == "flip":
            for _ in range(rng.randint(1, 8)):
                k = rng.randrange(len(b))
                b[k] ^= 1 << rng.randrange(8)
        elif op == "insert":
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        elif op == "delete":
            del b[i:i + rng.randint(1, 64)]
        elif op == "dup":
            j = min(len(b), i + rng.randint(1, 256))
            b[j:j] = b[i:j]
        elif op == "truncate":
            del b[rng.randrange(len(b) + 1):]
        elif op == "int32":
            i -= i % 4
            b[i:i + 4] = struct.pack("<I", rng.choice(INTERESTING_INTS))
        elif op == "nonutf8":
            b[i:i] = rng.choice(NON_UTF8)
        ops.append(op)
    return bytes(b), "bytes:" + ",".join(ops)


def token_mutate(rng: random.Random, data: bytes, n_ops: int | None = None) -> tuple[bytes, str]:
    toks = list(_TOKEN.finditer(data))
    if not toks:
        return byte_mutate(rng, data)
    edits = []  # (start, end, replacement)
    ops = []
    for _ in range(n_ops or rng.randint(1, 3)):
        m = rng.choice(toks)
        op = rng.choice(("number", "number", "swap", "delete", "dup", "nonutf8", "word"))
        if op == "number":
            nums = [t for t in toks if t.group(0)[:1].isdigit() or t.group(0)[:1] in b"+-."]
            m = rng.choice(nums) if nums else m
            edits.append((m.start(), m.end(), rng.choice(INTERESTING_NUMBERS).encode()))
        elif op == "swap":
            edits.append((m.start(), m.end(), rng.choice(toks).group(0)))
        elif op == "delete":
            edits.append((m.start(), m.end(), b""))
        elif op == "dup":
            edits.append((m.start(), m.end(), m.group(0) + b" " + m.group(0)))
        elif op == "nonutf8":
            edits.append((m.start(), m.start(), rng.choice(NON_UTF8)))
        else:
            edits.append((m.start(), m.end(), rng.choice((b"x", b"{", b"}", b"[", b"]", b"(", b")", b'"', b"@",
                                                            b"def", b"over", b"JOINT", b"End", b"MOTION", b"ROOT"))))
        ops.append(op)
    out = bytearray(data)
    for s, e, r in sorted(edits, key=lambda x: -x[0]):
        out[s:e] = r
    return bytes(out), "tokens:" + ",".join(ops)


# --------------------------------------------------------------------- BVH

def _bvh_chain(n: int, wide: bool = False) -> bytes:
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"]
    for k in range(n):
        lines += [f"JOINT j{k}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Yrotation Xrotation"]
        if wide:
            lines += ["End Site", "{", "OFFSET 0 1 0", "}", "}"]
    if not wide:
        lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * n
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.033333", " ".join(["0"] * (6 + 3 * n))]
    return ("\n".join(lines) + "\n").encode()


def bvh_structural(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    text = data.decode("latin-1")
    op = rng.choice(("deep", "wide", "channels", "frame_time", "frames", "bom", "crlf", "frame_line", "rename",
                     "extra_joint", "prefix", "drop_motion", "blank_run"))
    if op == "deep":
        return _bvh_chain(rng.choice((300, 1100, 5000, 20000))), "bvh:deep"
    if op == "wide":
        return _bvh_chain(rng.choice((500, 1100, 10000)), wide=True), "bvh:wide"
    if op == "channels":
        bad = rng.choice(("Zrotation Zrotation Xrotation", "Xrotation Xrotation Xrotation", "Zrotation Yrotation",
                          "Xposition Xposition Zrotation", "Zrotation Yrotation Xrotation Wrotation", "Yrotation Xrotation Zrotation"))
        k = bad.count(" ") + 1
        occ = [m for m in re.finditer(r"CHANNELS 3 \w+ \w+ \w+", text)]
        if occ:
            m = rng.choice(occ)
            text = text[:m.start()] + f"CHANNELS {k} {bad}" + text[m.end():]
    elif op == "frame_time":
        text = re.sub(r"Frame Time:\s*\S+", "Frame Time: " + rng.choice(INTERESTING_NUMBERS + ["1000000", "1e-320"]), text)
    elif op == "frames":
        text = re.sub(r"Frames:\s*\S+", "Frames: " + rng.choice(["0", "1", "2", "24", "26", "200000", "99999999999", "-1", "x"]), text)
    elif op == "bom":
        return b"\xef\xbb\xbf" + data, "bvh:bom"
    elif op == "crlf":
        text = text.replace("\n", "\r\n")
    elif op == "frame_line":
        lines = text.split("\n")
        i = rng.randrange(len(lines) - 3, len(lines))
        lines[i] = lines[i] + rng.choice([" 0", "", " 1e308", " nan"]) if rng.random() < 0.7 else ""
        text = "\n".join(lines)
    elif op == "rename":
        names = re.findall(r"(?:JOINT|ROOT) (\S+)", text)
        if len(names) > 2:
            a, b = rng.sample(names, 2)
            text = re.sub(rf"JOINT {re.escape(a)}\b", f"JOINT {b}", text, count=1)
    elif op == "extra_joint":
        m = re.search(r"JOINT LeftHand\s*\{\s*OFFSET[^\n]*\n\s*CHANNELS[^\n]*\n", text)
        if m:
            text = text[:m.end()] + "JOINT LeftHandExtra\n{\nOFFSET 5 0 0\nCHANNELS 3 Zrotation Yrotation Xrotation\nEnd Site\n{\nOFFSET 1 0 0\n}\n}\n" + text[m.end():]
            head, _, motion = text.partition("MOTION")
            lines = motion.split("\n")
            for k in range(3, len(lines)):
                if lines[k].strip():
                    lines[k] += " 0 0 0"
            text = head + "MOTION" + "\n".join(lines)
    elif op == "prefix":
        text = re.sub(r"((?:JOINT|ROOT) )(\S+)", lambda m: m.group(1) + rng.choice(("mixamorig:", "Bip01_", "x_")) + m.group(2), text)
    elif op == "drop_motion":
        text = text.replace("MOTION", "MOTON")
    elif op == "blank_run":
        text = text.replace("MOTION", "\n" * 20000 + " " * 20000 + "MOTION", 1)
    return text.encode("latin-1"), f"bvh:{op}"


# --------------------------------------------------------------------- glTF

def _paths(node, prefix=()):
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, prefix + (i,))


DEEP_MARK = "__fuzz_deep__"


def json_structural(rng: random.Random, doc: dict) -> str:
    """Mutate a glTF JSON document in place; returns what was done."""
    op = rng.choice(("retype", "retype", "delete", "dup", "uri", "count", "chain", "cycle", "fps", "keys", "deep"))
    allp = list(_paths(doc))
    if op in ("retype", "delete", "dup"):
        path, _ = rng.choice(allp[1:])
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        k = path[-1]
        if op == "retype":
            parent[k] = rng.choice([None, True, "x", -1, 1e308, 2 ** 40, [], {}, [1, 2], {"a": 1}, 0.5, "0", [None]])
        elif op == "delete":
            del parent[k]
        elif isinstance(parent, list):
            parent.insert(k, json.loads(json.dumps(parent[k])))
        return f"json:{op}:{'/'.join(map(str, path))[:60]}"
    if op == "uri":
        for key in ("buffers", "images"):
            if doc.get(key):
                rng.choice(doc[key])["uri"] = rng.choice(HOSTILE_STRINGS)
                return f"json:uri:{key}"
        doc.setdefault("images", []).append({"uri": rng.choice(HOSTILE_STRINGS)})
        return "json:uri:image"
    if op == "count":
        cands = [(p, v) for p, v in allp if isinstance(v, dict) and any(k in v for k in ("count", "byteLength", "byteStride", "byteOffset"))]
        if cands:
            _, d = rng.choice(cands)
            key = rng.choice([k for k in ("count", "byteLength", "byteStride", "byteOffset") if k in d] or ["count"])
            d[key] = rng.choice([0, 1, 3, 2 ** 31, 2 ** 40, 10 ** 12, -4, 7, 252])
            return f"json:count:{key}"
    if op in ("chain", "cycle"):
        nodes = doc.setdefault("nodes", [])
        if op == "chain":
            n = rng.choice((300, 2000, 10000))
            base = len(nodes)
            nodes.extend({"name": f"c{k}", "children": [base + k + 1]} for k in range(n - 1))
            nodes.append({"name": f"c{n - 1}"})
            if doc.get("skins"):
                doc["skins"][0]["joints"] = list(range(base, base + n)) if rng.random() < 0.5 else doc["skins"][0]["joints"] + [base + n - 1]
            return f"json:chain{n}"
        if len(nodes) > 2:
            a, b = rng.sample(range(len(nodes)), 2)
            nodes[a].setdefault("children", []).append(b)
            nodes[b].setdefault("children", []).append(a)
        return "json:cycle"
    if op in ("fps", "keys"):
        for a in doc.get("animations") or []:
            ex = a.setdefault("extras", {}).setdefault("usdinbetween", {})
            if op == "fps":
                ex["fps"] = rng.choice([1e9, 1e-9, 0, -30, "30", 1e308, 24, 1000.5])
            else:
                ex["keys"] = rng.choice([[0, 1e9], "x", [-1], [0, 0.5], [2 ** 63], None, list(range(100000))])
        return f"json:{op}"
    doc.setdefault("extras", {})["deep"] = DEEP_MARK + str(rng.choice((100, 5000, 100000)))
    return "json:deep"


def _mutate_floats(rng: random.Random, buf: bytes) -> bytes:
    b = bytearray(buf)
    for _ in range(rng.randint(1, 6)):
        if len(b) >= 4:
            i = rng.randrange(len(b) // 4) * 4
            b[i:i + 4] = struct.pack("<f", rng.choice(INTERESTING_FLOATS)) if rng.random() < 0.8 else \
                struct.pack("<I", rng.choice(INTERESTING_INTS))
    return bytes(b)


def gltf_structural(rng: random.Random, data: bytes, glb: bool) -> tuple[bytes, str]:
    bin_ = None
    try:
        if glb:
            n = struct.unpack_from("<I", data, 12)[0]
            doc = json.loads(data[20:20 + n])
            rest = data[20 + n:]
            if len(rest) >= 8:
                bin_ = rest[8:8 + struct.unpack_from("<I", rest, 0)[0]]
        else:
            doc = json.loads(data)
    except (ValueError, struct.error):
        return byte_mutate(rng, data)
    if rng.random() < 0.3:
        # the binary payload: key times, rotations, translations
        if bin_ is not None:
            bin_ = _mutate_floats(rng, bin_)
        elif doc.get("buffers") and str(doc["buffers"][0].get("uri", "")).startswith("data:"):
            head, _, b64 = doc["buffers"][0]["uri"].partition(",")
            doc["buffers"][0]["uri"] = head + "," + base64.b64encode(_mutate_floats(rng, base64.b64decode(b64))).decode()
        what = "gltf:floats"
    else:
        what = json_structural(rng, doc)
    js = json.dumps(doc).encode("utf-8")
    m = re.search(rb'"' + DEEP_MARK.encode() + rb'(\d+)"', js)
    if m:  # nested too deep for json.dumps itself: spliced in as text
        n = int(m.group(1))
        js = js[:m.start()] + b"[" * n + b"]" * n + js[m.end():]
    if not glb:
        return js, what
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if bin_ is not None:
        bin_ += b"\x00" * (-len(bin_) % 4)
        body += struct.pack("<II", len(bin_), 0x004E4942) + bin_
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body, what


# --------------------------------------------------------------------- USD (text layers)

def usda_structural(rng: random.Random, data: bytes, packed: bool = False) -> tuple[bytes, str]:
    text = data.decode("latin-1")
    op = rng.choice(("timecodes", "timecodes", "arc", "nonutf8", "deep", "keys", "joints", "tcps", "self", "values"))
    head_end = text.find(")")
    if op in ("timecodes", "tcps"):
        key = rng.choice(("startTimeCode", "endTimeCode")) if op == "timecodes" else \
            rng.choice(("timeCodesPerSecond", "framesPerSecond"))
        val = rng.choice(INTERESTING_NUMBERS[:24] + ["2000000", "1e-300"])
        if re.search(rf"{key} = \S+", text):
            text = re.sub(rf"{key} = \S+", f"{key} = {val}", text, count=1)
        else:
            text = text.replace("(", f"(\n    {key} = {val}", 1)
    elif op in ("arc", "self"):
        target = "walk.usda" if op == "self" else rng.choice(("../outside.usda", "/etc/hosts", "../../x.usda",
                                                              "missing.usda", "./base.usda", "outside_link.usda"))
        kind = rng.choice(("subLayers", "references", "payload"))
        if kind == "subLayers":
            text = text.replace("(", f"(\n    subLayers = [@{target}@]", 1)
        else:
            m = re.search(r'def (SkelRoot|Skeleton|Xform) "\w+"', text)
            if m:
                text = text[:m.end()] + f" (\n    prepend {'references' if kind == 'references' else 'payload'} = @{target}@\n)" + text[m.end():]
    elif op == "nonutf8":
        quotes = [m.start() + 1 for m in re.finditer(r'"', text)]
        if quotes:
            i = rng.choice(quotes)
            text = text[:i] + rng.choice(NON_UTF8).decode("latin-1") + text[i:]
    elif op == "deep":
        n = rng.choice((300, 1000) if packed else (300, 2000, 10000))  # the worker's packing of a deeper one is slow
        chain = "".join(f'def Xform "x{k}" {{\n' for k in range(n)) + "}\n" * n
        text = text + "\n" + chain
    elif op == "keys":
        text = re.sub(r'double\[\] "usdinbetween:keyTimeCodes" = \[[^\]]*\]',
                      rng.choice(('string "usdinbetween:keyTimeCodes" = "x"', 'int "usdinbetween:keyTimeCodes" = 3',
                                  'double[] "usdinbetween:keyTimeCodes" = [1e308, -5, 3]',
                                  'string[] "usdinbetween:keyTimeCodes" = ["a"]',
                                  'dictionary "usdinbetween:keyTimeCodes" = {}')), text)
    elif op == "joints":
        m = re.search(r"uniform token\[\] joints = \[([^\]]*)\]", text)
        if m:
            items = m.group(1).split(",")
            k = rng.randrange(len(items))
            choice = rng.random()
            if choice < 0.3:
                del items[k]
            elif choice < 0.6:
                items.insert(k, items[k])
            else:
                items[k] = ' "' + "/".join(["deep"] * rng.choice((2, 300, 3000))) + '"'
            text = text[:m.start(1)] + ",".join(items) + text[m.end(1):]
    else:
        nums = list(re.finditer(r"-?\d+\.\d+(?:e[-+]?\d+)?", text))
        for m in rng.sample(nums, min(len(nums), rng.randint(1, 5))):
            text = text[:m.start()] + rng.choice(("1e30", "nan", "inf", "3e38", "-1e9", "0")) + text[m.end():]
    del head_end
    return text.encode("latin-1"), f"usda:{op}"


# --------------------------------------------------------------------- dispatch

_FBX_VALUES = (0, -1, 1, 2 ** 31 - 1, -2 ** 31, 2 ** 62, 1e308, -1e308, float("nan"), float("inf"), 1e-320)


def fbx_structural(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    """A binary FBX with one record edited and written back: a number made extreme, an array
    cut, emptied or poisoned, a string emptied or made huge, a record dropped or doubled."""
    from usdinbetween.interchange import fbxbinary
    from .fbxwrite import write
    _, root = fbxbinary.parse(data, "seed")
    nodes, stack = [], [root]
    while stack:
        n = stack.pop()
        nodes.extend((n, c) for c in n.children)
        stack.extend(n.children)
    parent, node = rng.choice(nodes)
    r = rng.random()
    if r < 0.15:
        parent.children.remove(node)
        return write(root), f"fbx-drop-{node.name}"
    if r < 0.25:
        parent.children.append(node)
        return write(root), f"fbx-double-{node.name}"
    if not node.props:
        parent.children.remove(node)
        return write(root), f"fbx-drop-{node.name}"
    k = rng.randrange(len(node.props))
    code, v = node.codes[k], node.props[k]
    if code in "fdlib":
        a = v.copy()
        op = rng.choice(("cut", "empty", "poison", "grow"))
        if op == "cut":
            a = a[: rng.randrange(max(len(a), 1))]
        elif op == "empty":
            a = a[:0]
        elif op == "poison" and len(a):
            with np.errstate(over="ignore", invalid="ignore"):    # 1e308 into float32 is inf: wanted
                a[rng.randrange(len(a))] = rng.choice(_FBX_VALUES) if code in "fd" else rng.choice((0, -1, 2 ** 31 - 1))
        else:
            a = a.repeat(rng.choice((2, 7)))
        node.props[k] = a
        what = f"fbx-array-{op}-{node.name}"
    elif code in "SR":
        node.props[k] = rng.choice(("", "x" * 100_000, "Hips\x00\x01Model\x00\x01")) if code == "S" else b"\0" * rng.choice((0, 9999))
        what = f"fbx-string-{node.name}"
    else:
        val = rng.choice(_FBX_VALUES)
        if code in "YCIL":
            val = int(val) if isinstance(val, int) else rng.choice((0, -1, 2 ** 31 - 1))
            val = max(min(val, {"Y": 2 ** 15 - 1, "C": 1, "I": 2 ** 31 - 1, "L": 2 ** 63 - 1}[code]),
                      {"Y": -2 ** 15, "C": 0, "I": -2 ** 31, "L": -2 ** 63}[code])
        node.props[k] = val
        what = f"fbx-number-{node.name}"
    try:
        return write(root), what
    except (UnicodeEncodeError, struct.error, OverflowError, ValueError):
        return byte_mutate(rng, data)


def mutate(rng: random.Random, name: str, data: bytes, text_layer: bytes | None = None):
    """Mutate one seed file ``name`` (its format from the extension); ``text_layer`` is
    the usda text of a .usdc / .usdz seed (structural mutations edit it, then the worker
    packs it back). Returns (bytes, pack, what)."""
    ext = name.rsplit(".", 1)[-1].lower()
    r = rng.random()
    if r < 0.04:
        return data, None, "none"  # the seed itself: the good path must stay good
    if r < 0.15 and ext not in ("usdc", "usdz", "glb", "vrma") and not data.startswith(b"Kaydara"):
        out, what = token_mutate(rng, data, 1)
        return out, None, "mild-" + what
    r = rng.random()
    if ext == "fbx" and data.startswith(b"; FBX"):          # ASCII FBX: a text format
        out, what = byte_mutate(rng, data) if r < 0.3 else token_mutate(rng, data)
        return out, None, what
    if ext == "fbx":
        out, what = byte_mutate(rng, data) if r < 0.4 else fbx_structural(rng, data)
        return out, None, what
    if ext in ("usdc", "usdz"):
        if r < 0.45 or text_layer is None:
            out, what = byte_mutate(rng, data)
            return out, None, what
        out, what = usda_structural(rng, text_layer, packed=True) if r < 0.85 else token_mutate(rng, text_layer)
        return out, ext, what
    if r < 0.2:
        out, what = byte_mutate(rng, data)
    elif r < 0.5:
        out, what = token_mutate(rng, data)
    elif ext == "bvh":
        out, what = bvh_structural(rng, data)
    elif ext in ("gltf", "glb", "vrma"):
        out, what = gltf_structural(rng, data, ext in ("glb", "vrma"))
    else:
        out, what = usda_structural(rng, data)
    return out, None, what
