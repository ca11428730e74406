"""BVH reader/writer: round trips, channel layouts, End Sites, real files, bad input."""
import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.kinematics import clip_fk

from conftest_shared import bandai_bvh

MIXED = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Chest
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 5 0
\t\t\tCHANNELS 6 Xposition Yposition Zposition Yrotation Zrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 3 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0416667
1 2 3 90 0 0 0 0 90 0 5 0 0 0 0
1 2 3 0 0 0 0 0 0 0 5 0 0 0 0
"""


def test_mixed_orders_and_channels(tmp_path):
    p = tmp_path / "mixed.bvh"
    p.write_text(MIXED)
    c = read_bvh(p)
    assert c.skeleton.names == ["Hips", "Chest", "Head"]
    assert c.fps == 24.0
    assert c.skeleton.end_sites[2][0].tolist() == [0, 3, 0]
    # frame 0: hips 90 deg about Z, chest 90 about Z (order XYZ, z last)
    g, pos = clip_fk(c)
    assert np.allclose(pos[0, 0], [1, 2, 3])
    assert np.allclose(pos[0, 1], [1 - 10, 2, 3])          # +Y offset turned onto -X
    assert np.allclose(pos[0, 2], [1 - 10, 2 - 5, 3])      # two quarter turns: -Y
    out = tmp_path / "out.bvh"
    write_bvh(c, out)
    d = read_bvh(out)
    assert d.skeleton.channels == c.skeleton.channels
    assert d.skeleton.end_sites[2][0].tolist() == [0, 3, 0]
    assert np.abs(np.abs(quat.dot(c.rotations, d.rotations)) - 1).max() < 1e-12


def test_round_trip_precision_random(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "mixed.bvh"
    p.write_text(MIXED)
    c = read_bvh(p)
    T = 50
    rot = quat.unroll(quat.normalize(rng.normal(size=(T, 3, 4))))
    pos = np.repeat(c.positions[:1], T, axis=0) + rng.normal(size=(T, 3, 3)) * [[1], [0], [1]]
    c = c.copy(rotations=rot, positions=pos, keys=np.ones(T, bool))
    write_bvh(c, tmp_path / "r.bvh")
    d = read_bvh(tmp_path / "r.bvh")
    ang = np.degrees(2 * np.arccos(np.clip(np.abs(quat.dot(c.rotations, d.rotations)), -1, 1)))
    assert ang.max() < 1e-4
    assert np.abs(c.positions - d.positions)[:, [0, 2]].max() < 1e-4


def test_real_bandai_file_round_trip(tmp_path):
    src = bandai_bvh(tmp_path)
    c = read_bvh(src)
    assert len(c.skeleton) == 22 and c.fps == 30.0 and c.num_frames > 100
    assert all(len(ch) == 6 for ch in c.skeleton.channels)
    write_bvh(c, tmp_path / "rt.bvh")
    d = read_bvh(tmp_path / "rt.bvh")
    ang = np.degrees(2 * np.arccos(np.clip(np.abs(quat.dot(c.rotations, d.rotations)), -1, 1)))
    assert ang.max() < 1e-4
    assert np.abs(c.positions - d.positions).max() < 1e-4


@pytest.mark.parametrize("mutate,match", [
    (lambda t: t.split("MOTION")[0], "no MOTION"),
    (lambda t: t.replace("1 2 3 0 0 0 0 0 0 0 5 0 0 0 0", "1 2 3 0 0 0 0 0 0 0 5 0 0 0"), r":25: frame line has 14 values"),
    (lambda t: t.replace("1 2 3 90", "1 2 x 90"), r":24: non-numeric value 'x'"),
    (lambda t: t.replace("Frames: 2", "Frames: 0"), "zero frames"),
    (lambda t: t.replace("Frames: 2", "Frames: 3"), "header says 3 frames"),
    (lambda t: t.replace("CHANNELS 3 Xrotation Yrotation Zrotation", "CHANNELS 3 Xrotation Yrotation Wrotation"), "unknown channel"),
    (lambda t: t.replace("1 2 3 90", "1 2 nan 90"), "non-finite"),
    (lambda t: "hello world", "not a BVH"),
    (lambda t: t[:120], "no MOTION"),
])
def test_bad_files_name_file_and_line(tmp_path, mutate, match):
    p = tmp_path / "bad.bvh"
    p.write_text(mutate(MIXED))
    with pytest.raises(InputError, match=match) as e:
        read_bvh(p)
    assert "bad.bvh" in str(e.value)


SPACED = """HIERARCHY
ROOT Bip01
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Bip01 L Thigh
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT  Bip01 L  Calf {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -40 0
      }
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 90 0 0 0 0 0 0 0 90 0 0
"""


def test_joint_names_with_spaces(tmp_path):
    """3ds Max Biped names (``Bip01 L Thigh``) are the rest of the line, kept whole (inner
    spacing too), also when the ``{`` ends the name's line; written back the same."""
    p = tmp_path / "biped.bvh"
    p.write_text(SPACED)
    c = read_bvh(p)
    assert c.skeleton.names == ["Bip01", "Bip01 L Thigh", "Bip01 L  Calf"]
    assert c.skeleton.parents.tolist() == [-1, 0, 1]
    _, pos = clip_fk(c)
    # hips at 90 cm, the thigh 10 cm to the side, the calf 40 cm below it (its 90 deg turns only its End Site)
    assert np.allclose(pos[0, 2], [10, 50, 0])
    out = tmp_path / "out.bvh"
    write_bvh(c, out)
    assert read_bvh(out).skeleton.names == c.skeleton.names


def test_names_a_bvh_line_cannot_hold_are_made_writable(tmp_path):
    """An FBX or glTF joint may be named '' or hold a line break or braces (found by the fuzzer:
    a BVH written from an FBX with an empty model name did not read back). Written as BVH they
    are one line each, told apart, and read back as written."""
    from usdinbetween.interchange.bvh import bvh_names
    from usdinbetween.interchange.clip import Clip
    from usdinbetween.interchange.skeleton import Skeleton
    names = ["Hips", "", "a\nb", "x{y}", "a_b", "Left Arm"]
    assert bvh_names(names) == ["Hips", "joint1", "a_b", "x_y_", "a_b_4", "Left Arm"]
    sk = Skeleton(names=names, parents=[-1, 0, 1, 2, 3, 0], offsets=np.ones((6, 3)) * 5)
    clip = Clip(sk, np.tile([1.0, 0, 0, 0], (3, 6, 1)), np.tile(sk.offsets, (3, 1, 1)), fps=30.0)
    write_bvh(clip, tmp_path / "x.bvh")
    back = read_bvh(tmp_path / "x.bvh")
    assert back.skeleton.names == bvh_names(names) and back.num_frames == 3
