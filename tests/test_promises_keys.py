"""The README's promises about keys, gaps, variations and foot locking, through the
command line, checked against expectations written from outside the code:

- authored keys come out bit for bit (rotations to 1e-6, translations to 1e-6 cm) through
  ``fill`` (USD, glTF, glb, BVH; LaFAN1 and engine rigs; with variations) and
  ``transition``;
- every gap longer than one frame is filled, a one-frame gap included;
- ``--keys`` strides (every N-th frame from frame 0, and the last) and lists (``0-9,40``);
- ``--variations K`` writes K different animations, variation k being the single fill with
  seed ``seed + k``;
- foot locking changes the output where contacts are predicted and reduces the sliding of
  the foot joints, measured here by plain forward kinematics.

Non-key frames of the inputs hold a far-away pose, so a frame left unfilled is obvious.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import formats, quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.runtime.cli import main
from usdinbetween.runtime.stepper import default_model_path

from rigs import ue5_rig

TESTS = Path(__file__).resolve().parent
SAMPLES = TESTS.parent / "samples"
WALK = SAMPLES / "walk_lafan1.bvh"
ROT_TOL = 1e-6      # quaternion components (sign-aligned)
POS_TOL = 1e-6      # cm


@pytest.fixture(scope="module")
def model():
    p = default_model_path()
    if not p.is_file():
        pytest.skip(f"no default model installed at {p}")
    return str(p)


def run(*args) -> int:
    return main([str(a) for a in args])


def rot_diff(a, b):
    """Largest component difference of two quaternion arrays, each pair sign-aligned."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    s = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return float(np.abs(a - s * b).max())


def assert_keys_exact(out, src, frames, float32=False):
    """Key frames equal. ``float32``: the output stores float32 in metres (glTF
    accessors) while the input's values may be JSON doubles: one float32 rounding allowed."""
    frames = np.asarray(frames)
    assert out.skeleton.names == src.skeleton.names
    assert rot_diff(out.rotations[frames], src.rotations[frames]) < ROT_TOL
    tol = POS_TOL + (np.abs(src.positions[frames]) * 2.0 ** -23 if float32 else 0.0)
    assert np.all(np.abs(out.positions[frames] - src.positions[frames]) < tol)


def far_pose(clip, keys):
    """The clip with every non-key frame replaced by an identity pose 3 m above the origin."""
    c = clip.copy()
    gap = ~np.asarray(keys, bool)
    c.rotations[gap] = quat.identity(c.rotations.shape[1:-1])
    c.positions[gap, 0] = [0.0, 300.0, 0.0]
    return c


def read_result(path, k=None):
    """The filled clip of an output: it replaces its sparse source under the source's own
    name (the samples' ``walk``); glTF variations k > 0 are added as ``walk_<k>``; USD and
    BVH are read through their binding / their one clip."""
    if Path(path).suffix in (".glb", ".gltf") and k:
        names, _ = formats.list_animations(path)
        return formats.read_clip(path, animation=f"{names[0]}_{k}")
    return formats.read_clip(path)


def walk(T=120):
    return read_bvh(WALK).slice(0, T)


def filled_between(out, src_positions, keys):
    """Every non-key frame's root lies near the segment between the surrounding keys' roots
    (within 60 cm: a step of walking), i.e. it was generated, not left as the input."""
    k = np.flatnonzero(keys)
    root = out.positions[:, 0]
    for a, b in zip(k[:-1], k[1:]):
        for t in range(a + 1, b):
            lo = np.minimum(src_positions[a, 0], src_positions[b, 0]) - 60
            hi = np.maximum(src_positions[a, 0], src_positions[b, 0]) + 60
            assert np.all(root[t] > lo) and np.all(root[t] < hi), (t, root[t], lo, hi)


# --------------------------------------------------------------- keys bit for bit

@pytest.mark.parametrize("sample,ext", [("stage.usda", ".usda"), ("stage.usda", ".usdc"), ("stage.glb", ".glb"),
                                        ("stage.glb", ".gltf")])
def test_fill_keeps_authored_keys_bit_for_bit(tmp_path, model, sample, ext):
    src = tmp_path / ("in" + ext)
    if Path(sample).suffix == ext:
        shutil.copy(SAMPLES / sample, src)
    else:
        formats.write_clip(formats.read_clip(SAMPLES / sample), src)
    clip = formats.read_clip(src)
    keys = np.flatnonzero(clip.keys)
    assert 1 < len(keys) < clip.num_frames
    out = tmp_path / ("out" + ext)
    assert run(src, "-o", out, "--model", model) == 0
    res = read_result(out)
    assert res.num_frames == clip.num_frames
    assert_keys_exact(res, clip, keys, float32=ext in (".glb", ".gltf"))
    # the gaps were generated: the frames between keys are not the input's frames
    gap = ~clip.keys
    assert rot_diff(res.rotations[gap], clip.rotations[gap]) > 1e-3


@pytest.mark.parametrize("rig", ["lafan1", "ue5"])
def test_bvh_fill_keeps_keys_and_fills_every_gap(tmp_path, model, rig):
    lafan = walk(110)
    keys = np.zeros(lafan.num_frames, bool)
    keys[[*range(10), 11, 40, 41, 43, 70, 109]] = True        # one-frame gaps at 10 and 42
    if rig == "ue5":
        from usdinbetween.interchange.rigmap import RigMap
        clip = RigMap.build(ue5_rig(np.random.default_rng(3), a_pose=40.0), None).from_lafan1(lafan)
    else:
        clip = lafan
    src_clip = far_pose(clip, keys)
    src = tmp_path / "take.bvh"
    write_bvh(src_clip, src)
    src_clip = read_bvh(src)
    out = tmp_path / "take.filled.bvh"
    assert run(src, "-o", out, "--model", model, "--keys", "0-9,11,40-41,43,70,109") == 0
    res = read_bvh(out)
    assert_keys_exact(res, src_clip, np.flatnonzero(keys))
    filled_between(res, src_clip.positions, keys)
    # the one-frame gaps are filled: no far-away pose, close to the mean of the neighbours
    for t in (10, 42):
        mid = 0.5 * (src_clip.positions[t - 1, 0] + src_clip.positions[t + 1, 0])
        assert np.linalg.norm(res.positions[t, 0] - mid) < 10.0, t


def test_variations_keep_keys(tmp_path, model):
    src = tmp_path / "stage.glb"
    shutil.copy(SAMPLES / "stage.glb", src)
    clip = formats.read_clip(src)
    out = tmp_path / "v.glb"
    assert run(src, "-o", out, "--model", model, "--variations", "2", "--seed", "3") == 0
    for k in range(2):
        assert_keys_exact(read_result(out, k), clip, np.flatnonzero(clip.keys), float32=True)


@pytest.mark.parametrize("align", [True, False])
def test_transition_keeps_both_clips(tmp_path, model, align):
    w = read_bvh(WALK)
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    write_bvh(w.slice(0, 50), a)
    write_bvh(w.slice(120, 170), b)
    A, B = read_bvh(a), read_bvh(b)
    out = tmp_path / "ab.bvh"
    assert run("transition", a, b, "--frames", "20", "-o", out, "--model", model,
               *([] if align else ["--no-align"])) == 0
    ab = read_bvh(out)
    assert ab.num_frames == 50 + 20 + 50
    assert_keys_exact(ab, A, np.arange(50))
    tail = ab.slice(70, 120)
    if align:   # B moved to continue A: its joints' own motion is kept, the root may turn and move
        assert rot_diff(tail.rotations[:, 1:], B.rotations[:, 1:]) < ROT_TOL
        assert float(np.abs(tail.positions[:, 1:] - B.positions[:, 1:]).max()) < POS_TOL
        d = tail.positions[:, 0] - tail.positions[:1, 0]
        dB = B.positions[:, 0] - B.positions[:1, 0]
        assert np.allclose(np.linalg.norm(d[:, [0, 2]], axis=-1), np.linalg.norm(dB[:, [0, 2]], axis=-1), atol=1e-4)
    else:
        assert_keys_exact(tail, B, np.arange(50))


# --------------------------------------------------------------- --keys

@pytest.mark.parametrize("spec,expected", [("30", [0, 30, 60, 90, 99]), ("0-9,40,70,99", [*range(10), 40, 70, 99]),
                                           ("25", [0, 25, 50, 75, 99])])
def test_keys_option(tmp_path, model, spec, expected):
    clip = walk(100)
    keys = np.zeros(100, bool)
    keys[expected] = True
    src = tmp_path / "k.bvh"
    write_bvh(far_pose(clip, keys), src)
    src_clip = read_bvh(src)
    out = tmp_path / "k.out.bvh"
    assert run(src, "-o", out, "--model", model, "--keys", spec) == 0
    res = read_bvh(out)
    assert_keys_exact(res, src_clip, expected)
    filled_between(res, src_clip.positions, keys)


def test_keys_option_refuses_bad_specs(tmp_path, model, capsys):
    src = tmp_path / "k.bvh"
    write_bvh(walk(50), src)
    for spec in ("0", "-3", "5-2", "0,50", "a,b"):
        assert run(src, "-o", tmp_path / "x.bvh", "--model", model, "--keys", spec) == 2, spec
        err = capsys.readouterr().err
        assert "k.bvh" in err and err.count("\n") == 1
    assert not (tmp_path / "x.bvh").exists()


# --------------------------------------------------------------- --variations

def test_variations_are_the_fills_with_consecutive_seeds(tmp_path, model):
    src = tmp_path / "stage.glb"
    shutil.copy(SAMPLES / "stage.glb", src)
    out = tmp_path / "v.glb"
    K, seed = 3, 5
    assert run(src, "-o", out, "--model", model, "--variations", K, "--seed", seed, "--sigma", "0.5") == 0
    alts = [read_result(out, k) for k in range(K)]
    gap = ~formats.read_clip(src).keys
    for i in range(K):
        for j in range(i + 1, K):
            assert rot_diff(alts[i].rotations[gap], alts[j].rotations[gap]) > 1e-3, (i, j)
    for k in (0, K - 1):
        one = tmp_path / f"one{k}.glb"
        assert run(src, "-o", one, "--model", model, "--seed", seed + k, "--sigma", "0.5") == 0
        c = read_result(one)
        assert rot_diff(c.rotations, alts[k].rotations) < 1e-5, k
        assert float(np.abs(c.positions - alts[k].positions).max()) < 1e-4, k


def test_usd_variations_are_different(tmp_path, model):
    from pxr import Usd, UsdSkel
    src = tmp_path / "stage.usda"
    shutil.copy(SAMPLES / "stage.usda", src)
    out = tmp_path / "v.usda"
    assert run(src, "-o", out, "--model", model, "--variations", "2", "--seed", "0") == 0
    stage = Usd.Stage.Open(str(out))
    skel = stage.GetPrimAtPath("/Character/Skeleton")
    vs = skel.GetVariantSets().GetVariantSet("clip")
    names = vs.GetVariantNames()
    assert len(names) == 2
    rots = []
    for n in names:
        vs.SetVariantSelection(n)
        binding = UsdSkel.BindingAPI(skel)
        src_prim = stage.GetPrimAtPath(binding.GetAnimationSourceRel().GetTargets()[0])
        a = UsdSkel.Animation(src_prim)
        times = a.GetRotationsAttr().GetTimeSamples()
        rots.append(np.array([np.array(a.GetRotationsAttr().Get(t)) for t in times], float))
    assert rots[0].shape == rots[1].shape
    assert np.abs(rots[0] - rots[1]).max() > 1e-3


# --------------------------------------------------------------- foot locking

def test_foot_lock_changes_the_output_and_reduces_sliding(tmp_path, model):
    from usdinbetween.runtime.inbetween import Inbetweener
    clip = read_bvh(WALK).slice(0, 160)
    keys = np.zeros(160, bool)
    keys[:10] = True
    keys[[50, 90, 130, 159]] = True
    clip.keys = keys
    ib = Inbetweener(model)
    with_ik, _ = ib.fill(clip, foot_ik=True)
    without, _ = ib.fill(clip, foot_ik=False)
    gap = ~keys
    assert rot_diff(with_ik.rotations[gap], without.rotations[gap]) > 1e-3
    # contacts as the in-betweener holds them: the model's predictions, from its own steps (stepper outputs) ...
    st = ib.stepper
    cons = np.zeros((160, 4), bool)
    k = np.flatnonzero(keys)
    for a, b in zip(k[:-1], k[1:]):
        if b - a > 1:
            lo = max(0, a - 9)
            h = st.start(clip.rotations[lo:a + 1], clip.positions[lo:a + 1, 0], clip.rotations[b],
                         clip.positions[b, 0], b - a - 1)
            _, _, c = st.generate(h)
            cons[a + 1:b] = np.asarray(c) > 0.5
    # ... or held by the in-betweener because they are low and nearly still (footik.planted)
    from usdinbetween.runtime import footik
    cons |= footik.planted(clip_fk(without)[1]) > 0.5
    # ... and the foot and toe joints' motion during those contacts, by plain FK
    feet = [clip.skeleton.index(n) for n in ("LeftFoot", "LeftToe", "RightFoot", "RightToe")]

    def sliding(c):
        _, p = clip_fk(c)
        p = p[:, feet]
        d = np.linalg.norm(np.diff(p[..., [0, 2]], axis=0), axis=-1)      # horizontal motion per frame
        both = cons[1:] & cons[:-1] & gap[1:, None] & gap[:-1, None]
        return d[both].mean(), int(both.sum())

    s_ik, n = sliding(with_ik)
    s_no, _ = sliding(without)
    assert n >= 10
    print(f"foot sliding on {n} predicted-contact frames: {s_no:.3f} -> {s_ik:.3f} cm/frame")
    assert s_ik < 0.6 * s_no, (s_ik, s_no)
    # joints above the legs are untouched by the lock (in the first gap: later gaps see the
    # locked frames as context)
    legs = {clip.skeleton.index(n) for n in ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe", "RightUpLeg", "RightLeg",
                                             "RightFoot", "RightToe")}
    rest = [j for j in range(1, 22) if j not in legs]
    assert rot_diff(with_ik.rotations[:50, rest], without.rotations[:50, rest]) < 1e-5
