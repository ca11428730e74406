"""FBX skeletal animation in (binary or ASCII FBX 7, read only): the clips game pipelines trade.

The skeleton is the file's ``LimbNode`` models (with any model between two of them, and,
for several skeleton roots, the node they share); the models above it and the file's axis
system and unit (``GlobalSettings``) are folded into the root, so the clip is Y up in
centimetres. A joint's local transform is FBX's own
``T * Roff * Rp * Rpre * R * Rpost^-1 * Rp^-1 * Soff * Sp * S * Sp^-1`` with ``R`` from Euler
angles in the joint's ``RotationOrder`` (``eEulerXYZ``: X applied first) and scale left out
(joints are rigid here; animated scale is reported). Animation: each ``AnimationStack``
(take) is an animation, named as the file names it, its base layer read; a curve is
evaluated at every frame as its keys say (constant, linear, or cubic from the stored
slopes). Key frames are the frames any joint channel has a key on; the frame rate is the
file's ``TimeMode`` (``CustomFrameRate``) where the keys lie on it, else the one they fit.
The bind pose (``Pose`` of type ``BindPose``, else the skin clusters' ``TransformLink``) is
the rig map's calibration candidate. Bones written as plain nodes (``Null``: no ``LimbNode``
in the file) are found by the skin clusters that bind them, or with no skin either, as the
tree of nodes the take moves.

Written clips go to glTF, USD or BVH: this module does not write FBX.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from . import fbxascii, limits, quat
from .clip import Clip
from .errors import InputError
from .fbxbinary import MAX_VERSION, MIN_VERSION, Node, parse
from .keytimes import ALIGN_TOL, infer_fps
from .kinematics import bind_pose_rotations
from .skeleton import Skeleton, moved_subtree

EXTENSIONS = (".fbx",)
KTIME_PER_SECOND = 46_186_158_000
# FbxTime::EMode -> frames per second (0 is the default mode, 14 custom: CustomFrameRate)
_TIME_MODES = {1: 120.0, 2: 100.0, 3: 60.0, 4: 50.0, 5: 48.0, 6: 30.0, 7: 30.0, 8: 30000 / 1001, 9: 30000 / 1001,
               10: 25.0, 11: 24.0, 12: 1000.0, 13: 24000 / 1001, 15: 96.0, 16: 72.0, 17: 60000 / 1001,
               18: 120000 / 1001}
_ORDERS = {0: "XYZ", 1: "XZY", 2: "YZX", 3: "YXZ", 4: "ZXY", 5: "ZYX", 6: "XYZ"}
_JOINT_TYPES = ("LimbNode", "Limb", "Root")
_CONSTANT, _LINEAR, _CUBIC = 0x2, 0x4, 0x8


def _name(s) -> str:
    """An FBX object name without its class ('Hips\\x00\\x01Model' -> 'Hips')."""
    return str(s).split("\x00\x01")[0]


def _props70(node: Node | None) -> dict:
    out = {}
    if node is not None:
        p70 = node.find("Properties70")
        for p in (p70.children if p70 is not None else []):
            if p.name == "P" and p.props:
                out[str(p.props[0])] = p.props[4:]
    return out


def _vec(props: dict, key: str, default=(0.0, 0.0, 0.0)) -> np.ndarray:
    v = props.get(key)
    try:
        a = np.asarray([float(x) for x in v[:3]], dtype=np.float64) if v is not None and len(v) >= 3 else None
    except (TypeError, ValueError):
        a = None
    return np.asarray(default, dtype=np.float64) if a is None or not np.isfinite(a).all() else a


def _num(props: dict, key: str, default):
    v = props.get(key)
    if not v:
        return default
    try:
        x = float(v[0])
    except (TypeError, ValueError):
        return default
    return x if np.isfinite(x) else default


def _array(parent: Node | None, name: str, dtype, where) -> np.ndarray:
    """The values of ``parent``'s array record ``name`` (1-D, ``dtype``; empty when it is not
    there); InputError where the record holds something else (a string, a non-finite number
    where integers are meant)."""
    c = parent.find(name) if parent is not None else None
    if c is None or not c.props:
        return np.zeros(0, dtype=dtype)
    v = c.props[0]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = np.array([v])
    what = _name(parent.props[1]) if len(parent.props) > 1 and isinstance(parent.props[1], str) else parent.name
    if not isinstance(v, np.ndarray) or v.dtype.kind not in "iuf":
        raise InputError(f"{where}: the {name} of {parent.name} {what!r} is not an array of numbers")
    if np.dtype(dtype).kind in "iu" and v.dtype.kind == "f":
        if not np.isfinite(v).all() or (np.abs(v) > 2.0 ** 62).any():
            raise InputError(f"{where}: the {name} of {parent.name} {what!r} holds a number that is not a 64-bit integer")
    return v.astype(dtype).reshape(-1)


def euler_to_quat(deg: np.ndarray, order: str) -> np.ndarray:
    """Quaternions of FBX Euler angles (..., 3) in degrees, X Y Z, rotated in ``order`` (the
    first letter applied first: ``XYZ`` is ``Rz * Ry * Rx``)."""
    idx = {"X": 0, "Y": 1, "Z": 2}
    rev = order[::-1]
    return quat.from_euler(np.stack([deg[..., idx[c]] for c in rev], axis=-1), rev.lower(), degrees=True)


class _Scene:
    """The objects, connections and settings of one FBX document."""

    def __init__(self, root: Node, where: str):
        self.where = where
        objects = root.find("Objects")
        if objects is None:
            raise InputError(f"{where}: an FBX file with no Objects (no scene)")
        self.objects: dict[int, Node] = {}
        for o in objects.children:
            if o.props and isinstance(o.props[0], int):
                self.objects[o.props[0]] = o
        self.props = {i: _props70(o) for i, o in self.objects.items()}
        self.children: dict[int, list] = {}     # parent id -> [(child id, property)]
        self.parent_of: dict[int, int] = {}      # model -> model (OO)
        conns = root.find("Connections")
        for c in (conns.children if conns is not None else []):
            if c.name != "C" or len(c.props) < 3:
                continue
            kind, child, parent = c.props[0], c.props[1], c.props[2]
            prop = c.props[3] if len(c.props) > 3 else None
            self.children.setdefault(parent, []).append((child, prop))
            if kind == "OO" and self.kind(child) == "Model" and (self.kind(parent) == "Model"):
                self.parent_of[child] = parent
        # skin clusters: the bone each one binds (a model linked to it) and its bind matrix
        self.cluster_of: dict[int, Node] = {}
        for parent, kids in self.children.items():
            o = self.objects.get(parent)
            if o is not None and o.name == "Deformer" and len(o.props) > 2 and str(o.props[2]) == "Cluster":
                for child, _ in kids:
                    if self.kind(child) == "Model":
                        self.cluster_of[child] = o
        self.settings = _props70(root.find("GlobalSettings"))

    def kind(self, i) -> str | None:
        o = self.objects.get(i)
        return o.name if o is not None else None

    def model_type(self, i) -> str:
        o = self.objects[i]
        return str(o.props[2]) if len(o.props) > 2 else ""

    def linked(self, parent: int, kind: str, prop=None) -> list[tuple[int, object]]:
        return [(c, p) for c, p in self.children.get(parent, []) if self.kind(c) == kind and (prop is None or p == prop)]

    def ancestors(self, i: int) -> list[int]:
        out, seen = [], {i}
        while i in self.parent_of:
            i = self.parent_of[i]
            if i in seen:
                raise InputError(f"{self.where}: the model hierarchy has a cycle at {_name(self.objects[i].props[1])!r}")
            seen.add(i)
            out.append(i)
        return out


def _skeleton_nodes(sc: _Scene) -> tuple[list[int], np.ndarray, list[str]]:
    """Joint model ids (parents first), parents, warnings."""
    where = sc.where
    joints = [i for i, o in sc.objects.items() if o.name == "Model" and sc.model_type(i) in _JOINT_TYPES]
    if not joints:   # bones written as plain nodes (Null), known by the skin clusters that bind them
        joints = [i for i, o in sc.objects.items() if o.name == "Model" and i in sc.cluster_of]
    if not joints:   # no skin either (an animation exported without its mesh): the animated node tree
        joints = _animated_tree(sc)
    if not joints:
        raise InputError(f"{where}: no skeleton (no LimbNode models, no skinned bones, no animated nodes); export "
                         "the character's armature / joints")
    jset = set(joints)
    warn = []
    for j in list(joints):       # models between two joints are part of the skeleton
        chain = []
        for a in sc.ancestors(j):
            if a in jset:
                jset.update(chain)
                break
            chain.append(a)

    def joint_parent(j):
        return next((a for a in sc.ancestors(j) if a in jset), None)

    roots = [j for j in jset if joint_parent(j) is None]
    if len(roots) > 1:
        chains = [sc.ancestors(r) for r in roots]
        common = [a for a in chains[0] if all(a in c for c in chains[1:])]
        if common:
            jset.add(common[0])
            roots = [common[0]]
        else:   # separate skeletons: the largest
            size = {r: sum(1 for j in jset if r in sc.ancestors(j) or j == r) for r in roots}
            keep = max(roots, key=lambda r: (size[r], -joints.index(r) if r in joints else 0))
            others = [_name(sc.objects[r].props[1]) for r in roots if r != keep]
            warn.append(f"{len(roots)} separate skeletons; read the largest ({_name(sc.objects[keep].props[1])!r}), "
                        f"not {', '.join(others[:5])}")
            jset = {j for j in jset if j == keep or keep in sc.ancestors(j)}
            roots = [keep]
    limits.check_joints(where, len(jset))
    # parents first, keeping the file's order among siblings
    rank = {i: k for k, i in enumerate(sc.objects)}
    kids: dict[int, list[int]] = {j: [] for j in jset}
    for j in jset:
        p = joint_parent(j) if j != roots[0] else None
        if p is not None:
            kids[p].append(j)
    order, stack = [], [roots[0]]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(sorted(kids[j], key=lambda c: -rank[c]))
    limits.check_depth(where, max(len([a for a in sc.ancestors(j) if a in jset]) for j in order) + 1)
    index = {j: k for k, j in enumerate(order)}
    parents = np.array([-1] + [index[joint_parent(j)] for j in order[1:]], dtype=np.int64)
    return order, parents, warn


def _animated_tree(sc: _Scene) -> list[int]:
    """The models under the nearest common ancestor of the models an animation curve node
    moves (their largest tree), meshes, cameras and lights left out."""
    moved = sorted({parent for parent, kids in sc.children.items() if sc.kind(parent) == "Model"
                    for c, prop in kids if sc.kind(c) == "AnimationCurveNode"
                    and prop in ("Lcl Translation", "Lcl Rotation")})
    if not moved:
        return []
    kids: dict[int, list[int]] = {}
    for child, parent in sc.parent_of.items():
        kids.setdefault(parent, []).append(child)
    return moved_subtree(moved, sc.ancestors, kids, lambda m: sc.model_type(m) not in ("Mesh", "Camera", "Light"))


class _Static:
    """A model's transform properties (file units, degrees)."""

    def __init__(self, props: dict):
        self.t = _vec(props, "Lcl Translation")
        self.r = _vec(props, "Lcl Rotation")
        self.s = _vec(props, "Lcl Scaling", (1.0, 1.0, 1.0))
        # pre / post rotations and the rotation order count only where RotationActive is set
        # (the FBX SDK's rule, and Blender's importer's)
        active = bool(_num(props, "RotationActive", 0))
        self.pre = euler_to_quat(_vec(props, "PreRotation"), "XYZ") if active else quat.identity()
        self.post = euler_to_quat(_vec(props, "PostRotation"), "XYZ") if active else quat.identity()
        self.order = _ORDERS.get(int(_num(props, "RotationOrder", 0)), "XYZ") if active else "XYZ"
        self.roff = _vec(props, "RotationOffset")
        self.rp = _vec(props, "RotationPivot")
        self.soff = _vec(props, "ScalingOffset")
        self.sp = _vec(props, "ScalingPivot")

    def rotation(self, r: np.ndarray) -> np.ndarray:
        """``Rpre R Rpost^-1`` for Lcl Euler angles ``r`` (..., 3)."""
        return quat.mul(quat.mul(self.pre, euler_to_quat(r, self.order)), quat.inv(self.post))

    def local(self, t: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(translation, rotation) of ``T Roff Rp Rpre R Rpost^-1 Rp^-1 Soff`` for Lcl values
        ``t``, ``r`` (..., 3): the transform without scale."""
        q = self.rotation(r)
        return t + self.roff + self.rp + quat.rotate(q, self.soff - self.rp), q

    def matrix(self) -> np.ndarray:
        """The static local matrix, scale included (4, 4), column vectors."""
        r = quat.to_matrix(self.rotation(self.r))
        m = np.eye(4)
        m[:3, :3] = r * self.s[None, :]
        m[:3, 3] = self.t + self.roff + self.rp + r @ (self.soff + self.sp - self.rp - self.s * self.sp)
        return m


def _axis_rotation(settings: dict, where: str) -> np.ndarray:
    """The rotation from the file's axis system to Y up (quaternion)."""
    axes = np.eye(3)
    up, front, coord = (int(_num(settings, k, d)) for k, d in (("UpAxis", 1), ("FrontAxis", 2), ("CoordAxis", 0)))
    su, sf, sc = (1.0 if _num(settings, k, 1) >= 0 else -1.0 for k in ("UpAxisSign", "FrontAxisSign", "CoordAxisSign"))
    if sorted((up, front, coord)) != [0, 1, 2]:
        return quat.identity()
    m = np.stack([axes[coord] * sc, axes[up] * su, axes[front] * sf])     # file -> canonical (X right, Y up, Z front)
    if np.linalg.det(m) < 0:
        raise InputError(f"{where}: a left-handed FBX axis system (UpAxis {up}, FrontAxis {front}, CoordAxis "
                         f"{coord}); export it right-handed (the FBX default)")
    return quat.from_matrix(m)


def _curve(sc: _Scene, cid: int, fps: float, t0: int, T: int) -> tuple[np.ndarray, np.ndarray]:
    """A curve's values at frames 0..T-1 and its key frames (rounded, in range)."""
    c = sc.objects[cid]
    times = _array(c, "KeyTime", np.int64, sc.where)
    vals = _array(c, "KeyValueFloat", np.float64, sc.where)
    if len(times) != len(vals):
        raise InputError(f"{sc.where}: animation curve {cid} has {len(times)} key times and {len(vals)} values")
    if not len(times):
        d = _array(c, "Default", np.float64, sc.where)
        v = float(d[0]) if d.size and np.isfinite(d[0]) else 0.0
        return np.full(T, v), np.zeros(0, dtype=np.int64)
    if not np.isfinite(vals).all():
        raise InputError(f"{sc.where}: animation curve {cid} has a non-finite key value")
    if (np.diff(times) <= 0).any():
        raise InputError(f"{sc.where}: animation curve {cid} has key times out of order")
    kf = (times.astype(np.float64) - float(t0)) / KTIME_PER_SECOND * fps
    flags = _expand(sc, c, "KeyAttrFlags", len(times), _LINEAR)
    slopes = _expand_data(sc, c, len(times))
    f = np.arange(T, dtype=np.float64)
    out = np.interp(f, kf, vals)
    seg = np.clip(np.searchsorted(kf, f, side="right") - 1, 0, len(kf) - 1)
    inside = (f > kf[0]) & (f < kf[-1])
    k = seg[inside]
    interp = flags[k].astype(np.int64)
    const = (interp & _CONSTANT) != 0
    cubic = ((interp & _CUBIC) != 0) & ~const
    fi = f[inside]
    o = out[inside]
    o[const] = vals[k[const]]
    if cubic.any() and slopes is not None:
        kc = k[cubic]
        dt = (kf[kc + 1] - kf[kc]) / fps
        s = (fi[cubic] - kf[kc]) / (kf[kc + 1] - kf[kc])
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        o[cubic] = h00 * vals[kc] + h10 * dt * slopes[kc, 0] + h01 * vals[kc + 1] + h11 * dt * slopes[kc, 1]
    out[inside] = o
    on = np.rint(kf)
    key_frames = on[(np.abs(kf - on) < ALIGN_TOL) & (on >= 0) & (on < T)].astype(np.int64)
    return out, key_frames


def _expand(sc: _Scene, c: Node, name: str, n: int, default: int) -> np.ndarray:
    """A per-key attribute array from FBX's shared runs (KeyAttrRefCount); ``default`` for
    every key where they do not add up."""
    vals, counts = _array(c, name, np.int64, sc.where), _array(c, "KeyAttrRefCount", np.int64, sc.where)
    if not vals.size or len(vals) != len(counts) or (counts < 0).any() or counts.sum() != n:
        return np.full(n, default)
    return np.repeat(vals, counts)


def _expand_data(sc: _Scene, c: Node, n: int) -> np.ndarray | None:
    """(n, 2) right slope and next key's left slope (value per second) per key, or None."""
    data = _array(c, "KeyAttrDataFloat", np.float64, sc.where)
    counts = _array(c, "KeyAttrRefCount", np.int64, sc.where)
    if not data.size or len(data) != 4 * len(counts) or (counts < 0).any() or counts.sum() != n \
            or not np.isfinite(data).all():
        return None
    return np.repeat(data.reshape(-1, 4)[:, :2], counts, axis=0)


def _stacks(sc: _Scene) -> list[int]:
    return [i for i, o in sc.objects.items() if o.name == "AnimationStack"]


def _load(path) -> _Scene:
    where = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    limits.check_buffer_size(where, len(raw), "the file")
    if fbxascii.is_ascii_fbx(raw[:64]):
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
        version, root = fbxascii.parse(text, where)
        if not MIN_VERSION <= version <= MAX_VERSION:
            raise InputError(f"{where}: ASCII FBX version {version / 1000:.1f}; versions {MIN_VERSION / 1000:.1f} to "
                             f"{MAX_VERSION / 1000:.1f} are read (export FBX 2011 or newer)")
        return _Scene(root, where)
    return _Scene(parse(raw, where)[1], where)


def animation_names(path) -> tuple[list[str], int | None]:
    """The takes (animation stacks) of an FBX file, the first read by default."""
    sc = _load(path)
    names = [_name(sc.objects[s].props[1]) if len(sc.objects[s].props) > 1 else f"#{k}" for k, s in enumerate(_stacks(sc))]
    return names, (0 if names else None)


def _pick_stack(sc: _Scene, animation) -> tuple[int | None, str]:
    stacks = _stacks(sc)
    names = [_name(sc.objects[s].props[1]) if len(sc.objects[s].props) > 1 else "" for s in stacks]
    if animation is None:
        return (stacks[0], names[0]) if stacks else (None, "")
    a = str(animation)
    if a in names:
        k = names.index(a)
    elif a.lstrip("#").isdigit() and int(a.lstrip("#")) < len(stacks):
        k = int(a.lstrip("#"))
    else:
        raise InputError(f"{sc.where}: no animation named {a!r}; the file has {', '.join(repr(n) for n in names) or 'none'}")
    return stacks[k], names[k]


def read_fbx(path, animation=None) -> Clip:
    """A Clip (cm, Y up) from an FBX file's skeleton and one take."""
    sc = _load(path)
    order, parents, warn = _skeleton_nodes(sc)
    names = _joint_names(sc, order)
    static = [_Static(sc.props[i]) for i in order]
    J = len(order)
    stack, aname = _pick_stack(sc, animation)
    layers = [lid for lid, _ in sc.linked(stack, "AnimationLayer")] if stack is not None else []
    if len(layers) > 1:
        warn.append(f"take {aname!r} has {len(layers)} animation layers; the base layer is read")
    curve_nodes = {cn for cn, _ in sc.linked(layers[0], "AnimationCurveNode")} if layers else set()
    fq, ft, scale, unit = _root_frame(sc, order, curve_nodes, warn)
    chans = _joint_channels(sc, order, curve_nodes)
    t0, fps, T = _frame_grid(sc, stack, chans, J, warn)
    lcl_t, lcl_r, keys = _sample(sc, chans, static, names, t0, fps, T, warn)

    pos = np.empty((T, J, 3))
    rot = np.empty((T, J, 4))
    rest_t = np.empty((J, 3))
    rest_q = np.empty((J, 4))
    for j, st in enumerate(static):
        pos[:, j], rot[:, j] = st.local(lcl_t[:, j], lcl_r[:, j])
        rest_t[j], rest_q[j] = st.local(st.t, st.r)
    bind_q = _bind_pose(sc, order, parents, rest_t, rest_q)
    # fold the frame into the root; file units -> cm
    offsets = rest_t * scale
    pos = pos * scale
    offsets[0] = quat.rotate(fq, offsets[0]) + ft
    pos[:, 0] = quat.rotate(fq, pos[:, 0]) + ft
    rest_rot = rest_q.copy()
    rest_rot[0] = quat.mul(fq, rest_rot[0])
    rot[:, 0] = quat.mul(fq, rot[:, 0])
    rot = quat.unroll(rot, axis=0)
    bind_rot = None
    if bind_q is not None:
        bind_rot = bind_q.copy()
        bind_rot[0] = rest_rot[0]
    for w in warn:
        warnings.warn(f"{path}: {w}", stacklevel=2)
    skeleton = Skeleton(names=names, parents=parents, offsets=offsets, rest_rotations=rest_rot, units="centimeters",
                        up_axis="Y", name=names[0] or Path(path).stem, bind_rotations=bind_rot)
    meta = dict(format="fbx", path=str(Path(path).resolve()), animation_name=aname, warnings=warn, unit_cm=unit,
                up_axis=_up_name(sc.settings))
    return Clip(skeleton, rot, pos, fps=fps, keys=keys, name=aname or Path(path).stem, source=str(path), meta=meta)


def _joint_names(sc: _Scene, order: list[int]) -> list[str]:
    """The joints' names; an unnamed one is ``joint<k>``, two of one name (two namespaces
    merged) are kept apart."""
    names = [_name(sc.objects[i].props[1]) if len(sc.objects[i].props) > 1 else "" for i in order]
    seen: set[str] = set()
    for k, n in enumerate(names):
        n = n.strip() or f"joint{k}"          # an unnamed model
        while n in seen:
            n = f"{n}_{k}"
        names[k] = n
        seen.add(n)
    return names


def _root_frame(sc: _Scene, order: list[int], curve_nodes: set, warn: list) -> tuple:
    """(rotation, translation cm, scale to cm, the file's cm per unit): the nodes above the root,
    the axis system and the unit folded into one frame. A node there whose curves hold one
    value (Blender bakes the armature object so) stands at it; one that moves is reported."""
    where = sc.where
    above = np.eye(4)
    moved = False
    for a in reversed(sc.ancestors(order[0])):
        st = _Static(sc.props[a])
        for cn, prop in [(c, p) for c, p in sc.children.get(a, []) if c in curve_nodes]:
            attr = {"Lcl Translation": "t", "Lcl Rotation": "r", "Lcl Scaling": "s"}.get(str(prop))
            for c, ch in sc.linked(cn, "AnimationCurve") if attr else []:
                v = _array(sc.objects[c], "KeyValueFloat", np.float64, where)
                axis = {"d|X": 0, "d|Y": 1, "d|Z": 2}.get(str(ch))
                if axis is None or not v.size or not np.isfinite(v).all():
                    continue
                moved |= bool(np.ptp(v) > 1e-6 * max(1.0, float(np.abs(v).max())))
                getattr(st, attr)[axis] = v[0]
        above = above @ st.matrix()
    if moved:
        warn.append("a node above the skeleton is animated (root motion on a parent node); only its first frame "
                    "is used: bake that motion onto the root joint to have it in-betweened")
    unit = _num(sc.settings, "UnitScaleFactor", 1.0)
    if not unit > 0:
        raise InputError(f"{where}: UnitScaleFactor {unit:g} is not positive")
    cols = above[:3, :3]
    s = np.linalg.norm(cols, axis=0)
    fq, fs, ft = quat.identity(), 1.0, above[:3, 3].copy()
    if np.allclose(s, s.mean(), rtol=1e-4) and s.mean() > 0 and np.linalg.det(cols) > 0:
        fq, fs = quat.from_matrix(cols / s), float(s.mean())
    else:
        warn.append("the nodes above the skeleton have non-uniform or mirroring scale; their rotation and scale are ignored")
    axis_q = _axis_rotation(sc.settings, where)
    return quat.mul(axis_q, fq), quat.rotate(axis_q, ft) * unit, fs * unit, unit


def _joint_channels(sc: _Scene, order: list[int], curve_nodes: set) -> dict:
    """{(joint, 'Lcl Translation' | 'Lcl Rotation' | 'Lcl Scaling'): {'node': curve node, 'd|X': curve, ...}}."""
    chans: dict[tuple[int, str], dict[str, int]] = {}
    joint_of = {m: k for k, m in enumerate(order)}
    for parent, kids in sc.children.items():
        for child, prop in kids:
            if child in curve_nodes and parent in joint_of and prop in ("Lcl Translation", "Lcl Rotation", "Lcl Scaling"):
                curves = {str(p): c for c, p in sc.linked(child, "AnimationCurve")}
                chans[(joint_of[parent], str(prop))] = {"node": child, **curves}
    return chans


def _frame_grid(sc: _Scene, stack, chans: dict, J: int, warn: list) -> tuple[int, float, int]:
    """(first frame's time in ticks, frames per second, frames): the file's TimeMode where the
    keys lie on it, else the rate they fit; from the take's start where it is before the first
    key (the frames before it hold)."""
    where = sc.where
    times = [_array(sc.objects[c], "KeyTime", np.int64, where) for ch in chans.values() for k, c in ch.items()
             if k != "node"]
    times = [t for t in times if t.size]
    all_t = np.unique(np.concatenate(times)) if times else np.zeros(1, dtype=np.int64)
    start = _num(sc.props.get(stack, {}), "LocalStart", None) if stack is not None else None
    lead = (float(all_t[0]) - start) / KTIME_PER_SECOND if start is not None else 0.0
    t0 = int(start) if 0.0 < lead <= limits.MAX_FRAMES / limits.MIN_FPS else int(all_t[0])
    fps = _file_fps(sc.settings)
    sec = (all_t.astype(np.float64) - float(t0)) / KTIME_PER_SECOND
    if fps is None or not np.all(np.abs(sec * fps - np.rint(sec * fps)) < ALIGN_TOL):
        stated = fps
        fps, w = infer_fps(sec)
        if stated is not None and times:
            warn.append(f"its key times are not on the frame grid of its TimeMode ({stated:g} fps): read at {fps:g} fps")
        if w and times:
            warn.append(w)
    fps = limits.check_fps(f"{where}: frame rate", fps)
    T = limits.check_frames(where, int(np.rint(sec[-1] * fps)) + 1, J, fps)
    off = sec * fps
    between = int((np.abs(off - np.rint(off)) >= ALIGN_TOL).sum())
    if between:
        warn.append(f"{between} key time(s) between frames at {fps:g} fps; sampled, not kept as keys (bake or "
                    "snap the keys to frames)")
    return t0, fps, T


def _sample(sc: _Scene, chans: dict, static: list, names: list, t0: int, fps: float, T: int, warn: list):
    """The joints' Lcl translations and Euler angles on every frame (T, J, 3) and the key frames:
    the frames any joint channel has a key on (the first frame where nothing is animated)."""
    lcl_t = np.repeat(np.stack([st.t for st in static])[None], T, axis=0)
    lcl_r = np.repeat(np.stack([st.r for st in static])[None], T, axis=0)
    keys = np.zeros(T, dtype=bool)
    scaled = []
    for (j, prop), ch in chans.items():
        node_props = sc.props.get(ch["node"], {})
        for axis, letter in enumerate("XYZ"):
            cid = ch.get(f"d|{letter}")
            if cid is None:               # no curve: the curve node's own value
                v = _num(node_props, f"d|{letter}", None)
                if v is not None and prop != "Lcl Scaling":
                    (lcl_t if prop == "Lcl Translation" else lcl_r)[:, j, axis] = v
                continue
            vals, kf = _curve(sc, cid, fps, t0, T)
            keys[kf] = True
            if prop == "Lcl Translation":
                lcl_t[:, j, axis] = vals
            elif prop == "Lcl Rotation":
                lcl_r[:, j, axis] = vals
            elif not np.allclose(vals, 1.0, atol=1e-4):
                scaled.append(names[j])
    if scaled:
        warn.append(f"joint {scaled[0]!r} has animated scale; scale is ignored")
    if not np.allclose(np.stack([st.s for st in static]), 1.0, atol=1e-4):
        warn.append("joints carry scale; scale is ignored")
    if not keys.any():
        keys[0] = True
    return lcl_t, lcl_r, keys


def _up_name(settings: dict) -> str:
    """'Y', 'Z', '-Z', ...: the file's up axis as its GlobalSettings say."""
    up = int(_num(settings, "UpAxis", 1))
    return ("-" if _num(settings, "UpAxisSign", 1) < 0 else "") + ("XYZ"[up] if 0 <= up <= 2 else "Y")


def _file_fps(settings: dict) -> float | None:
    mode = int(_num(settings, "TimeMode", 0))
    if mode == 14:
        r = _num(settings, "CustomFrameRate", 0.0)
        return r if r > 0 else None
    return _TIME_MODES.get(mode)


def _bind_pose(sc: _Scene, order, parents, rest_t, rest_q) -> np.ndarray | None:
    """Local rotations of the file's bind pose (a ``Pose`` of type ``BindPose``: world matrices
    of the nodes the mesh was bound with), or None."""
    index = {m: k for k, m in enumerate(order)}
    sources = [[(pn.find("Node"), pn.find("Matrix")) for pn in o.find_all("PoseNode")] for o in sc.objects.values()
               if o.name == "Pose" and len(o.props) > 2 and str(o.props[2]) == "BindPose"]
    # else the skin clusters' TransformLink: each bone's world matrix when the mesh was bound
    sources.append([(Node("Node", [m]), c.find("TransformLink")) for m, c in sc.cluster_of.items()])
    for pairs in sources:
        world = np.tile(np.eye(4), (len(order), 1, 1))
        known = np.zeros(len(order), bool)
        for node, matrix in pairs:
            if node is None or matrix is None or not node.props or not matrix.props:
                continue
            k = index.get(node.props[0]) if isinstance(node.props[0], int) else None
            m = matrix.props[0]
            if k is None or not isinstance(m, np.ndarray) or m.shape != (16,) or not np.isfinite(m).all():
                continue
            m = m.astype(np.float64)
            world[k], known[k] = m.reshape(4, 4).T, True      # stored column-major (translation last)
        if known.sum() > 1:
            return bind_pose_rotations(world, parents, rest_t, rest_q, known, root_from_bind=False)
    return None
