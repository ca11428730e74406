"""Build the shipped samples in ``samples/`` from one held-out Bandai Namco clip.

    python scripts/make_samples.py [--data ../shared/data/bandai-namco] [--out samples]

Steps:

1. read ``dataset-2/dataset-2_walk_youthful_003.bvh`` (test split: dataset-2 style
   ``youthful``) straight from ``dataset-2-walk.tar.xz``; keep its first 221 frames;
2. carry it onto LaFAN1 (``RigMap.build(..., calibration_pose=frame 0).to_lafan1``),
   start it at the origin and turn it to walk along +Z (the glTF forward axis);
3. carry that onto an engine-style rig built here from joint positions: UE5 mannequin
   names (root, pelvis, spine_01..05, neck_01..02, head, clavicle/upperarm/lowerarm/hand,
   thigh/calf/foot/ball), an A-pose rest (arms 45 degrees down), and UE-like joint
   frames (Z-up root; every bone along its joint's local X, pointing away from the parent
   on the left and centre, towards it on the right), so no rest orientation is identity;
4. keys: frames 0-9 (a run of 10 context frames, so the first gap has full context),
   then one key every second: 40, 70, ..., 220 (the last frame);
5. write ``stage.usda`` (SkelRoot /Character, Skeleton, a skinned low-poly box body,
   SkelAnimation with time samples on the key frames only), ``stage.glb`` (same
   character, one LINEAR animation whose sampler input times are the key times) and
   ``walk_lafan1.bvh`` (the LaFAN1 clip, every frame, for ``--keys`` demos);
6. check: read_usd / read_gltf give the keys and the pose; no UsdValidation errors; the
   Khronos glTF validator (when node and tests/node_modules are there) reports no errors.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.fileio import atomic_path
from usdinbetween.interchange.kinematics import fk, local_from_global_rotations, rest_fk
from usdinbetween.interchange.rigmap import RigMap
from usdinbetween.interchange.rigmap.reference import rotation_from_axes
from usdinbetween.interchange.skeleton import Skeleton, lafan1

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "bandai-namco"
ARCHIVE = "dataset-2-walk.tar.xz"
MEMBER = "dataset-2/dataset-2_walk_youthful_003.bvh"
FPS = 30
CONTEXT = 10          # frames 0..9 are keys
STRIDE = 30           # then one key per second
FIRST_KEY = 40
FRAMES = 221          # 0..220: the last frame is a key
A_POSE_DEG = 45.0
SCALE = 0.97          # a slightly smaller character than LaFAN1's
FOOT_PITCH_DEG = 30.0
ROLL_DEG = 12.0

UP, FWD, LEFT = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])


def key_frames(T: int = FRAMES) -> np.ndarray:
    """Frames 0..CONTEXT-1, then FIRST_KEY, FIRST_KEY+STRIDE, ... below T."""
    return np.concatenate([np.arange(CONTEXT), np.arange(FIRST_KEY, T, STRIDE)]).astype(int)


# --- source clip -----------------------------------------------------------------------

def read_source(data: Path) -> Clip:
    arch = data / ARCHIVE
    if not arch.is_file():
        sys.exit(f"make_samples: {arch} not found; pass --data FOLDER (the bandai-namco data folder)")
    with tarfile.open(arch) as tf:
        text = tf.extractfile(tf.getmember(MEMBER)).read().decode("utf-8")
    clip = read_bvh(Path(MEMBER).name, text=text)
    if clip.num_frames < FRAMES:
        sys.exit(f"make_samples: {MEMBER} has {clip.num_frames} frames, need {FRAMES}")
    return clip


def to_lafan1(src: Clip) -> Clip:
    rm = RigMap.build(src.skeleton, None, calibration_pose=src.rotations[0], source_name=MEMBER)
    lc = rm.to_lafan1(src.slice(0, FRAMES))
    # Start at the origin and walk along +Z.
    root = lc.positions[:, 0]
    d = root[-1] - root[0]
    heading = np.arctan2(d[0], d[2])
    q = quat.from_angle_axis(-heading, UP)
    c = np.array([root[0, 0], 0.0, root[0, 2]])
    rot = lc.rotations.copy()
    pos = lc.positions.copy()
    rot[:, 0] = quat.mul(q, rot[:, 0])
    pos[:, 0] = quat.rotate(q, root - c)
    return lc.copy(rotations=quat.unroll(rot), positions=pos, name="walk", source="", meta={})


# --- the engine-style rig --------------------------------------------------------------

def lafan1_tpose_positions() -> np.ndarray:
    sk = lafan1()
    ref = RigMap.build(sk, "lafan1").target_ref
    _, p = fk(local_from_global_rotations(ref, sk.parents), sk.offsets, sk.parents)
    return p


def ue5_positions() -> tuple[list[str], list[int], np.ndarray]:
    """Joint names, parents and world positions (cm) of the rest A-pose."""
    sk = lafan1()
    base = lafan1_tpose_positions() * SCALE
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        pivot = base[sk.index(side + "Arm")].copy()
        q = quat.from_angle_axis(np.radians(A_POSE_DEG) * sgn, np.array([0.0, 0.0, -1.0]))
        for part in ("Arm", "ForeArm", "Hand"):
            i = sk.index(side + part)
            base[i] = pivot + quat.rotate(q, base[i] - pivot)
    P = {n: base[i] for i, n in enumerate(sk.names)}
    rows = [("root", None, np.zeros(3)), ("pelvis", "root", P["Hips"])]
    sp = [P["Spine"], 0.5 * (P["Spine"] + P["Spine1"]), P["Spine1"], 0.5 * (P["Spine1"] + P["Spine2"]), P["Spine2"]]
    parent = "pelvis"
    for k, p in enumerate(sp, 1):
        rows.append((f"spine_0{k}", parent, p))
        parent = f"spine_0{k}"
    rows += [("neck_01", "spine_05", P["Neck"]), ("neck_02", "neck_01", 0.5 * (P["Neck"] + P["Head"])),
             ("head", "neck_02", P["Head"])]
    for side, s in (("Left", "l"), ("Right", "r")):
        rows += [(f"clavicle_{s}", "spine_05", P[side + "Shoulder"]), (f"upperarm_{s}", f"clavicle_{s}", P[side + "Arm"]),
                 (f"lowerarm_{s}", f"upperarm_{s}", P[side + "ForeArm"]), (f"hand_{s}", f"lowerarm_{s}", P[side + "Hand"])]
    for side, s in (("Left", "l"), ("Right", "r")):
        rows += [(f"thigh_{s}", "pelvis", P[side + "UpLeg"]), (f"calf_{s}", f"thigh_{s}", P[side + "Leg"]),
                 (f"foot_{s}", f"calf_{s}", P[side + "Foot"]), (f"ball_{s}", f"foot_{s}", P[side + "Toe"])]
    names = [r[0] for r in rows]
    parents = [-1 if r[1] is None else names.index(r[1]) for r in rows]
    pos = np.array([r[2] for r in rows])
    # A standing foot: the ball FOOT_PITCH_DEG below the ankle, forward (the T-pose has it level).
    for s in ("l", "r"):
        a, b = names.index(f"foot_{s}"), names.index(f"ball_{s}")
        L = np.linalg.norm(pos[b] - pos[a])
        t = np.radians(FOOT_PITCH_DEG)
        pos[b] = pos[a] + L * np.array([0.0, -np.sin(t), np.cos(t)])
    # Feet on the ground (ball joints 2.5 cm up), pelvis above the root.
    balls = [names.index("ball_l"), names.index("ball_r")]
    pos[1:, 1] -= pos[balls, 1].mean() - 2.5
    pos[1:, [0, 2]] -= pos[1, [0, 2]]
    return names, parents, pos


PRIMARY_CHILD = {"pelvis": "spine_01", "spine_05": "neck_01"}


def ue5_rig() -> Skeleton:
    """UE5-named skeleton whose rest pose puts the joints at ue5_positions(), with
    UE-like local frames: the root is Z up (-90 degrees about X), every other joint has
    its bone along local X (negated on the right side) and Z towards a hint axis."""
    names, parents, pos = ue5_positions()
    J = len(names)
    F = np.empty((J, 4))
    for j, n in enumerate(names):
        if parents[j] < 0:
            F[j] = quat.from_angle_axis(-np.pi / 2, LEFT)
            continue
        kids = [c for c in range(J) if parents[c] == j]
        if n in PRIMARY_CHILD:
            kids = [names.index(PRIMARY_CHILD[n])]
        d = pos[kids[0]] - pos[j] if kids else pos[j] - pos[parents[j]]
        d = d / np.linalg.norm(d)
        hint = UP if abs(np.dot(d, FWD)) > 0.7 else FWD
        if n.endswith("_r"):
            d = -d
        # A roll about the bone (as engine rigs have, from their authoring tools), so that
        # no joint's local rest rotation is the identity.
        roll = quat.from_angle_axis(np.radians(ROLL_DEG * (-1) ** j * (1 + j % 3) / 2), LEFT)
        F[j] = quat.mul(rotation_from_axes(d, hint), roll)
    offsets = np.zeros((J, 3))
    rest = np.zeros((J, 4))
    for j in range(J):
        p = parents[j]
        if p < 0:
            offsets[j], rest[j] = pos[j], F[j]
        else:
            offsets[j] = quat.inv_rotate(F[p], pos[j] - pos[p])
            rest[j] = quat.mul(quat.inv(F[p]), F[j])
    offsets = np.round(offsets, 5) + 0.0
    rest = quat.normalize(np.where(np.abs(rest) < 1e-9, 0.0, rest))
    sk = Skeleton(names, parents, offsets, rest_rotations=rest, name="Character")
    _, check = rest_fk(sk)
    assert np.allclose(check, pos, atol=1e-3)
    return sk


# --- a low-poly box body ---------------------------------------------------------------

# (parent joint, child joint or None for a leaf) -> (width, depth, length for leaves), cm
BOX = {"pelvis": (24, 16), "spine": (28, 17), "neck": (8, 8), "clavicle": (7, 7), "upperarm": (8, 8),
       "lowerarm": (7, 7), "thigh": (13, 13), "calf": (10, 10), "foot": (9, 6), "root": None}
LEAF = {"head": (17, 20, 24), "hand": (8, 3, 16), "ball": (9, 3, 8)}


def _box(a: np.ndarray, b: np.ndarray, width: float, depth: float):
    """24 points (4 per face), outward normals, 12 CCW triangles of a box from a to b."""
    ax = b - a
    L = np.linalg.norm(ax)
    ax = ax / L
    hint = UP if abs(np.dot(ax, FWD)) > 0.7 else FWD
    dv = hint - np.dot(hint, ax) * ax
    dv /= np.linalg.norm(dv)
    wv = np.cross(dv, ax)  # (wv, dv, ax) is right-handed
    # Corners in the box frame (u along wv, v along dv, s along ax).
    def P(u, v, s):
        return a + ax * (s * L) + wv * (u * width / 2) + dv * (v * depth / 2)
    faces = []  # (normal, 4 corners CCW seen from outside)
    faces.append((ax, [P(-1, -1, 1), P(1, -1, 1), P(1, 1, 1), P(-1, 1, 1)]))
    faces.append((-ax, [P(-1, -1, 0), P(-1, 1, 0), P(1, 1, 0), P(1, -1, 0)]))
    faces.append((wv, [P(1, -1, 0), P(1, 1, 0), P(1, 1, 1), P(1, -1, 1)]))
    faces.append((-wv, [P(-1, -1, 0), P(-1, -1, 1), P(-1, 1, 1), P(-1, 1, 0)]))
    faces.append((dv, [P(-1, 1, 0), P(-1, 1, 1), P(1, 1, 1), P(1, 1, 0)]))
    faces.append((-dv, [P(-1, -1, 0), P(1, -1, 0), P(1, -1, 1), P(-1, -1, 1)]))
    pts, nrm = [], []
    for n, quad in faces:
        # make the winding agree with the normal
        q = np.array(quad)
        if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), n) < 0:
            q = q[::-1]
        pts.append(q)
        nrm.append(np.repeat(n[None], 4, axis=0))
    return np.concatenate(pts), np.concatenate(nrm)


def body_mesh(sk: Skeleton):
    """Points (cm, bind pose), normals, quads (N, 4) and the joint of each point."""
    grot, gpos = rest_fk(sk)
    pts, nrm, joint = [], [], []

    def add(j, a, b, w, d):
        p, n = _box(a, b, w, d)
        pts.append(p)
        nrm.append(n)
        joint.append(np.full(len(p), j))

    for c in range(1, len(sk)):
        p = sk.parents[c]
        pname = sk.names[p]
        kind = pname.split("_")[0]
        if kind == "root" or (pname == "pelvis" and sk.names[c].startswith("thigh")):
            continue
        if pname == "spine_05" and not sk.names[c].startswith("neck"):
            continue  # the chest box covers the clavicle roots
        w, d = BOX["spine" if kind == "spine" else kind]
        add(p, gpos[p], gpos[c], w, d)
    for j, n in enumerate(sk.names):
        kind = n.split("_")[0]
        if kind in LEAF:
            w, d, L = LEAF[kind]
            axis = quat.rotate(grot[j], np.array([1.0, 0.0, 0.0]))
            if n.endswith("_r"):
                axis = -axis
            if kind == "head":
                axis = UP
            add(j, gpos[j] - axis * (2.0 if kind != "head" else 4.0), gpos[j] + axis * L, w, d)
    # hips block across the thighs
    tl, tr = gpos[sk.index("thigh_l")], gpos[sk.index("thigh_r")]
    add(sk.index("pelvis"), tr - (tl - tr) * 0.25, tl + (tl - tr) * 0.25, 14, 16)
    points = np.concatenate(pts)
    quads = np.arange(len(points)).reshape(-1, 4)
    return points, np.concatenate(nrm), quads, np.concatenate(joint)


# --- matrices --------------------------------------------------------------------------

def row_matrices(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Row-vector 4x4 (USD layout) from translations and w-first quaternions."""
    m = np.zeros(t.shape[:-1] + (4, 4))
    m[..., :3, :3] = np.swapaxes(quat.to_matrix(q), -1, -2)
    m[..., 3, :3] = t
    m[..., 3, 3] = 1.0
    return m


def clean(a: np.ndarray, decimals: int = 9) -> np.ndarray:
    """Round off float noise (1e-16 entries) so the .usda text stays readable."""
    return np.ascontiguousarray(np.round(a, decimals) + 0.0)


def joint_tokens(sk: Skeleton) -> list[str]:
    tok: list[str] = []
    for j, n in enumerate(sk.names):
        p = sk.parents[j]
        tok.append(n if p < 0 else tok[p] + "/" + n)
    return tok


def xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


# --- USD -------------------------------------------------------------------------------

def write_stage(clip: Clip, keys: np.ndarray, mesh, path: Path) -> None:
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt
    sk = clip.skeleton
    tokens = joint_tokens(sk)
    points, normals, quads, joint = mesh
    T = clip.num_frames
    with atomic_path(path) as tmp:
        layer = Sdf.Layer.CreateNew(str(tmp))
        stage = Usd.Stage.Open(layer)
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 0.01)
        stage.SetTimeCodesPerSecond(FPS)
        stage.SetFramesPerSecond(FPS)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(T - 1)
        layer.documentation = (f"usdinbetween sample: {MEMBER} (Bandai Namco Research Motion Dataset, CC BY-NC 4.0) "
                               f"on a UE5-named rig; keys = authored time samples (frames {CONTEXT} context + one per second)")
        root = UsdSkel.Root.Define(stage, "/Character")
        stage.SetDefaultPrim(root.GetPrim())
        skel = UsdSkel.Skeleton.Define(stage, "/Character/Skeleton")
        skel.CreateJointsAttr(Vt.TokenArray(tokens))
        if hasattr(skel, "CreateJointNamesAttr"):
            skel.CreateJointNamesAttr(Vt.TokenArray(sk.names))
        rest = row_matrices(sk.offsets, quat.normalize(sk.rest_rotations))
        rest_arr = Vt.Matrix4dArray.FromNumpy(clean(rest))
        skel.CreateRestTransformsAttr(rest_arr)
        bind = np.asarray(UsdSkel.ConcatJointTransforms(UsdSkel.Topology(Vt.TokenArray(tokens)), rest_arr))
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(clean(bind)))

        anim = UsdSkel.Animation.Define(stage, "/Character/Skeleton/Anim")
        anim.CreateJointsAttr(Vt.TokenArray(tokens))
        anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((len(sk), 3), dtype=np.float16)))
        t_attr, r_attr = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr()
        q = np.ascontiguousarray(xyzw(quat.normalize(clip.rotations)) + 0.0, dtype=np.float32)
        p = np.ascontiguousarray(np.round(clip.positions, 4) + 0.0, dtype=np.float32)
        for f in keys:
            t_attr.Set(Vt.Vec3fArray.FromNumpy(p[f]), Usd.TimeCode(float(f)))
            r_attr.Set(Vt.QuatfArray.FromNumpy(q[f]), Usd.TimeCode(float(f)))
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

        body = UsdGeom.Mesh.Define(stage, "/Character/Body")
        body.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(points, dtype=np.float32)))
        body.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals, dtype=np.float32)))
        body.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        body.CreateFaceVertexCountsAttr(Vt.IntArray([4] * len(quads)))
        body.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in quads.reshape(-1)]))
        body.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        body.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, points.min(0))), Gf.Vec3f(*map(float, points.max(0)))]))
        body.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(0.62, 0.64, 0.68)]))
        bapi = UsdSkel.BindingAPI.Apply(body.GetPrim())
        bapi.CreateSkeletonRel().SetTargets([skel.GetPath()])
        bapi.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([int(j) for j in joint]))
        bapi.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * len(joint)))
        bapi.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))

        # SkelRoot extent: the skinned body over the key frames (what a viewer needs to frame it).
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for f in keys:
            ext = UsdGeom.Boundable.ComputeExtentFromPlugins(root, Usd.TimeCode(float(f)))
            if ext:
                lo = np.minimum(lo, np.asarray(ext[0]))
                hi = np.maximum(hi, np.asarray(ext[1]))
        if np.isfinite(lo).all():
            root.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
        layer.Save()
        stage = layer = None


# --- glTF ------------------------------------------------------------------------------

def write_glb(clip: Clip, keys: np.ndarray, mesh, path: Path) -> None:
    import pygltflib as g
    sk = clip.skeleton
    J = len(sk)
    points, normals, quads, joint = mesh
    M = 0.01  # cm -> m
    blob = bytearray()
    views: list = []
    accessors: list = []

    def add(arr: np.ndarray, atype: str, ctype: int, target=None, bounds=False) -> int:
        arr = np.ascontiguousarray(arr)
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=arr.nbytes, target=target))
        blob.extend(arr.tobytes())
        ncomp = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[atype]
        flat = arr.reshape(-1, ncomp)
        acc = g.Accessor(bufferView=len(views) - 1, componentType=ctype, count=len(flat), type=atype)
        if bounds:
            acc.min = [float(v) for v in flat.min(0)]
            acc.max = [float(v) for v in flat.max(0)]
        accessors.append(acc)
        return len(accessors) - 1

    nodes = []
    rot = quat.normalize(sk.rest_rotations)
    for j, n in enumerate(sk.names):
        kids = [int(c) for c in np.nonzero(sk.parents == j)[0]]
        nodes.append(g.Node(name=n, translation=[float(v) * M for v in sk.offsets[j]],
                            rotation=[float(v) for v in xyzw(rot[j])], children=kids or None))
    grot, gpos = rest_fk(sk)
    ibm = np.linalg.inv(row_matrices(gpos * M, grot))  # flat row-vector layout == glTF column-major
    ibm[:, :3, 3], ibm[:, 3, 3] = 0.0, 1.0  # exactly affine (the validator checks)
    ibm = ibm.astype(np.float32)
    ibm_acc = add(ibm.reshape(J, 16), "MAT4", g.FLOAT)
    pos_acc = add((points * M).astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER, bounds=True)
    nrm_acc = add(normals.astype(np.float32), "VEC3", g.FLOAT, g.ARRAY_BUFFER)
    jnt = np.zeros((len(joint), 4), dtype=np.uint8)
    jnt[:, 0] = joint
    wts = np.zeros((len(joint), 4), dtype=np.float32)
    wts[:, 0] = 1.0
    jnt_acc = add(jnt, "VEC4", g.UNSIGNED_BYTE, g.ARRAY_BUFFER)
    wts_acc = add(wts, "VEC4", g.FLOAT, g.ARRAY_BUFFER)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(-1).astype(np.uint16)
    idx_acc = add(tris, "SCALAR", g.UNSIGNED_SHORT, g.ELEMENT_ARRAY_BUFFER)
    mesh_node = len(nodes)
    nodes.append(g.Node(name="Body", mesh=0, skin=0))

    times = add((keys / FPS).astype(np.float32), "SCALAR", g.FLOAT, bounds=True)
    samplers, channels = [], []
    q = xyzw(quat.normalize(clip.rotations[keys]))
    for j in range(J):
        out = add(q[:, j].astype(np.float32), "VEC4", g.FLOAT)
        samplers.append(g.AnimationSampler(input=times, output=out, interpolation=g.ANIM_LINEAR))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=j, path=g.ROTATION)))
    moving = [j for j in range(J) if not np.allclose(clip.positions[:, j], sk.offsets[j], atol=1e-6)]
    for j in moving:
        out = add((clip.positions[keys, j] * M).astype(np.float32), "VEC3", g.FLOAT)
        samplers.append(g.AnimationSampler(input=times, output=out, interpolation=g.ANIM_LINEAR))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=j, path=g.TRANSLATION)))

    material = g.Material(name="grey", pbrMetallicRoughness=g.PbrMetallicRoughness(
        baseColorFactor=[0.62, 0.64, 0.68, 1.0], metallicFactor=0.0, roughnessFactor=0.8))
    prim = g.Primitive(attributes=g.Attributes(POSITION=pos_acc, NORMAL=nrm_acc, JOINTS_0=jnt_acc, WEIGHTS_0=wts_acc),
                       indices=idx_acc, material=0)
    gl = g.GLTF2(
        asset=g.Asset(version="2.0", generator="usdinbetween scripts/make_samples.py",
                      copyright="Motion: Bandai Namco Research Motion Dataset (CC BY-NC 4.0), Kobayashi et al. 2023"),
        scene=0, scenes=[g.Scene(name="Character", nodes=[0, mesh_node])], nodes=nodes,
        meshes=[g.Mesh(name="Body", primitives=[prim])], materials=[material],
        skins=[g.Skin(name="Character", joints=list(range(J)), inverseBindMatrices=ibm_acc, skeleton=0)],
        animations=[g.Animation(name="walk", samplers=samplers, channels=channels,
                                extras={"usdinbetween": {"fps": float(FPS)}})],
        accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))])
    gl.set_binary_blob(bytes(blob))
    with atomic_path(path) as tmp:
        gl.save_binary(str(tmp))


# --- checks ----------------------------------------------------------------------------

def usd_errors(path: Path) -> list:
    from pxr import Usd, UsdValidation
    stage = Usd.Stage.Open(str(path))
    reg = UsdValidation.ValidationRegistry()
    errs = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators()).Validate(stage)
    return [(e.GetName(), e.GetMessage()) for e in errs]


def gltf_validator(path: Path) -> dict | None:
    node = shutil.which("node")
    script = ROOT / "tests" / "gltf_validate.mjs"
    if node is None or not (ROOT / "tests" / "node_modules" / "gltf-validator").is_dir():
        return None
    p = subprocess.run([node, str(script), str(path)], capture_output=True, text=True, timeout=120)
    if p.returncode == 2:
        raise SystemExit(f"make_samples: the glTF validator could not run: {p.stderr.strip()}")
    return json.loads(p.stdout)


def verify(ue: Clip, keys: np.ndarray, out: Path) -> None:
    from usdinbetween.interchange.gltf import read_gltf
    from usdinbetween.interchange.usd import read_usd
    _, want = fk(ue.rotations, ue.positions, ue.skeleton.parents)
    for f, reader in (("stage.usda", read_usd), ("stage.glb", read_gltf)):
        c = reader(out / f)
        got_keys = np.nonzero(c.keys)[0]
        assert np.array_equal(got_keys, keys), f"{f}: keys {got_keys} != {keys}"
        assert c.skeleton.names == ue.skeleton.names, f"{f}: joints differ"
        _, gp = fk(c.rotations[keys], c.positions[keys], c.skeleton.parents)
        err = np.abs(gp - want[keys]).max()
        assert err < 0.05, f"{f}: key poses differ by {err:.3f} cm"
        print(f"  {f}: {c.num_frames} frames, {len(got_keys)} keys, max key-pose error {err:.4f} cm")
    errs = usd_errors(out / "stage.usda")
    assert not errs, f"stage.usda: UsdValidation errors {errs}"
    print("  stage.usda: UsdValidation: no errors")
    rep = gltf_validator(out / "stage.glb")
    if rep is None:
        print("  stage.glb: glTF validator not available (node / tests/node_modules); skipped")
    else:
        i = rep["issues"]
        assert i["numErrors"] == 0, f"stage.glb: validator errors {i['messages'][:5]}"
        print(f"  stage.glb: glTF validator: {i['numErrors']} errors, {i['numWarnings']} warnings, {i['numInfos']} infos")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DATA, help=f"the bandai-namco data folder (default {DATA})")
    ap.add_argument("--out", type=Path, default=ROOT / "samples")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)

    src = read_source(a.data)
    lc = to_lafan1(src)
    rig = ue5_rig()
    ue = RigMap.build(rig, "ue5").from_lafan1(lc)
    keys = key_frames(ue.num_frames)
    mask = np.zeros(ue.num_frames, dtype=bool)
    mask[keys] = True
    ue = ue.copy(keys=mask, name="walk")
    lc = lc.copy(keys=np.ones(lc.num_frames, dtype=bool))

    mesh = body_mesh(rig)
    write_stage(ue, keys, mesh, a.out / "stage.usda")
    write_glb(ue, keys, mesh, a.out / "stage.glb")
    write_bvh(lc, a.out / "walk_lafan1.bvh", precision=4)
    print(f"{MEMBER}: {ue.num_frames} frames at {FPS} fps on {len(rig)} joints; keys {keys.tolist()}")
    for f in ("stage.usda", "stage.glb", "walk_lafan1.bvh"):
        print(f"  {a.out / f}: {(a.out / f).stat().st_size / 1024:.1f} kB")
    verify(ue, keys, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
