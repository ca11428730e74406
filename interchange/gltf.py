"""glTF 2.0 skins and animations in and out: ``read_gltf(path) -> Clip`` and
``write_gltf(clip, path)``, for ``.gltf`` (JSON, data-URI or local buffers) and ``.glb``.

The JSON is handled as plain dicts (read with ``json``, GLB chunks parsed here), so a
template's meshes, materials, extensions and extras pass through untouched.

Reading
    The skin is the first one, or the one whose joints the chosen animation targets most.
    The joint hierarchy is restricted to the skin's joints: a joint's parent is its nearest
    ancestor node that is also a joint, and joints are reordered so parents come first
    (keeping the skin's order where it already is). Skin joints with several roots get their nearest common
    ancestor node as an extra root joint (``meta["extra_root"]``). Node TRS is read
    directly; ``matrix`` nodes are decomposed. One glTF animation is one clip
    (``animation`` = name or index, default the first); its LINEAR, STEP and CUBICSPLINE
    (Hermite, spec formula) samplers are sampled on frames from the first to the last key
    time at ``fps`` (default: the fps stored by this writer in the animation's extras,
    else the first of 30, 24, 25, 60, 50, 48, 120, ... on which every key time falls, else
    the key spacing, else 30). ``keys`` are the sampler input times as frame indices,
    unless the animation's ``extras.usdinbetween.keys`` (written here) says otherwise.
    Scale channels and node scales are ignored (a warning when they are not 1).

Frames and units
    Metres become centimetres. The rest transform of the nodes above the root joint
    (rotation, translation and uniform scale; e.g. a ``Z_UP`` or ``Armature`` node) is
    folded into the root joint so the clip is in world space, Y up; the writer undoes it
    with the template's own ancestors (``meta["root_frame"]``).

Security
    Nothing is ever fetched. Buffer and image URIs that are remote (any ``scheme:`` other
    than a well-formed base64 ``data:`` URI, or ``//host``), absolute, or that escape the
    file's folder are refused, as are malformed data URIs and accessors or buffer views
    that read past their buffer.

Writing
    ``.gltf`` gets one embedded base64 buffer, ``.glb`` one BIN chunk. With ``template``
    (the original glTF): everything is kept (the template's buffers are merged into the
    one output buffer, relative image URIs are re-anchored at the output's folder) and
    the animation named ``animation_name`` is added, or replaced when one has that name
    (``replace=True``: the clip replaces the animation it was read from, in place, under
    that animation's own name, keeping its channels on nodes the clip does not animate),
    targeting the template's joint nodes (matrix joint nodes are rewritten as TRS, which
    animated nodes require). Without template: a minimal valid skinned asset: one node
    per joint with its rest TRS, a skin with column-major inverse bind matrices, and a
    tiny mesh (one small triangle per joint, weighted fully to it) so DCCs import an
    armature. Animations are LINEAR with one shared input accessor (min/max), unit
    quaternions (x, y, z, w) and translations in metres, one sample per frame, and the
    clip's fps and key frames in ``extras.usdinbetween``. ``variations``: K animations
    named ``f"{animation_name}_{k}"`` (the output then holds these clips; ``clip``
    supplies the skeleton).
"""
from __future__ import annotations

import base64
import binascii
import copy
import heapq
import json
import os
import re
import struct
import urllib.parse
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import gltfprune, limits, quat
from .clip import Clip, clips_to_write
from .errors import InputError
from .fileio import atomic_open, check_not_input
from .framedigest import edited_frames, frame_digests, keep_edited
from .keytimes import ALIGN_TOL as _ALIGN_TOL, infer_fps, on_grid as _on_grid
from .kinematics import bind_pose_rotations, fk
from .skeleton import Skeleton, moved_subtree

EXTENSIONS = (".gltf", ".glb", ".vrma")
BINARY_EXTENSIONS = (".glb", ".vrma")      # .vrma: a VRM Animation, a GLB with no skin
GLB_MAGIC = 0x46546C67
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT, UNSIGNED_BYTE, UNSIGNED_SHORT = 5126, 5121, 5123
ARRAY_BUFFER = 34962
_COMPONENTS = {5120: np.dtype("<i1"), 5121: np.dtype("<u1"), 5122: np.dtype("<i2"),
               5123: np.dtype("<u2"), 5125: np.dtype("<u4"), 5126: np.dtype("<f4")}
_NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_UNREADABLE_EXTENSIONS = ("EXT_meshopt_compression", "KHR_meshopt_compression")
_UNIT_TOL = 1e-2    # |norm - 1| above this is refused; below it quaternions are normalised
EXTRAS_KEY = "usdinbetween"


# --- loading -----------------------------------------------------------------------

@dataclass
class _Doc:
    path: Path
    gltf: dict
    buffers: list
    glb: bool


def _parse_glb(raw: bytes, path) -> tuple[dict, bytes | None]:
    if len(raw) < 20:
        raise InputError(f"{path}: too short for a GLB file ({len(raw)} bytes)")
    magic, version, length = struct.unpack_from("<III", raw, 0)
    if magic != GLB_MAGIC:
        from .formats import describe_content
        raise InputError(f"{path}: not a binary glTF (.glb) file ({describe_content(raw[:64])})")
    if version != 2:
        raise InputError(f"{path}: GLB version {version}; only glTF 2.0 is supported")
    if length > len(raw):
        raise InputError(f"{path}: GLB header says {length} bytes but the file has {len(raw)} (truncated?)")
    off, js, bin_ = 12, None, None
    while off + 8 <= length:
        clen, ctype = struct.unpack_from("<II", raw, off)
        body = raw[off + 8: off + 8 + clen]
        if len(body) != clen:
            raise InputError(f"{path}: GLB chunk at byte {off} runs past the end of the file")
        if ctype == CHUNK_JSON and js is None:
            js = body
        elif ctype == CHUNK_BIN and bin_ is None and js is not None:
            bin_ = body
        off += 8 + clen
    if js is None:
        raise InputError(f"{path}: GLB file without a JSON chunk")
    return _parse_json(js, path), bin_


def _no_constant(name):
    raise json.JSONDecodeError(f"{name} is not JSON (glTF numbers are finite)", name, 0)


def _finite_float(s):
    v = float(s)
    if not np.isfinite(v):
        raise json.JSONDecodeError(f"number {s[:40]} is out of range", s, 0)
    return v


def _parse_json(data: bytes, path) -> dict:
    try:
        doc = json.loads(data.decode("utf-8-sig"), parse_constant=_no_constant, parse_float=_finite_float)
    except RecursionError:
        raise InputError(f"{path}: the glTF JSON is nested too deeply") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        from .formats import describe_content
        raise InputError(f"{path}: not glTF JSON ({describe_content(data[:64])}; {e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise InputError(f"{path}: not a glTF file (no 'asset' object)")
    version = str(doc["asset"].get("version", ""))
    if not version.startswith("2"):
        raise InputError(f"{path}: glTF version {version!r}; only glTF 2.0 is supported")
    return doc


_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")
_DATA_URI = re.compile(r"^data:([^,]*?)(;base64)?,(.*)$", re.S)


def _local_uri(uri: str, folder: Path, what: str, path) -> Path:
    """The local file a relative URI names, refusing remote, absolute and escaping ones."""
    if not isinstance(uri, str) or not uri:
        raise InputError(f"{path}: {what} has an empty or non-string uri")
    if _SCHEME.match(uri) or uri.startswith("//"):
        raise InputError(f"{path}: {what} uri {uri[:80]!r} is remote or not a local file; "
                         f"refusing to fetch it (embed it or put the file beside the glTF)")
    rel = urllib.parse.unquote(uri)
    if rel.startswith(("/", "\\")) or os.path.isabs(rel) or re.match(r"^[A-Za-z]:", rel):
        raise InputError(f"{path}: {what} uri {uri[:80]!r} is an absolute path; only paths relative to the glTF are allowed")
    base = folder.resolve()
    target = (base / rel).resolve()
    if target != base and base not in target.parents:
        raise InputError(f"{path}: {what} uri {uri[:80]!r} leaves the glTF's folder; refusing it")
    return target


def _data_uri(uri: str, what: str, path) -> bytes:
    m = _DATA_URI.match(uri)
    if not m or not m.group(2):
        raise InputError(f"{path}: {what} has a malformed data uri (expected data:<mime>;base64,<data>)")
    try:
        return base64.b64decode(re.sub(r"\s+", "", m.group(3)), validate=True)
    except (binascii.Error, ValueError):
        raise InputError(f"{path}: {what} has a malformed data uri (bad base64)") from None


def _load(path) -> _Doc:
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in EXTENSIONS:
        raise InputError(f"{path}: not a glTF file name (expected .gltf, .glb or .vrma)")
    try:
        limits.check_file_size(path, p.stat().st_size)
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    if ext in BINARY_EXTENSIONS:
        gltf, bin_chunk = _parse_glb(raw, path)
    else:
        if raw[:4] == b"glTF":
            raise InputError(f"{path}: it looks like a binary glTF (.glb) file; rename it to .glb")
        gltf, bin_chunk = _parse_json(raw, path), None
    req = gltf.get("extensionsRequired") if isinstance(gltf, dict) else None
    blocked = [e for e in (req if isinstance(req, list) else []) if e in _UNREADABLE_EXTENSIONS]
    if blocked:
        raise InputError(f"{path}: requires {blocked[0]}, which compresses buffer data usdinbetween cannot decode; "
                         "decompress the file first (e.g. gltf-transform copy, or gltfpack without -c)")
    folder = p.parent
    buffers = []
    for i, b in enumerate(_list(gltf, "buffers", path)):
        what = f"buffer {i}"
        n = _int(b.get("byteLength"), f"{what} byteLength", path)
        limits.check_buffer_size(path, n, what)
        uri = b.get("uri")
        if uri is None:
            if not (i == 0 and bin_chunk is not None):
                raise InputError(f"{path}: {what} has no uri and there is no GLB BIN chunk for it")
            data = bin_chunk
        elif isinstance(uri, str) and uri.startswith("data:"):
            data = _data_uri(uri, what, path)
        else:
            f = _local_uri(uri, folder, what, path)
            try:
                data = f.read_bytes()
            except OSError as e:
                raise InputError(f"{path}: {what} file {uri!r} cannot be read ({e.strerror})") from None
        if len(data) < n:
            raise InputError(f"{path}: {what} holds {len(data)} bytes but its byteLength says {n}")
        buffers.append(bytes(data[:n]))
    for i, im in enumerate(_list(gltf, "images", path)):
        uri = im.get("uri")
        if uri is None:
            continue
        if isinstance(uri, str) and uri.startswith("data:"):
            if not _DATA_URI.match(uri):
                raise InputError(f"{path}: image {i} has a malformed data uri")
        else:
            _local_uri(uri, folder, f"image {i}", path)
    return _Doc(p, gltf, buffers, ext in BINARY_EXTENSIONS)


def _list(d: dict, key: str, path) -> list:
    v = d.get(key, [])
    if not isinstance(v, list):
        raise InputError(f"{path}: '{key}' is not a list")
    return v


def _int(v, what: str, path) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < 0:
        raise InputError(f"{path}: {what} is {v!r}, not a non-negative integer")
    return v


def _get(doc: _Doc, key: str, i, what: str) -> dict:
    items = doc.gltf.get(key) or []
    if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < len(items) or not isinstance(items[i], dict):
        raise InputError(f"{doc.path}: {what} refers to {key}[{i}], which does not exist")
    return items[i]


def _view_bytes(doc: _Doc, bv_index, what: str):
    bv = _get(doc, "bufferViews", bv_index, what)
    b = _int(bv.get("buffer"), f"bufferView {bv_index} buffer", doc.path)
    if b >= len(doc.buffers):
        raise InputError(f"{doc.path}: bufferView {bv_index} refers to buffer {b}, which does not exist")
    off = _int(bv.get("byteOffset", 0), f"bufferView {bv_index} byteOffset", doc.path)
    n = _int(bv.get("byteLength"), f"bufferView {bv_index} byteLength", doc.path)
    if off + n > len(doc.buffers[b]):
        raise InputError(f"{doc.path}: bufferView {bv_index} (bytes {off}..{off + n}) reads past the end of "
                         f"buffer {b} ({len(doc.buffers[b])} bytes)")
    return memoryview(doc.buffers[b])[off:off + n], bv.get("byteStride")


def _read_elements(doc: _Doc, bv_index, offset: int, count: int, dtype, ncomp: int, what: str,
                   strided: bool = True) -> np.ndarray:
    view, stride = _view_bytes(doc, bv_index, what)
    elem = dtype.itemsize * ncomp
    stride = stride if (strided and stride) else elem
    if stride < elem:
        raise InputError(f"{doc.path}: {what}: byteStride {stride} is smaller than its element ({elem} bytes)")
    need = offset + stride * (count - 1) + elem if count else 0
    if need > len(view):
        raise InputError(f"{doc.path}: {what} reads past the end of its bufferView {bv_index} "
                         f"(needs {need} bytes, the view has {len(view)})")
    if count == 0:
        return np.zeros((0, ncomp), dtype=dtype)
    arr = np.ndarray((count, ncomp), dtype=dtype, buffer=view, offset=offset, strides=(stride, dtype.itemsize))
    return np.array(arr)


def _accessor(doc: _Doc, index, what: str) -> np.ndarray:
    """An accessor's elements as float64 (count, ncomp), bounds-checked; normalised
    integers are scaled to [-1, 1] / [0, 1]; sparse accessors are applied."""
    acc = _get(doc, "accessors", index, what)
    what = f"accessor {index} ({what})"
    ctype = acc.get("componentType")
    if ctype not in _COMPONENTS:
        raise InputError(f"{doc.path}: {what} has unknown componentType {ctype!r}")
    atype = acc.get("type")
    if atype not in _NCOMP:
        raise InputError(f"{doc.path}: {what} has unknown type {atype!r}")
    dtype, ncomp = _COMPONENTS[ctype], _NCOMP[atype]
    count = _int(acc.get("count"), f"{what} count", doc.path)
    limits.check_buffer_size(doc.path, count * ncomp * 8, f"{what} of {count:,} elements")
    if "bufferView" in acc:
        off = _int(acc.get("byteOffset", 0), f"{what} byteOffset", doc.path)
        data = _read_elements(doc, acc["bufferView"], off, count, dtype, ncomp, what).astype(np.float64)
    else:
        data = np.zeros((count, ncomp))
    sp = acc.get("sparse")
    if sp:
        n = _int(sp.get("count"), f"{what} sparse count", doc.path)
        ind, val = sp.get("indices") or {}, sp.get("values") or {}
        itype = ind.get("componentType")
        if itype not in (5121, 5123, 5125):
            raise InputError(f"{doc.path}: {what} has sparse indices of componentType {itype!r}")
        idx = _read_elements(doc, ind.get("bufferView"), _int(ind.get("byteOffset", 0), "sparse byteOffset", doc.path),
                             n, _COMPONENTS[itype], 1, f"{what} sparse indices", strided=False)[:, 0].astype(np.int64)
        vals = _read_elements(doc, val.get("bufferView"), _int(val.get("byteOffset", 0), "sparse byteOffset", doc.path),
                              n, dtype, ncomp, f"{what} sparse values", strided=False).astype(np.float64)
        if n and (idx.max() >= count):
            raise InputError(f"{doc.path}: {what} has a sparse index past its count {count}")
        data[idx] = vals
    if acc.get("normalized") and ctype in _NORM:
        data = np.maximum(data / _NORM[ctype], -1.0)
    return data


# --- nodes and skins -----------------------------------------------------------------

def _node_trs(node: dict, what: str, path):
    """Translation (3,), w-first rotation (4,), scale (3,) of a node (matrix decomposed)."""
    if "matrix" in node:
        m = np.asarray(node["matrix"], dtype=np.float64)
        if m.shape != (16,) or not np.isfinite(m).all():
            raise InputError(f"{path}: {what} has a malformed matrix")
        m = m.reshape(4, 4).T  # column-major -> row-major, column vectors
        t = m[:3, 3].copy()
        cols = m[:3, :3]
        s = np.linalg.norm(cols, axis=0)
        if (s < 1e-12).any():
            raise InputError(f"{path}: {what} matrix has zero scale")
        r = cols / s
        if np.linalg.det(r) < 0:
            s[0], r[:, 0] = -s[0], -r[:, 0]
        return t, quat.from_matrix(r), s
    t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
    r = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    if t.shape != (3,) or r.shape != (4,) or s.shape != (3,) or not (np.isfinite(t).all() and np.isfinite(r).all() and np.isfinite(s).all()):
        raise InputError(f"{path}: {what} has a malformed or non-finite translation/rotation/scale")
    n = np.linalg.norm(r)
    if abs(n - 1.0) > _UNIT_TOL:
        raise InputError(f"{path}: {what} rotation is not a unit quaternion (|q| = {n:.4g})")
    return t, np.concatenate([r[3:], r[:3]]) / n, s


def _trs_matrix(t, q, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat.to_matrix(q) * np.asarray(s)[None, :]
    m[:3, 3] = t
    return m


def _parents_of(doc: _Doc) -> dict:
    nodes = _list(doc.gltf, "nodes", doc.path)
    parent: dict[int, int] = {}
    for i, n in enumerate(nodes):
        for c in n.get("children", []) or []:
            if not isinstance(c, int) or not 0 <= c < len(nodes):
                raise InputError(f"{doc.path}: node {i} has child {c!r}, which does not exist")
            if c in parent or c == i:
                raise InputError(f"{doc.path}: node {c} has more than one parent (not a tree)")
            parent[c] = i
    # Depth of every node, each visited once (linear); a chain that comes back is a cycle.
    depth: dict[int, int] = {}
    for i in range(len(nodes)):
        chain, p = [], i
        while p is not None and p not in depth:
            if len(chain) > len(nodes):
                raise InputError(f"{doc.path}: the node hierarchy has a cycle through node {i}")
            chain.append(p)
            p = parent.get(p)
        d = depth[p] if p is not None else 0
        for q in reversed(chain):
            d += 1
            depth[q] = d
        limits.check_depth(doc.path, d, "node hierarchy")
    return parent


def _ancestors(node: int, parent: dict) -> list[int]:
    out, p = [], parent.get(node)
    while p is not None:
        out.append(p)
        p = parent.get(p)
    return out


def _node_names(doc: _Doc, nodes: list[int]) -> list[str]:
    all_nodes = doc.gltf.get("nodes", [])
    names = []
    for i in nodes:
        n = all_nodes[i].get("name")
        names.append(n if isinstance(n, str) and n else f"node_{i}")
    seen: dict[str, int] = {}
    for k, n in enumerate(names):
        if names.count(n) > 1:
            seen[n] = seen.get(n, 0) + 1
            if seen[n] > 1:
                names[k] = f"{n}_{nodes[k]}"
    return names


@dataclass
class _Rig:
    skin: int
    nodes: list          # node index per clip joint (parents first)
    parents: np.ndarray
    names: list
    extra_root: int | None
    rest_t: np.ndarray   # (J, 3) metres, node-local
    rest_q: np.ndarray   # (J, 4) w-first
    frame_q: np.ndarray  # x_world_m = frame_s * rotate(frame_q, x) + frame_t
    frame_t: np.ndarray
    frame_s: float
    warnings: list
    bind_q: np.ndarray | None = None   # (J, 4) local rotations of the inverse bind matrices' pose, where not rest


def _bind_rotations(doc: _Doc, skin: dict, order: list, parents, rest_t, rest_q) -> np.ndarray | None:
    """Local rotations of the pose the skin was bound in (its inverse bind matrices), or None
    where there are none, they are not a pose of this skeleton, or it is the rest pose
    (:func:`kinematics.bind_pose_rotations`). An exporter that writes the scene's current pose as
    the nodes' transforms (a character posed when it was exported) gives a rest pose that is a
    frame of motion; the bind pose is the rig's own standing one. The root keeps its node
    rotation: the matrices also hold the mesh's transform at binding."""
    if "inverseBindMatrices" not in skin:
        return None
    try:
        ibm = _accessor(doc, skin["inverseBindMatrices"], "inverse bind matrices")
    except InputError:
        return None
    joints = skin["joints"]
    if ibm.shape != (len(joints), 16) or not np.isfinite(ibm).all():
        return None
    row = {j: k for k, j in enumerate(joints)}
    world = np.tile(np.eye(4), (len(order), 1, 1))
    known = np.array([n in row for n in order])
    try:
        for k, n in enumerate(order):
            if n in row:
                world[k] = np.linalg.inv(ibm[row[n]].reshape(4, 4).T)   # column-major
    except np.linalg.LinAlgError:
        return None
    return bind_pose_rotations(world, parents, rest_t, rest_q, known, root_from_bind=False)


def _rig(doc: _Doc, skin_index: int) -> _Rig:
    path = doc.path
    skins = _skins(doc)
    if not isinstance(skin_index, int) or not 0 <= skin_index < len(skins) or not isinstance(skins[skin_index], dict):
        raise InputError(f"{path}: refers to skin {skin_index!r}, which does not exist")
    skin = skins[skin_index]
    joints = skin.get("joints")
    if not isinstance(joints, list) or not joints:
        raise InputError(f"{path}: skin {skin_index} has no joints")
    nodes = _list(doc.gltf, "nodes", path)
    for j in joints:
        if not isinstance(j, int) or not 0 <= j < len(nodes):
            raise InputError(f"{path}: skin {skin_index} names joint node {j!r}, which does not exist")
    if len(set(joints)) != len(joints):
        raise InputError(f"{path}: skin {skin_index} lists a joint node twice")
    parent = _parents_of(doc)
    jset = set(joints)
    warn: list[str] = []
    # Nodes between a joint and its nearest joint ancestor (a skin listing only weighted
    # bones, as Unity and Maya write it) are part of the skeleton: their transforms and
    # animation are read and written like the joints'.
    between = []
    for j in joints:
        chain = []
        for a in _ancestors(j, parent):
            if a in jset:
                between += [c for c in chain if c not in between]
                break
            chain.append(a)
    if between:
        joints = list(joints) + between
        jset.update(between)

    def joint_parent(j):
        for a in _ancestors(j, parent):
            if a in jset:
                return a
        return None

    roots = [j for j in joints if joint_parent(j) is None]
    extra = None
    if len(roots) > 1:
        chains = [_ancestors(r, parent) for r in roots]
        common = [a for a in chains[0] if all(a in c for c in chains[1:])]
        if not common:
            raise InputError(f"{path}: skin {skin_index} joints have no common root node "
                             f"(roots {roots[:8]}); the skin is invalid")
        extra = common[0]
        jset.add(extra)
        joints = [extra] + list(joints)
        roots = [extra]
    rank = {j: k for k, j in enumerate(joints)}
    children: dict[int, list[int]] = {j: [] for j in joints}
    for j in joints:
        p = joint_parent(j) if j != extra else None
        if p is not None:
            children[p].append(j)
    # Parents first, otherwise keeping the skin's order (Kahn's algorithm, lowest rank
    # first): a skin already listed parents-first keeps its joint order exactly.
    order, ready = [], [(rank[roots[0]], roots[0])]
    while ready:
        _, j = heapq.heappop(ready)
        order.append(j)
        for c in children[j]:
            heapq.heappush(ready, (rank[c], c))
    index = {j: k for k, j in enumerate(order)}
    parents = np.array([-1 if k == 0 else index[joint_parent(j)] for k, j in enumerate(order)], dtype=np.int64)

    trs = [_node_trs(nodes[j], f"node {j}", path) for j in order]
    rest_t = np.array([t for t, _, _ in trs])
    rest_q = np.array([q for _, q, _ in trs])
    scales = np.array([s for _, _, s in trs])
    if not np.allclose(scales, 1.0, atol=1e-4):
        warn.append("joint nodes carry scale; scale is ignored")

    world = np.eye(4)
    for a in reversed(_ancestors(order[0], parent)):
        world = world @ _trs_matrix(*_node_trs(nodes[a], f"node {a}", path))
    fq, ft, fs = quat.identity(), np.zeros(3), 1.0
    if not np.allclose(world, np.eye(4), atol=1e-12):
        cols = world[:3, :3]
        s = np.linalg.norm(cols, axis=0)
        r = cols / np.maximum(s, 1e-12)
        if np.allclose(s, s.mean(), rtol=1e-5) and np.linalg.det(r) > 0:
            fq, ft, fs = quat.from_matrix(r), world[:3, 3].copy(), float(s.mean())
        else:
            warn.append("the nodes above the root joint have non-uniform or mirroring scale; their transform is ignored")
    bind_q = _bind_rotations(doc, skin, order, parents, rest_t, rest_q)
    return _Rig(skin_index, order, parents, _node_names(doc, order), extra, rest_t, rest_q, fq, ft, fs, warn, bind_q)


# --- animations -------------------------------------------------------------------

def _pick_animation(doc: _Doc, animation):
    anims = _list(doc.gltf, "animations", doc.path)
    names = [a.get("name") or f"#{i}" for i, a in enumerate(anims)]
    if not anims:
        raise InputError(f"{doc.path}: has no animations")
    if animation is None:
        return 0
    if isinstance(animation, int) and not isinstance(animation, bool):
        if 0 <= animation < len(anims):
            return animation
        raise InputError(f"{doc.path}: no animation {animation} (it has {len(anims)}: {names})")
    hits = [i for i, a in enumerate(anims) if a.get("name") == animation]
    if hits:
        return hits[0]
    if isinstance(animation, str) and animation.isdigit() and int(animation) < len(anims):
        return int(animation)
    if isinstance(animation, str) and animation.startswith("#") and animation[1:].isdigit() \
            and int(animation[1:]) < len(anims):
        return int(animation[1:])
    raise InputError(f"{doc.path}: no animation named {animation!r}; animations: {names}")


def animation_names(path) -> tuple[list[str], int]:
    """The names of the file's animations (``#i`` for an unnamed one) and the index read
    by default (0)."""
    doc = _load(path)
    anims = _list(doc.gltf, "animations", doc.path)
    return [(a.get("name") if isinstance(a, dict) and a.get("name") else f"#{i}") for i, a in enumerate(anims)], 0


def _targets(anim: dict) -> list[int]:
    return [(c.get("target") or {}).get("node") for c in anim.get("channels", []) or []]


# VRM humanoid bones (1.0 and 0.x names) -> LaFAN1 joints; Spine1 / Spine2 follow from whether
# the file has an upper chest (LaFAN1's Spine2 is where the arms leave)
_VRM_BONES = {"hips": "Hips", "spine": "Spine", "neck": "Neck", "head": "Head"}
for _s, _S in (("left", "Left"), ("right", "Right")):
    _VRM_BONES.update({f"{_s}Shoulder": f"{_S}Shoulder", f"{_s}UpperArm": f"{_S}Arm", f"{_s}LowerArm": f"{_S}ForeArm",
                       f"{_s}Hand": f"{_S}Hand", f"{_s}UpperLeg": f"{_S}UpLeg", f"{_s}LowerLeg": f"{_S}Leg",
                       f"{_s}Foot": f"{_S}Foot", f"{_s}Toes": f"{_S}Toe"})


def _humanoid(doc: _Doc, nodes: list[int]) -> dict | None:
    """LaFAN1 joint -> clip joint index from the file's VRM humanoid bones (``VRMC_vrm_animation``,
    ``VRMC_vrm`` or VRM 0.x ``VRM``), or None where it declares none or not every joint the
    map needs (the rig's structure maps it then)."""
    ext = doc.gltf.get("extensions") if isinstance(doc.gltf.get("extensions"), dict) else {}
    bones: dict[str, int] = {}
    for key in ("VRMC_vrm_animation", "VRMC_vrm", "VRM"):
        hb = ((ext.get(key) or {}).get("humanoid") or {}).get("humanBones") if isinstance(ext.get(key), dict) else None
        if isinstance(hb, dict):
            bones = {str(b): v.get("node") for b, v in hb.items() if isinstance(v, dict)}
        elif isinstance(hb, list):
            bones = {str(v.get("bone")): v.get("node") for v in hb if isinstance(v, dict)}
        if bones:
            break
    joint = {n: k for k, n in enumerate(nodes)}
    bones = {b: joint[n] for b, n in bones.items() if isinstance(n, int) and n in joint}
    if not bones:
        return None
    from .rigmap.names import missing_required
    from .skeleton import lafan1
    out = {n: None for n in lafan1().names}
    for b, name in _VRM_BONES.items():
        if b in bones:
            out[name] = bones[b]
    if "upperChest" in bones:
        out["Spine1"], out["Spine2"] = bones.get("chest"), bones["upperChest"]
    else:
        out["Spine2"] = bones.get("chest")
    return None if missing_required(out) else out


def _skins(doc: _Doc) -> list:
    """The document's skins; for a file with none (animation only, as a VRM Animation
    ``.vrma``), one virtual skin of the nodes its animations move, the largest tree of them
    (never written: the file stays skinless)."""
    skins = _list(doc.gltf, "skins", doc.path)
    if skins:
        return skins
    nodes = _list(doc.gltf, "nodes", doc.path)
    moved = sorted({n for a in (doc.gltf.get("animations") or []) if isinstance(a, dict) for n in _targets(a)
                    if isinstance(n, int) and 0 <= n < len(nodes)})
    if not moved:
        return []
    parent = _parents_of(doc)
    kids: dict[int, list[int]] = {}
    for c, p in parent.items():
        kids.setdefault(p, []).append(c)
    joints = moved_subtree(moved, lambda n: _ancestors(n, parent), kids,
                           lambda n: not (isinstance(nodes[n], dict) and {"mesh", "camera"} & set(nodes[n])))
    return [{"name": "animated nodes", "joints": joints}]


def _pick_skin(doc: _Doc, anim: dict | None) -> int:
    skins = _skins(doc)
    if not skins:
        raise InputError(f"{doc.path}: has no skin and no animated nodes, so no skeleton to animate")
    if anim is None or len(skins) == 1:
        return 0
    tgt = set(_targets(anim))
    hits = [len(tgt & set(s.get("joints") or [])) for s in skins]
    return int(np.argmax(hits))


def _sample(frames_k: np.ndarray, values: np.ndarray, interp: str, nframes: int, fps: float, rotation: bool):
    """Evaluate a sampler at frames 0..nframes-1; ``frames_k`` are key times in frames."""
    K = len(frames_k)
    f = np.arange(nframes, dtype=np.float64)
    if interp == "CUBICSPLINE":
        a_in, v, b_out = values[0::3], values[1::3], values[2::3]
        if rotation and len(v) > 1:
            # q and -q are one rotation, but a spline on the components through keys in opposite
            # hemispheres passes near zero (Blender writes such keys): each key, with its two
            # tangents, is taken in the hemisphere of the key before it, as Blender reads them
            flip = np.sum(v[1:] * v[:-1], axis=-1) < 0
            sign = np.concatenate([[1.0], np.cumprod(np.where(flip, -1.0, 1.0))])[:, None]
            a_in, v, b_out = a_in * sign, v * sign, b_out * sign
    else:
        v = values
    if K == 1:
        out = np.repeat(v[:1], nframes, axis=0)
        return quat.normalize(out) if rotation else out
    i = np.clip(np.searchsorted(frames_k, f, side="right") - 1, 0, K - 2)
    f0, f1 = frames_k[i], frames_k[i + 1]
    span = f1 - f0
    u = np.clip(np.where(span > 0, (f - f0) / np.where(span > 0, span, 1.0), 1.0), 0.0, 1.0)
    if interp == "STEP":
        return np.where((u >= 1.0)[:, None], v[i + 1], v[i])
    if interp == "CUBICSPLINE":
        dt = (span / fps)[:, None]
        uu = u[:, None]
        h00 = 2 * uu ** 3 - 3 * uu ** 2 + 1
        h10 = uu ** 3 - 2 * uu ** 2 + uu
        h01 = -2 * uu ** 3 + 3 * uu ** 2
        h11 = uu ** 3 - uu ** 2
        out = h00 * v[i] + h10 * dt * b_out[i] + h01 * v[i + 1] + h11 * dt * a_in[i + 1]
        return quat.normalize(out) if rotation else out
    if rotation:
        return quat.slerp(v[i], v[i + 1], u)
    return v[i] + (v[i + 1] - v[i]) * u[:, None]


_MALFORMED = (AttributeError, TypeError, ValueError, KeyError, IndexError, OverflowError, RecursionError)


def _malformed(path, e: Exception) -> InputError:
    return InputError(f"{path}: malformed glTF (a value of the wrong type or out of range: "
                      f"{' '.join(str(e).split())[:120] or type(e).__name__})")


def read_gltf(path, animation=None, fps: float | None = None) -> Clip:
    """Read one glTF animation of one skin as a Clip (cm, Y up, w-first)."""
    try:
        return _read_gltf(path, animation, fps)
    except InputError:
        raise
    except _MALFORMED as e:  # wrong JSON types anywhere (a string for a node list, ...)
        raise _malformed(path, e) from None


def _read_gltf(path, animation=None, fps: float | None = None) -> Clip:
    doc = _load(path)
    path = str(path)
    ai = _pick_animation(doc, animation)
    anim = doc.gltf["animations"][ai]
    raw_name = anim.get("name") if isinstance(anim.get("name"), str) else None
    aname = raw_name or f"animation_{ai}"
    si = _pick_skin(doc, anim)
    rig = _rig(doc, si)
    warn = list(rig.warnings)
    index = {n: k for k, n in enumerate(rig.nodes)}
    tgt = set(_targets(anim))
    for k, other in enumerate(doc.gltf.get("skins") or []):   # one animation driving two characters (QA)
        if k != si and isinstance(other, dict) and len(tgt & (set(other.get("joints") or []) - set(rig.nodes))) >= 2:
            warn.append(f"the animation also drives skin {k} ({other.get('name') or 'unnamed'}), which is not filled: "
                        "its channels stay as authored; give each character its own animation to fill both")
    samplers = anim.get("samplers") or []
    where = f"{path}: animation {aname!r}"

    extras = (anim.get("extras") or {}).get(EXTRAS_KEY) if isinstance(anim.get("extras"), dict) else None
    extras = extras if isinstance(extras, dict) else {}
    chans, raw = [], []       # raw: the values as written, where this tool stored their fingerprints
    above = set(_ancestors(rig.nodes[0], _parents_of(doc)))
    moved = []                              # nodes above the skeleton that this animation moves
    for ci, ch in enumerate(anim.get("channels") or []):
        tgt = ch.get("target") or {}
        node, prop = tgt.get("node"), tgt.get("path")
        if node in above and prop in ("translation", "rotation") and node not in moved:
            moved.append(node)
        if node not in index or prop not in ("translation", "rotation", "scale"):
            continue
        si = ch.get("sampler")
        if not isinstance(si, int) or not 0 <= si < len(samplers):
            raise InputError(f"{where}: channel {ci} refers to sampler {si!r}, which does not exist")
        s = samplers[si]
        interp = s.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise InputError(f"{where}: sampler {si} has unknown interpolation {interp!r}")
        t = _accessor(doc, s.get("input"), f"sampler {si} input")[:, 0]
        if t.size == 0 or not np.isfinite(t).all():
            raise InputError(f"{where}: sampler {si} has empty or non-finite key times")
        if (np.diff(t) <= 0).any():
            k = int(np.argmax(np.diff(t) <= 0))
            what = "repeats" if t[k + 1] == t[k] else "comes before"
            raise InputError(f"{where}: sampler {si} key times are not increasing (key {k + 1} at {t[k + 1]:g} s "
                             f"{what} key {k} at {t[k]:g} s)")
        out = _accessor(doc, s.get("output"), f"sampler {si} output")
        width = 4 if prop == "rotation" else 3
        need = len(t) * (3 if interp == "CUBICSPLINE" else 1)
        if out.shape != (need, width):
            raise InputError(f"{where}: sampler {si} has {out.shape[0]}x{out.shape[1]} output values "
                             f"for {len(t)} {interp} keys of {prop}")
        if not np.isfinite(out).all():
            k = int(np.argwhere(~np.isfinite(out).all(axis=1))[0][0])
            raise InputError(f"{where}: non-finite {prop} value at key {k} of sampler {si} "
                             f"(joint {rig.names[index[node]]!r})")
        if "frame_digests" in extras and prop != "scale":
            raw.append((int(node), prop, t, out.astype(np.float32)))
        if prop == "translation":
            limits.check_values(f"{where}: sampler {si} output", out, "translation")
        if prop == "rotation":
            vals = out if interp != "CUBICSPLINE" else out[1::3]
            n = np.linalg.norm(vals, axis=1)
            if (np.abs(n - 1.0) > _UNIT_TOL).any():
                k = int(np.argmax(np.abs(n - 1.0)))
                raise InputError(f"{where}: non-unit rotation (|q| = {n[k]:.4g}) at key {k} of sampler {si} "
                                 f"(joint {rig.names[index[node]]!r})")
            out = np.concatenate([out[:, 3:], out[:, :3]], axis=1)  # xyzw -> wxyz
            if interp != "CUBICSPLINE":
                out = out / n[:, None]
        chans.append((index[node], prop, t, out, interp))
    if not chans:
        raise InputError(f"{where} animates none of the joints of skin {rig.skin}")

    all_t = np.unique(np.concatenate([c[2] for c in chans]))
    t0 = float(all_t[0])
    stored = extras.get("fps")
    stored = float(stored) if isinstance(stored, (int, float)) and np.isfinite(stored) and stored > 0 else None
    if stored is not None and not limits.MIN_FPS <= stored <= limits.MAX_FPS:
        # a broken note (hand-edited, another tool's number): the key times decide, as for a re-timed file
        warn.append(f"its usdinbetween extras say {stored:g} fps, outside {limits.MIN_FPS:g} to {limits.MAX_FPS:g} "
                    "fps: the extras are ignored")
        extras, stored = {}, None
    if stored is not None and not _on_grid((all_t - t0) * stored):
        # written by this tool, then re-timed by another (a 24 fps re-export keeping the extras):
        # the key times say how the clip plays, not the note (it was read at 30 fps, keys moved; found by QA)
        warn.append(f"its usdinbetween extras say {stored:g} fps but its key times are not on that grid (re-timed by "
                    "another tool?): the extras are ignored")
        extras, stored = {}, None
    if fps is None:
        if stored is not None:
            fps = stored
        else:
            fps, w = infer_fps(all_t)
            if w:
                warn.append(w)
    fps = limits.check_fps(f"{path}: animation {aname!r}", fps)
    limits.check_duration(f"{where} (key times {t0:g} to {float(all_t[-1]):g} s)", float(all_t[-1]) - t0)

    def to_frames(t):
        x = (t - t0) * fps
        r = np.rint(x)
        return np.where(np.abs(x - r) < _ALIGN_TOL, r, x)

    T = limits.check_frames(where, int(np.rint((all_t[-1] - t0) * fps)) + 1, len(rig.nodes), fps)
    rot = np.repeat(rig.rest_q[None], T, axis=0)
    pos = np.repeat(rig.rest_t[None], T, axis=0)
    for j, prop, t, out, interp in chans:
        val = _sample(to_frames(t), out, interp, T, fps, prop == "rotation")
        if prop == "rotation":
            rot[:, j] = val
        elif prop == "translation":
            pos[:, j] = val
        elif not np.allclose(val, 1.0, atol=1e-4):
            warn.append(f"joint {rig.names[j]!r} has animated scale; scale is ignored")

    keys = np.zeros(T, dtype=bool)
    stored = extras.get("keys")
    if isinstance(stored, list) and stored and all(isinstance(k, int) and 0 <= k < T for k in stored):
        keys[stored] = True
        # frames edited since this tool wrote them (their samples no longer match): keys too
        if raw and all(len(t) == T and len(o) == T for _, _, t, o in raw):
            note = keep_edited(keys, edited_frames(extras["frame_digests"], *[o for *_, o in sorted(
                raw, key=lambda c: (c[0], c[1]))]), "frames", str)
            if note:
                warn.append(note)
    else:
        kf = np.rint((all_t - t0) * fps).astype(np.int64)
        keys[np.clip(kf, 0, T - 1)] = True
    # the authored time of each key frame, written back as it was (an exporter's times off the
    # exact grid, Blender's frame x 1.0000001 / 30, came back 1-2 float32 units off, found by QA)
    kf = np.rint((all_t - t0) * fps).astype(np.int64)
    on_frame = (np.abs((all_t - t0) * fps - kf) < _ALIGN_TOL) & (kf >= 0) & (kf < T)
    key_times = {int(k): float(t) for k, t in zip(kf[on_frame], all_t[on_frame]) if keys[int(k)]}

    # Metres -> cm; fold the root joint's ancestors into the root (world space, Y up).
    sc = 100.0 * rig.frame_s
    offsets = rig.rest_t * sc
    rest_rot = rig.rest_q.copy()
    offsets[0] = quat.rotate(rig.frame_q, rig.rest_t[0]) * sc + rig.frame_t * 100.0
    rest_rot[0] = quat.mul(rig.frame_q, rest_rot[0])
    bind_rot = None
    if rig.bind_q is not None:
        bind_rot = rig.bind_q.copy()
        bind_rot[0] = rest_rot[0]
    pos = pos * sc
    pos[:, 0] = quat.rotate(rig.frame_q, pos[:, 0]) + rig.frame_t * 100.0
    rot[:, 0] = quat.mul(rig.frame_q, rot[:, 0])
    rot = quat.unroll(rot, axis=0)

    if moved:
        nm = _node_names(doc, moved)
        warn.append(f"node {nm[0]!r} above the skeleton is animated (root motion on a parent node); only its node "
                    "transform is used, not its animation: bake that motion onto the root joint to have it in-betweened")
    for w in warn:
        warnings.warn(f"{path}: {w}", stacklevel=2)
    skin = _skins(doc)[rig.skin]
    skeleton = Skeleton(names=rig.names, parents=rig.parents, offsets=offsets, rest_rotations=rest_rot,
                        units="centimeters", up_axis="Y", name=skin.get("name") or Path(path).stem,
                        bind_rotations=bind_rot, humanoid=_humanoid(doc, list(rig.nodes)))
    meta = dict(format="gltf", path=str(Path(path).resolve()), skin=rig.skin, joint_nodes=list(rig.nodes),
                extra_root=rig.extra_root, animation=ai, animation_name=aname, time_offset=t0, key_times=key_times,
                source_animation_name=raw_name,
                root_frame=dict(rotation=rig.frame_q.tolist(), translation=(rig.frame_t * 100.0).tolist(),
                                scale=sc / 100.0),
                warnings=warn)
    return Clip(skeleton, rot, pos, fps=fps, keys=keys, name=aname, source=path, meta=meta)


# --- writing ----------------------------------------------------------------------

class _Blob:
    """One output buffer: append 4-byte aligned blobs, add views and accessors."""

    def __init__(self, gltf: dict, data: bytes = b""):
        self.gltf = gltf
        self.data = bytearray(data)
        self._pad()

    def _pad(self):
        self.data.extend(b"\x00" * (-len(self.data) % 4))

    def view(self, raw: bytes, target: int | None = None) -> int:
        self._pad()
        bv = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            bv["target"] = target
        self.data.extend(raw)
        self._pad()
        self.gltf.setdefault("bufferViews", []).append(bv)
        return len(self.gltf["bufferViews"]) - 1

    def accessor(self, view: int, offset: int, arr: np.ndarray, atype: str, ctype: int = FLOAT,
                 bounds: bool = False) -> int:
        acc = {"bufferView": view, "byteOffset": offset, "componentType": ctype, "count": int(arr.shape[0]),
               "type": atype}
        if bounds:
            flat = arr.reshape(arr.shape[0], -1)
            if ctype == FLOAT:
                acc["min"] = [float(x) for x in flat.min(axis=0)]
                acc["max"] = [float(x) for x in flat.max(axis=0)]
            else:
                acc["min"] = [int(x) for x in flat.min(axis=0)]
                acc["max"] = [int(x) for x in flat.max(axis=0)]
        self.gltf.setdefault("accessors", []).append(acc)
        return len(self.gltf["accessors"]) - 1

    def add(self, arr: np.ndarray, atype: str, ctype: int = FLOAT, bounds: bool = False, target=None) -> int:
        return self.accessor(self.view(np.ascontiguousarray(arr).tobytes(), target), 0, arr, atype, ctype, bounds)


def _merge_template(doc: _Doc, out_path: Path) -> tuple[dict, _Blob]:
    """A deep copy of the template with all its buffers merged into one output buffer and
    image files embedded when the output goes to another folder."""
    g = copy.deepcopy(doc.gltf)
    data = bytearray()
    base = []
    for b in doc.buffers:
        data.extend(b"\x00" * (-len(data) % 4))
        base.append(len(data))
        data.extend(b)
    for bv in g.get("bufferViews", []) or []:
        bv["byteOffset"] = int(bv.get("byteOffset", 0)) + base[int(bv.get("buffer", 0))]
        bv["buffer"] = 0
    g.pop("buffers", None)
    blob = _Blob(g, bytes(data))
    src_dir, out_dir = doc.path.parent.resolve(), out_path.resolve().parent
    if src_dir != out_dir:
        # Relative image files would not be found (or would escape the output's folder):
        # embed them in the output buffer.
        for i, im in enumerate(g.get("images", []) or []):
            uri = im.get("uri")
            if not isinstance(uri, str) or uri.startswith("data:"):
                continue
            f = _local_uri(uri, doc.path.parent, f"image {i}", doc.path)
            try:
                raw = f.read_bytes()
            except OSError as e:
                raise InputError(f"{doc.path}: image {i} file {uri!r} cannot be read ({e.strerror})") from None
            mime = im.get("mimeType") or _image_mime(raw, f)
            if mime is None:
                raise InputError(f"{doc.path}: image {i} ({uri!r}) is of unknown type and cannot be embedded; "
                                 f"write the output next to the template")
            del im["uri"]
            im["bufferView"] = blob.view(raw)
            im["mimeType"] = mime
    return g, blob


def _image_mime(raw: bytes, f: Path) -> str | None:
    if raw.startswith(b"\x89PNG"):
        return "image/png"
    if raw.startswith(b"\xff\xd8"):
        return "image/jpeg"
    if raw[:4] == b"RIFF" and raw[8:12] == b"WEBP":
        return "image/webp"
    if raw.startswith(b"\xabKTX 20"):
        return "image/ktx2"
    return {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webp": "image/webp",
            ".ktx2": "image/ktx2"}.get(f.suffix.lower())


def _template_rig(doc: _Doc, clip: Clip) -> tuple[_Rig, list[int]]:
    """The template skin the clip animates and, per clip joint, its node."""
    skins = _skins(doc)
    if not skins:
        raise InputError(f"{doc.path}: the template has no skin and no animated nodes to animate")
    same = clip.meta.get("format") == "gltf" and clip.meta.get("path") == str(doc.path.resolve())
    order = [clip.meta["skin"]] if same and isinstance(clip.meta.get("skin"), int) and clip.meta["skin"] < len(skins) else []
    order += [i for i in range(len(skins)) if i not in order]
    best, missing = None, None
    for si in order:
        rig = _rig(doc, si)
        by_name = {n: k for k, n in enumerate(rig.names)}
        miss = [n for n in clip.skeleton.names if n not in by_name]
        if not miss:
            best = (rig, [by_name[n] for n in clip.skeleton.names])
            break
        if missing is None or len(miss) < len(missing):
            missing = miss
    if best is None:
        raise InputError(f"{doc.path}: no skin of the template has the clip's joints {missing[:8]}; "
                         f"write without a template or map the clip onto this rig first")
    rig, cidx = best
    if cidx[0] != 0:
        raise InputError(f"{doc.path}: the clip's root joint {clip.skeleton.names[0]!r} is not the root of "
                         f"skin {rig.skin} ({rig.names[0]!r})")
    p = clip.skeleton.parents
    wrong = [clip.skeleton.names[j] for j in range(1, len(p)) if rig.parents[cidx[j]] != cidx[p[j]]]
    if wrong:
        raise InputError(f"{doc.path}: joints {wrong[:8]} have other parents in skin {rig.skin} than in the clip")
    return rig, [rig.nodes[k] for k in cidx]


def _node_space(clip: Clip, fq, ft_cm, fs) -> tuple[np.ndarray, np.ndarray]:
    """Clip (cm, world) -> node-local rotations (w-first) and translations in metres."""
    rot = quat.normalize(clip.rotations).copy()
    sc = 100.0 * fs
    pos = clip.positions / sc
    iq = quat.inv(fq)
    rot[:, 0] = quat.mul(iq, rot[:, 0])
    pos[:, 0] = quat.rotate(iq, clip.positions[:, 0] - ft_cm) / sc
    return rot, pos


def _standalone(clip: Clip) -> tuple[dict, _Blob, list[int]]:
    skel = clip.skeleton
    J = len(skel)
    g: dict = {"asset": {"version": "2.0", "generator": "usdinbetween"}, "scene": 0}
    blob = _Blob(g)
    rest_q = quat.normalize(skel.standing_rotations())
    rest_t = skel.offsets / 100.0
    nodes = []
    for j in range(J):
        q = rest_q[j]
        n = {"name": skel.names[j], "translation": [float(x) for x in rest_t[j]],
             "rotation": [float(q[1]), float(q[2]), float(q[3]), float(q[0])]}
        kids = [int(c) for c in np.nonzero(skel.parents == j)[0]]
        if kids:
            n["children"] = kids
        nodes.append(n)
    mesh_node = J
    nodes.append({"name": f"{skel.name or 'rig'}_mesh", "mesh": 0, "skin": 0})
    g["nodes"] = nodes
    g["scenes"] = [{"nodes": [0, mesh_node]}]
    # Inverse bind matrices: inverse of each joint's rest world matrix, column-major.
    grot, gpos = fk(rest_q, rest_t, skel.parents)
    world = np.zeros((J, 4, 4))
    world[:, :3, :3] = quat.to_matrix(grot)
    world[:, :3, 3] = gpos
    world[:, 3, 3] = 1.0
    ibm = np.linalg.inv(world)
    ibm[:, 3, :] = [0.0, 0.0, 0.0, 1.0]
    ibm_acc = blob.add(np.swapaxes(ibm, 1, 2).reshape(J, 16).astype(np.float32), "MAT4")
    g["skins"] = [{"name": skel.name or "skeleton", "joints": list(range(J)), "inverseBindMatrices": ibm_acc,
                   "skeleton": 0}]
    # A tiny mesh: one small triangle per joint at its rest position, weighted fully to it.
    size = 0.02
    tri = np.array([[0.0, 0.0, 0.0], [size, 0.0, 0.0], [0.0, size, 0.0]])
    verts = (gpos[:, None, :] + tri[None]).reshape(-1, 3).astype(np.float32)
    jtype, jdt = (UNSIGNED_BYTE, np.uint8) if J < 256 else (UNSIGNED_SHORT, np.uint16)
    jidx = np.zeros((3 * J, 4), dtype=jdt)
    jidx[:, 0] = np.repeat(np.arange(J), 3)
    wts = np.zeros((3 * J, 4), dtype=np.float32)
    wts[:, 0] = 1.0
    attrs = {"POSITION": blob.add(verts, "VEC3", bounds=True, target=ARRAY_BUFFER),
             "JOINTS_0": blob.add(jidx, "VEC4", ctype=jtype, target=ARRAY_BUFFER),
             "WEIGHTS_0": blob.add(wts, "VEC4", target=ARRAY_BUFFER)}
    g["meshes"] = [{"name": f"{skel.name or 'rig'}_joints", "primitives": [{"attributes": attrs, "mode": 4}]}]
    return g, blob, list(range(J))


def _sampler_accessors(anim) -> set[int]:
    if not isinstance(anim, dict):
        return set()
    return {s[k] for s in anim.get("samplers") or [] if isinstance(s, dict)
            for k in ("input", "output") if isinstance(s.get(k), int)}


def _frame_digests(channels: list) -> list[int]:
    """Per-frame fingerprints (framedigest) of (node, path, (T, w) values as written) channels,
    in node and path order, so the file's channel order does not matter."""
    return [int(d) for d in frame_digests(*[a for _, _, a in sorted(channels, key=lambda c: (c[0], c[1]))])]


def _add_animation(g: dict, blob: _Blob, clip: Clip, name: str, nodes: list[int], fq, ft_cm, fs,
                   time_offset: float, at: int | None = None, key_times: dict | None = None) -> set[int]:
    """Add (or, ``at``, replace) the clip's animation; returns the accessors of the samplers
    it replaced (candidates for :func:`gltfprune.drop_unused`)."""
    rot, pos = _node_space(clip, fq, ft_cm, fs)
    T = clip.num_frames
    times = (time_offset + np.arange(T) / clip.fps).astype(np.float32)
    if key_times:   # the source's own key times at its keys, where they keep the times increasing
        kt = times.copy()
        for k, t in key_times.items():
            if 0 <= k < T and clip.keys[k]:
                kt[k] = np.float32(t)
        if T < 2 or (np.diff(kt) > 0).all():
            times = kt
    if T > 1 and not (np.diff(times) > 0).all():
        raise InputError(f"clip {clip.name!r}: {T} frames at {clip.fps} fps do not fit float32 key times")
    qx = np.concatenate([rot[..., 1:], rot[..., :1]], axis=-1)  # wxyz -> xyzw
    qx = qx / np.linalg.norm(qx, axis=-1, keepdims=True)
    # One view: times, then per joint translations (T, 3) and rotations (T, 4), all float32.
    tr = np.ascontiguousarray(np.swapaxes(pos, 0, 1), dtype=np.float32)  # (J, T, 3)
    rq = np.ascontiguousarray(np.swapaxes(qx, 0, 1), dtype=np.float32)   # (J, T, 4)
    view = blob.view(times.tobytes() + tr.tobytes() + rq.tobytes())
    t_acc = blob.accessor(view, 0, times.reshape(T, 1), "SCALAR", bounds=True)
    base_t = times.nbytes
    base_r = base_t + tr.nbytes
    samplers, channels = [], []
    for j, node in enumerate(nodes):
        a_t = blob.accessor(view, base_t + j * T * 12, tr[j], "VEC3")
        a_r = blob.accessor(view, base_r + j * T * 16, rq[j], "VEC4")
        for acc, prop in ((a_t, "translation"), (a_r, "rotation")):
            samplers.append({"input": t_acc, "output": acc, "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": int(node), "path": prop}})
    keys = [int(k) for k in np.nonzero(clip.keys)[0]]
    anims = g.setdefault("animations", [])
    new = {"name": name, "channels": channels, "samplers": samplers,
           "extras": {EXTRAS_KEY: {"fps": float(clip.fps), "keys": keys,
                                   "frame_digests": _frame_digests([(int(n), p, a) for j, n in enumerate(nodes)
                                                                    for p, a in (("rotation", rq[j]), ("translation", tr[j]))])}}}
    if at is not None and 0 <= at < len(anims) and isinstance(anims[at], dict):
        # Replace the source animation in place; keep its channels on anything not written
        # here (other nodes, scale, morph weights) and its other extras.
        old = anims[at]
        written = {(int(n), p) for n in nodes for p in ("translation", "rotation")}
        old_samplers = old.get("samplers") or []
        for ch in old.get("channels") or []:
            tgt = ch.get("target") or {}
            si = ch.get("sampler")
            if (tgt.get("node"), tgt.get("path")) in written or not isinstance(si, int) or not 0 <= si < len(old_samplers):
                continue
            new["samplers"].append(old_samplers[si])
            new["channels"].append({**ch, "sampler": len(new["samplers"]) - 1})
        extras = dict(old.get("extras") or {}) if isinstance(old.get("extras"), dict) else {}
        extras[EXTRAS_KEY] = new["extras"][EXTRAS_KEY]
        new["extras"] = extras
        anims[at] = new
        return _sampler_accessors(old)
    gone = set().union(*(_sampler_accessors(a) for a in anims if isinstance(a, dict) and a.get("name") == name))
    anims[:] = [a for a in anims if a.get("name") != name]
    anims.append(new)
    return gone


def _write_file(g: dict, blob: _Blob, path: Path) -> None:
    data = bytes(blob.data)
    glb = path.suffix.lower() in BINARY_EXTENSIONS
    if data:
        buf = {"byteLength": len(data)}
        if not glb:
            buf["uri"] = "data:application/octet-stream;base64," + base64.b64encode(data).decode("ascii")
        g["buffers"] = [buf]
    else:
        g.pop("buffers", None)
    if glb:
        js = json.dumps(g, separators=(",", ":"), allow_nan=False).encode("utf-8")
        js += b" " * (-len(js) % 4)
        chunks = struct.pack("<II", len(js), CHUNK_JSON) + js
        if data:
            data += b"\x00" * (-len(data) % 4)
            chunks += struct.pack("<II", len(data), CHUNK_BIN) + data
        out = struct.pack("<III", GLB_MAGIC, 2, 12 + len(chunks)) + chunks
    else:
        out = json.dumps(g, indent=1, allow_nan=False).encode("utf-8")
    with atomic_open(path, "wb") as f:
        f.write(out)


def write_gltf(clip: Clip, path, template=None, variations=None, animation_name: str = "inbetween",
               replace: bool = False) -> None:
    """Write ``clip`` (or ``variations``) as glTF 2.0; see the module docstring.
    ``replace`` with ``template`` the file the clip was read from: the clip replaces the
    animation it was read from, in place and under its name (``variations``: the first
    one does, the others are added as ``<name>_1``, ``<name>_2``, ...)."""
    try:
        _write_gltf(clip, path, template, variations, animation_name, replace)
    except InputError:
        raise
    except _MALFORMED as e:
        if template is None:
            raise
        raise _malformed(template, e) from None


def _write_gltf(clip: Clip, path, template=None, variations=None, animation_name: str = "inbetween",
                replace: bool = False) -> None:
    path = Path(path)
    if path.suffix.lower() not in EXTENSIONS:
        raise InputError(f"{path}: cannot write glTF with extension {path.suffix!r}; use .gltf, .glb or .vrma")
    src = clip.source if clip.source and Path(clip.source).exists() else None
    check_not_input(path, template, src)
    clips = clips_to_write(clip, variations)
    same_file = template is not None and clip.meta.get("format") == "gltf" and \
        clip.meta.get("path") == str(Path(template).resolve())
    time_offset = float(clip.meta.get("time_offset", 0.0)) if same_file else 0.0
    if template is not None:
        doc = _load(template)
        rig, nodes = _template_rig(doc, clip)
        g, blob = _merge_template(doc, path)
        for n in nodes:  # animated nodes must use TRS, not a matrix
            node = g["nodes"][n]
            if "matrix" in node:
                t, q, s = _node_trs(node, f"node {n}", template)
                del node["matrix"]
                node.update(translation=[float(x) for x in t], rotation=[float(q[1]), float(q[2]), float(q[3]), float(q[0])],
                            scale=[float(x) for x in s])
        fq, ft_cm, fs = rig.frame_q, rig.frame_t * 100.0, rig.frame_s
    else:
        g, blob, nodes = _standalone(clip)
        fq, ft_cm, fs = quat.identity(), np.zeros(3), 1.0
    at = None
    if replace and same_file and isinstance(clip.meta.get("animation"), int):
        at = clip.meta["animation"]
        animation_name = str(clip.meta.get("animation_name") or animation_name)
        own = clip.meta.get("source_animation_name", animation_name)
    else:
        own = animation_name
    # the others <name>_1, ...: names no other animation of the file has (a user's walk_1 is kept)
    taken = {a.get("name") for i, a in enumerate(g.get("animations") or []) if isinstance(a, dict) and i != at}
    names, k = [own if isinstance(own, str) else animation_name], 1
    while len(names) < len(clips):
        cand = f"{animation_name}_{k}"
        if cand not in taken:
            names.append(cand)
        k += 1
    replaced = set()
    for k, (name, c) in enumerate(zip(names, clips)):
        replaced |= _add_animation(g, blob, c, name, nodes, fq, ft_cm, fs, time_offset, at=at if k == 0 else None,
                                   key_times=clip.meta.get("key_times") if same_file else None)
    # the replaced keys' accessors, views and bytes go (the validator's UNUSED_OBJECT; the file would grow)
    blob.data = bytearray(gltfprune.drop_unused(g, bytes(blob.data), replaced))
    _write_file(g, blob, path)
