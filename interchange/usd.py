"""UsdSkel in and out: ``read_usd(path) -> Clip`` and ``write_usd(clip, path)``.

Reading (``.usda``, ``.usdc``, ``.usd``, ``.usdz``)
    The Skeleton is the only one in the stage, or the one named by ``skeleton_path``
    (several without it is an error that lists them). Its animation is the SkelAnimation
    bound through ``skel:animationSource`` (on the Skeleton prim or inherited from an
    ancestor), or the prim named by ``animation``. Joint topology comes from the
    ``joints`` tokens (``UsdSkel.Topology``, validated); joint names are ``jointNames``
    when authored and unique, else the last path element of each token (else the whole
    token). The rest pose is ``restTransforms`` (joint-local), or is derived from
    ``bindTransforms`` (skeleton space) when those are missing. Every integer time code in
    the stage's [start, end] range (widened to the animation's own time samples, for a
    stage holding clips of several lengths) becomes a frame, sampled with USD's own interpolation;
    fps = timeCodesPerSecond. Joints the animation leaves out take their rest transform.
    ``keys`` are the authored time samples of ``rotations`` and ``translations`` (union),
    except when the file carries ``customData.usdinbetween.keyTimeCodes`` on the
    SkelAnimation (this writer stores the key frames there, because it writes a sample on
    every frame).

    A Skeleton with several root joints gets a synthetic root joint, named after the
    Skeleton prim, standing for skeleton space (``meta["synthetic_root"]``).

Frames and units
    The Clip is in centimetres and Y up, in world space: translations are scaled by
    ``metersPerUnit * 100`` and the Skeleton prim's local-to-world transform (at the start
    time code, when it is rotation + translation + uniform scale) is folded into the root
    joint. **Z-up stages are converted on read** by a basis change applied to the root
    joint only: world (x, y, z) -> (x, z, -y), i.e. a -90 degree turn about X
    pre-multiplied onto the root rotation and applied to the root translation. Joint-local
    rotations of all other joints are unchanged, so the rig's own joint frames survive
    bit for bit; the writer undoes the same transform (``meta["root_frame"]``).

Writing (``.usda`` or ``.usdc``/``.usd`` by extension; ``.usdz`` is refused)
    Without ``template``: a standalone stage, Y up, metersPerUnit 0.01 (cm):
    ``/<Name>`` SkelRoot (defaultPrim) > ``Skeleton`` (joints, jointNames, restTransforms,
    bindTransforms = rest in skeleton space, SkelBindingAPI with skel:animationSource) >
    ``<animation_name>`` SkelAnimation with translations and rotations sampled on every
    frame and constant scales authored as a default.

    With ``template`` (the original input stage): a new small layer that **sublayers the
    template** (relative asset path) and adds only the animation: a new SkelAnimation
    child ``<animation_name>`` of the template's Skeleton prim and a stronger
    ``skel:animationSource`` on that Skeleton. Meshes, materials, bindings and the
    original SkelAnimation are kept untouched in the template; the output must stay next
    to a template it can still find (the path is relative). The template's upAxis,
    metersPerUnit, defaultPrim and skeleton transform are honoured when converting back.
    A sublayer (rather than a reference) keeps every prim at its own path, so bindings and
    relationships in the template still resolve.

    ``replace=True`` (the template is the stage the clip was read from): instead of a new
    child, the clip is authored over the SkelAnimation it was read from, at the same prim
    path, so the filled clip replaces its sparse source under its own name; the template's
    other SkelAnimations are untouched. With ``variations`` the source prim gets the first
    one, and the variant set (variants ``<name>_<k>``) holds them all in a new child.

    ``variations``: a list of clips written as a variant set ``clip`` on the Skeleton prim,
    variants ``f"{animation_name}_{k}"``, each defining its own ``<animation_name>``
    SkelAnimation child and setting skel:animationSource (also authored outside the
    variants, so it beats a template's own binding); the selection is the first one. The
    output then holds exactly these clips; ``clip`` supplies the skeleton and fps.

    Key frames are stored as ``customData.usdinbetween.keyTimeCodes`` on each
    SkelAnimation so a read-back gives the same ``Clip.keys``.
"""
from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import quat
from .clip import Clip, clips_to_write
from .errors import AmbiguousInputError, InputError
from .framedigest import edited_frames, frame_digests, keep_edited
from .kinematics import bind_pose_rotations
from . import limits
from .fileio import atomic_path, check_not_input, check_usd_layers
from .skeleton import Skeleton

READ_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")
WRITE_EXTENSIONS = (".usd", ".usda", ".usdc")
KEYS_CUSTOM_DATA = "usdinbetween:keyTimeCodes"
DIGESTS_CUSTOM_DATA = "usdinbetween:frameDigests"     # framedigest: the frames as written

# World (x, y, z) of a Z-up stage -> (x, z, -y) in Y up: -90 degrees about X.
_ZUP_TO_YUP = quat.from_angle_axis(-np.pi / 2, np.array([1.0, 0.0, 0.0]))
_UNIT_TOL = 1e-2  # |norm - 1| above this is refused; below it quaternions are normalised


def _pxr():
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt
    except ImportError as e:  # pragma: no cover - usd-core is a dependency
        raise InputError(f"USD support needs usd-core (pip install usd-core): {e}") from None
    return Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt


def _utf8_refused(fn):
    """Reading functions whose first argument is the file: a name or string in the file that
    is not valid UTF-8 (USD hands its bytes to Python as they are) is one InputError naming
    the file instead of a UnicodeDecodeError from deep inside the reader."""
    @functools.wraps(fn)
    def wrapper(path, *args, **kwargs):
        try:
            return fn(path, *args, **kwargs)
        except UnicodeDecodeError as e:
            raise InputError(f"{path}: a name or string in the file is not valid UTF-8 (byte 0x{e.object[e.start]:02x}); "
                             f"re-export it with UTF-8 names") from None
    return wrapper


def _tf_message(e: Exception, replace: dict | None = None) -> str:
    """The first message of a Tf.ErrorException, one line (safe on non-UTF-8 text)."""
    from .diagnostics import tf_message
    return tf_message(e, replace)


# --- opening and finding -------------------------------------------------------------

def _check_file(path: str) -> None:
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in READ_EXTENSIONS:
        raise InputError(f"{path}: not a USD file name (expected one of {', '.join(READ_EXTENSIONS)})")
    if not p.is_file():
        raise InputError(f"{path}: no such file")
    with open(p, "rb") as f:
        head = f.read(64)
    ok = {
        ".usdc": head.startswith(b"PXR-USDC"),
        ".usda": head.lstrip().startswith(b"#usda"),
        ".usdz": head.startswith(b"PK\x03\x04"),
        ".usd": head.startswith(b"PXR-USDC") or head.lstrip().startswith(b"#usda"),
    }[ext]
    if not ok:
        from .formats import describe_content
        raise InputError(f"{path}: not a {ext} file ({describe_content(head)}); check the file or its extension")


def _open_stage(path: str):
    _, Sdf, Tf, Usd, _, _, _ = _pxr()
    _check_file(path)
    limits.check_file_size(path, os.path.getsize(path))
    check_usd_layers(path)
    # A layer still held open in this process (an earlier read or write of the same
    # file) would be reused from the registry: reload it so the file on disk is read.
    old = Sdf.Layer.Find(str(Path(path).resolve()))
    if old is not None and not old.dirty:
        try:
            old.Reload(force=True)
        except Exception:  # noqa: BLE001 - a failed reload falls through to Open
            pass
    try:
        root = Sdf.Layer.FindOrOpen(str(path))  # held: the stage reuses it
        if root is not None:
            _check_layer_size(root, path)
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as e:
        raise InputError(f"{path}: cannot open as USD: {_tf_message(e)}") from None
    if stage is None:
        raise InputError(f"{path}: cannot open as USD")
    errors = list(stage.GetCompositionErrors()) if hasattr(stage, "GetCompositionErrors") else []
    if errors:
        from .diagnostics import _text
        msgs = "; ".join(_text(lambda e=e: str(e)) for e in errors[:5])
        more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
        raise InputError(f"{path}: composition error: {msgs}{more}; fix or restore the missing layers")
    _check_layer_timing(stage, path)
    return stage


def _check_layer_size(layer, path: str) -> None:
    """The prim hierarchy of the root layer within the depth and count limits, before USD
    composes it (a 10,000-deep prim chain takes USD many seconds to compose)."""
    _, Sdf, _, _, _, _, _ = _pxr()
    deepest, count = 0, 0

    def visit(p):
        nonlocal deepest, count
        if p.IsPrimPath():
            count += 1
            deepest = max(deepest, p.pathElementCount)
    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    limits.check_depth(path, deepest, "prim hierarchy")
    limits.check_nodes(path, count, "prims")


def _check_layer_timing(stage, path: str) -> None:
    """Every layer's frame rates, time codes and sublayer offsets in range before any time
    sample is asked for (USD itself hangs on a sublayer mapped by 1e-320 time codes per
    second)."""
    for layer in stage.GetUsedLayers():
        name = Path(str(layer.realPath or layer.identifier)).name
        if layer.HasTimeCodesPerSecond():
            limits.check_fps(f"{path}: layer {name} timeCodesPerSecond", layer.timeCodesPerSecond)
        if layer.HasFramesPerSecond():
            limits.check_fps(f"{path}: layer {name} framesPerSecond", layer.framesPerSecond)
        for key in ("startTimeCode", "endTimeCode"):
            if getattr(layer, f"Has{key[0].upper()}{key[1:]}")():
                v = float(getattr(layer, key))
                if not (np.isfinite(v) and abs(v) <= limits.MAX_TIME_CODE):
                    raise InputError(f"{path}: layer {name} {key} {v:g} is beyond +-{limits.MAX_TIME_CODE:g} (the limit)")
        for off in layer.subLayerOffsets:
            if not (np.isfinite(off.offset) and abs(off.offset) <= limits.MAX_TIME_CODE
                    and np.isfinite(off.scale) and 1e-3 <= off.scale <= 1e3):
                raise InputError(f"{path}: layer {name} has a sublayer time offset {off.offset:g} / scale {off.scale:g} "
                                 f"out of range (offset within +-{limits.MAX_TIME_CODE:g}, scale 0.001 to 1000)")


def _all_of(stage, schema_name: str) -> list:
    _, _, _, Usd, _, _, _ = _pxr()
    pred = Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)
    return [p for p in Usd.PrimRange.Stage(stage, pred) if p.GetTypeName() == schema_name]


def _find_skeleton(stage, path: str, skeleton_path=None, animation=None):
    """The Skeleton: the one named, the only one, or the one whose skel:animationSource is the
    named ``animation`` (a stage with several characters: picking one's animation picks it)."""
    skels = _all_of(stage, "Skeleton")
    listing = ", ".join(str(p.GetPath()) for p in skels[:20]) or "none"
    if skeleton_path is not None:
        prim = stage.GetPrimAtPath(str(skeleton_path))
        if not prim or prim.GetTypeName() != "Skeleton":
            raise InputError(f"{path}: no Skeleton prim at {skeleton_path} (Skeletons in the stage: {listing})")
        return prim
    if not skels:
        raise InputError(f"{path}: no UsdSkel Skeleton prim in the stage; nothing to animate")
    if len(skels) > 1 and animation is not None:
        want = _bound_animation(stage, skels[0], path, animation).GetPath()
        users = []
        for sk in skels:
            try:
                if _bound_animation(stage, sk, path).GetPath() == want:
                    users.append(sk)
            except InputError:
                pass
        if len(users) == 1:
            return users[0]
    if len(skels) > 1:
        raise AmbiguousInputError(f"{path}: {len(skels)} Skeleton prims ({listing}); choose one with --skeleton PATH, "
                         "or name the animation of the one you mean (--animation /path/to/SkelAnimation)")
    return skels[0]


def _joint_names(skel, tokens: list[str]) -> list[str]:
    names_attr = skel.GetJointNamesAttr() if hasattr(skel, "GetJointNamesAttr") else None
    if names_attr is not None and names_attr.HasAuthoredValue():
        names = [str(n) for n in (names_attr.Get() or [])]
        if len(names) == len(tokens) and len(set(names)) == len(names) and all(names):
            return names
    leaves = [t.rstrip("/").split("/")[-1] for t in tokens]
    if len(set(leaves)) == len(leaves):
        return leaves
    return list(tokens)


def _decompose(m: np.ndarray, what: str):
    """Row-vector 4x4 matrices (..., 4, 4) -> translations, w-first quaternions, scales."""
    m = np.asarray(m, dtype=np.float64)
    t = m[..., 3, :3].copy()
    rows = m[..., :3, :3]
    s = np.linalg.norm(rows, axis=-1)
    if not np.isfinite(m).all():
        raise InputError(f"{what}: non-finite matrix")
    if (s < 1e-12).any():
        raise InputError(f"{what}: a transform has zero scale")
    rrow = rows / s[..., :, None]  # = R^T of the column-vector rotation
    det = np.linalg.det(rrow)
    if (det < 0).any():
        raise InputError(f"{what}: a transform is mirrored (negative scale); not supported")
    r = np.swapaxes(rrow, -1, -2)
    return t, quat.from_matrix(r), s


def _compose(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Row-vector 4x4 matrices from translations and w-first quaternions."""
    t = np.asarray(t, dtype=np.float64)
    m = np.zeros(t.shape[:-1] + (4, 4))
    m[..., :3, :3] = np.swapaxes(quat.to_matrix(q), -1, -2)
    m[..., 3, :3] = t
    m[..., 3, 3] = 1.0
    return m


@dataclass
class _SkelInfo:
    prim_path: str
    tokens: list            # the Skeleton's joint tokens (file order)
    names: list             # clip joint names (synthetic root first when there is one)
    parents: np.ndarray     # clip parents
    rest_t: np.ndarray      # (Jc, 3) clip-order rest translations, file units (synthetic: 0)
    rest_q: np.ndarray      # (Jc, 4) w-first
    rest_s: np.ndarray      # (Jc, 3)
    synthetic_root: bool
    frame_q: np.ndarray     # root frame: x_cm_yup = scale * rotate(frame_q, x_file) + frame_t
    frame_t: np.ndarray
    frame_scale: float
    meters_per_unit: float
    up_axis: str
    warnings: list
    bind_q: np.ndarray | None = None   # (Jc, 4) local rotations of bindTransforms, where they differ from rest


def _skeleton_info(stage, prim, path: str, time: float) -> _SkelInfo:
    _, _, _, Usd, UsdGeom, UsdSkel, _ = _pxr()
    skel = UsdSkel.Skeleton(prim)
    where = f"{path}: Skeleton {prim.GetPath()}"
    root = UsdSkel.Root.Find(prim)
    cache = UsdSkel.Cache()
    if root:
        cache.Populate(root, Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
    sq = cache.GetSkelQuery(skel)
    if not sq:
        raise InputError(f"{where}: not a valid skeleton (check its joints attribute)")
    tokens = [str(t) for t in sq.GetJointOrder()]
    if not tokens:
        raise InputError(f"{where}: has no joints")
    limits.check_joints(where, len(tokens))
    from pxr import Sdf
    def prim_path(t):
        ok = Sdf.Path.IsValidPathString(t)
        return bool(ok[0] if isinstance(ok, tuple) else ok) and Sdf.Path(t).IsPrimPath()
    bad = next((t for t in tokens if not prim_path(t)), None)
    if bad is not None:   # UsdSkel cannot read the hierarchy from it: every joint became a root
        raise InputError(f"{where}: joint {bad!r} is not a valid USD path (joint tokens are paths of "
                         f"identifiers: no spaces, colons or dots), so no tool can read the hierarchy; "
                         f"write it as {'/'.join(_valid_identifier(x) for x in bad.split('/'))!r}")
    topo = sq.GetTopology()
    ok, why = topo.Validate()
    if not ok:
        raise InputError(f"{where}: invalid joint topology: {why}")
    parents = np.asarray(list(topo.GetParentIndices()), dtype=np.int64)
    J = len(tokens)
    depth = np.zeros(J, dtype=np.int64)
    for j in range(J):  # Validate() passed: parents come first
        depth[j] = depth[parents[j]] + 1 if parents[j] >= 0 else 1
    limits.check_depth(where, int(depth.max()))
    warn: list[str] = []

    rest = skel.GetRestTransformsAttr().Get()
    if rest is not None and len(rest) == J:
        local = np.asarray(rest, dtype=np.float64).reshape(J, 4, 4)
    else:
        bind = skel.GetBindTransformsAttr().Get()
        if bind is None or len(bind) != J:
            got = "no" if rest is None else f"{len(rest)}"
            raise InputError(f"{where}: has {got} restTransforms and no usable bindTransforms for its {J} joints")
        bind = np.asarray(bind, dtype=np.float64).reshape(J, 4, 4)
        # skel = local * parentSkel (row vectors) -> local = skel * inv(parentSkel).
        local = bind.copy()
        has_p = parents >= 0
        local[has_p] = bind[has_p] @ np.linalg.inv(bind[parents[has_p]])
        warn.append("restTransforms missing: rest pose derived from bindTransforms")
    rest_t, rest_q, rest_s = _decompose(local, f"{where} rest transforms")
    if not np.allclose(rest_s, 1.0, atol=1e-4):
        warn.append("rest transforms carry scale; scale is ignored")
    bind_q = _bind_rotations(skel, parents, rest_t, rest_q) if rest is not None and len(rest) == J else None

    names = _joint_names(skel, tokens)
    roots = np.nonzero(parents < 0)[0]
    synthetic = len(roots) > 1
    if synthetic:
        root_name = prim.GetName()
        while root_name in names:
            root_name += "_root"
        names = [root_name] + names
        parents = np.concatenate([[-1], np.where(parents < 0, 0, parents + 1)])
        rest_t = np.concatenate([np.zeros((1, 3)), rest_t])
        rest_q = np.concatenate([quat.identity((1,)), rest_q])
        rest_s = np.concatenate([np.ones((1, 3)), rest_s])
        if bind_q is not None:
            bind_q = np.concatenate([quat.identity((1,)), bind_q])

    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    if not (np.isfinite(mpu) and mpu > 0):
        raise InputError(f"{path}: metersPerUnit {mpu} is not positive")
    up = str(UsdGeom.GetStageUpAxis(stage)).upper()
    fq = quat.identity()
    ft = np.zeros(3)
    fs = mpu * 100.0
    world = np.asarray(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(time)), dtype=np.float64)
    if not np.allclose(world, np.eye(4), atol=1e-12):
        try:
            wt, wq, ws = _decompose(world, f"Skeleton {prim.GetPath()} local-to-world transform")
            if np.allclose(ws, ws.mean(), rtol=1e-5) and np.allclose(world[:3, 3], 0, atol=1e-9):
                fq, ft, fs = wq, wt * fs, fs * float(ws.mean())
            else:
                warn.append("Skeleton prim transform has shear or non-uniform scale; it is ignored")
        except InputError as e:
            warn.append(f"{e}; it is ignored")
    if up == "Z":
        fq = quat.mul(_ZUP_TO_YUP, fq)
        ft = quat.rotate(_ZUP_TO_YUP, ft)
    elif up != "Y":
        raise InputError(f"{path}: upAxis {up!r} is neither Y nor Z")
    return _SkelInfo(str(prim.GetPath()), tokens, names, parents, rest_t, rest_q, rest_s, synthetic,
                     fq, ft, fs, mpu, up, warn, bind_q)


def _bind_rotations(skel, parents: np.ndarray, rest_t: np.ndarray, rest_q: np.ndarray) -> np.ndarray | None:
    """Local rotations (J, 4) of the Skeleton's ``bindTransforms`` (the pose it was skinned in),
    or None where they are missing, not a pose of this skeleton or the rest pose's own
    (:func:`kinematics.bind_pose_rotations`).

    Blender's USD exporter writes ``restTransforms`` as a frame of the animation and the
    armature's rest only in ``bindTransforms``: a rig map calibrated on that "rest" took a
    walking frame for the standing reference (its fills 0.7 cm further from the capture, found
    by QA). The reader keeps ``restTransforms`` as the rest (what an unanimated joint shows)."""
    bind = skel.GetBindTransformsAttr().Get()
    if bind is None or len(bind) != len(parents):
        return None
    world = np.swapaxes(np.asarray(bind, dtype=np.float64).reshape(-1, 4, 4), 1, 2)   # row -> column vectors
    return bind_pose_rotations(world, parents, rest_t, rest_q)


def _bound_animation(stage, skel_prim, path: str, animation=None):
    _, _, _, _, _, UsdSkel, _ = _pxr()
    anims = _all_of(stage, "SkelAnimation")
    listing = ", ".join(str(p.GetPath()) for p in anims[:20]) or "none"
    if animation is not None:
        name = str(animation)
        prim = stage.GetPrimAtPath(name) if name.startswith("/") else None
        if not prim:
            hits = [p for p in anims if p.GetName() == name]
            if len(hits) > 1:
                raise InputError(f"{path}: {len(hits)} SkelAnimations are named {name!r} "
                                 f"({', '.join(str(p.GetPath()) for p in hits[:8])}); give the prim path")
            prim = hits[0] if hits else None
        if not prim or prim.GetTypeName() != "SkelAnimation":
            raise InputError(f"{path}: no animation named {name!r} (SkelAnimations in the stage: {listing})")
        return prim
    p = skel_prim
    while p and not p.IsPseudoRoot():
        rel = UsdSkel.BindingAPI(p).GetAnimationSourceRel()
        if rel and rel.HasAuthoredTargets():
            targets = rel.GetForwardedTargets()
            if not targets:
                raise InputError(f"{path}: skel:animationSource on {p.GetPath()} targets nothing; "
                                 f"SkelAnimations in the stage: {listing}")
            prim = stage.GetPrimAtPath(targets[0])
            if not prim or prim.GetTypeName() != "SkelAnimation":
                raise InputError(f"{path}: skel:animationSource on {p.GetPath()} targets {targets[0]}, "
                                 f"which is not a SkelAnimation prim (SkelAnimations in the stage: {listing})")
            return prim
        p = p.GetParent()
    raise InputError(f"{path}: Skeleton {skel_prim.GetPath()} has no skel:animationSource "
                     f"(SkelAnimations in the stage: {listing}); pass animation=PRIM_PATH")


@_utf8_refused
def animation_names(path, skeleton_path=None) -> tuple[list[str], int | None]:
    """The SkelAnimation prims of a stage (their paths) and the index of the one bound to
    the Skeleton through skel:animationSource (None when there is none)."""
    path = str(path)
    stage = _open_stage(path)
    anims = [str(p.GetPath()) for p in _all_of(stage, "SkelAnimation")]
    try:
        bound = str(_bound_animation(stage, _find_skeleton(stage, path, skeleton_path), path).GetPath())
    except InputError:
        bound = None
    return anims, (anims.index(bound) if bound in anims else None)


def _check_quats(q: np.ndarray, where: str, names, times) -> np.ndarray:
    """Refuse non-finite or clearly non-unit quaternions; normalise near-unit ones."""
    n = np.linalg.norm(q, axis=-1)
    bad = ~np.isfinite(q).all(axis=-1) | (np.abs(n - 1.0) > _UNIT_TOL)
    if bad.any():
        t, j = np.argwhere(bad)[0]
        v = q[t, j]
        what = "non-finite" if not np.isfinite(v).all() else f"non-unit (|q| = {n[t, j]:.4g})"
        raise InputError(f"{where}: {what} rotation at time code {times[t]:g}, joint {names[j]!r}")
    return q / n[..., None]


# --- reading ---------------------------------------------------------------------

@_utf8_refused
def read_usd(path, skeleton_path=None, animation=None) -> Clip:
    """Read the animated UsdSkel Skeleton of a stage as a Clip (cm, Y up, w-first)."""
    _, _, Tf, Usd, _, UsdSkel, _ = _pxr()
    path = str(path)
    stage = _open_stage(path)
    skel_prim = _find_skeleton(stage, path, skeleton_path, animation)
    anim_prim = _bound_animation(stage, skel_prim, path, animation)
    anim = UsdSkel.Animation(anim_prim)
    where = f"{path}: SkelAnimation {anim_prim.GetPath()}"

    tr_attr, rot_attr = anim.GetTranslationsAttr(), anim.GetRotationsAttr()
    samples = sorted(set(tr_attr.GetTimeSamples()) | set(rot_attr.GetTimeSamples()))
    if stage.HasAuthoredTimeCodeRange():
        start, end = float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode())
        if samples and end >= start:   # a stage with several clips: cover the chosen one's samples too
            start, end = min(start, float(samples[0])), max(end, float(samples[-1]))
    elif samples:
        start, end = float(samples[0]), float(samples[-1])
    else:
        start = end = 0.0
    if not (np.isfinite(start) and np.isfinite(end)) or end < start:
        raise InputError(f"{path}: time code range [{start}, {end}] is empty")
    tcps = limits.check_fps(f"{path}: timeCodesPerSecond", stage.GetTimeCodesPerSecond())
    span = end - start
    if not np.isfinite(span) or span + 1 > limits.MAX_FRAMES:
        raise InputError(f"{path}: time code range [{start:g}, {end:g}] has more than {limits.MAX_FRAMES:,} frames "
                         f"(the limit); check startTimeCode/endTimeCode")
    step = _time_step(samples, start, tcps)
    T = int(np.floor(span / step + 1e-6)) + 1
    limits.check_frames(f"{path}: time code range [{start:g}, {end:g}]", T, 1, tcps / step)
    times = start + step * np.arange(T, dtype=np.float64)

    info = _skeleton_info(stage, skel_prim, path, start)
    off = 1 if info.synthetic_root else 0
    limits.check_frames(f"{path}: time code range [{start:g}, {end:g}]", T, len(info.names), tcps / step)
    anim_tokens = [str(t) for t in (anim.GetJointsAttr().Get() or [])]
    limits.check_joints(where, len(anim_tokens))
    index = {t: i + off for i, t in enumerate(info.tokens)}
    src = np.array([i for i, t in enumerate(anim_tokens) if t in index], dtype=np.int64)
    dst = np.array([index[anim_tokens[i]] for i in src], dtype=np.int64)
    if not anim_tokens:
        raise InputError(f"{where}: has no joints attribute; it animates nothing")
    if len(src) == 0:
        raise InputError(f"{where}: none of its joints are joints of Skeleton {info.prim_path}")
    twice = next((t for i, t in enumerate(anim_tokens) if t in anim_tokens[:i]), None)
    if twice is not None:   # UsdSkel keeps the last; an engine reading the first saw a pop into every gap (QA)
        raise InputError(f"{where}: its joints list {twice!r} twice; list each joint once")

    def bad_values(a, width):
        bad = ~np.isfinite(a).all(axis=-1)
        if width == 4:
            bad |= np.abs(np.linalg.norm(np.where(np.isfinite(a), a, 0.0), axis=-1) - 1.0) > _UNIT_TOL
        return bad

    def name_authored_bad(attr, width):
        """Raise naming the authored sample behind a bad frame, at its own time code (found on
        the interpolated frames, a NaN key at 70 was reported at 41, found by QA)."""
        for tc in attr.GetTimeSamples():
            v = attr.Get(tc)
            a = np.asarray(v, dtype=np.float64) if v is not None else np.empty((0, width))
            if a.shape == (len(anim_tokens), width) and bad_values(a, width).any():
                j = int(np.argmax(bad_values(a, width)))
                what = "non-finite" if not np.isfinite(a[j]).all() else f"non-unit (|q| = {np.linalg.norm(a[j]):.4g})"
                noun = "rotation" if width == 4 else attr.GetName().rstrip("s")
                raise InputError(f"{where}: {what} {noun} at time code {tc:g}, joint {anim_tokens[j]!r}")

    def sample(attr, width):
        if not attr.HasValue():
            return None
        out = np.empty((T, len(anim_tokens), width), dtype=np.float64)
        for f, tc in enumerate(times):
            v = attr.Get(Usd.TimeCode(tc))
            a = np.asarray(v, dtype=np.float64) if v is not None else np.empty((0, width))
            if a.shape != (len(anim_tokens), width):
                raise InputError(f"{where}: {attr.GetName()} has {len(a)} values at time {tc:g} "
                                 f"for {len(anim_tokens)} joints")
            out[f] = a
        if bad_values(out, width).any():   # only then are the authored samples read again
            name_authored_bad(attr, width)
        return out

    try:
        trans = sample(tr_attr, 3)
        rots = sample(rot_attr, 4)
        scales = sample(anim.GetScalesAttr(), 3)
    except Tf.ErrorException as e:
        raise InputError(f"{where}: cannot read samples: {_tf_message(e)}") from None

    rot = np.repeat(info.rest_q[None], T, axis=0)
    pos = np.repeat(info.rest_t[None], T, axis=0)
    anames = [anim_tokens[i] for i in src]
    if rots is not None and len(src):
        r = _check_quats(rots[:, src], where, anames, times)
        rot[:, dst] = np.concatenate([r[..., 3:], r[..., :3]], axis=-1)  # xyzw -> wxyz
    if trans is not None and len(src):
        t = trans[:, src]
        if not np.isfinite(t).all():
            f, j = np.argwhere(~np.isfinite(t).all(axis=-1))[0]
            raise InputError(f"{where}: non-finite translation at time code {times[f]:g}, joint {anames[j]!r}")
        limits.check_values(f"{where}: translations", t, "translation")
        pos[:, dst] = t
    warn = list(info.warnings)
    joint_scales = None
    if scales is not None and len(src) and not np.allclose(scales[np.isfinite(scales)], 1.0, atol=1e-3):
        sc_ = scales[:, src]
        if not np.isfinite(sc_).all() or (sc_ <= 0).any():
            raise InputError(f"{where}: scales must be finite and positive")
        # carried beside the motion: the model ignores scale; the keys keep their own on output
        joint_scales = np.ones((T, len(info.names), 3))
        joint_scales[:, dst] = sc_
        warn.append("animated scales differ from 1: kept at the keys and interpolated between them; "
                    "the motion is generated without them")

    # Units and frame: file units -> cm, skeleton space -> world Y up (root joint only).
    sc = info.frame_scale
    offsets = info.rest_t * sc
    rest_rot = info.rest_q.copy()
    pos = pos * sc
    rest_rot[0] = quat.mul(info.frame_q, rest_rot[0])
    bind_rot = None
    if info.bind_q is not None:
        bind_rot = info.bind_q.copy()
        bind_rot[0] = quat.mul(info.frame_q, bind_rot[0])
    offsets[0] = quat.rotate(info.frame_q, info.rest_t[0]) * sc + info.frame_t
    rot[:, 0] = quat.mul(info.frame_q, rot[:, 0])
    pos[:, 0] = quat.rotate(info.frame_q, pos[:, 0]) + info.frame_t
    rot = quat.unroll(rot, axis=0)

    keys = np.zeros(T, dtype=bool)
    stored = anim_prim.GetCustomDataByKey(KEYS_CUSTOM_DATA)
    key_times = None
    if stored is not None:
        try:
            kt = np.asarray(list(stored), dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            kt = np.zeros(0)  # not a list of numbers
        if kt.size > 1 and np.isfinite(kt).all() and (np.diff(kt) <= 0).any():
            k = int(np.argmax(np.diff(kt) <= 0))
            raise InputError(f"{where}: customData {KEYS_CUSTOM_DATA} key time codes are not increasing "
                             f"({kt[k + 1]:g} after {kt[k]:g}); list each key once, in order")
        if kt.size and np.isfinite(kt).all() and (kt >= start - 1e-6).all() and (kt <= end + 1e-6).all():
            key_times = kt
        else:
            warn.append(f"customData {KEYS_CUSTOM_DATA} is out of the time range; using time samples as keys")
    if key_times is None:
        key_times = np.asarray(samples, dtype=np.float64)
    if key_times.size:
        x = (key_times - start) / step
        off = np.abs(x - np.rint(x)) > 1e-3
        if off.any():
            tc = float(key_times[np.argmax(off)])
            raise InputError(f"{where}: a key at time code {tc:g} is between frames (frames are every {step:g} time "
                             f"codes from {start:g}, {tcps:g} per second); keys must be on frames: bake or retime the keys")
        k = np.rint(x).astype(np.int64)
        keys[k[(k >= 0) & (k < T)]] = True
    if not keys.any() and not samples:
        keys[:] = True  # only default values: a single still pose, authored
    digests = anim_prim.GetCustomDataByKey(DIGESTS_CUSTOM_DATA)
    if stored is not None and digests is not None and trans is not None and rots is not None:
        note = keep_edited(keys, edited_frames(digests, trans.astype(np.float32), rots.astype(np.float32)),
                           "time codes", lambda f: f"{start + f * step:g}")
        if note:
            warn.append(note)

    for w in warn:
        warnings.warn(f"{path}: {w}", stacklevel=2)
    skeleton = Skeleton(names=info.names, parents=info.parents, offsets=offsets, rest_rotations=rest_rot,
                        units="centimeters", up_axis="Y", name=skel_prim.GetName(), bind_rotations=bind_rot)
    meta = dict(format="usd", path=str(Path(path).resolve()), skeleton_path=info.prim_path,
                animation_path=str(anim_prim.GetPath()), metersPerUnit=info.meters_per_unit,
                upAxis=info.up_axis, start_time_code=start, end_time_code=end, timeCodesPerSecond=tcps,
                time_codes_per_frame=step,
                joint_tokens=list(info.tokens), animation_tokens=list(anim_tokens), synthetic_root=info.synthetic_root,
                animation_in_instance=bool(anim_prim.IsInstanceProxy()),
                cm_per_unit=info.meters_per_unit * 100.0,
                root_frame=dict(rotation=info.frame_q.tolist(), translation=info.frame_t.tolist(),
                                scale=info.frame_scale / (info.meters_per_unit * 100.0)),
                warnings=warn)
    if joint_scales is not None:
        meta["joint_scales"] = joint_scales
    clip = Clip(skeleton, rot, pos, fps=tcps / step, keys=keys, name=anim_prim.GetName(), source=path, meta=meta)
    return clip


def _time_step(samples, start: float, tcps: float) -> float:
    """Time codes per frame: 1, unless the samples lie on a finer regular grid (a sublayer
    authored at 30 per second composed into a 24 per second stage: every 0.8) that is at
    least 10 frames per second. Keys off every such grid are refused by the caller."""
    x = np.asarray(samples, dtype=np.float64) - start
    if not len(x) or np.all(np.abs(x - np.rint(x)) <= 1e-3):
        return 1.0
    d = np.diff(np.unique(x))
    d = d[d > 1e-6]
    if not len(d):
        return 1.0
    step = float(d.min())
    if tcps / step >= 10.0 and np.all(np.abs(x / step - np.rint(x / step)) <= 1e-3):
        return tcps / round(tcps / step, 6)        # 0.8 rather than 0.7999999999999998: 30 fps, not 30.000000000000007
    return 1.0


def _key_scales(clip: Clip):
    """(T, J, 3) joint scales to write: the clip's authored ones (``meta['joint_scales']``,
    from a USD input) on its keys, linear between them, held outside; None when none."""
    s = clip.meta.get("joint_scales")
    if s is None:
        return None
    s = np.asarray(s, dtype=np.float64)
    if s.shape != (clip.num_frames, len(clip.skeleton), 3):
        return None                      # another clip's (a transition's B): not this one's frames
    k = np.flatnonzero(clip.keys)
    if not len(k):
        return s
    f = np.arange(clip.num_frames)
    flat = s[k].reshape(len(k), -1)
    out = np.stack([np.interp(f, k, flat[:, i]) for i in range(flat.shape[1])], axis=-1)
    return out.reshape(s.shape)


# --- writing ---------------------------------------------------------------------

def _valid_identifier(name: str) -> str:
    _, _, Tf, _, _, _, _ = _pxr()
    return Tf.MakeValidIdentifier(str(name)) or "joint"


def _joint_tokens(skeleton: Skeleton) -> list[str]:
    tokens: list[str] = []
    used: set[str] = set()
    for j, name in enumerate(skeleton.names):
        base = _valid_identifier(name)
        p = skeleton.parents[j]
        prefix = tokens[p] + "/" if p >= 0 else ""
        tok, k = prefix + base, 1
        while tok in used:
            tok, k = f"{prefix}{base}_{k}", k + 1
        used.add(tok)
        tokens.append(tok)
    return tokens


def _to_file_space(clip: Clip, fq, ft, fs, synthetic: bool):
    """Clip (cm, Y up, world) -> file-space local translations and rotations for the
    clip's joints: the inverse of the reader's root-frame fold."""
    rot = quat.normalize(clip.rotations).copy()
    pos = clip.positions / fs
    iq = quat.inv(fq)
    roots = [0]
    if synthetic:
        # Compose the synthetic root's (normally identity) motion into the real roots.
        roots = [c for c in range(1, len(clip.skeleton)) if clip.skeleton.parents[c] == 0]
        q0, p0 = rot[:, 0:1], clip.positions[:, 0:1]
        wq = quat.mul(q0, rot[:, roots])
        wp = p0 + quat.rotate(q0, clip.positions[:, roots])
    else:
        wq, wp = rot[:, :1], clip.positions[:, :1]
    rot[:, roots] = quat.mul(iq, wq)
    pos[:, roots] = quat.rotate(iq, wp - ft) / fs
    return rot, pos


def _variant_of(stage, prim_path):
    """The selected variant (a UsdVariantSet) that the prim at ``prim_path`` gets its
    strongest opinion from, or None: a file that keeps one animation per variant at one
    path (``animation = {walk, run}``) gets the fill in the selected variant only."""
    prim = stage.GetPrimAtPath(str(prim_path))
    if not prim:
        return None
    for spec in prim.GetPrimStack():
        p = spec.path
        if p.ContainsPrimVariantSelection():
            owner = p
            while owner.ContainsPrimVariantSelection() and not owner.IsPrimVariantSelectionPath():
                owner = owner.GetParentPath()
            vset_name, selection = owner.GetVariantSelection()
            owner_prim = stage.GetPrimAtPath(owner.StripAllVariantSelections())
            if owner_prim and owner_prim.GetVariantSets().HasVariantSet(vset_name):
                vs = owner_prim.GetVariantSets().GetVariantSet(vset_name)
                if vs.GetVariantSelection() == selection:
                    return vs
            return None
    return None


def _authored_keys(stage, anim_path, tokens, keys_tc) -> dict:
    """The source animation's own samples at the key time codes, ``{attribute name: {time
    code: value}}``, where it has one there and animates exactly ``tokens``: written back as
    they were (bit for bit: read, normalised and turned, a float32 quaternion came back one
    unit in the last place off)."""
    prim = stage.GetPrimAtPath(str(anim_path))
    if not prim:
        return {}
    attr = prim.GetAttribute("joints")
    if not attr or [str(t) for t in (attr.Get() or [])] != list(tokens):
        return {}
    Gf, *_, Vt = _pxr()
    out = {}
    for name, type_name, arr, elem in (("translations", "float3[]", Vt.Vec3fArray, Gf.Vec3f),
                                       ("rotations", "quatf[]", Vt.QuatfArray, Gf.Quatf),
                                       ("scales", "half3[]", Vt.Vec3hArray, Gf.Vec3h)):
        a = prim.GetAttribute(name)
        if not a or str(a.GetTypeName()) != type_name:
            continue
        have = np.asarray(a.GetTimeSamples(), dtype=np.float64)
        vals = {}
        for tc in keys_tc:
            i = int(np.argmin(np.abs(have - tc))) if have.size else -1
            if i >= 0 and abs(have[i] - tc) < 1e-6:
                v = a.Get(float(have[i]))
                if v is not None and len(v) == len(tokens):
                    # an exporter's own element type (quath[] rotations, double3[] translations: the
                    # schema's type is UsdSkel's) in the schema's, or it cannot be written (found by QA)
                    vals[float(tc)] = v if isinstance(v, arr) else arr([elem(x) for x in v])
        out[name] = vals
    return out


def _author_animation(stage, layer, anim_path, tokens, rot, pos, keys_tc, start, scales=None, step: float = 1.0,
                      raw=None):
    """Define a SkelAnimation at ``anim_path`` (in the stage's current edit target) with
    one sample per frame; rot (T, J, 4) w-first, pos (T, J, 3), file units; ``scales``
    (T, J, 3) time-sampled when given, else a constant 1. ``raw``: authored values to write
    as they are at their time codes (:func:`_authored_keys`)."""
    _, Sdf, _, Usd, _, UsdSkel, Vt = _pxr()
    anim = UsdSkel.Animation.Define(stage, anim_path)
    anim.CreateJointsAttr(tokens)
    t_attr = anim.CreateTranslationsAttr()
    r_attr = anim.CreateRotationsAttr()
    s_attr = anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((len(tokens), 3), dtype=np.float16)))
    anim.GetPrim().SetCustomDataByKey(KEYS_CUSTOM_DATA, Vt.DoubleArray([float(k) for k in keys_tc]))
    et = stage.GetEditTarget()
    t_spec, r_spec = et.MapToSpecPath(t_attr.GetPath()), et.MapToSpecPath(r_attr.GetPath())
    q = quat.normalize(rot)
    qx = np.ascontiguousarray(np.concatenate([q[..., 1:], q[..., :1]], axis=-1), dtype=np.float32)
    px = np.ascontiguousarray(pos, dtype=np.float32)
    sx = None if scales is None else np.ascontiguousarray(scales, dtype=np.float16)
    s_spec = et.MapToSpecPath(s_attr.GetPath())
    anim.GetPrim().SetCustomDataByKey(DIGESTS_CUSTOM_DATA, Vt.Int64Array([int(d) for d in frame_digests(px, qx)]))
    with Sdf.ChangeBlock():
        for f in range(q.shape[0]):
            tc = start + f * step
            layer.SetTimeSample(t_spec, tc, Vt.Vec3fArray.FromNumpy(px[f]))
            layer.SetTimeSample(r_spec, tc, Vt.QuatfArray.FromNumpy(qx[f]))
            if sx is not None:
                layer.SetTimeSample(s_spec, tc, Vt.Vec3hArray.FromNumpy(sx[f]))
        for name, spec in (("translations", t_spec), ("rotations", r_spec), ("scales", s_spec)):
            if name == "scales" and sx is None:
                continue
            for tc, v in (raw or {}).get(name, {}).items():
                layer.SetTimeSample(spec, tc, v)
    return anim


def _template_target(clip: Clip, template: str):
    """Open the template; return (stage, skeleton prim, _SkelInfo, clip->file joint map)."""
    stage = _open_stage(template)
    sp = clip.meta.get("skeleton_path")
    prim = stage.GetPrimAtPath(sp) if sp else None
    if not prim or prim.GetTypeName() != "Skeleton":
        prim = _find_skeleton(stage, template, None)
    start = float(stage.GetStartTimeCode()) if stage.HasAuthoredTimeCodeRange() else 0.0
    info = _skeleton_info(stage, prim, template, start)
    by_name = {n: i for i, n in enumerate(info.names)}
    extra = [n for n in clip.skeleton.names if n not in by_name]
    if extra:
        raise InputError(f"{template}: Skeleton {info.prim_path} has no joints {extra[:8]} of the clip; "
                         f"write without a template or map the clip onto this rig first")
    cidx = np.array([by_name[n] for n in clip.skeleton.names])
    if cidx[0] != 0:
        raise InputError(f"{template}: the clip's root joint {clip.skeleton.names[0]!r} is not the root of "
                         f"Skeleton {info.prim_path} ({info.names[0]!r})")
    p = clip.skeleton.parents
    wrong = [clip.skeleton.names[j] for j in range(1, len(p)) if info.parents[cidx[j]] != cidx[p[j]]]
    if wrong:
        raise InputError(f"{template}: joints {wrong[:8]} have other parents in Skeleton {info.prim_path} "
                         f"than in the clip")
    return stage, prim, info, cidx


def write_usd(clip: Clip, path, template=None, variations=None, animation_name: str = "inbetween",
              replace: bool = False) -> None:
    """Write ``clip`` (or ``variations`` as a variant set) as a UsdSkel stage; see the
    module docstring for the layout, the template rule and units. ``replace`` with
    ``template`` the stage the clip was read from: the clip is authored over the
    SkelAnimation it was read from (same prim path, so same name), in the new layer."""
    _, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITE_EXTENSIONS:
        hint = " (write .usdc, then package it with UsdUtils.CreateNewUsdzPackage)" if ext == ".usdz" else ""
        raise InputError(f"{path}: cannot write USD with extension {ext!r}; use .usda or .usdc{hint}")
    src = clip.source if clip.source and Path(clip.source).exists() else None
    check_not_input(path, template, src)
    clips = clips_to_write(clip, variations)
    anim_name = base_name = _valid_identifier(animation_name)
    fps = float(clip.fps)

    if template is not None:
        template = str(template)
        tstage, tprim, info, cidx = _template_target(clip, template)
        taken = {c.GetName() for c in tprim.GetAllChildren()}
        same_file = clip.meta.get("format") == "usd" and clip.meta.get("path") == str(Path(template).resolve())
        replace_path = None
        if replace and same_file and isinstance(clip.meta.get("animation_path"), str):
            rp = tstage.GetPrimAtPath(clip.meta["animation_path"])
            if rp and rp.GetTypeName() == "SkelAnimation":
                replace_path = clip.meta["animation_path"]
        base, k = anim_name, 1
        while anim_name in taken:  # never merge into a prim the template already has
            anim_name, k = f"{base}_{k}", k + 1
        step = 1.0
        if same_file and isinstance(clip.meta.get("start_time_code"), (int, float)):
            start = float(clip.meta["start_time_code"])
            st_ = clip.meta.get("time_codes_per_frame")
            step = float(st_) if isinstance(st_, (int, float)) and st_ > 0 else 1.0
        else:
            start = float(tstage.GetStartTimeCode()) if tstage.HasAuthoredTimeCodeRange() else 0.0
        fq, ft, fs = info.frame_q, info.frame_t, info.frame_scale
        synthetic = info.synthetic_root
        off = 1 if synthetic else 0
        # Joints animated: the clip's joints, in the template Skeleton's own order; over the
        # animation the clip was read from, that animation's own joints in its own order (a
        # joint it leaves out stays at rest, as UsdSkel has it)
        order = np.argsort(cidx)
        order = order[cidx[order] >= off]
        tokens = [info.tokens[cidx[j] - off] for j in order]
        own = clip.meta.get("animation_tokens")
        if replace_path and isinstance(own, list) and own != tokens:
            by_token = dict(zip(tokens, order))
            kept = [t for t in own if t in by_token]
            if kept:
                tokens, order = kept, np.array([by_token[t] for t in kept])
        skel_path = info.prim_path
        up = UsdGeom.GetStageUpAxis(tstage)
        mpu = UsdGeom.GetStageMetersPerUnit(tstage)
        playback_fps = float(tstage.GetFramesPerSecond())   # the playback rate as the input composes it
        dp = tstage.GetDefaultPrim()
        default_prim = dp.GetName() if dp else None
        if default_prim is None:
            roots = [p for p in tstage.GetPseudoRoot().GetChildren()]
            default_prim = roots[0].GetName() if roots else None
        del tstage
    else:
        replace_path = None
        start, step = 0.0, 1.0
        fq, ft, fs = quat.identity(), np.zeros(3), 1.0
        synthetic = False
        order = np.arange(len(clip.skeleton))
        tokens = _joint_tokens(clip.skeleton)
        root_name = _valid_identifier(clip.skeleton.name or "Rig")
        if root_name == "Skeleton":
            root_name = "Rig"
        skel_path = f"/{root_name}/Skeleton"
        up, mpu, default_prim = UsdGeom.Tokens.y, 0.01, root_name
        playback_fps = fps

    T_max = max(c.num_frames for c in clips)
    with atomic_path(path) as tmp:
        why = "no space or no permission?"
        try:
            layer = Sdf.Layer.CreateNew(str(tmp))
        except Tf.ErrorException as e:
            layer, why = None, _tf_message(e, {tmp: path})
        if layer is None:
            raise InputError(f"{path}: cannot create a USD layer ({why})")
        try:
            if template is not None:
                rel = os.path.relpath(Path(template).resolve(), path.resolve().parent)
                rel = rel.replace(os.sep, "/")
                layer.subLayerPaths.append(rel if rel.startswith("../") else "./" + rel)
            stage = Usd.Stage.Open(layer)
            if template is not None:
                errors = list(stage.GetCompositionErrors())
                if errors:
                    raise InputError(f"{path}: cannot compose the template {template}: {errors[0]}")
            UsdGeom.SetStageUpAxis(stage, up)
            UsdGeom.SetStageMetersPerUnit(stage, mpu)
            stage.SetTimeCodesPerSecond(fps * step)
            stage.SetFramesPerSecond(playback_fps)
            stage.SetStartTimeCode(start)
            stage.SetEndTimeCode(start + (T_max - 1) * step)
            if template is None:
                skel_root = UsdSkel.Root.Define(stage, f"/{default_prim}")
                stage.SetDefaultPrim(skel_root.GetPrim())
                skel = UsdSkel.Skeleton.Define(stage, skel_path)
                skel.CreateJointsAttr(tokens)
                if hasattr(skel, "CreateJointNamesAttr"):
                    skel.CreateJointNamesAttr(list(clip.skeleton.names))
                rest = _compose(clip.skeleton.offsets, quat.normalize(clip.skeleton.standing_rotations()))
                rest_arr = Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(rest))
                skel.CreateRestTransformsAttr(rest_arr)
                skel.CreateBindTransformsAttr(UsdSkel.ConcatJointTransforms(UsdSkel.Topology(tokens), rest_arr))
                skel_prim = skel.GetPrim()
            else:
                if default_prim:
                    layer.defaultPrim = default_prim
                skel_prim = stage.GetPrimAtPath(skel_path)
            new_path = Sdf.Path(skel_path).AppendChild(anim_name)
            anim_path = Sdf.Path(replace_path) if replace_path and not variations else new_path
            # the binding is authored only where it changes: over the animation the stage
            # already binds, an opinion here would outvote the file's own animation variants
            # and cannot be authored on an instance proxy (a crowd's instanceable character)
            bound = None
            if template is not None and skel_prim:
                src_ = UsdSkel.BindingAPI(skel_prim).GetInheritedAnimationSource()
                bound = src_.GetPath() if src_ else None
            if template is None or bound != anim_path:
                if template is not None:
                    if skel_prim and skel_prim.IsInstanceProxy():
                        raise InputError(f"{template}: Skeleton {skel_path} is inside an instance, and binding the "
                                         f"animation {anim_path} to it is an edit inside the instance: bind it on the "
                                         "instance (skel:animationSource) or make the prim not instanceable")
                    skel_prim = stage.OverridePrim(skel_path)
                binding = UsdSkel.BindingAPI.Apply(skel_prim)
                binding.CreateAnimationSourceRel().SetTargets([anim_path])

            def author(c: Clip, at=None):
                rot, pos = _to_file_space(c, fq, ft, fs, synthetic)
                keys_tc = start + step * np.nonzero(c.keys)[0]
                sc = _key_scales(c)
                target = at or anim_path
                raw = _authored_keys(stage, target, tokens, keys_tc) if replace_path and str(target) == replace_path else {}
                _author_animation(stage, layer, target, tokens, rot[:, order], pos[:, order], keys_tc, start,
                                  None if sc is None else sc[:, order], step, raw)

            if variations:
                if replace_path:
                    # the source SkelAnimation holds the first variation (a variant could not
                    # override the template's own opinions: they are local, variants weaker)
                    author(clips[0], Sdf.Path(replace_path))
                vset_name, k_ = "clip", 1
                while skel_prim.GetVariantSets().HasVariantSet(vset_name):   # the file's own set is left alone
                    vset_name, k_ = f"clip_{k_}", k_ + 1
                vset = skel_prim.GetVariantSets().AddVariantSet(vset_name)
                vbase = Sdf.Path(replace_path).name if replace_path else base_name
                names = [f"{vbase}_{k}" for k in range(len(clips))]
                for name, c in zip(names, clips):
                    vset.AddVariant(name)
                    vset.SetVariantSelection(name)
                    with vset.GetVariantEditContext():
                        author(c)
                        binding.CreateAnimationSourceRel().SetTargets([anim_path])
                vset.SetVariantSelection(names[0])
            else:
                vctx = _variant_of(stage, replace_path) if replace_path else None
                if vctx is not None:   # the animation lives in a variant: the fill goes into that variant only
                    with vctx.GetVariantEditContext():
                        author(clips[0])
                else:
                    author(clips[0])
            layer.Save()
        except Tf.ErrorException as e:
            raise InputError(f"{path}: cannot write USD: {_tf_message(e, {tmp: path})}") from None
        finally:
            stage = None
            layer = None
