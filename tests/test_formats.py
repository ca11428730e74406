"""Dispatch by extension and cross-format round trips: BVH -> USD -> glTF -> BVH and
glTF -> USD -> glTF, on a synthetic rig and on a real Bandai Namco clip."""
from __future__ import annotations

import json
import shutil
import subprocess
import tarfile
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.formats import read_clip, write_clip
from usdinbetween.interchange.skeleton import Skeleton

TESTS = Path(__file__).resolve().parent
BANDAI = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai-namco"
ROT_TOL = 1e-5   # radians
POS_TOL = 1e-4   # cm


def synthetic_bvh_clip(T: int = 20, seed: int = 1) -> Clip:
    """A BVH-like rig (identity rest rotations) with keys on every frame."""
    rng = np.random.default_rng(seed)
    names = ["Hips", "Spine", "Chest", "Head", "LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"]
    parents = [-1, 0, 1, 2, 0, 4, 0, 6]
    offsets = rng.normal(size=(8, 3)) * 10.0
    offsets[0] = [0.0, 95.0, 0.0]
    skel = Skeleton(names, parents, offsets, name="SynthBVH")
    rot = quat.unroll(quat.normalize(rng.normal(size=(T, 8, 4))), axis=0)
    return Clip.from_root(skel, rot, offsets[0] + np.cumsum(rng.normal(size=(T, 3)), axis=0), fps=30.0)


def synthetic_gltf_clip(T: int = 16, seed: int = 2) -> Clip:
    """A glTF-like rig: rest rotations, sparse keys, animated child translation."""
    rng = np.random.default_rng(seed)
    names = ["root", "pelvis", "spine_01", "head", "thigh_l", "thigh_r"]
    parents = [-1, 0, 1, 2, 1, 1]
    offsets = rng.normal(size=(6, 3)) * 8.0
    skel = Skeleton(names, parents, offsets, rest_rotations=quat.normalize(rng.normal(size=(6, 4))), name="Rig")
    rot = quat.unroll(quat.normalize(rng.normal(size=(T, 6, 4))), axis=0)
    pos = np.repeat(offsets[None], T, axis=0)
    pos[:, 0] += rng.normal(size=(T, 3)) * 20
    pos[:, 1] += rng.normal(size=(T, 3))
    keys = np.zeros(T, dtype=bool)
    keys[[0, 1, T // 2, T - 1]] = True
    return Clip(skel, rot, pos, fps=30.0, keys=keys, name="take")


def rot_error(a, b) -> float:
    d = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    return float((4.0 * np.arcsin(np.clip(d / 2.0, 0.0, 1.0))).max())


def assert_same_motion(a: Clip, b: Clip):
    assert a.skeleton.names == b.skeleton.names
    assert np.array_equal(a.skeleton.parents, b.skeleton.parents)
    assert a.num_frames == b.num_frames and a.fps == pytest.approx(b.fps)
    assert rot_error(a.rotations, b.rotations) < ROT_TOL
    assert np.abs(a.positions - b.positions).max() < POS_TOL
    assert np.abs(a.skeleton.offsets - b.skeleton.offsets).max() < POS_TOL
    assert rot_error(a.skeleton.rest_rotations, b.skeleton.rest_rotations) < ROT_TOL
    assert np.array_equal(a.keys, b.keys)


def gltf_errors(path) -> int | None:
    node = shutil.which("node")
    if node is None or not (TESTS / "node_modules" / "gltf-validator").is_dir():
        return None
    p = subprocess.run([node, str(TESTS / "gltf_validate.mjs"), str(path)], capture_output=True, text=True, timeout=120)
    return json.loads(p.stdout)["issues"]["numErrors"]


def usd_errors(path) -> list:
    from pxr import Usd, UsdValidation
    reg = UsdValidation.ValidationRegistry()
    errs = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators()).Validate(Usd.Stage.Open(str(path)))
    return [(e.GetName(), e.GetMessage()) for e in errs]


def bvh_usd_gltf_bvh(bvh: Path, tmp: Path) -> tuple[Clip, Clip]:
    first = read_clip(bvh)
    write_clip(first, tmp / "a.usdc")
    assert usd_errors(tmp / "a.usdc") == []
    u = read_clip(tmp / "a.usdc")
    write_clip(u, tmp / "b.glb")
    g = read_clip(tmp / "b.glb")
    write_clip(g, tmp / "c.bvh", channels=first.skeleton.channels)
    return first, read_clip(tmp / "c.bvh")


def test_bvh_usd_gltf_bvh_synthetic(tmp_path):
    src = tmp_path / "synth.bvh"
    write_bvh(synthetic_bvh_clip(), src)
    first, last = bvh_usd_gltf_bvh(src, tmp_path)
    assert_same_motion(first, last)
    assert last.keys.all()
    n = gltf_errors(tmp_path / "b.glb")
    assert n in (None, 0)


def test_gltf_usd_gltf_synthetic(tmp_path):
    clip = synthetic_gltf_clip()
    write_clip(clip, tmp_path / "a.gltf")
    a = read_clip(tmp_path / "a.gltf")
    assert_same_motion(clip, a)
    write_clip(a, tmp_path / "b.usda")
    b = read_clip(tmp_path / "b.usda")
    assert_same_motion(a, b)
    # Back into glTF on the original file as template (a template of another family is
    # ignored: a .usda template for a .glb output is not used).
    write_clip(b, tmp_path / "c.glb", template=tmp_path / "a.gltf")
    write_clip(b, tmp_path / "d.glb", template=tmp_path / "b.usda")
    for name in ("c.glb", "d.glb"):
        c = read_clip(tmp_path / name)
        assert_same_motion(a, c)
        assert gltf_errors(tmp_path / name) in (None, 0)


def _bandai_bvh(tmp_path: Path) -> Path:
    archive = BANDAI / "dataset-1.tar.xz"
    if not archive.is_file():
        pytest.skip(f"Bandai Namco data not found at {archive} (needs ../shared/data)")
    with tarfile.open(archive) as tar:
        for m in tar:
            if m.isfile() and m.name.endswith(".bvh"):
                out = tmp_path / Path(m.name).name
                out.write_bytes(tar.extractfile(m).read())
                return out
    pytest.skip(f"no .bvh in {archive}")


@pytest.mark.data
def test_bandai_round_trips(tmp_path):
    bvh = _bandai_bvh(tmp_path)
    first, last = bvh_usd_gltf_bvh(bvh, tmp_path)
    assert first.num_frames > 100 and first.skeleton.names[:2] == ["joint_Root", "Hips"]
    assert_same_motion(first, last)
    assert gltf_errors(tmp_path / "b.glb") in (None, 0)
    # glTF -> USD -> glTF on the same real motion, with the glTF as template.
    g = read_clip(tmp_path / "b.glb")
    write_clip(g, tmp_path / "d.usda")
    assert usd_errors(tmp_path / "d.usda") == []
    write_clip(read_clip(tmp_path / "d.usda"), tmp_path / "e.gltf", template=tmp_path / "b.glb")
    assert_same_motion(g, read_clip(tmp_path / "e.gltf"))


# --- dispatch and bad input ---------------------------------------------------------

def test_unknown_extensions(tmp_path):
    p = tmp_path / "x.ma"
    p.write_text("//Maya ASCII 2024 scene")
    with pytest.raises(InputError, match="unsupported file type '.ma'.*.bvh, .usd.*export the clip as glTF .glb "
                                         "or USD: Blender, Maya, Unreal and Unity"):
        read_clip(p)
    with pytest.raises(InputError, match="cannot write '.ma'.*write .glb or .usd and import that"):
        write_clip(synthetic_bvh_clip(T=2), p)
    with pytest.raises(InputError, match="cannot write '.fbx'.*FBX is read, not written: write .glb or .usd"):
        write_clip(synthetic_bvh_clip(T=2), tmp_path / "x.fbx")
    q = tmp_path / "x.xyz"                     # no hint for a file type that is not a DCC's or an engine's
    q.write_text("?")
    with pytest.raises(InputError, match=r"'.xyz'; expected one of [.a-z, ]*$"):
        read_clip(q)
    with pytest.raises(InputError, match="no such file"):
        read_clip(tmp_path / "missing.glb")


@pytest.mark.parametrize("name, content, looks", [
    ("a.usda", b"glTF\x02\x00\x00\x00", "binary glTF"),
    ("a.usdc", b"#usda 1.0\n", "text USD"),
    ("a.usd", b"HIERARCHY\nROOT x", "BVH"),
    ("a.glb", b'{"asset": {"version": "2.0"}}', "JSON"),
    ("a.gltf", b"PXR-USDC\x00\x08", "binary USD"),
    ("a.bvh", b'{"asset": {}}', "JSON"),
    ("a.usdz", b"", "empty"),
    ("a.fbx", b"glTF\x02\x00\x00\x00", "binary glTF"),
    ("a.glb", b"Kaydara FBX Binary  \x00\x1a\x00", "binary FBX"),
])
def test_content_not_what_the_extension_says(tmp_path, name, content, looks):
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(InputError, match=f"extension says .* but .*{looks}"):
        read_clip(p)


def test_write_dispatch_and_options(tmp_path):
    clip = synthetic_gltf_clip(T=6)
    variants = [clip, clip.copy(rotations=clip.rotations[::-1].copy())]
    write_clip(clip, tmp_path / "v.usda", variations=variants, animation_name="alt")
    assert "alt_1" in (tmp_path / "v.usda").read_text()
    write_clip(clip, tmp_path / "v.glb", variations=variants)
    got = read_clip(tmp_path / "v.glb", animation="inbetween_1")
    assert rot_error(got.rotations, variants[1].rotations) < ROT_TOL
    write_clip(clip, tmp_path / "x.bvh")
    assert read_clip(tmp_path / "x.bvh").num_frames == 6


def test_write_refuses_input_path(tmp_path):
    clip = synthetic_gltf_clip(T=4)
    src = tmp_path / "in.glb"
    write_clip(clip, src)
    c = read_clip(src)
    before = src.read_bytes()
    for kw in ({}, {"template": src}):
        with pytest.raises(InputError, match="output path is the input"):
            write_clip(c, src, **kw)
    bvh = tmp_path / "in.bvh"
    write_clip(clip, bvh)
    b = read_clip(bvh)
    with pytest.raises(InputError, match="output path is the input"):
        write_clip(b, bvh)
    assert src.read_bytes() == before
