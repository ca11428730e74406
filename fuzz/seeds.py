"""Seed files: small valid inputs of each format, written with the project's own writers
(LaFAN1 and an engine-style rig with extra joints, a sublayered USD pair, a glTF with an
external buffer), plus the repository's samples and Blender's FBX fixture when they are there."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

# family -> list of seed names (files in the seed folder); multi-file seeds list the main file first
FAMILIES = ("bvh", "gltf", "usd", "fbx")


def _clip(T: int = 25, seed: int = 0, keys=(0, 8, 16, 24)):
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.clip import Clip
    from usdinbetween.interchange.skeleton import lafan1
    sk = lafan1()
    r = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    ang = 0.3 * np.sin(2 * np.pi * r.uniform(0.3, 1.2, (len(sk), 3)) * t[:, None, None] + r.uniform(0, 6, (len(sk), 3)))
    rot = quat.from_euler(ang, "zyx")
    root = np.stack([40 * t, 90 + 2 * np.sin(5 * t), 10 * t], -1)
    k = np.zeros(T, bool)
    k[list(keys)] = True
    return Clip.from_root(sk, rot, root, fps=30.0, keys=k, name="walk", source="")


def _renamed(clip, prefix: str = "rig:"):
    """The clip on a copy of its skeleton with prefixed names and one extra leaf joint."""
    from usdinbetween.interchange.clip import Clip
    from usdinbetween.interchange.skeleton import Skeleton
    sk = clip.skeleton
    names = [prefix + n for n in sk.names] + [prefix + "LeftHandIndex1"]
    hand = sk.names.index("LeftHand")
    parents = np.concatenate([sk.parents, [hand]])
    offsets = np.concatenate([sk.offsets, [[8.0, 0.0, 0.0]]])
    rest = np.concatenate([sk.rest_rotations, [[1.0, 0, 0, 0]]])
    s2 = Skeleton(names=names, parents=parents, offsets=offsets, rest_rotations=rest, name="rig")
    T = clip.num_frames
    rot = np.concatenate([clip.rotations, np.tile([1.0, 0, 0, 0], (T, 1, 1))], axis=1)
    pos = np.concatenate([clip.positions, np.tile(offsets[-1], (T, 1, 1))], axis=1)
    return Clip(s2, rot, pos, fps=clip.fps, keys=clip.keys.copy(), name="walk", source="")


def make_seeds(folder) -> dict:
    """Write the seed files into ``folder``; returns {family: [seed, ...]} where a seed is
    a list of file names (the input first, then the files it reads)."""
    from pxr import Sdf, UsdUtils
    from usdinbetween.interchange.bvh import write_bvh
    from usdinbetween.interchange.gltf import write_gltf
    from usdinbetween.interchange.usd import write_usd
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    clip = _clip()
    other = _renamed(_clip(seed=1))
    seeds: dict = {f: [] for f in FAMILIES}

    write_bvh(clip, folder / "walk.bvh")
    write_bvh(other, folder / "rig.bvh")
    seeds["bvh"] += [["walk.bvh"], ["rig.bvh"]]

    write_gltf(clip, folder / "walk.gltf")
    write_gltf(clip, folder / "walk.glb")
    write_gltf(other, folder / "rig.glb")
    # a .gltf with its buffer in a file beside it
    import base64
    import json
    g = json.loads((folder / "walk.gltf").read_text())
    uri = g["buffers"][0]["uri"]
    (folder / "ext.bin").write_bytes(base64.b64decode(uri.split(",", 1)[1]))
    g["buffers"][0]["uri"] = "ext.bin"
    (folder / "ext.gltf").write_text(json.dumps(g))
    seeds["gltf"] += [["walk.gltf"], ["walk.glb"], ["rig.glb"], ["ext.gltf", "ext.bin"]]
    # an animation-only GLB with no skin or mesh, as a VRM Animation
    import struct
    raw = (folder / "walk.glb").read_bytes()
    n = struct.unpack_from("<I", raw, 12)[0]
    g = json.loads(raw[20:20 + n])
    g.pop("skins", None)
    g.pop("meshes", None)
    g["nodes"] = [{k: v for k, v in node.items() if k not in ("skin", "mesh")} for node in g["nodes"]]
    js = json.dumps(g).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + raw[20 + n:]
    (folder / "walk.vrma").write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    seeds["gltf"].append(["walk.vrma"])

    write_usd(clip, folder / "walk.usda")
    write_usd(other, folder / "rig.usda")  # the text form of rig.usdc (structural mutations edit it)
    for stem in ("walk", "rig"):
        Sdf.Layer.FindOrOpen(str(folder / f"{stem}.usda")).Export(str(folder / f"{stem}.usdc"))
    UsdUtils.CreateNewUsdzPackage(str(folder / "walk.usdc"), str(folder / "walk.usdz"))
    # a stage that sublayers another (the layer an output must never replace)
    shutil.copy(folder / "walk.usda", folder / "base.usda")
    (folder / "top.usda").write_text('#usda 1.0\n(\n    subLayers = [@./base.usda@]\n)\n')
    seeds["usd"] += [["walk.usda"], ["walk.usdc"], ["rig.usdc"], ["walk.usdz"], ["top.usda", "base.usda"]]

    fbx = REPO / "tests" / "fixtures" / "blender" / "walk_ue5_blender.fbx"   # Blender's FBX (the tool writes none)
    if fbx.is_file():
        shutil.copy(fbx, folder / "walk.fbx")
        from usdinbetween.interchange import fbxbinary
        from .fbxwrite import write_ascii
        (folder / "ascii.fbx").write_text(write_ascii(fbxbinary.parse(fbx.read_bytes(), fbx)[1]))
        seeds["fbx"] += [["walk.fbx"], ["ascii.fbx"]]
    samples = REPO / "samples"
    for name, fam in (("stage.usda", "usd"), ("stage.glb", "gltf")):
        if (samples / name).is_file():
            shutil.copy(samples / name, folder / name)
            seeds[fam].append([name])
    return seeds
