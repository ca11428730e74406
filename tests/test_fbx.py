"""Binary FBX in: the reader against the capture a file was exported from and against Blender's
own FBX importer (pre / post rotations, rotation orders, pivots, a Z-up axis system, inches);
the command line on an FBX clip (a .glb beside it that the Khronos validator passes, the keys
kept); bad FBX: one line, exit 2, nothing written."""
from __future__ import annotations

import json
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import fbxbinary
from usdinbetween.interchange.fbx import _name, read_fbx
from usdinbetween.interchange.formats import read_clip
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.runtime.cli import main

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from fuzz import fbxwrite  # noqa: E402

FBX = REPO / "tests" / "fixtures" / "blender" / "walk_ue5_blender.fbx"     # scripts/make_blender_fixtures.py


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """The walk the fixture was exported from: samples/walk_lafan1.bvh on the sample's UE5 rig."""
    out = tmp_path_factory.mktemp("capture") / "walk_ue5.glb"
    assert main(["convert", str(REPO / "samples" / "walk_lafan1.bvh"), str(out), "--template",
                 str(REPO / "samples" / "stage.glb")]) == 0
    return read_clip(str(out), animation="walk_lafan1")


def _world(clip, names):
    return clip_fk(clip)[1][:, [clip.skeleton.names.index(n) for n in names]]


def test_a_blender_fbx_is_the_capture_it_was_exported_from(capture):
    """Blender 5.0's FBX export of 61 frames of the walk: every joint where the capture has it
    (Blender simplifies curves that are nearly linear: within 1 cm, 0.05 cm on average), Y up
    in centimetres (hips 93 cm up), the left foot on the character's left, 30 fps, one take."""
    clip = read_fbx(FBX)
    assert clip.fps == 30 and clip.num_frames == 61 and clip.keys.all()
    got, want = _world(clip, capture.skeleton.names), clip_fk(capture)[1][:61]
    d = np.linalg.norm(got - want, axis=-1)
    assert d.max() < 1.0 and d.mean() < 0.05, (d.max(), d.mean())
    names = clip.skeleton.names
    p = clip_fk(clip)[1]
    assert 90 < p[0, names.index("pelvis"), 1] < 96
    # the character's left (up x the way it walks, Y up): the left foot is there, on average
    walk = p[-1, names.index("pelvis")] - p[0, names.index("pelvis")]
    left = np.cross([0.0, 1.0, 0.0], walk / np.linalg.norm(walk))
    assert np.mean((p[:, names.index("foot_l")] - p[:, names.index("foot_r")]) @ left) > 10


def _edited(tmp_path, name, rotation_active):
    """The fixture with pre / post rotations and other rotation orders on four joints, a rotation
    pivot and offset on one, and its GlobalSettings saying Z up (front -Y) in inches."""
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    models = {_name(m.props[1]): m for m in root.find("Objects").find_all("Model")}
    edits = {"thigh_l": ((10, -20, 30), (5, 0, -15), 4), "upperarm_r": ((0, 45, 0), (0, 0, 20), 5),
             "spine_01": ((15, 0, 0), (0, 0, 0), 2), "calf_r": ((0, 0, 0), (12, 7, 0), 1), "hand_l": ((0, 0, 0), (0, 0, 0), 3)}
    for n, (pre, post, order) in edits.items():
        m = models[n]
        fbxwrite.set_p70(m, fbxwrite.p70("PreRotation", "Vector3D", pre, "DDD"))
        fbxwrite.set_p70(m, fbxwrite.p70("PostRotation", "Vector3D", post, "DDD"))
        fbxwrite.set_p70(m, fbxwrite.p70("RotationOrder", "enum", [order], "I"))
        if rotation_active:
            fbxwrite.set_p70(m, fbxwrite.p70("RotationActive", "bool", [1], "I"))
    fbxwrite.set_p70(models["neck_01"], fbxwrite.p70("RotationOffset", "Vector3D", (0.01, 0.02, 0.0), "DDD"))
    fbxwrite.set_p70(models["neck_01"], fbxwrite.p70("RotationPivot", "Vector3D", (0.0, 0.03, 0.01), "DDD"))
    gs = root.find("GlobalSettings")
    for k, v in (("UpAxis", 2), ("UpAxisSign", 1), ("FrontAxis", 1), ("FrontAxisSign", -1), ("CoordAxis", 0),
                 ("CoordAxisSign", 1)):
        fbxwrite.set_p70(gs, fbxwrite.p70(k, "int", [v], "I"))
    fbxwrite.set_p70(gs, fbxwrite.p70("UnitScaleFactor", "double", [2.54], "D"))
    p = tmp_path / name
    p.write_bytes(fbxwrite.write(root))
    return p


def test_the_reader_agrees_with_blenders_fbx_importer(tmp_path, capture):
    """Blender's FBX importer is the reference: the fixture; the fixture edited (pre / post
    rotations, ZXY / ZYX / YZX / XZY / YXZ orders, a rotation pivot and offset, Z up, inches) with
    RotationActive set and not (where it is not, the SDK and Blender leave the pre / post rotations
    and the order out); and the capture exported by Blender with other export options (Z up, X
    forward, bones along X, leaf bones, all scale applied): every joint within 0.01 cm of where
    Blender puts it, on every frame (and the exports, undone, where the capture has it)."""
    from test_blender import BLENDER_PY, _WHY
    if _WHY is not None:
        pytest.skip(_WHY)
    glb = tmp_path / "capture.glb"
    assert main(["convert", str(REPO / "samples" / "walk_lafan1.bvh"), str(glb), "--template",
                 str(REPO / "samples" / "stage.glb")]) == 0
    r = subprocess.run([BLENDER_PY, str(REPO / "tests" / "blender_fbx_export.py"), str(glb), "walk_lafan1",
                        str(tmp_path)], capture_output=True, text=True, timeout=600)
    exports = sorted(p for p in tmp_path.glob("*.fbx"))
    assert len(exports) == 5, r.stderr[-2000:]
    for f in exports:      # Blender's axis and unit conversions undone: the capture (to its curve simplification)
        d = np.linalg.norm(_world(read_fbx(f), capture.skeleton.names) - clip_fk(capture)[1][:61], axis=-1)
        assert d.mean() < 0.05 and d.max() < 1.0, (f.name, d.mean(), d.max())
    files = [FBX, _edited(tmp_path, "active.fbx", True), _edited(tmp_path, "inactive.fbx", False), *exports]
    out = tmp_path / "blender.json"
    r = subprocess.run([BLENDER_PY, str(REPO / "tests" / "blender_fbx_import.py"), str(out), *map(str, files)],
                       capture_output=True, text=True, timeout=600)
    assert out.is_file(), r.stderr[-2000:]
    ref = json.loads(out.read_text())
    for f in files:
        bl = ref[str(f)]
        b = np.asarray(bl["frames"]) * 100.0                     # Blender: Z up, metres
        b = np.stack([b[..., 0], b[..., 2], -b[..., 1]], axis=-1)
        got = _world(read_fbx(f), [n for n in bl["names"] if not n.endswith("_end")])   # Blender's leaf bones
        b = b[:, [k for k, n in enumerate(bl["names"]) if not n.endswith("_end")]]
        assert len(got) == len(b)
        d = np.linalg.norm(got - b, axis=-1)
        assert d.max() < 0.01, (f.name, d.max(), bl["names"][int(d.max(0).argmax())])
    # the edits did change the motion: the two edited files are not the fixture's
    names = read_fbx(FBX).skeleton.names
    assert np.abs(_world(read_fbx(files[1]), names) - _world(read_fbx(files[2]), names)).max() > 5


def test_fill_an_fbx_clip_writes_a_valid_glb_beside_it(tmp_path, capsys, capture):
    """An FBX clip (baked on every frame, as Blender and most engines export) filled with --keys:
    a .glb beside it (FBX is not written), which the Khronos validator passes, whose rest pose is
    the rig's bind pose, whose key frames are the FBX's and whose gaps are closer to the capture
    than interpolation."""
    src = tmp_path / "walk.fbx"
    src.write_bytes(FBX.read_bytes())
    assert main([str(src)]) == 0
    assert "--keys" in capsys.readouterr().out                 # every frame a key: says how to choose
    assert main([str(src), "--keys", "0-9,40,60"]) == 0
    out = tmp_path / "walk.inbetween.glb"
    assert out.is_file() and src.read_bytes() == FBX.read_bytes()
    r = subprocess.run(["node", str(REPO / "tests" / "gltf_validate.mjs"), str(out)], capture_output=True, text=True,
                       timeout=120)
    if r.returncode == 2 and "not installed" in r.stderr:
        pytest.skip("gltf-validator is not installed: npm install --prefix tests")
    rep = json.loads(r.stdout)["issues"]
    assert rep["numErrors"] == 0, rep["messages"][:5]
    clip, filled = read_fbx(src), read_clip(str(out))
    names = clip.skeleton.names
    # the .glb's rest pose is the rig's bind pose, not the frame Blender wrote as the nodes' rest
    from usdinbetween.interchange import quat
    assert np.degrees(quat.angle(clip.skeleton.rest_rotations, clip.skeleton.bind_rotations)).max() > 20
    assert np.degrees(quat.angle(filled.skeleton.rest_rotations, clip.skeleton.bind_rotations)).max() < 0.01
    usd = tmp_path / "walk.usda"
    assert main([str(src), "--keys", "0-9,40,60", "-o", str(usd)]) == 0       # and as USD restTransforms
    assert np.degrees(quat.angle(read_clip(str(usd)).skeleton.rest_rotations, clip.skeleton.bind_rotations)).max() < 0.01
    a, b = _world(clip, names), _world(filled, names)
    keys = np.zeros(61, bool)
    keys[[*range(10), 40, 60]] = True
    assert np.abs(a[keys] - b[keys]).max() < 1e-3
    gt = clip_fk(capture)[1][:61][:, [capture.skeleton.names.index(n) for n in names]]
    err = np.linalg.norm(b - gt, axis=-1)[~keys].mean()
    # interpolation: the key poses' joint positions lerped (a lower bound on what slerp would do badly)
    t = np.arange(61, dtype=float)
    lerp = a.copy()
    for s, e in ((9, 40), (40, 60)):
        w = ((t[s + 1:e] - s) / (e - s))[:, None, None]
        lerp[s + 1:e] = (1 - w) * a[s] + w * a[e]
    assert err < np.linalg.norm(lerp - gt, axis=-1)[~keys].mean()


def test_info_lists_the_takes_and_a_missing_take_is_named(tmp_path, capsys):
    assert main(["info", str(FBX)]) == 0
    text = capsys.readouterr().out
    assert "61 frames at 30 fps, 26 joints (centimetres, Y up)" in text and "(read, default)" in text
    assert main(["info", str(_edited(tmp_path, "e.fbx", True))]) == 0
    assert "(inches, Z up)" in capsys.readouterr().out         # the file's own space, not the clip's
    assert main(["info", str(FBX), "--animation", "nope"]) == 2
    err = capsys.readouterr().err
    assert "no animation named 'nope'" in err and len(err.strip().splitlines()) == 1


def test_convert_dataset_takes_fbx_files(tmp_path):
    src = tmp_path / "lib"
    src.mkdir()
    (src / "walk.fbx").write_bytes(FBX.read_bytes())
    assert main(["convert-dataset", str(src), str(tmp_path / "out"), "--workers", "1"]) == 0
    got = read_clip(str(tmp_path / "out" / "walk.bvh"))
    assert got.skeleton.names[0] == "Hips" and got.num_frames == 61


def _refused(capsys, argv, *words):
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("usdinbetween: error: "), err
    for w in words:
        assert w in err[0], (w, err[0])


def _with(tmp_path, name, edit):
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    edit(root)
    p = tmp_path / name
    p.write_bytes(fbxwrite.write(root))
    return p


def test_bad_fbx_is_one_line_and_writes_nothing(tmp_path, capsys):
    raw = FBX.read_bytes()
    (tmp_path / "cut.fbx").write_bytes(raw[:len(raw) // 2])
    (tmp_path / "ascii.fbx").write_text("; FBX 7.4.0 project file\nFBXHeaderExtension:  {\n}\n")
    (tmp_path / "old.fbx").write_bytes(raw[:23] + (6100).to_bytes(4, "little") + raw[27:])
    (tmp_path / "text.fbx").write_text("hello")

    def no_bones(root):
        objects = root.find("Objects")
        objects.children = [o for o in objects.children if o.name not in ("Deformer", "AnimationCurveNode")]
        for m in objects.find_all("Model"):
            m.props[2] = "Null"

    def uneven(root):
        c = root.find("Objects").find_all("AnimationCurve")[5]
        c.find("KeyValueFloat").props[0] = c.find("KeyValueFloat").props[0][:-1]

    def lefty(root):
        fbxwrite.set_p70(root.find("GlobalSettings"), fbxwrite.p70("CoordAxisSign", "int", [-1], "I"))

    (tmp_path / "ascii6.fbx").write_text("; FBX 6.1.0 project file\nFBXHeaderExtension:  {\n}\n")
    (tmp_path / "unclosed.fbx").write_text(ASCII_CHAIN.rsplit("}", 2)[0])
    (tmp_path / "count.fbx").write_text(ASCII_CHAIN.replace("KeyTime: *2", "KeyTime: *3"))
    (tmp_path / "junk.fbx").write_text(ASCII_CHAIN.replace("Shading: Y", "Shading: Y @@"))
    # found by the fuzzer: a string where an array belongs
    (tmp_path / "scalar.fbx").write_text(ASCII_CHAIN.replace("KeyAttrRefCount: *1 {\n\t\t\ta: 2\n\t\t}",
                                                             'KeyAttrRefCount: "2"'))
    (tmp_path / "bigtime.fbx").write_text(ASCII_CHAIN.replace("a: 0,\n15395386000", "a: 0,\n99999999999999999999"))
    cases = [("bigtime.fbx", "not a 64-bit integer"), ("cut.fbx", "corrupt FBX"), ("ascii.fbx", "no Objects"), ("ascii6.fbx", "ASCII FBX version 6.1"),
             ("unclosed.fbx", "is not closed"), ("count.fbx", "says 3 values and holds 2"),
             ("junk.fbx", "not ASCII FBX syntax"), ("scalar.fbx", "not an array of numbers"),
             ("old.fbx", "FBX version 6.1"),
             ("text.fbx", "not recognised"), (_with(tmp_path, "nobones.fbx", no_bones).name, "no skeleton"),
             (_with(tmp_path, "uneven.fbx", uneven).name, "key times and"),
             (_with(tmp_path, "lefty.fbx", lefty).name, "left-handed")]
    before = sorted(p.name for p in tmp_path.iterdir())
    for name, word in cases:
        _refused(capsys, [tmp_path / name, "--keys", "0,30", "-o", tmp_path / "o.glb"], name, word)
    _refused(capsys, [FBX, "--keys", "0,30", "-o", tmp_path / "o.fbx"], "FBX is read, not written")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_deflated_array_is_inflated_no_further_than_its_length(tmp_path, capsys):
    """An array whose zlib stream inflates past its stated length (a decompression bomb: 50 MB
    for 4 values) is refused after inflating no more than those 4 values."""
    import struct
    bomb = zlib.compress(b"\0" * 50_000_000)
    prop = b"d" + struct.pack("<III", 4, 1, len(bomb)) + bomb
    name = b"KeyValueFloat"
    rec_len = 13 + len(name) + len(prop)
    body = struct.pack("<IIIB", 27 + rec_len, 1, len(prop), len(name)) + name + prop
    p = tmp_path / "bomb.fbx"
    p.write_bytes(fbxbinary.MAGIC + b"\x1a\x00" + struct.pack("<I", 7400) + body + b"\0" * 13)
    _refused(capsys, ["info", p], "bomb.fbx", "corrupt FBX")


def test_bones_written_as_plain_nodes_are_found_by_their_skin_clusters(tmp_path):
    """Some exporters write bones as Null models; the skin clusters that bind them name them.
    The fixture with its LimbNodes made Null and its BindPose left out reads as the fixture,
    the bind pose then from the clusters' TransformLink matrices; with no clusters either, the
    tree of nodes the take moves is the skeleton; with no animation either it is refused (test
    above)."""
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    objects = root.find("Objects")
    objects.children.remove(next(o for o in objects.find_all("Pose") if o.props[2] == "BindPose"))
    for m in objects.find_all("Model"):
        if m.props[2] == "LimbNode":
            m.props[2] = "Null"
    p = tmp_path / "nulls.fbx"
    p.write_bytes(fbxwrite.write(root))
    a, b = read_fbx(FBX), read_fbx(p)
    assert a.skeleton.names == b.skeleton.names
    assert np.abs(clip_fk(a)[1] - clip_fk(b)[1]).max() < 1e-9
    assert a.skeleton.bind_rotations is not None
    assert np.abs(a.skeleton.bind_rotations - b.skeleton.bind_rotations).max() < 1e-9
    # no skin either (an animation exported without its mesh): the tree of nodes the take moves
    objects.children = [o for o in objects.children if o.name != "Deformer"]
    p.write_bytes(fbxwrite.write(root))
    c = read_fbx(p)
    assert c.skeleton.names == a.skeleton.names and c.skeleton.bind_rotations is None
    assert np.abs(clip_fk(a)[1] - clip_fk(c)[1]).max() < 1e-9


def _animate(root, model_name, prop, values, base=800_000_000):
    """Give ``model_name`` an ``AnimationCurveNode`` on ``prop`` with one curve per axis (``values``
    (3, K) over K keys one frame apart), on the file's base layer, wired as FBX wires them."""
    objects, conns = root.find("Objects"), root.find("Connections")
    model = next(m for m in objects.find_all("Model") if _name(m.props[1]) == model_name)
    layer = objects.find("AnimationLayer").props[0]
    cn = base
    objects.children.append(fbxbinary.Node("AnimationCurveNode", [cn, "\x00\x01AnimCurveNode", ""], codes="LSS"))
    conns.children += [fbxbinary.Node("C", ["OO", cn, layer], codes="SLL"),
                       fbxbinary.Node("C", ["OP", cn, model.props[0], prop], codes="SLLS")]
    for k, axis in enumerate("XYZ"):
        v = np.asarray(values[k], dtype=np.float32)
        times = np.arange(len(v), dtype=np.int64) * (46_186_158_000 // 30)
        objects.children.append(fbxbinary.Node("AnimationCurve", [cn + 1 + k, "\x00\x01AnimCurve", ""], [
            fbxbinary.Node("KeyTime", [times], codes="l"), fbxbinary.Node("KeyValueFloat", [v], codes="f")], codes="LSS"))
        conns.children.append(fbxbinary.Node("C", ["OP", cn + 1 + k, cn, f"d|{axis}"], codes="SLLS"))


def test_a_node_above_the_skeleton_with_curves(tmp_path, recwarn):
    """Blender bakes the armature object too: curves that hold one value (its rest) change
    nothing and say nothing; curves that move it (root motion on a parent node) are reported,
    the node standing where it is on the first frame."""
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    _animate(root, "Character", "Lcl Rotation", [[-90.0] * 61, [0.0] * 61, [0.0] * 61])
    held = tmp_path / "held.fbx"
    held.write_bytes(fbxwrite.write(root))
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    _animate(root, "Character", "Lcl Translation", [np.linspace(0, 3, 61), [0.0] * 61, [0.0] * 61])
    moved = tmp_path / "moved.fbx"
    moved.write_bytes(fbxwrite.write(root))
    ref = clip_fk(read_fbx(FBX))[1]
    recwarn.clear()
    assert np.abs(clip_fk(read_fbx(held))[1] - ref).max() < 1e-3          # float32 curve values
    assert not [w for w in recwarn if "above the skeleton" in str(w.message)]
    assert np.abs(clip_fk(read_fbx(moved))[1] - ref).max() < 1e-3     # its first frame: where it is at rest
    assert [w for w in recwarn if "above the skeleton is animated" in str(w.message)]


# A hand-written ASCII FBX: a three-joint chain (hips 100 cm up, spine 10 cm above, head 20 cm
# above that), its spine keyed about Z from 0 to 90 deg over frames 0-10 at 30 fps, with the
# syntax's comments, a bare word, class-prefixed names and an array over two lines.
ASCII_CHAIN = """; FBX 7.4.0 project file
; ----------------------------------------------------
FBXHeaderExtension:  {
	FBXHeaderVersion: 1003
	FBXVersion: 7400
}
GlobalSettings:  {
	Version: 1000
	Properties70:  {
		P: "UpAxis", "int", "Integer", "",1
		P: "UnitScaleFactor", "double", "Number", "",1
		P: "TimeMode", "enum", "", "",6
	}
}
Objects:  {
	Model: 10, "Model::Hips", "LimbNode" {
		Version: 232
		Properties70:  {
			P: "Lcl Translation", "Lcl Translation", "", "A",0,100,0
		}
		Shading: Y
	}
	Model: 11, "Model::Spine", "LimbNode" {
		Properties70:  {
			P: "Lcl Translation", "Lcl Translation", "", "A",0,10,0
		}
	}
	Model: 12, "Model::Head", "LimbNode" {
		Properties70:  {
			P: "Lcl Translation", "Lcl Translation", "", "A",0,20,0
		}
	}
	AnimationStack: 20, "AnimStack::Take 001", "" {
	}
	AnimationLayer: 21, "AnimLayer::BaseLayer", "" {
	}
	AnimationCurveNode: 30, "AnimCurveNode::R", "" {
		Properties70:  {
			P: "d|X", "Number", "", "A",0
			P: "d|Y", "Number", "", "A",0
			P: "d|Z", "Number", "", "A",0
		}
	}
	AnimationCurve: 31, "AnimCurve::", "" {
		Default: 0
		KeyVer: 4009
		KeyTime: *2 {
			a: 0,
15395386000
		}
		KeyValueFloat: *2 {
			a: 0,90
		}
		KeyAttrFlags: *1 {
			a: 24836
		}
		KeyAttrDataFloat: *4 {
			a: 0,0,218434821,0
		}
		KeyAttrRefCount: *1 {
			a: 2
		}
	}
}
Connections:  {
	;Model::Hips, Model::RootNode
	C: "OO",10,0
	C: "OO",11,10
	C: "OO",12,11
	C: "OO",21,20
	C: "OO",30,21
	;AnimCurveNode::R, Model::Spine
	C: "OP",30,11, "Lcl Rotation"
	C: "OP",31,30, "d|Z"
}
"""


def test_an_ascii_fbx_by_hand(tmp_path):
    """The chain's head by hand: at frame 0 straight up (0, 130, 0); at frame 5 the spine is
    turned 45 deg about +Z (linear keys), the head 20 cm along (-sin 45, cos 45) above the spine
    at (0, 110, 0); at frame 10, 90 deg: (-20, 110, 0). Keys on frames 0 and 10, 30 fps, one take."""
    p = tmp_path / "chain.fbx"
    p.write_text(ASCII_CHAIN)
    clip = read_fbx(p)
    assert clip.skeleton.names == ["Hips", "Spine", "Head"] and clip.fps == 30 and clip.num_frames == 11
    assert np.flatnonzero(clip.keys).tolist() == [0, 10] and clip.name == "Take 001"
    head = clip_fk(clip)[1][:, 2]
    s = np.sqrt(0.5)
    assert np.allclose(head[[0, 5, 10]], [[0, 130, 0], [-20 * s, 110 + 20 * s, 0], [-20, 110, 0]], atol=1e-4)


def test_an_absurd_take_start_is_set_aside(tmp_path):
    """Found by the fuzzer: a take whose LocalStart is 1e30 ticks before its first key (a
    negative clip length in int64) reads from its first key."""
    p = tmp_path / "start.fbx"
    p.write_text(ASCII_CHAIN.replace('"AnimStack::Take 001", "" {\n',
                                     '"AnimStack::Take 001", "" {\n\t\tProperties70:  {\n\t\t\tP: "LocalStart", '
                                     '"KTime", "Time", "",-1e30\n\t\t}\n'))
    assert "LocalStart" in p.read_text()
    clip = read_fbx(p)
    assert clip.num_frames == 11 and np.flatnonzero(clip.keys).tolist() == [0, 10]


def test_an_ascii_fbx_is_read_as_its_binary_twin(tmp_path):
    """The fixture written as ASCII FBX (arrays wrapped over lines, names as 'Model::root')
    reads as the binary file does, joint for joint."""
    _, root = fbxbinary.parse(FBX.read_bytes(), FBX)
    p = tmp_path / "walk_ascii.fbx"
    p.write_text(fbxwrite.write_ascii(root))
    assert p.read_text().startswith("; FBX 7.4.0 project file") and '"Model::pelvis"' in p.read_text()
    a, b = read_fbx(FBX), read_fbx(p)
    assert a.skeleton.names == b.skeleton.names and a.fps == b.fps and (a.keys == b.keys).all()
    assert np.abs(clip_fk(a)[1] - clip_fk(b)[1]).max() < 1e-9
    assert np.abs(a.skeleton.bind_rotations - b.skeleton.bind_rotations).max() < 1e-9


def test_an_unnamed_model_is_named_by_its_place(tmp_path):
    """Found by the fuzzer: a model with an empty name gave a joint named '' (a BVH written from
    it did not read back). It is joint<k>, its place in the skeleton."""
    p = tmp_path / "unnamed.fbx"
    p.write_text(ASCII_CHAIN.replace('"Model::Spine"', '"Model::"'))
    assert read_fbx(p).skeleton.names == ["Hips", "joint1", "Head"]
    from usdinbetween.interchange.formats import write_clip
    write_clip(read_fbx(p), tmp_path / "o.bvh")
    assert read_clip(str(tmp_path / "o.bvh")).skeleton.names == ["Hips", "joint1", "Head"]
