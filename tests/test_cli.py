"""The command line: convert / convert-dataset / info, exit status 2 on bad input,
nothing half-written, inputs never overwritten."""
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime.cli import main

from conftest_shared import bandai_bvh
from rigs import mixamo_rig, random_lafan1_motion


WALK = Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh"


def run(*args):
    return main([str(a) for a in args])


def test_convert_bandai_onto_lafan1(tmp_path, capsys):
    src = bandai_bvh(tmp_path)
    before = src.read_bytes()
    out = tmp_path / "walk_lafan1.bvh"
    assert run("convert", src, out) == 0
    c = read_bvh(out)
    assert c.skeleton.names == lafan1().names
    assert np.allclose(c.skeleton.offsets, lafan1().offsets, atol=1e-5)
    assert src.read_bytes() == before
    assert "rig map bandai" in capsys.readouterr().out


def test_convert_lafan1_onto_rig_and_back(tmp_path):
    rng = np.random.default_rng(0)
    rig = mixamo_rig(rng, frames="identity")
    from usdinbetween.interchange.rigmap import RigMap
    rm = RigMap.build(rig, None)
    motion = random_lafan1_motion(rng)
    src = tmp_path / "mixamo.bvh"
    write_bvh(rm.from_lafan1(motion), src)
    out = tmp_path / "lafan.bvh"
    assert run("convert", src, out) == 0
    _, p0 = clip_fk(motion)
    _, p1 = clip_fk(read_bvh(out))
    assert np.abs(p0 - p1).max() < 1e-3


def test_info_prints_correspondence(tmp_path, capsys):
    src = bandai_bvh(tmp_path)
    assert run("info", src) == 0
    out = capsys.readouterr().out
    assert "preset bandai" in out and "Spine1" in out and "absent" in out and "UpperLeg_L" in out


def test_bad_bvh_exit_2_and_no_output(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333\n0 0 0 0 0\n")
    out = tmp_path / "out.bvh"
    assert run("convert", bad, out) == 2
    err = capsys.readouterr().err
    assert "bad.bvh" in err and err.count("\n") == 1
    assert not out.exists()
    assert not list(tmp_path.glob(".out*"))


def test_unmappable_rig_exit_2(tmp_path, capsys):
    from usdinbetween.interchange.skeleton import Skeleton
    sk = Skeleton(["a", "b"], [-1, 0], [[0, 0, 0], [0, 10, 0]])
    clip = Clip.from_root(sk, np.tile([1.0, 0, 0, 0], (3, 2, 1)), np.zeros((3, 3)))
    src = tmp_path / "two.bvh"
    write_bvh(clip, src)
    assert run("convert", src, tmp_path / "o.bvh") == 2
    assert "cannot map the rig" in capsys.readouterr().err


def test_output_equal_to_input_refused(tmp_path, capsys):
    src = bandai_bvh(tmp_path)
    before = src.read_bytes()
    assert run("convert", src, src) == 2
    assert src.read_bytes() == before
    assert "input" in capsys.readouterr().err


def test_convert_dataset_tree_and_archive(tmp_path, capsys):
    src = bandai_bvh(tmp_path)
    tree = tmp_path / "tree" / "sub"
    tree.mkdir(parents=True)
    (tree / "a.bvh").write_bytes(src.read_bytes())
    (tree / "broken.bvh").write_text("HIERARCHY\n")
    arch = tmp_path / "tree" / "pack.tar.xz"
    with tarfile.open(arch, "w:xz") as tf:
        tf.add(src, arcname="inner/b.bvh")
    out = tmp_path / "out"
    assert run("convert-dataset", tmp_path / "tree", out, "--workers", 1) == 0
    assert (out / "sub" / "a.bvh").exists() and (out / "inner" / "b.bvh").exists()
    text = capsys.readouterr().out
    assert "converted 2 files" in text and "broken.bvh" in text


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "usdinbetween.runtime.cli", "info", "/no/such/file.bvh"], capture_output=True, text=True)
    assert r.returncode == 2 and "/no/such/file.bvh" in r.stderr


def test_output_pipe_closed_is_not_the_inputs_fault():
    """`usdinbetween info FILE | head -1`: a reader that leaves early gets the shell's 141 and no
    message (it was "error: FILE: Broken pipe", exit 2, blaming the input)."""
    import os
    r, w = os.pipe()
    os.close(r)                          # no reader: the first write fails with EPIPE
    try:
        p = subprocess.run([sys.executable, "-m", "usdinbetween.runtime.cli", "info", str(WALK)], stdout=w,
                           stderr=subprocess.PIPE, text=True)
    finally:
        os.close(w)
    assert p.returncode == 141 and p.stderr == ""


# ------------------------------------------------------------------ --keys, by hand

def test_parse_keys_strides_and_lists_by_hand():
    from usdinbetween.runtime.cli import parse_keys
    f = lambda spec, n=12: np.flatnonzero(parse_keys(spec, n, "clip.bvh")).tolist()   # noqa: E731
    assert f("1") == list(range(12))                     # every frame a key (nothing to fill, but valid)
    assert f("5") == [0, 5, 10, 11]                       # every 5th from 0, and the last
    assert f("11") == [0, 11] and f("20") == [0, 11]
    assert f(" 0-2,5,9-11 ") == [0, 1, 2, 5, 9, 10, 11]
    assert f("0,11") == [0, 11] and f("3-3") == [3]
    for spec, words in (("0", "a stride is at least 1"), ("-1", "neither"), ("x", "neither"), ("0-9,", "neither"),
                        ("5-2", "out of order"), ("0-12", "outside the clip's 12 frames"),
                        ("0,12", "outside"), ("0-4,4", "repeats"), ("0-4,2-6", "repeats"), ("6,3", "comes before")):
        with pytest.raises(InputError) as e:
            parse_keys(spec, 12, "clip.bvh")
        assert str(e.value).startswith("clip.bvh: --keys") and words in str(e.value), (spec, str(e.value))


@pytest.mark.parametrize("spec", ["0-9,11,30", "0,30"])
def test_unmapped_joints_follow_their_keys_and_keep_their_translations(tmp_path, spec):
    """UE5's index_01_l / _r are not on the LaFAN1 skeleton: between two keys they turn by
    the slerp of their own key rotations (hand-computed here), not held at the reference pose;
    their animated translation (not the bone offset) is kept on the generated frames; the keys
    are the input's (to 1e-6)."""
    from usdinbetween.interchange import formats, quat
    from usdinbetween.interchange.rigmap import RigMap
    from rigs import ue5_rig
    from usdinbetween.runtime.cli import parse_keys
    rng = np.random.default_rng(3)
    rig = ue5_rig(rng)
    rm = RigMap.build(rig, None)
    clip = rm.from_lafan1(read_bvh(WALK).slice(0, 40))
    fingers = [clip.skeleton.index("index_01_l"), clip.skeleton.index("index_01_r")]
    a_rot = quat.from_angle_axis(np.radians(10.0), np.array([0.0, 0.0, 1.0]))
    b_rot = quat.from_angle_axis(np.radians(70.0), np.array([0.0, 0.0, 1.0]))
    clip.rotations[:, fingers] = np.where(np.arange(40)[:, None, None] < 20, a_rot, b_rot)
    shift = np.array([0.0, 1.5, 0.0])
    clip.positions[:, fingers] = clip.skeleton.offsets[fingers] + shift          # animated, not the offset
    src, out = tmp_path / "ue5.glb", tmp_path / "out.glb"
    formats.write_clip(clip, src)
    keyed = formats.read_clip(src)                # what the file holds (float32)
    assert run(src, "-o", out, "--keys", spec) == 0
    got = formats.read_clip(out)
    k = np.flatnonzero(parse_keys(spec, 40, "x"))
    for t in (10, 12, 20, 27):
        a, b = k[k < t].max(), k[k > t].min()
        want = quat.slerp(keyed.rotations[a, fingers], keyed.rotations[b, fingers], (t - a) / (b - a))
        assert np.abs(quat.mul_inv(got.rotations[t, fingers], want)[..., 1:]).max() < 1e-5, t
        np.testing.assert_allclose(got.positions[t, fingers], keyed.positions[t, fingers], atol=1e-4)
        assert np.abs(got.positions[t, fingers] - clip.skeleton.offsets[fingers]).max() > 1.0
    for t in k:                            # the README's promise: 1e-6 (glTF stores float32)
        np.testing.assert_allclose(got.rotations[t], keyed.rotations[t], atol=1e-6)
        np.testing.assert_allclose(got.positions[t], keyed.positions[t], atol=1e-6)


def _rescaled(clip, s):
    """The clip with every length times ``s`` (the same motion in other units)."""
    return Clip(clip.skeleton.copy(offsets=clip.skeleton.offsets * s), clip.rotations, clip.positions * s,
                fps=clip.fps, keys=clip.keys, name=clip.name)


@pytest.mark.parametrize("units, s", [("metres", 0.01), ("inches", 1 / 2.54)])
def test_lafan1_names_in_other_units_are_mapped(tmp_path, capsys, units, s):
    """A clip with LaFAN1's joint names in metres or inches is the same motion as in cm: its
    fill, scaled back, is the cm fill (it used to reach the model unscaled: 3 m off)."""
    walk = read_bvh(WALK)
    src = tmp_path / f"walk_{units}.bvh"
    write_bvh(_rescaled(walk, s), src)
    assert run(src, "--keys", "15", "-o", tmp_path / "out.bvh") == 0
    assert run(WALK, "--keys", "15", "-o", tmp_path / "ref.bvh") == 0
    _, p = clip_fk(read_bvh(tmp_path / "out.bvh"))
    _, ref = clip_fk(read_bvh(tmp_path / "ref.bvh"))
    assert np.abs(p / s - ref).max() < 0.5          # cm, of a 170 cm body
    assert run("info", src) == 0
    assert f"{s:.3g}x LaFAN1's length" in capsys.readouterr().out


def test_inbetweener_refuses_lafan1_names_in_metres():
    from usdinbetween.runtime.inbetween import Inbetweener
    walk = _rescaled(read_bvh(WALK), 0.01)
    walk.source = "walk_m.bvh"
    with pytest.raises(InputError, match=r"walk_m.bvh: LaFAN1's joints, but its bones are 0.01x"):
        Inbetweener().fill(walk)


def test_lafan1_skeleton_under_other_names_fills_as_lafan1(tmp_path):
    """The sample walk's skeleton with its joints renamed UE-style (pelvis, thigh_l, ...): carried
    exactly, the same fill as under LaFAN1's names (it was calibrated on the clip's first frame,
    a walking pose: up to 40 cm off, a forearm turned 97 deg)."""
    walk = read_bvh(WALK)
    ue = {"Hips": "pelvis", "Spine": "spine_01", "Spine1": "spine_02", "Spine2": "spine_03", "Neck": "neck_01", "Head": "head"}
    for s, x in (("Left", "l"), ("Right", "r")):
        ue.update({s + "UpLeg": f"thigh_{x}", s + "Leg": f"calf_{x}", s + "Foot": f"foot_{x}", s + "Toe": f"ball_{x}",
                   s + "Shoulder": f"clavicle_{x}", s + "Arm": f"upperarm_{x}", s + "ForeArm": f"lowerarm_{x}", s + "Hand": f"hand_{x}"})
    renamed = walk.copy(skeleton=walk.skeleton.copy(names=[ue[n] for n in walk.skeleton.names]))
    write_bvh(renamed, tmp_path / "ue.bvh")
    assert run(tmp_path / "ue.bvh", "--keys", "15", "-o", tmp_path / "ue.out.bvh") == 0
    assert run(WALK, "--keys", "15", "-o", tmp_path / "ref.bvh") == 0
    _, p = clip_fk(read_bvh(tmp_path / "ue.out.bvh"))
    _, ref = clip_fk(read_bvh(tmp_path / "ref.bvh"))
    assert np.abs(p - ref).max() < 0.01


@pytest.mark.parametrize("sample", ["stage.glb", "stage.usda"])
def test_keys_on_a_file_with_its_own_keys_is_refused(tmp_path, capsys, sample):
    """`--keys` on a sparse glTF / USD replaced the authored keys without a word (found by QA:
    keys 100-220 of the sample glTF dropped, its USD keys moved by 6-67 cm): refused, exit 2,
    nothing written; on a clip keyed on every frame (the glTF baked by a fill) it still chooses keys."""
    import shutil
    src = tmp_path / sample
    shutil.copy(WALK.parent / sample, src)
    out = tmp_path / ("out" + src.suffix)
    assert run(src, "--keys", "0-9,40,70", "-o", out) == 2
    err = capsys.readouterr().err
    assert str(src) in err and "keys of its own" in err and err.count("\n") == 1
    assert not out.exists()
    from usdinbetween.interchange import formats
    own = ",".join(str(k) for k in np.flatnonzero(formats.read_clip(str(src)).keys))
    assert run(src, "--keys", own, "-o", out) == 0 and out.exists()    # its own keys, named: the same fill
    out.unlink()
    baked = tmp_path / ("baked" + src.suffix)         # every frame a key, as a DCC bakes it
    full = tmp_path / ("full" + src.suffix)
    assert run(src, "-o", full) == 0
    c = formats.read_clip(str(full))
    formats.write_clip(c.copy(keys=np.ones(c.num_frames, bool)), baked)
    assert run(baked, "--keys", "0-9,40,70", "-o", out) == 0 and out.exists()


def test_an_unwritable_output_is_named_as_given(tmp_path, monkeypatch, capsys):
    """A folder the user may not write in: the one line names the output and its folder, not
    the hidden temporary file (it said `stage.glb: .../ro/.out.3tfp60rx.glb: Permission
    denied`, found by QA). Simulated: this suite may run as root, whom permissions do not stop."""
    import errno
    import tempfile
    from usdinbetween.interchange import fileio

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / ".out.xyz.bvh"))
    out = tmp_path / "out.bvh"
    monkeypatch.setattr(tempfile, "mkstemp", denied)
    assert run("convert", WALK, out) == 2
    err = capsys.readouterr().err
    assert f"{out}: cannot write in folder {tmp_path} (Permission denied)" in err and ".out.xyz" not in err
    monkeypatch.undo()

    def no_rename(src, dst):
        raise PermissionError(errno.EACCES, "Permission denied", src)
    monkeypatch.setattr(fileio.os, "replace", no_rename)
    assert run("convert", WALK, out) == 2
    err = capsys.readouterr().err
    assert f"{out}: cannot be written (Permission denied)" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []          # nothing half-written, no temporary file


def test_variations_into_a_bvh_is_one_line_before_the_work(tmp_path, capsys):
    """BVH holds one animation: `--variations 3 -o out.bvh` ended in a traceback (exit 1)
    after filling everything (found by QA)."""
    out = tmp_path / "v.bvh"
    assert run(WALK, "--keys", "30", "--variations", "3", "-o", out) == 2
    err = capsys.readouterr().err
    assert f"{out}: a BVH file holds one animation" in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_read_only_output_is_not_replaced(tmp_path, capsys, monkeypatch):
    """An existing output nobody may write (a version-controlled file not checked out): the
    atomic rename replaced it even so, as root or not (found by QA). Refused in one line,
    before any work; the file is untouched. Made writable, it is replaced as usual."""
    import stat
    out = tmp_path / "out.bvh"
    out.write_text("locked\n")
    out.chmod(stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
    from usdinbetween.runtime.inbetween import Inbetweener

    def no_fill(*a, **k):
        raise AssertionError("filled before refusing the output")
    with monkeypatch.context() as m:                                  # refused before the fill, not after it
        m.setattr(Inbetweener, "fill", no_fill)
        assert run(WALK, "--keys", "0-9,40,70", "-o", out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"usdinbetween: error: {out}: the output exists and is read-only (checked in to version control?); "
                   "make it writable or choose another output"]
    assert out.read_text() == "locked\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]
    out.chmod(0o644)
    assert run(WALK, "--keys", "0-9,40,70", "-o", out) == 0 and out.read_text().startswith("HIERARCHY")


def test_a_transition_between_two_takes_of_one_file_gets_a_name_any_system_takes(tmp_path):
    """Takes named as DCCs name them ('Armature|Walk' from Blender, 'mixamo.com', 'Take 001:Run')
    give the default output name with the characters Windows refuses (| : * ? " < >) replaced."""
    import json
    import struct
    src = tmp_path / "moves.glb"
    assert main(["convert", "samples/walk_lafan1.bvh", str(src), "--template", "samples/stage.glb"]) == 0
    raw = src.read_bytes()
    n = struct.unpack_from("<I", raw, 12)[0]
    doc = json.loads(raw[20:20 + n])
    doc["animations"][1]["name"] = 'Armature|Run:"2"'
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    rest = raw[20 + n:]
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + rest
    src.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body)
    assert main(["transition", f"{src}:walk", f'{src}:Armature|Run:"2"', "--frames", "10"]) == 0
    assert (tmp_path / "moves_to_Armature_Run_2_.glb").is_file()
