"""Clips at any frame rate (issue 10, item 1): the model runs at 30 fps, the output is at
the source's rate and time codes, authored keys come back bit for bit at their authored
times (also between 30 fps frames), and the frames between keys are the 30 fps motion
resampled to the source's frames.

The sources are the LaFAN1 walk in samples/ (real capture at 30 fps) resampled to each
rate. The reference for "the same motion" is the 30 fps fill of the capture with the
same key times, resampled gap by gap (from the frames up to each gap's closing key) to
the source's frame times with the same sampler.
"""
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import formats
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.resample import gap_plan, resample, sample_frames
from usdinbetween.runtime import cli
from usdinbetween.runtime.footik import global_positions
from usdinbetween.runtime.inbetween import Inbetweener, gaps_of

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "walk_lafan1.bvh"
NTSC = 30000 / 1001
RATES = [24.0, 25.0, 60.0, 120.0, NTSC]


@pytest.fixture(scope="module")
def capture():
    """Two seconds of the LaFAN1 walk at 30 fps."""
    return read_bvh(SAMPLE).slice(0, 61)


@pytest.fixture(scope="module")
def ib():
    return Inbetweener()


def keyed(clip, times):
    """``clip`` with keys at ``times`` (seconds), each of which must be one of its frames."""
    x = np.asarray(times, dtype=np.float64) * clip.fps
    assert np.allclose(x, np.rint(x), atol=1e-6), (clip.fps, times)
    k = np.zeros(clip.num_frames, dtype=bool)
    k[np.rint(x).astype(int)] = True
    return clip.copy(keys=k)


def context_times(fps, until):
    """Every frame time of a clip at ``fps`` from 0 to ``until`` seconds (a run of keys the
    first gap takes as its context)."""
    return list(np.arange(int(round(until * fps)) + 1) / fps)


def world(clip_or_rot, pos=None, parents=None):
    if pos is None:
        c = clip_or_rot
        return global_positions(c.rotations, c.positions, c.skeleton.parents)
    return global_positions(clip_or_rot, pos, parents)


# ---------------------------------------------------------------- planning and sampling

def test_gap_plan_lands_both_keys_on_the_model_grid():
    assert gap_plan(10, 40, 30.0) == (29, 1.0)                 # 30 fps: the clip's own frames
    n, step = gap_plan(0, 24, 24.0)                             # one second at 24 fps
    assert n == 29 and step == pytest.approx(0.8)               # 30 model steps of 0.8 source frames
    n, step = gap_plan(6, 18, 24.0)                             # 0.25 s -> 0.75 s: 15 model steps
    assert (n, step) == (14, 12 / 15)
    n, step = gap_plan(0, 30, NTSC)                             # 1.001 s: 30.03 model frames -> 30 steps
    assert (n, step) == (29, 1.0)
    n, step = gap_plan(0, 11, 24.0)                             # 0.4583 s = 13.75 model frames -> 14 steps
    assert n == 13 and step * (n + 1) == 11                     # stretched by 1.8 %: b lands exactly
    assert gap_plan(0, 2, 120.0) == (0, 2.0)                    # under 1.5 model frames: nothing generated
    with pytest.raises(InputError, match="increasing"):
        gap_plan(5, 5, 30.0)


def test_sampling_whole_frames_copies_them_bit_for_bit(capture):
    x = np.array([0.0, 3.0, 60.0])
    r, p = sample_frames(capture.rotations, capture.positions, x)
    assert np.array_equal(r, capture.rotations[[0, 3, 60]]) and np.array_equal(p, capture.positions[[0, 3, 60]])


def test_catmull_rom_reproduces_a_cubic_and_a_constant_spin():
    """Uniform Catmull-Rom is exact on quadratics; built from slerps it is exact on a
    constant-rate rotation about a fixed axis."""
    from usdinbetween.interchange import quat
    t = np.arange(8.0)
    pos = np.zeros((8, 1, 3))
    pos[:, 0, 0] = 2.0 + 0.5 * t - 0.25 * t ** 2
    rot = quat.from_angle_axis(0.3 * t, np.array([0.0, 1.0, 0.0]))[:, None]
    x = np.array([1.5, 2.25, 5.8])
    r, p = sample_frames(rot, pos, x)
    assert np.allclose(p[:, 0, 0], 2.0 + 0.5 * x - 0.25 * x ** 2, atol=1e-12)
    ang, _ = quat.to_angle_axis(r[:, 0])
    assert np.allclose(ang, 0.3 * x, atol=1e-12)


# ---------------------------------------------------------------- the in-betweener

@pytest.mark.parametrize("fps, until, mid", [(24.0, 1 / 3, 1.5), (25.0, 0.4, 1.6), (60.0, 1 / 3, 1.5),
                                             (120.0, 1 / 3, 1.5)])
def test_fill_at_any_rate_matches_the_30fps_fill(capture, ib, fps, until, mid):
    """Key times on both grids (24 fps: every 1/6 s, 25 fps: every 1/5 s)."""
    times = [1.0, mid, 2.0]
    ref, _ = ib.fill(keyed(capture, context_times(30.0, until) + times))
    src = keyed(resample(capture, fps), context_times(fps, until) + times)
    out, rep = ib.fill(src)
    assert out.fps == fps and out.num_frames == src.num_frames
    k = src.keys
    assert np.array_equal(out.rotations[k], src.rotations[k]) and np.array_equal(out.positions[k], src.positions[k])
    worst = 0.0
    for s, b in gaps_of(k):
        b30 = int(round(b / fps * 30))
        r, p = sample_frames(ref.rotations[:b30 + 1], ref.positions[:b30 + 1], np.arange(s, b) / fps * 30)
        d = np.linalg.norm(world(r, p, ref.skeleton.parents) - world(out.slice(s, b)), axis=-1)
        worst = max(worst, float(d.max()))
    # a rate bug (the context on source frames instead of the model grid) puts it 8-19 cm off; what is left is the
    # context resampled from other frames: at 24 fps 0.65 cm with the default (a knee; 0.17 cm with the one-stream
    # rmi-bandai-cmu-vel, which carries less of the context's velocity on), at 25 fps 0.06, at 60 / 120 fps 0.000
    bound = 1.0 if fps == 24.0 else 0.5
    assert worst < bound, f"{fps} fps fill is {worst:.3f} cm from the 30 fps fill"
    edges = [until] + times
    assert [g.model_frames for g in rep.gaps] == [int(round((tb - ta) * 30)) - 1 for ta, tb in zip(edges, edges[1:])]


def test_ntsc_rate_is_filled_on_its_own_frames(capture, ib):
    """29.97 fps: a one-second-ish gap is 30.03 model frames, so the grid is the clip's own
    frames (stretched 0.1 %): the fill equals the 30 fps fill of the same frames, and the
    output keeps 29.97 fps."""
    keys = context_times(30.0, 1 / 3) + [1.0, 2.0]
    ref, _ = ib.fill(keyed(capture, keys))
    ntsc = keyed(capture, keys).copy(fps=NTSC)
    out, _ = ib.fill(ntsc)
    assert out.fps == NTSC
    assert np.array_equal(out.rotations, ref.rotations) and np.array_equal(out.positions, ref.positions)


@pytest.mark.parametrize("fps", [24.0, 120.0])
def test_keys_between_30fps_frames_come_back_exactly(capture, ib, fps):
    """Keys at 0.25 s and 0.75 s (between 30 fps frames) stay where they were authored,
    bit for bit; the frames between them are generated (not held)."""
    src = resample(capture, fps)
    times = context_times(fps, 0.25) + [0.75, 0.75 + 2 / fps, 1.5]     # and a gap too short for the model
    src = keyed(src, times)
    out, rep = ib.fill(src)
    k = src.keys
    assert np.array_equal(out.rotations[k], src.rotations[k]) and np.array_equal(out.positions[k], src.positions[k])
    assert rep.gaps[0].model_frames == 14
    a, b = int(0.25 * fps), int(0.75 * fps)
    moved = np.linalg.norm(np.diff(world(out)[a:b + 1, 0], axis=0), axis=-1)
    assert (moved > 0.05).all()                                          # the hips move on every frame
    if fps == 120.0:
        assert rep.interpolated == [(b + 1, b + 1)]


def test_bad_frame_rates_refused(capture, ib):
    for bad in (0.0, -24.0, float("nan")):
        c = capture.copy()
        c.fps = bad
        with pytest.raises(InputError, match="frame rate"):
            ib.fill(c)
        with pytest.raises(InputError, match="frame rate"):
            resample(capture, bad)


# ---------------------------------------------------------------- through the files

def _key_times(path, clip):
    """Authored key times in seconds as the file stores them."""
    fam = formats.family(path)
    k = np.flatnonzero(clip.keys)
    if fam == "usd":
        from pxr import Usd
        stage = Usd.Stage.Open(str(path))
        prim = stage.GetPrimAtPath(clip.meta["animation_path"])
        tc = np.asarray(list(prim.GetCustomDataByKey("usdinbetween:keyTimeCodes")), dtype=np.float64)
        return tc / stage.GetTimeCodesPerSecond()
    if fam == "gltf":
        from usdinbetween.interchange import gltf
        doc = gltf._load(path)
        anim = doc.gltf["animations"][clip.meta["animation"]]
        t = gltf._accessor(doc, anim["samplers"][0]["input"], "times")[:, 0]
        return t[k]
    return k / clip.fps


@pytest.mark.parametrize("ext", [".bvh", ".usda", ".glb"])
@pytest.mark.parametrize("fps", RATES)
def test_fill_command_keeps_the_source_rate_and_key_times(tmp_path, capture, ext, fps):
    src_clip = resample(capture, fps)
    times = context_times(fps, 1 / 3) + [round(0.75 * fps) / fps, round(1.5 * fps) / fps]   # mostly off the 30 fps grid
    src_clip = keyed(src_clip, times)
    src_clip.name = "walk"
    src = tmp_path / f"walk{ext}"
    formats.write_clip(src_clip, src)
    inp = formats.read_clip(src)
    out = tmp_path / f"filled{ext}"
    args = [str(src), "-o", str(out)]
    if ext == ".bvh":
        args += ["--keys", ",".join(str(int(i)) for i in np.flatnonzero(src_clip.keys))]
        inp.keys = src_clip.keys.copy()
    assert cli.main(args) == 0
    got = formats.read_clip(out)
    if ext == ".bvh":
        got.keys = inp.keys.copy()        # BVH stores no keys
    assert got.fps == inp.fps == pytest.approx(fps, rel=1e-12) and got.num_frames == inp.num_frames
    k = inp.keys
    assert np.array_equal(got.keys, k)
    assert np.abs(got.rotations[k] - inp.rotations[k]).max() < 1e-5
    assert np.abs(got.positions[k] - inp.positions[k]).max() < 1e-5
    assert np.abs(_key_times(out, got) - _key_times(src, inp)).max() < 1e-5
    assert np.abs(_key_times(out, got) - np.asarray(times)).max() < 1e-5
    gen = ~k
    assert np.linalg.norm(world(got)[gen] - world(inp)[gen], axis=-1).max() > 1.0   # generated, not copied
    if fps in (24.0, NTSC) and ext == ".usda":
        from test_usd import validation_errors
        assert validation_errors(out) == []
    if fps in (24.0, NTSC) and ext == ".glb":
        from test_gltf import assert_valid
        assert_valid(out)


def test_transition_and_preview_at_24fps(tmp_path, capture, capsys):
    c24 = resample(capture, 24.0)
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    formats.write_clip(c24.slice(0, 20), a)
    formats.write_clip(c24.slice(24, 48), b)
    out = tmp_path / "ab.bvh"
    assert cli.main(["transition", str(a), str(b), "--frames", "12", "-o", str(out)]) == 0
    got = formats.read_clip(out)
    A = formats.read_clip(a)
    assert got.fps == 24.0 and got.num_frames == 20 + 12 + 24
    assert np.abs(got.rotations[:20] - A.rotations).max() < 1e-5
    usd = tmp_path / "ab.usda"                                  # convert keeps the rate and time codes
    assert cli.main(["convert", str(out), str(usd)]) == 0
    conv = formats.read_clip(usd)
    assert conv.fps == 24.0 and conv.num_frames == got.num_frames and conv.meta["timeCodesPerSecond"] == 24.0
    assert cli.main(["convert", str(out), str(tmp_path / "ab30.bvh"), "--fps", "30"]) == 0
    assert read_bvh(tmp_path / "ab30.bvh").fps == 30.0
    png = tmp_path / "ab.png"
    assert cli.main(["preview", str(out), "-o", str(png), "--frames", "3"]) == 0
    assert png.stat().st_size > 1000
