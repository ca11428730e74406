"""glTF reader/writer: round trips, the Khronos validator, templates, samplers, security."""
from __future__ import annotations

import base64
import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.gltf import read_gltf, write_gltf
from usdinbetween.interchange.kinematics import fk
from usdinbetween.interchange.skeleton import Skeleton

TESTS = Path(__file__).resolve().parent
from clipcheck import ROT_TOL, assert_same_clip, rot_error


def synthetic_clip(T: int = 24, seed: int = 0) -> Clip:
    rng = np.random.default_rng(seed)
    names = ["Hips", "Spine", "Chest", "Head", "Left:UpLeg", "LeftLeg", "RightUpLeg", "RightLeg", "LeftArm"]
    parents = [-1, 0, 1, 2, 0, 4, 0, 6, 2]
    offsets = rng.normal(size=(9, 3)) * 10.0
    offsets[0] = [0.0, 95.0, 0.0]
    skel = Skeleton(names, parents, offsets, rest_rotations=quat.normalize(rng.normal(size=(9, 4))), name="Synth")
    rot = quat.unroll(quat.normalize(rng.normal(size=(T, 9, 4))), axis=0)
    pos = np.repeat(offsets[None], T, axis=0)
    pos[:, 0] += np.cumsum(rng.normal(size=(T, 3)), axis=0) * 3.0
    pos[:, 8] += rng.normal(size=(T, 3))
    keys = np.zeros(T, dtype=bool)
    keys[[0, 1, 2, T // 2, T - 2, T - 1]] = True
    return Clip(skel, rot, pos, fps=30.0, keys=keys, name="synthetic")


def validator_report(path) -> dict:
    """Run tests/gltf_validate.mjs; skip when node or the npm package is missing."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator runs on Node.js")
    if not (TESTS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("gltf-validator is not installed: run `npm install --prefix tests`")
    p = subprocess.run([node, str(TESTS / "gltf_validate.mjs"), str(path)], capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 1), p.stderr
    return json.loads(p.stdout)


def assert_valid(path):
    rep = validator_report(path)
    errors = [m for m in rep["issues"]["messages"] if m["severity"] == 0]
    assert rep["issues"]["numErrors"] == 0, errors


def load_json(path: Path) -> dict:
    return json.loads(path.read_text())


def save_json(path: Path, g: dict):
    path.write_text(json.dumps(g))


def blob_of(g: dict) -> bytes:
    uri = g["buffers"][0]["uri"]
    return base64.b64decode(uri.split(",", 1)[1])


def set_blob(g: dict, data: bytes):
    g["buffers"] = [{"byteLength": len(data), "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}]


# --- round trips -----------------------------------------------------------------

@pytest.mark.parametrize("ext", [".gltf", ".glb"])
def test_round_trip_standalone(tmp_path, ext):
    clip = synthetic_clip()
    out = tmp_path / f"clip{ext}"
    write_gltf(clip, out)
    back = read_gltf(out)
    assert_same_clip(clip, back)
    assert back.meta["skin"] == 0 and back.meta["animation_name"] == "inbetween"
    if ext == ".glb":
        raw = out.read_bytes()
        assert raw[:4] == b"glTF" and struct.unpack_from("<I", raw, 8)[0] == len(raw)
    assert_valid(out)


def test_standalone_structure(tmp_path):
    clip = synthetic_clip(T=5)
    out = tmp_path / "s.gltf"
    write_gltf(clip, out)
    g = load_json(out)
    assert len(g["skins"]) == 1 and len(g["skins"][0]["joints"]) == 9
    prim = g["meshes"][0]["primitives"][0]
    assert {"POSITION", "JOINTS_0", "WEIGHTS_0"} <= set(prim["attributes"])
    anim = g["animations"][0]
    inputs = {s["input"] for s in anim["samplers"]}
    assert len(inputs) == 1  # one shared input accessor
    acc = g["accessors"][inputs.pop()]
    assert acc["min"] == [0.0] and acc["max"][0] == pytest.approx(4 / 30)
    assert all(s["interpolation"] == "LINEAR" for s in anim["samplers"])
    # Inverse bind matrices are column-major: translation in elements 12..14.
    data = blob_of(g)
    ibm_acc = g["accessors"][g["skins"][0]["inverseBindMatrices"]]
    bv = g["bufferViews"][ibm_acc["bufferView"]]
    ibm = np.frombuffer(data, np.float32, 16 * 9, bv["byteOffset"]).reshape(9, 16)
    assert np.allclose(ibm[:, [3, 7, 11]], 0.0) and np.allclose(ibm[:, 15], 1.0)
    assert anim["extras"]["usdinbetween"]["keys"] == np.nonzero(clip.keys)[0].tolist()


def test_template_keeps_everything_and_replaces_by_name(tmp_path):
    clip = synthetic_clip(T=8)
    src = tmp_path / "rig.glb"
    write_gltf(clip, src, animation_name="idle")
    base = read_gltf(src)
    edited = base.copy(rotations=base.rotations[::-1].copy())
    out = tmp_path / "rig.inbetween.glb"
    write_gltf(edited, out, template=src)
    assert [a["name"] for a in _glb_json(out)["animations"]] == ["idle", "inbetween"]
    assert_same_clip(edited, read_gltf(out, animation="inbetween"))
    assert_same_clip(base, read_gltf(out, animation="idle"))
    assert_same_clip(base, read_gltf(out, animation=0))
    # Same name again: replaced, not duplicated; meshes and skins unchanged.
    out2 = tmp_path / "again.gltf"
    write_gltf(base, out2, template=out, variations=[base, edited])
    g = load_json(out2)
    # the first variation under the name (replacing it), the others <name>_1, ... (README)
    assert [a["name"] for a in g["animations"]] == ["idle", "inbetween", "inbetween_1"]
    assert_same_clip(base, read_gltf(out2, animation="inbetween"))
    assert g["meshes"] == _glb_json(src)["meshes"] and g["skins"] == _glb_json(src)["skins"]
    assert_same_clip(edited, read_gltf(out2, animation="inbetween_1"))
    assert_valid(out)
    assert_valid(out2)


def _glb_json(path: Path) -> dict:
    raw = path.read_bytes()
    n = struct.unpack_from("<I", raw, 12)[0]
    return json.loads(raw[20:20 + n])


def test_ancestors_matrix_nodes_and_image_uris(tmp_path):
    """A rotated, scaled parent node above the root joint is folded into the root (the
    clip is in world space) and undone on write; matrix joints are decomposed and
    written back as TRS; an image file is embedded when the output goes elsewhere."""
    clip = synthetic_clip(T=6)
    plain = tmp_path / "plain.gltf"
    write_gltf(clip, plain)
    g = load_json(plain)
    n = len(g["nodes"])
    axis = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    qa = quat.from_angle_axis(0.7, axis)
    g["nodes"].append({"name": "Armature", "children": [0], "translation": [0.1, 0.2, 0.3],
                       "rotation": [*qa[1:], qa[0]], "scale": [0.5, 0.5, 0.5]})
    g["scenes"][0]["nodes"] = [n, n - 1]
    j = g["nodes"][2]  # Chest as a matrix node
    m = np.eye(4)
    m[:3, :3] = quat.to_matrix([j["rotation"][3], *j["rotation"][:3]])
    m[:3, 3] = j["translation"]
    del j["translation"], j["rotation"]
    j["matrix"] = m.T.reshape(-1).tolist()
    (tmp_path / "tex").mkdir()
    (tmp_path / "tex" / "skin.png").write_bytes(tiny_png())
    g["images"] = [{"uri": "tex/skin.png"}]
    g["animations"] = []
    src = tmp_path / "nested.gltf"
    save_json(src, g)
    # Read the rest pose through a one-key animation on the root.
    g["animations"] = [_one_key_animation(g, 0)]
    save_json(src, g)
    rest = read_gltf(src)
    _, gpos = fk(rest.skeleton.rest_rotations, rest.skeleton.offsets, rest.skeleton.parents)
    _, local = fk(clip.skeleton.rest_rotations, clip.skeleton.offsets, clip.skeleton.parents)
    expected = (0.5 * quat.rotate(qa, local / 100.0) + [0.1, 0.2, 0.3]) * 100.0
    assert np.abs(gpos - expected).max() < 1e-4
    assert rest.meta["root_frame"]["scale"] == pytest.approx(0.5)

    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / "nested.inbetween.gltf"
    moved = rest.copy(rotations=np.repeat(clip.rotations[:1], 1, axis=0))
    write_gltf(moved, out, template=src)
    g2 = load_json(out)
    assert "uri" not in g2["images"][0] and g2["images"][0]["mimeType"] == "image/png"
    bv = g2["bufferViews"][g2["images"][0]["bufferView"]]
    assert blob_of(g2)[bv["byteOffset"]:bv["byteOffset"] + bv["byteLength"]] == tiny_png()
    assert "matrix" not in g2["nodes"][2] and "rotation" in g2["nodes"][2]
    back = read_gltf(out, animation="inbetween")
    assert_same_clip(moved, back)
    assert_valid(out)
    # Node-local values in the file are the file's own (not world) values.
    anim = g2["animations"][-1]
    ch = [c for c in anim["channels"] if c["target"] == {"node": 1, "path": "rotation"}][0]
    acc = g2["accessors"][anim["samplers"][ch["sampler"]]["output"]]
    bv = g2["bufferViews"][acc["bufferView"]]
    q = np.frombuffer(blob_of(g2), np.float32, 4, bv["byteOffset"] + acc["byteOffset"])
    assert rot_error(np.array([q[3], *q[:3]]), clip.rotations[0, 1]) < ROT_TOL


def tiny_png() -> bytes:
    """A valid 1x1 RGBA PNG."""
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 6, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00\xff\x00\x00\xff")) + chunk(b"IEND", b""))


def _one_key_animation(g: dict, node: int) -> dict:
    """Append a one-key rotation animation (the node's own rest rotation) to g."""
    data = bytearray(blob_of(g))
    data += b"\x00" * (-len(data) % 4)
    rot = g["nodes"][node].get("rotation", [0, 0, 0, 1])
    off = len(data)
    data += np.array([0.0], np.float32).tobytes() + np.array(rot, np.float32).tobytes()
    g["bufferViews"].append({"buffer": 0, "byteOffset": off, "byteLength": 20})
    v = len(g["bufferViews"]) - 1
    g["accessors"] += [{"bufferView": v, "componentType": 5126, "count": 1, "type": "SCALAR", "min": [0.0], "max": [0.0]},
                       {"bufferView": v, "byteOffset": 4, "componentType": 5126, "count": 1, "type": "VEC4"}]
    a = len(g["accessors"])
    set_blob(g, bytes(data))
    return {"name": "rest", "samplers": [{"input": a - 2, "output": a - 1}],
            "channels": [{"sampler": 0, "target": {"node": node, "path": "rotation"}}]}


def build(tmp_path: Path, name: str, nodes, skins, channels, arrays: dict) -> Path:
    """A hand-made glTF: ``arrays`` name -> float32 (count, n); ``channels`` are
    (node, path, input name, output name, interpolation)."""
    data = bytearray()
    g = {"asset": {"version": "2.0"}, "nodes": nodes, "skins": skins, "bufferViews": [], "accessors": [],
         "scenes": [{"nodes": [0]}], "scene": 0}
    index = {}
    kinds = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
    for key, arr in arrays.items():
        arr = np.asarray(arr, np.float32).reshape(len(arr), -1)
        g["bufferViews"].append({"buffer": 0, "byteOffset": len(data), "byteLength": arr.nbytes})
        acc = {"bufferView": len(g["bufferViews"]) - 1, "componentType": 5126, "count": len(arr),
               "type": kinds[arr.shape[1]]}
        if arr.shape[1] == 1:
            acc["min"], acc["max"] = [float(arr.min())], [float(arr.max())]
        g["accessors"].append(acc)
        index[key] = len(g["accessors"]) - 1
        data += arr.tobytes()
    samplers, chans = [], []
    for node, prop, inp, outp, interp in channels:
        samplers.append({"input": index[inp], "output": index[outp], "interpolation": interp})
        chans.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": prop}})
    g["animations"] = [{"name": "take", "samplers": samplers, "channels": chans}]
    set_blob(g, bytes(data))
    p = tmp_path / name
    save_json(p, g)
    return p


def test_step_cubic_and_fps_inference(tmp_path):
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    q0 = [0, 0, 0, 1]
    q1 = [0, 0, np.sin(0.5), np.cos(0.5)]
    zero = [0, 0, 0]
    arrays = {"t2": [[0.0], [0.1]],
              "rot": [q0, q1],
              "cubic": [zero, [0, 0, 0], zero, zero, [0, 0.3, 0], zero]}  # in-tangent, value, out-tangent
    p = build(tmp_path, "s.gltf", nodes, [{"joints": [0, 1]}],
              [(1, "rotation", "t2", "rot", "STEP"), (0, "translation", "t2", "cubic", "CUBICSPLINE")], arrays)
    c = read_gltf(p)
    assert c.fps == 30 and c.num_frames == 4
    assert np.nonzero(c.keys)[0].tolist() == [0, 3]
    w = np.array([q0[3], *q0[:3]]), np.array([q1[3], *q1[:3]])
    for f, want in ((0, w[0]), (1, w[0]), (2, w[0]), (3, w[1])):
        assert rot_error(c.rotations[f, 1], want) < ROT_TOL
    # Zero tangents: Hermite weights h01(1/3) = 7/27, h01(2/3) = 20/27.
    assert c.positions[:, 0, 1] == pytest.approx([0.0, 30 * 7 / 27, 30 * 20 / 27, 30.0], abs=1e-4)
    assert c.positions[0, 1] == pytest.approx([0, 100, 0])

    arrays = {"t": np.arange(6)[:, None] / 24.0, "r": np.tile(q1, (6, 1))}
    p = build(tmp_path, "f24.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], arrays)
    c = read_gltf(p)
    assert c.fps == 24 and c.num_frames == 6 and c.keys.all()
    assert read_gltf(p, fps=48).num_frames == 11

    arrays = {"t": np.array([[1.0], [1.1], [1 + 10 / 30]]), "r": [q0, q1, q0]}
    p = build(tmp_path, "sparse.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], arrays)
    c = read_gltf(p)
    assert c.fps == 30 and c.num_frames == 11 and c.meta["time_offset"] == pytest.approx(1.0)
    assert np.nonzero(c.keys)[0].tolist() == [0, 3, 10]
    assert rot_error(c.rotations[6, 1], quat.slerp(w[1], w[0], 3 / 7)) < 1e-5


def test_multi_root_skin_and_skin_choice(tmp_path):
    nodes = [{"name": "Armature", "children": [1, 2]}, {"name": "A", "children": [3]}, {"name": "B"},
             {"name": "A2"}, {"name": "Other"}]
    arrays = {"t": [[0.0], [0.5]], "r": [[0, 0, 0, 1], [1, 0, 0, 0]], "p": [[0, 0, 0], [0, 1, 0]]}
    skins = [{"joints": [4]}, {"joints": [3, 1, 2]}]
    p = build(tmp_path, "mr.gltf", nodes, skins, [(3, "rotation", "t", "r", "LINEAR"), (2, "translation", "t", "p", "LINEAR")], arrays)
    c = read_gltf(p)
    assert c.meta["skin"] == 1  # the skin the animation targets
    assert c.skeleton.names == ["Armature", "A", "A2", "B"] and c.skeleton.parents.tolist() == [-1, 0, 1, 0]
    assert c.meta["extra_root"] == 0 and c.meta["joint_nodes"] == [0, 1, 3, 2]
    assert c.positions[-1, 3] == pytest.approx([0, 100, 0])
    with pytest.raises(InputError, match=r"no animation named 'walk'; animations: \['take'\]"):
        read_gltf(p, animation="walk")
    with pytest.raises(InputError, match="no animation 3"):
        read_gltf(p, animation=3)


# --- bad input ---------------------------------------------------------------------

@pytest.fixture
def small_gltf(tmp_path) -> Path:
    p = tmp_path / "small.gltf"
    write_gltf(synthetic_clip(T=4), p)
    return p


@pytest.mark.parametrize("uri, match", [
    ("http://example.com/x.bin", "remote or not a local file"),
    ("https://example.com/x.bin", "remote or not a local file"),
    ("file:///etc/passwd", "remote or not a local file"),
    ("//example.com/x.bin", "remote or not a local file"),
    ("/etc/passwd", "absolute path"),
    ("%2Fetc%2Fpasswd", "absolute path"),
    ("../outside.bin", "leaves the glTF's folder"),
    ("sub/../../outside.bin", "leaves the glTF's folder"),
    ("data:application/octet-stream;base64,@@@@", "malformed data uri"),
    ("data:application/octet-stream,AAAA", "malformed data uri"),
])
def test_refuses_bad_uris(small_gltf, uri, match):
    g = load_json(small_gltf)
    g["buffers"][0]["uri"] = uri
    save_json(small_gltf, g)
    with pytest.raises(InputError, match=match):
        read_gltf(small_gltf)


def test_refuses_remote_image_and_reads_local_buffer(small_gltf):
    g = load_json(small_gltf)
    (small_gltf.parent / "data.bin").write_bytes(blob_of(g))
    g["buffers"][0]["uri"] = "data.bin"
    save_json(small_gltf, g)
    assert read_gltf(small_gltf).num_frames == 4
    g["images"] = [{"uri": "https://example.com/tex.png"}]
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="image 0 uri 'https://example.com/tex.png' is remote"):
        read_gltf(small_gltf)


def test_accessor_and_view_past_buffer(small_gltf):
    g = load_json(small_gltf)
    anim = g["animations"][0]
    acc = g["accessors"][anim["samplers"][0]["output"]]
    acc["count"] += 1000
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="reads past the end of its bufferView"):
        read_gltf(small_gltf)
    g = load_json(small_gltf)
    acc = g["accessors"][anim["samplers"][0]["output"]]
    acc["count"] -= 1000
    g["bufferViews"][acc["bufferView"]]["byteLength"] += 10 ** 6
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="reads past the end of buffer 0"):
        read_gltf(small_gltf)
    g = load_json(small_gltf)
    g["buffers"][0]["byteLength"] += 4
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="byteLength says"):
        read_gltf(small_gltf)


@pytest.mark.parametrize("what", ["rotation", "time"])
def test_nan_keys(small_gltf, what):
    g = load_json(small_gltf)
    data = bytearray(blob_of(g))
    anim = g["animations"][0]
    s = [s for s, c in zip(anim["samplers"], anim["channels"]) if c["target"]["path"] == "rotation"][0]
    acc = g["accessors"][s["output" if what == "rotation" else "input"]]
    off = g["bufferViews"][acc["bufferView"]]["byteOffset"] + acc.get("byteOffset", 0) + 4
    data[off:off + 4] = np.array([np.nan], np.float32).tobytes()
    set_blob(g, bytes(data))
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="non-finite"):
        read_gltf(small_gltf)


def test_not_what_the_extension_says(tmp_path, small_gltf):
    fake = tmp_path / "fake.glb"
    fake.write_bytes(small_gltf.read_bytes())
    with pytest.raises(InputError, match=r"not a binary glTF \(.glb\) file.*JSON"):
        read_gltf(fake)
    usda = tmp_path / "fake.gltf"
    usda.write_text("#usda 1.0\n")
    with pytest.raises(InputError, match="not glTF JSON.*text USD"):
        read_gltf(usda)
    glb = tmp_path / "clip.glb"
    write_gltf(synthetic_clip(T=3), glb)
    named = tmp_path / "glb.gltf"
    named.write_bytes(glb.read_bytes())
    with pytest.raises(InputError, match="rename it to .glb"):
        read_gltf(named)
    trunc = tmp_path / "trunc.glb"
    trunc.write_bytes(glb.read_bytes()[:-100])
    with pytest.raises(InputError, match="truncated"):
        read_gltf(trunc)


def test_no_skin_or_no_animation(small_gltf):
    """A file with no skin (animation only, as a VRM Animation) is the tree of nodes its
    animation moves: the same clip as with the skin; with no skin and nothing animated there is
    no skeleton."""
    with_skin = read_gltf(small_gltf)
    g = load_json(small_gltf)
    g.pop("skins")
    g["nodes"][-1].pop("skin")
    save_json(small_gltf, g)
    skinless = read_gltf(small_gltf)
    assert skinless.skeleton.names == with_skin.skeleton.names
    assert np.abs(fk(skinless.rotations, skinless.positions, skinless.skeleton.parents)[1]
                  - fk(with_skin.rotations, with_skin.positions, with_skin.skeleton.parents)[1]).max() < 1e-9
    g["animations"][0]["channels"] = []
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="has no skin and no animated nodes"):
        read_gltf(small_gltf)
    g = load_json(small_gltf)
    g.pop("animations")
    save_json(small_gltf, g)
    with pytest.raises(InputError, match="has no animations"):
        read_gltf(small_gltf)


def test_output_is_never_the_input(small_gltf):
    clip = read_gltf(small_gltf)
    before = small_gltf.read_bytes()
    with pytest.raises(InputError, match="output path is the input"):
        write_gltf(clip, small_gltf, template=small_gltf)
    with pytest.raises(InputError, match="output path is the input"):
        write_gltf(clip, small_gltf)
    assert small_gltf.read_bytes() == before


def test_failed_write_leaves_previous_file(tmp_path, monkeypatch):
    clip = synthetic_clip(T=5)
    out = tmp_path / "keep.glb"
    write_gltf(clip, out)
    before = out.read_bytes()
    bad = clip.copy()
    bad.rotations[2, 1] = np.nan
    with pytest.raises(InputError, match="non-finite rotation at frame 2"):
        write_gltf(bad, out)
    import usdinbetween.interchange.gltf as gltf_mod
    real = gltf_mod.atomic_open

    class Boom(Exception):
        pass

    def failing(path, mode="w", **kw):
        import contextlib

        @contextlib.contextmanager
        def cm():
            with real(path, mode, **kw) as f:
                f.write(b"partial")
                raise Boom("disk full")
                yield f
        return cm()
    monkeypatch.setattr(gltf_mod, "atomic_open", failing)
    with pytest.raises(Boom):
        write_gltf(clip, out)
    assert out.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.glb"]


# --- a published asset -------------------------------------------------------------

# Khronos SimpleSkin (CC0, hand-written by javagl; KhronosGroup/glTF-Sample-Assets
# Models/SimpleSkin, embedded-buffer variant): 2 joints, one LINEAR rotation channel
# on node 2, 12 keys every 0.5 s swinging +-90 degrees about Z.
_SIMPLE_SKIN_BUFFERS = [
    ("AAABAAMAAAADAAIAAgADAAUAAgAFAAQABAAFAAcABAAHAAYABgAHAAkABgAJAAgAAAAAvwAAAAAAAAAAAAAAPwAAAAAAAAAAAAAAvwAAAD8A"
     "AAAAAAAAPwAAAD8AAAAAAAAAvwAAgD8AAAAAAAAAPwAAgD8AAAAAAAAAvwAAwD8AAAAAAAAAPwAAwD8AAAAAAAAAvwAAAEAAAAAAAAAAPwAA"
     "AEAAAAAA", 168),
    ("AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAEAAAAAAAAAAAAAAAAAAAABAAAAAAAAAAAAAAAAAAAAAQAAAAAAAAAAAAAAAAAA"
     "AAEAAAAAAAAAAAAAAAAAAAABAAAAAAAAAAAAAAAAAAAAAQAAAAAAAAAAAAAAAAAAAAEAAAAAAAAAAAAAAAAAAAABAAAAAAAAAAAAAAAAAAAA"
     "gD8AAAAAAAAAAAAAAAAAAIA/AAAAAAAAAAAAAAAAAABAPwAAgD4AAAAAAAAAAAAAQD8AAIA+AAAAAAAAAAAAAAA/AAAAPwAAAAAAAAAAAAAA"
     "PwAAAD8AAAAAAAAAAAAAgD4AAEA/AAAAAAAAAAAAAIA+AABAPwAAAAAAAAAAAAAAAAAAgD8AAAAAAAAAAAAAAAAAAIA/AAAAAAAAAAA=", 320),
    ("AACAPwAAAAAAAAAAAAAAAAAAAAAAAIA/AAAAAAAAAAAAAAAAAAAAAAAAgD8AAAAAAAAAAAAAAAAAAAAAAACAPwAAgD8AAAAAAAAAAAAAAAAA"
     "AAAAAACAPwAAAAAAAAAAAAAAAAAAAAAAAIA/AAAAAAAAAAAAAIC/AAAAAAAAgD8=", 128),
    ("AAAAAAAAAD8AAIA/AADAPwAAAEAAACBAAABAQAAAYEAAAIBAAACQQAAAoEAAALBAAAAAAAAAAAAAAAAAAACAPwAAAAAAAAAAkxjEPkSLbD8A"
     "AAAAAAAAAPT9ND/0/TQ/AAAAAAAAAAD0/TQ/9P00PwAAAAAAAAAAkxjEPkSLbD8AAAAAAAAAAAAAAAAAAIA/AAAAAAAAAAAAAAAAAACAPwAA"
     "AAAAAAAAkxjEvkSLbD8AAAAAAAAAAPT9NL/0/TQ/AAAAAAAAAAD0/TS/9P00PwAAAAAAAAAAkxjEvkSLbD8AAAAAAAAAAAAAAAAAAIA/", 240),
]


def simple_skin(path: Path) -> Path:
    g = {
        "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"skin": 0, "mesh": 0}, {"children": [2]},
                  {"translation": [0.0, 1.0, 0.0], "rotation": [0.0, 0.0, 0.0, 1.0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 1, "JOINTS_0": 2, "WEIGHTS_0": 3}, "indices": 0}]}],
        "skins": [{"inverseBindMatrices": 4, "joints": [1, 2]}],
        "animations": [{"channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
                        "samplers": [{"input": 5, "interpolation": "LINEAR", "output": 6}]}],
        "buffers": [{"uri": "data:application/gltf-buffer;base64," + b, "byteLength": n} for b, n in _SIMPLE_SKIN_BUFFERS],
        "bufferViews": [{"buffer": 0, "byteLength": 48, "target": 34963},
                        {"buffer": 0, "byteOffset": 48, "byteLength": 120, "target": 34962},
                        {"buffer": 1, "byteLength": 320, "byteStride": 16},
                        {"buffer": 2, "byteLength": 128}, {"buffer": 3, "byteLength": 240}],
        "accessors": [{"bufferView": 0, "componentType": 5123, "count": 24, "type": "SCALAR"},
                      {"bufferView": 1, "componentType": 5126, "count": 10, "type": "VEC3",
                       "max": [0.5, 2.0, 0.0], "min": [-0.5, 0.0, 0.0]},
                      {"bufferView": 2, "componentType": 5123, "count": 10, "type": "VEC4"},
                      {"bufferView": 2, "byteOffset": 160, "componentType": 5126, "count": 10, "type": "VEC4"},
                      {"bufferView": 3, "componentType": 5126, "count": 2, "type": "MAT4"},
                      {"bufferView": 4, "componentType": 5126, "count": 12, "type": "SCALAR", "max": [5.5], "min": [0.0]},
                      {"bufferView": 4, "byteOffset": 48, "componentType": 5126, "count": 12, "type": "VEC4",
                       "max": [0.0, 0.0, 0.707, 1.0], "min": [0.0, 0.0, -0.707, 0.707]}],
        "asset": {"version": "2.0"},
    }
    save_json(path, g)
    return path


def test_khronos_simple_skin(tmp_path):
    src = simple_skin(tmp_path / "SimpleSkin.gltf")
    c = read_gltf(src)
    assert c.skeleton.names == ["node_1", "node_2"] and c.skeleton.parents.tolist() == [-1, 0]
    assert c.fps == 30 and c.num_frames == 166  # keys every 0.5 s up to 5.5 s
    assert np.nonzero(c.keys)[0].tolist() == list(range(0, 166, 15))
    assert c.skeleton.offsets[1] == pytest.approx([0.0, 100.0, 0.0])
    # Published key values: +90 degrees about Z at t = 1.0 s and 1.5 s, -90 at 4.0 s and 4.5 s.
    z90 = quat.from_angle_axis(np.pi / 2, [0.0, 0.0, 1.0])
    assert rot_error(c.rotations[30, 1], z90) < 1e-3 and rot_error(c.rotations[45, 1], z90) < 1e-3
    assert rot_error(c.rotations[120, 1], quat.inv(z90)) < 1e-3 and rot_error(c.rotations[135, 1], quat.inv(z90)) < 1e-3
    assert rot_error(c.rotations[:, 0], quat.identity((166,))) < 1e-9
    # Written back onto the asset: its mesh and skin are kept and it still validates.
    for ext in (".gltf", ".glb"):
        out = tmp_path / f"SimpleSkin.inbetween{ext}"
        write_gltf(c, out, template=src)
        back = read_gltf(out, animation="inbetween")
        assert_same_clip(c, back)
        g = load_json(out) if ext == ".gltf" else _glb_json(out)
        assert len(g["animations"]) == 2 and len(g["buffers"]) == 1 and g["skins"][0]["joints"] == [1, 2]
    for p in (src, tmp_path / "SimpleSkin.inbetween.gltf", tmp_path / "SimpleSkin.inbetween.glb"):
        assert_valid(p)  # last: skips when the validator is not installed


@pytest.mark.parametrize("frames, fps, want", [
    ([1, 11, 21, 31, 41], 25.0, 25.0),            # Blender: first key at frame 1 -> 0.04 s (30 would fit the spacings)
    ([1, 21, 41, 61], 60.0, 60.0),                # 1/60 s: not on the 30 fps grid
    ([1, 16, 31, 46], 50.0, 50.0),
    ([0, 10, 20, 30, 40, 50, 60], 30 * 1.001, 30.03),   # Blender writes a 29.97 scene on a 30.03 fps grid
    ([1, 11, 21, 31], 24 * 1.001, 24.024),
    ([0, 5, 13, 20, 31], 24.0, 24.0),             # uneven spacing, first key at 0
])
def test_fps_from_exporter_key_times(tmp_path, frames, fps, want):
    """Key times as a DCC writes them (frame / fps, from the scene's first frame): the rate is
    the one that puts every key on a whole frame, so the output's frames land on the source's
    (before: 25 / 60 fps read as 30, and a 29.97 scene keyed every 10 frames as 3 fps)."""
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    q = [[0, 0, np.sin(0.1 * k), np.cos(0.1 * k)] for k in range(len(frames))]
    t = np.array(frames, np.float64)[:, None] / fps
    p = build(tmp_path, "k.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], {"t": t, "r": q})
    c = read_gltf(p)
    assert c.fps == pytest.approx(want, rel=1e-4)
    assert np.nonzero(c.keys)[0].tolist() == [f - frames[0] for f in frames]
    assert c.num_frames == frames[-1] - frames[0] + 1


def test_sparse_keys_on_no_grid_warn_and_sample_at_30(tmp_path):
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    t = np.array([[0.0], [0.3071], [0.7193], [1.1]])
    q = [[0, 0, 0, 1]] * 4
    p = build(tmp_path, "odd.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], {"t": t, "r": q})
    with pytest.warns(UserWarning, match="not on a regular grid"):
        c = read_gltf(p)
    assert c.fps == 30


def test_cubic_rotation_keys_in_opposite_hemispheres(tmp_path):
    """Blender writes CUBICSPLINE rotations whose consecutive keys can be q and -q' (the same
    rotations): each key and its tangents are read in the previous key's hemisphere. Zero
    tangents, identity -> 60 deg about Z, written negated: the midpoint is 30 deg about Z
    (normalised lerp at u = 1/2 is the slerp midpoint); on the raw components it was ~150."""
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    a = np.radians(60) / 2
    q1 = [0, 0, -np.sin(a), -np.cos(a)]                     # -(60 deg about Z), xyzw
    z = [0, 0, 0, 0]
    arrays = {"t": [[0.0], [2 / 30]], "r": [z, [0, 0, 0, 1], z, z, q1, z]}
    p = build(tmp_path, "c.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "CUBICSPLINE")], arrays)
    c = read_gltf(p)
    assert c.num_frames == 3
    half = np.radians(30) / 2
    assert rot_error(c.rotations[1, 1], np.array([np.cos(half), 0, 0, np.sin(half)])) < 1e-5


def test_a_clip_cut_at_an_odd_time_keeps_its_common_rate(tmp_path):
    """Keys every frame at 30 fps from 1.001 s (a clip cut out of a longer one): 30 fps from its
    first key, not a rate within 0.5 % of 30 that the absolute times would also fit."""
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    t = (1.001 + np.arange(12) / 30.0)[:, None]
    q = [[0, 0, np.sin(0.05 * k), np.cos(0.05 * k)] for k in range(12)]
    p = build(tmp_path, "cut.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], {"t": t, "r": q})
    assert read_gltf(p).fps == 30


def test_nodes_between_skin_joints_are_part_of_the_skeleton(tmp_path):
    """A skin listing only weighted bones (Unity, Maya): the node between two joints keeps its
    transform and animation. root (joint) > mid (not a joint: up 1 m, turned 90 deg about Z)
    > child (joint, 1 m along its +Y): the child is at (-1, 1, 0) m, by hand (it was read at
    (0, 1, 0) m: the mid node's transform was dropped, 80 cm off on a real rig)."""
    a = np.radians(90) / 2
    nodes = [{"name": "root", "children": [1]},
             {"name": "mid", "translation": [0, 1, 0], "rotation": [0, 0, np.sin(a), np.cos(a)], "children": [2]},
             {"name": "child", "translation": [0, 1, 0]}]
    arrays = {"t": [[0.0], [1 / 30]], "r": [[0, 0, 0, 1], [0, 0, 0, 1]]}
    p = build(tmp_path, "mid.gltf", nodes, [{"joints": [0, 2]}], [(0, "rotation", "t", "r", "LINEAR")], arrays)
    c = read_gltf(p)
    assert c.skeleton.names == ["root", "mid", "child"]
    _, pos = fk(c.rotations, c.positions, c.skeleton.parents)
    assert np.allclose(pos[0, 2], [-100, 100, 0], atol=1e-4)


def test_variations_keep_a_users_animation_of_the_same_name(tmp_path):
    """`--variations`: the others are <name>_1, ... only where no animation of the file has that
    name (a user's walk_1 was deleted)."""
    clip = synthetic_clip(T=8)
    src = tmp_path / "rig.glb"
    write_gltf(clip, src, animation_name="walk")
    write_gltf(clip, tmp_path / "two.glb", template=src, animation_name="walk_1")
    base = read_gltf(tmp_path / "two.glb", animation="walk")
    write_gltf(base, tmp_path / "out.glb", template=tmp_path / "two.glb", replace=True, variations=[base, base])
    assert [a["name"] for a in _glb_json(tmp_path / "out.glb")["animations"]] == ["walk", "walk_1", "walk_2"]


def test_an_unnamed_animation_keeps_no_name_and_required_compression_is_named(tmp_path):
    nodes = [{"name": "root", "children": [1]}, {"name": "child", "translation": [0, 1, 0]}]
    arrays = {"t": [[0.0], [1 / 30], [2 / 30]], "r": [[0, 0, 0, 1]] * 3}
    p = build(tmp_path, "n.gltf", nodes, [{"joints": [0, 1]}], [(1, "rotation", "t", "r", "LINEAR")], arrays)
    g = load_json(p)
    g["animations"][0]["name"] = ""
    save_json(p, g)
    c = read_gltf(p)
    c.keys[1] = False
    write_gltf(c, tmp_path / "o.gltf", template=p, replace=True)
    assert [a.get("name") for a in load_json(tmp_path / "o.gltf")["animations"]] == [""]
    g["extensionsRequired"] = g["extensionsUsed"] = ["EXT_meshopt_compression"]
    save_json(p, g)
    with pytest.raises(InputError, match="requires EXT_meshopt_compression, which compresses buffer data"):
        read_gltf(p)


def test_root_motion_on_a_node_above_the_skeleton_is_reported(tmp_path):
    nodes = [{"name": "Character", "children": [1]}, {"name": "root", "children": [2]}, {"name": "child", "translation": [0, 1, 0]}]
    arrays = {"t": [[0.0], [1 / 30]], "tr": [[0, 0, 0], [0.5, 0, 0]], "r": [[0, 0, 0, 1]] * 2}
    p = build(tmp_path, "rm.gltf", nodes, [{"joints": [1, 2]}],
              [(0, "translation", "t", "tr", "LINEAR"), (1, "rotation", "t", "r", "LINEAR")], arrays)
    with pytest.warns(UserWarning, match="node 'Character' above the skeleton is animated"):
        read_gltf(p)


def test_authored_key_times_off_the_exact_grid_come_back_bit_for_bit(tmp_path):
    """Blender writes frame x 1.0000001 / fps: the keys' times came back 1-2 float32 units
    off (rebuilt from the rate), and channels left as authored then ended after the filled
    ones (found by QA)."""
    import pygltflib
    from usdinbetween.runtime.cli import main
    src = tmp_path / "off.glb"
    g = pygltflib.GLTF2().load(str(Path("samples/stage.glb")))
    blob = bytearray(g.binary_blob())
    inputs = {s.input for a in g.animations for s in a.samplers}
    for i in inputs:
        acc = g.accessors[i]
        view = g.bufferViews[acc.bufferView]
        off = (view.byteOffset or 0) + (acc.byteOffset or 0)
        t = np.frombuffer(bytes(blob[off:off + 4 * acc.count]), dtype=np.float32) * np.float32(1.0000001)
        blob[off:off + 4 * acc.count] = t.astype(np.float32).tobytes()
        acc.max, acc.min = [float(t.max())], [float(t.min())]
    g.set_binary_blob(bytes(blob))
    g.save(str(src))
    out = tmp_path / "off.out.glb"
    assert main([str(src), "-o", str(out)]) == 0

    def times(path):
        d = pygltflib.GLTF2().load(str(path))
        b = d.binary_blob()
        acc = d.accessors[d.animations[0].samplers[0].input]
        view = d.bufferViews[acc.bufferView]
        off = (view.byteOffset or 0) + (acc.byteOffset or 0)
        return np.frombuffer(b[off:off + 4 * acc.count], dtype=np.float32)
    before, after = times(src), times(out)
    assert np.isin(before, after).all(), np.setdiff1d(before, after)[:5]      # every authored time, bit for bit


def test_an_animation_driving_a_second_skin_is_said(tmp_path):
    """One animation on two characters: only one is filled; the other's channels stayed as
    authored without a word (found by QA)."""
    import warnings
    nodes = [{"name": "a_root", "children": [1]}, {"name": "a_child", "translation": [0, 1, 0], "children": [2]},
             {"name": "a_tip", "translation": [0, 1, 0]},
             {"name": "b_root", "children": [4]}, {"name": "b_child", "translation": [0, 1, 0]}]
    q0, q1 = [0, 0, 0, 1], [0, 0, np.sin(0.5), np.cos(0.5)]
    arrays = {"t": np.arange(4)[:, None] / 30.0, "r": [q0, q1, q0, q1]}
    chans = [(1, "rotation", "t", "r", "LINEAR"), (2, "rotation", "t", "r", "LINEAR"),
             (3, "rotation", "t", "r", "LINEAR"), (4, "rotation", "t", "r", "LINEAR")]
    p = build(tmp_path, "two.gltf", nodes, [{"name": "A", "joints": [0, 1, 2]}, {"name": "B", "joints": [3, 4]}],
              chans, arrays)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        read_gltf(p)
    assert any("also drives skin 1 (B), which is not filled" in str(w.message) for w in caught)


def _mesh_arrays(path: Path) -> dict:
    """Every mesh attribute, index and inverse-bind accessor of a glTF as numpy arrays, read
    with pygltflib (an independent reader)."""
    pygltflib = pytest.importorskip("pygltflib")
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob() if str(path).endswith(".glb") else None
    if blob is None:
        blob = base64.b64decode(g.buffers[0].uri.split(",", 1)[1])
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}

    def arr(i):
        a = g.accessors[i]
        bv = g.bufferViews[a.bufferView]
        n = width[a.type]
        start = (bv.byteOffset or 0) + (a.byteOffset or 0)
        return np.frombuffer(blob, dtype=dtype[a.componentType], count=a.count * n, offset=start).reshape(a.count, n)
    out = {}
    for m, mesh in enumerate(g.meshes):
        for p, prim in enumerate(mesh.primitives):
            for k, v in vars(prim.attributes).items():
                if isinstance(v, int):
                    out[f"mesh{m}/{p}/{k}"] = arr(v)
            if prim.indices is not None:
                out[f"mesh{m}/{p}/indices"] = arr(prim.indices)
    for s, skin in enumerate(g.skins):
        out[f"skin{s}"] = arr(skin.inverseBindMatrices)
    return out


def test_a_fill_in_place_leaves_no_unused_objects_and_keeps_the_mesh(tmp_path):
    """The fill replaces the animation it read: the old keys' accessors, views and bytes go
    (the validator reported each as UNUSED_OBJECT and every rewrite kept them), the mesh and
    skin data are the same numbers, a user's own unused accessor stays, and a file with an
    extension not known to be safe is left with them."""
    src = tmp_path / "stage.glb"
    shutil.copy(TESTS.parent / "samples" / "stage.glb", src)
    assert validator_report(src)["issues"]["numInfos"] == 0
    c = read_gltf(src)
    out = tmp_path / "out.glb"
    write_gltf(c, out, template=src, replace=True)
    rep = validator_report(out)
    assert rep["issues"]["numErrors"] == 0 and rep["issues"]["numInfos"] == 0, rep["issues"]["messages"][:3]
    before, after = _mesh_arrays(src), _mesh_arrays(out)
    assert before.keys() == after.keys() and before
    for k in before:
        assert np.array_equal(before[k], after[k]), k
    assert_same_clip(read_gltf(out), c)
    # rewriting the output again: the same binary data and objects (the previous keys do not pile up;
    # the JSON may differ by a few digits of the frame fingerprints)
    c2 = read_gltf(out)
    out2 = tmp_path / "out2.glb"
    write_gltf(c2, out2, template=out, replace=True)
    (j1, b1), (j2, b2) = _glb_parts(out), _glb_parts(out2)
    assert len(b2) == len(b1) and len(j2["accessors"]) == len(j1["accessors"])
    assert len(j2["bufferViews"]) == len(j1["bufferViews"])
    assert abs(out2.stat().st_size - out.stat().st_size) < 64
    # a user's own unused accessor is theirs: kept (one INFO, as in their file)
    g = _glb_json(src)
    g["accessors"].append(dict(g["accessors"][0]))
    mine = tmp_path / "mine.gltf"
    raw = src.read_bytes()
    json_len = struct.unpack("<I", raw[12:16])[0]
    bin_chunk = raw[20 + json_len + 8:]
    g["buffers"] = [{"byteLength": len(bin_chunk), "uri": "data:application/octet-stream;base64," + base64.b64encode(bin_chunk).decode()}]
    save_json(mine, g)
    write_gltf(read_gltf(mine), tmp_path / "mine-out.gltf", template=mine, replace=True)
    infos = [m for m in validator_report(tmp_path / "mine-out.gltf")["issues"]["messages"] if m["code"] == "UNUSED_OBJECT"]
    assert len(infos) == 1 and infos[0]["pointer"].startswith("/accessors/"), infos
    pruned = len(load_json(tmp_path / "mine-out.gltf")["accessors"])
    # an extension that may point at buffer data in ways not known: nothing is dropped
    g["extensionsUsed"] = ["EXT_some_vendor_extension"]
    save_json(mine, g)
    write_gltf(read_gltf(mine), tmp_path / "ext-out.gltf", template=mine, replace=True)
    kept = load_json(tmp_path / "ext-out.gltf")["accessors"]
    assert len(kept) > pruned and kept[:len(g["accessors"])] == g["accessors"]
    # a VRM avatar's extensions point at nodes, meshes and materials only: pruned as usual
    g["extensionsUsed"] = ["VRMC_vrm", "VRMC_springBone", "KHR_materials_unlit"]
    save_json(mine, g)
    write_gltf(read_gltf(mine), tmp_path / "vrm-out.gltf", template=mine, replace=True)
    assert len(load_json(tmp_path / "vrm-out.gltf")["accessors"]) == pruned


def test_extras_of_this_tool_give_way_to_key_times_retimed_by_another(tmp_path):
    """A fill written at 30 fps, then re-timed to 24 fps by another tool that kept the
    animation's extras: the key times say how it plays (it was read at 30 fps, the keys
    rounded onto 30 fps frames, two one-frame gaps made up; found by QA), with a warning."""
    clip = synthetic_clip(T=25)
    p = tmp_path / "c.gltf"
    write_gltf(clip, p)
    g = load_json(p)
    assert g["animations"][0]["extras"]["usdinbetween"]["fps"] == 30.0
    data = bytearray(blob_of(g))
    acc = g["accessors"][g["animations"][0]["samplers"][0]["input"]]
    bv = g["bufferViews"][acc["bufferView"]]
    start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
    t = np.frombuffer(bytes(data[start:start + 4 * acc["count"]]), np.float32) * np.float32(30 / 24)
    data[start:start + 4 * acc["count"]] = t.astype(np.float32).tobytes()
    acc["min"], acc["max"] = [float(t.min())], [float(t.max())]
    g["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(bytes(data)).decode()
    q = tmp_path / "retimed.gltf"
    save_json(q, g)
    with pytest.warns(UserWarning, match="extras say 30 fps but its key times are not on that grid"):
        c = read_gltf(q)
    assert c.fps == 24.0 and c.num_frames == 25
    # every frame has a key time, and with the extras set aside nothing says which were authored
    assert c.keys.all()
    # untouched, the extras are the writer's own and agree with the times: no warning
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_gltf(p).fps == 30.0


def test_an_absurd_extras_fps_gives_way_to_the_key_times(tmp_path):
    """Extras saying 1e6 fps (hand-edited, or another tool's number) refused the whole file
    (one line, exit 2, even with a frame rate given); the note is this tool's own, the key
    times say how the clip plays: it is read from them, with a warning (found by QA)."""
    p = tmp_path / "c.gltf"
    write_gltf(synthetic_clip(T=25), p)
    g = load_json(p)
    g["animations"][0]["extras"]["usdinbetween"]["fps"] = 1.0e6
    q = tmp_path / "absurd.gltf"
    save_json(q, g)
    for kw, fps in (({}, 30.0), ({"fps": 60.0}, 60.0)):
        with pytest.warns(UserWarning, match="extras say 1e\\+06 fps, outside 0.1 to 1000 fps: the extras are ignored"):
            c = read_gltf(q, **kw)
        assert c.fps == fps and c.num_frames == 1 + 24 * round(fps / 30)


def test_a_rig_exported_posed_is_calibrated_on_its_inverse_bind_matrices(tmp_path):
    """An exporter that writes the scene's current pose as the joint nodes' transforms (the
    character posed mid-walk when it was exported) gives a "rest pose" that is a frame of
    motion; the skin's inverse bind matrices keep the pose it was bound in. The rig map
    calibrates on that: the posed file fills as the file exported at rest does, and closer to
    the capture than a calibration on the posed nodes (the same file without its matrices)."""
    from usdinbetween.interchange.formats import read_clip
    from usdinbetween.interchange.kinematics import clip_fk
    from usdinbetween.runtime.cli import main
    walk = tmp_path / "walk.glb"
    assert main(["convert", "samples/walk_lafan1.bvh", str(walk), "--template", "samples/stage.glb"]) == 0
    gt = read_clip(str(walk), animation="walk_lafan1")
    assert _glb_parts(walk)[0]["skins"][0].get("inverseBindMatrices") is not None
    pose = gt.rotations[30]

    def posed(name, keep_matrices):
        doc, blob = _glb_parts(walk)
        for j, node in enumerate(gt.meta["joint_nodes"][1:], start=1):   # the root keeps its place
            w, x, y, z = pose[j]
            doc["nodes"][node]["rotation"] = [float(x), float(y), float(z), float(w)]
        if not keep_matrices:
            for skin in doc["skins"]:
                skin.pop("inverseBindMatrices", None)
        p = tmp_path / name
        _write_glb(p, doc, blob)
        return p

    keys = np.zeros(gt.num_frames, bool)
    keys[[*range(10), 40, 70, 100]] = True
    err = {}
    for name, src in (("rest", walk), ("posed", posed("posed.glb", True)), ("posed_no_ibm", posed("posed_no_ibm.glb", False))):
        out = tmp_path / f"{name}.out.glb"
        assert main([str(src), "--animation", "walk_lafan1", "--keys", "0-9,40,70,100", "-o", str(out)]) == 0
        got = read_clip(str(out), animation="walk_lafan1")
        d = np.linalg.norm(clip_fk(got)[1] - clip_fk(gt)[1], axis=-1)[:101]
        err[name] = float(d[~keys[:101]].mean())
    assert abs(err["posed"] - err["rest"]) < 0.01, err
    assert err["posed"] < err["posed_no_ibm"] - 0.5, err


def _glb_parts(path):
    raw = Path(path).read_bytes()
    n = struct.unpack_from("<I", raw, 12)[0]
    doc = json.loads(raw[20:20 + n])
    m = struct.unpack_from("<I", raw, 20 + n)[0]
    return doc, raw[28 + n:28 + n + m]


def _write_glb(path, doc, blob):
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
    Path(path).write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)


def test_a_vrm_animation_fills_as_a_skinless_glb(tmp_path):
    """A VRM Animation (.vrma) is a GLB with nodes and animations and no skin or mesh: the
    sample's walk made so (its keys kept) fills like the sample, and the output is a .vrma
    beside it that the Khronos validator passes, still without a skin."""
    from usdinbetween.interchange.kinematics import clip_fk
    from usdinbetween.runtime.cli import main
    src = tmp_path / "walk.glb"
    shutil.copy(TESTS.parent / "samples" / "stage.glb", src)
    doc, blob = _glb_parts(src)
    doc.pop("skins")
    for n in doc["nodes"]:
        n.pop("skin", None)
        n.pop("mesh", None)
    doc.pop("meshes", None)
    doc["extensionsUsed"] = ["VRMC_vrm_animation"]
    doc["extensions"] = {"VRMC_vrm_animation": {"specVersion": "1.0", "humanoid": {"humanBones": {
        "hips": {"node": next(i for i, n in enumerate(doc["nodes"]) if n.get("name") == "pelvis")}}}}}
    vrma = tmp_path / "walk.vrma"
    _write_glb(vrma, doc, blob)
    assert main([str(src), "-o", str(tmp_path / "ref.glb")]) == 0
    assert main([str(vrma)]) == 0
    out = tmp_path / "walk.inbetween.vrma"
    ref, got = read_gltf(tmp_path / "ref.glb"), read_gltf(out)
    assert got.skeleton.names == ref.skeleton.names
    assert np.abs(clip_fk(got)[1] - clip_fk(ref)[1]).max() < 0.05
    written, _ = _glb_parts(out)
    assert "skins" not in written and written["extensions"]["VRMC_vrm_animation"]["specVersion"] == "1.0"
    r = subprocess.run(["node", str(TESTS / "gltf_validate.mjs"), str(out)], capture_output=True, text=True, timeout=120)
    if r.returncode == 2 and "not installed" in r.stderr:
        pytest.skip("gltf-validator is not installed: npm install --prefix tests")
    rep = json.loads(r.stdout)["issues"]
    assert rep["numErrors"] == 0, rep["messages"][:5]


UE5_AS_VRM = {"hips": "pelvis", "spine": "spine_01", "chest": "spine_03", "upperChest": "spine_05", "neck": "neck_01",
              "head": "head", "leftShoulder": "clavicle_l", "leftUpperArm": "upperarm_l", "leftLowerArm": "lowerarm_l",
              "leftHand": "hand_l", "rightShoulder": "clavicle_r", "rightUpperArm": "upperarm_r",
              "rightLowerArm": "lowerarm_r", "rightHand": "hand_r", "leftUpperLeg": "thigh_l", "leftLowerLeg": "calf_l",
              "leftFoot": "foot_l", "leftToes": "ball_l", "rightUpperLeg": "thigh_r", "rightLowerLeg": "calf_r",
              "rightFoot": "foot_r", "rightToes": "ball_r"}


@pytest.mark.parametrize("version", ["1.0", "0.x"])
def test_vrm_humanoid_bones_are_the_rig_map(tmp_path, capsys, version):
    """A VRM file names its humanoid bones (VRMC_vrm / VRMC_vrm_animation as a dict, VRM 0.x as
    a list): that is the rig map (the sides still checked). The sample's bones declared so fill
    as the sample does (the structure finds the same map); declared with left and right
    swapped, the file is refused, named, in one line."""
    from usdinbetween.interchange.kinematics import clip_fk
    from usdinbetween.runtime.cli import main
    src = TESTS.parent / "samples" / "stage.glb"

    def with_bones(name, bones):
        doc, blob = _glb_parts(src)
        node = {n.get("name"): i for i, n in enumerate(doc["nodes"])}
        if version == "1.0":
            ext = {"VRMC_vrm": {"specVersion": "1.0", "humanoid": {"humanBones": {
                b: {"node": node[n]} for b, n in bones.items()}}}}
        else:
            ext = {"VRM": {"humanoid": {"humanBones": [{"bone": b, "node": node[n]} for b, n in bones.items()]}}}
        doc["extensions"], doc["extensionsUsed"] = ext, list(ext)
        p = tmp_path / name
        _write_glb(p, doc, blob)
        return p

    vrm = with_bones("vrm.glb", UE5_AS_VRM)
    assert read_gltf(vrm).skeleton.humanoid["Spine2"] == read_gltf(vrm).skeleton.names.index("spine_05")
    assert main(["info", str(vrm)]) == 0
    assert "joints from the file's humanoid bones (VRM)" in capsys.readouterr().out
    assert main(["rigmap", str(vrm)]) == 0
    assert "the file's VRM humanoid bones" in capsys.readouterr().out
    assert main([str(vrm), "-o", str(tmp_path / "vrm_out.glb")]) == 0
    assert main([str(src), "-o", str(tmp_path / "ref.glb")]) == 0
    a, b = read_gltf(tmp_path / "vrm_out.glb"), read_gltf(tmp_path / "ref.glb")
    assert np.abs(clip_fk(a)[1] - clip_fk(b)[1]).max() < 0.05
    swap = {b: (n[:-2] + ("_r" if n.endswith("_l") else "_l") if n[-2:] in ("_l", "_r") else n)
            for b, n in UE5_AS_VRM.items()}
    bad = with_bones("swapped.glb", swap)
    capsys.readouterr()
    assert main([str(bad), "-o", str(tmp_path / "bad_out.glb")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "swapped.glb" in err[0] and "left" in err[0].lower(), err
    assert not (tmp_path / "bad_out.glb").exists()


def test_a_pose_edited_between_the_stored_keys_is_kept_when_filled_again(tmp_path, capsys):
    """A filled glTF keeps its key list and frame fingerprints in the animation's extras (a tool
    that keeps extras may let the animator change a pose between the keys; Blender drops them).
    A rotation changed at frame 25, between keys 10 and 40: filled again, frame 25 is a key,
    bit for bit, with a warning naming it; an unedited refill warns of nothing. The fingerprints
    are extras: the Khronos validator still passes the file."""
    from usdinbetween.runtime.cli import main
    a = tmp_path / "a.glb"
    assert main([str(TESTS.parent / "samples" / "stage.glb"), "-o", str(a)]) == 0
    capsys.readouterr()
    assert main([str(a), "-o", str(tmp_path / "again.glb")]) == 0
    assert "edited since" not in capsys.readouterr().err
    doc, blob = _glb_parts(a)
    blob = bytearray(blob)
    anim = doc["animations"][0]
    assert len(anim["extras"]["usdinbetween"]["frame_digests"]) == 221
    ch = next(c for c in anim["channels"] if c["target"]["path"] == "rotation" and c["target"]["node"] == 5)
    acc = doc["accessors"][anim["samplers"][ch["sampler"]]["output"]]
    off = doc["bufferViews"][acc["bufferView"]].get("byteOffset", 0) + acc.get("byteOffset", 0) + 25 * 16
    struct.pack_into("<4f", blob, off, 0.0, 0.0, 0.2588190, 0.9659258)
    edited = tmp_path / "edited.glb"
    _write_glb(edited, doc, bytes(blob))
    out = tmp_path / "out.glb"
    assert main([str(edited), "-o", str(out)]) == 0
    msgs = [ln for ln in capsys.readouterr().err.splitlines() if "edited since" in ln]
    assert len(msgs) == 1 and "edited.glb" in msgs[0] and "(frames 25)" in msgs[0], msgs
    got, src = read_gltf(out), read_gltf(edited)
    assert got.keys[25] and np.abs(got.rotations[25] - src.rotations[25]).max() < 1e-6
    r = subprocess.run(["node", str(TESTS / "gltf_validate.mjs"), str(a)], capture_output=True, text=True, timeout=120)
    if r.returncode == 2 and "not installed" in r.stderr:
        pytest.skip("gltf-validator is not installed: npm install --prefix tests")
    assert json.loads(r.stdout)["issues"]["numErrors"] == 0
