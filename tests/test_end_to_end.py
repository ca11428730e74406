"""``usdinbetween FILE`` end to end on engine rigs: a UE5-named rig in an A-pose rest
(USD) and a Mixamo-named rig in a T-pose rest (glTF), both written here from the held-out
Bandai walk shipped in samples/. The filled motion, mapped back onto LaFAN1, is compared
with the held-out ground truth and must beat interpolation on global positions. Output
files must satisfy pxr.UsdValidation / the Khronos validator; inputs stay byte-identical."""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import formats, quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import RigMap
from usdinbetween.runtime.cli import main
from usdinbetween.runtime.stepper import default_model_path

from rigs import mixamo_rig, ue5_rig

TESTS = Path(__file__).resolve().parent
WALK = TESTS.parent / "samples" / "walk_lafan1.bvh"


@pytest.fixture(scope="module")
def model():
    p = default_model_path()
    if not p.is_file():
        pytest.skip(f"no default model installed at {p}")
    return p


def keys_every_second(T):
    k = np.zeros(T, bool)
    k[:10] = True
    k[40::30] = True
    k[-1] = True
    return k


def interpolate_gaps(clip):
    """SLERP local rotations and LERP the root between keys (the interpolation baseline)."""
    out = clip.copy()
    kidx = np.flatnonzero(clip.keys)
    for a, b in zip(kidx[:-1], kidx[1:]):
        if b - a > 1:
            t = ((np.arange(a + 1, b) - a) / (b - a))[:, None]
            out.rotations[a + 1:b] = quat.slerp(clip.rotations[a][None], clip.rotations[b][None], t)
            out.positions[a + 1:b] = (1 - t[..., None]) * clip.positions[a] + t[..., None] * clip.positions[b]
    return out


@pytest.mark.parametrize("make,ext,preset", [(lambda r: ue5_rig(r, a_pose=40.0), ".usda", "ue5"),
                                              (lambda r: mixamo_rig(r), ".glb", "mixamo")])
def test_engine_rig_filled_beats_interpolation(tmp_path, model, make, ext, preset, capsys):
    gt_lafan = read_bvh(WALK)
    rig = make(np.random.default_rng(7))
    rm = RigMap.build(rig, None)
    assert rm.preset == preset
    gt_rig = rm.from_lafan1(gt_lafan)
    gt_rig.keys = keys_every_second(gt_rig.num_frames)
    src = tmp_path / f"character{ext}"
    formats.write_clip(gt_rig, src)
    before = src.read_bytes()
    out = tmp_path / f"character.inbetween{ext}"
    assert main([str(src)]) == 0
    assert src.read_bytes() == before
    filled = formats.read_clip(out)
    assert filled.skeleton.names == rig.names
    keys = gt_rig.keys
    assert np.array_equal(filled.keys, keys)
    assert np.abs(np.abs(quat.dot(filled.rotations[keys], gt_rig.rotations[keys])) - 1).max() < 1e-5
    # compare on LaFAN1, gap frames only
    _, p_gt = clip_fk(gt_lafan)
    _, p_fill = clip_fk(rm.to_lafan1(filled))
    _, p_int = clip_fk(rm.to_lafan1(interpolate_gaps(gt_rig)))
    gap = ~keys
    e_fill = np.linalg.norm(p_fill[gap] - p_gt[gap], axis=-1).mean()
    e_int = np.linalg.norm(p_int[gap] - p_gt[gap], axis=-1).mean()
    print(f"{preset}: mean joint position error on gap frames: model {e_fill:.2f} cm, interpolation {e_int:.2f} cm")
    assert e_fill < e_int


def test_usd_output_validates(tmp_path, model):
    from pxr import Usd, UsdSkel, UsdValidation
    src = tmp_path / "stage.usda"
    shutil.copy(TESTS.parent / "samples" / "stage.usda", src)
    assert main([str(src)]) == 0
    out = tmp_path / "stage.inbetween.usda"
    stage = Usd.Stage.Open(str(out))
    reg = UsdValidation.ValidationRegistry()
    errors = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators()).Validate(stage)
    assert [e.GetMessage() for e in errors] == []
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    ok, why = UsdSkel.Topology(skel.GetJointsAttr().Get()).Validate()
    assert ok, why
    clip = formats.read_clip(out)
    assert clip.num_frames == formats.read_clip(src).num_frames


def test_glb_output_validates(tmp_path, model):
    node = shutil.which("node")
    script = TESTS / "gltf_validate.mjs"
    if not node or not (TESTS / "node_modules" / "gltf-validator").exists():
        pytest.skip("Node.js or the npm package gltf-validator is missing (npm install --prefix tests)")
    src = tmp_path / "stage.glb"
    shutil.copy(TESTS.parent / "samples" / "stage.glb", src)
    assert main([str(src), "--variations", "2", "--sigma", "0.5", "--seed", "1"]) == 0
    r = subprocess.run([node, str(script), str(tmp_path / "stage.inbetween.glb")], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_usd_in_gltf_out(tmp_path, model):
    src = tmp_path / "stage.usda"
    shutil.copy(TESTS.parent / "samples" / "stage.usda", src)
    out = tmp_path / "out.glb"
    assert main([str(src), "-o", str(out)]) == 0
    c = formats.read_clip(out)
    assert c.num_frames == formats.read_clip(src).num_frames


def test_output_equal_to_input_refused(tmp_path, model, capsys):
    src = tmp_path / "stage.usda"
    shutil.copy(TESTS.parent / "samples" / "stage.usda", src)
    before = src.read_bytes()
    assert main([str(src), "-o", str(src)]) == 2
    assert src.read_bytes() == before


def test_disk_full_while_writing_keeps_previous_file(tmp_path, model, monkeypatch, capsys):
    import errno
    from usdinbetween.interchange import fileio
    src = tmp_path / "stage.usda"
    shutil.copy(TESTS.parent / "samples" / "stage.usda", src)
    out = tmp_path / "stage.inbetween.usda"
    out.write_text("previous")

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(out))
    monkeypatch.setattr(fileio.os, "replace", full)
    assert main([str(src)]) == 2
    err = capsys.readouterr().err
    assert "No space left" in err and err.count("\n") == 1
    assert out.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stage.inbetween.usda", "stage.usda"]


def test_transition_between_two_clips(tmp_path, model):
    from usdinbetween.interchange.bvh import write_bvh
    walk = read_bvh(WALK)
    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    write_bvh(walk.slice(0, 80), a)
    write_bvh(walk.slice(120, 200), b)
    out = tmp_path / "ab.bvh"
    assert main(["transition", str(a), str(b), "--frames", "30", "-o", str(out)]) == 0
    ab = read_bvh(out)
    assert ab.num_frames == 80 + 30 + 80
    # clip A is kept exactly, the transition leaves A's last frame and lands on B's (moved) first frame
    assert np.abs(np.abs(quat.dot(ab.rotations[:80], walk.rotations[:80])) - 1).max() < 1e-5
    _, p = clip_fk(ab)
    _, pw = clip_fk(walk)
    fastest = np.linalg.norm(np.diff(pw, axis=0), axis=-1).max()      # fastest joint of the capture, cm/frame
    step = np.linalg.norm(np.diff(p[75:115], axis=0), axis=-1).max()
    assert np.isfinite(p).all() and step < 1.5 * fastest
    only = tmp_path / "only.bvh"
    assert main(["transition", str(a), str(b), "--frames", "30", "-o", str(only), "--only-transition"]) == 0
    assert read_bvh(only).num_frames == 32


def test_transition_at_24_fps_runs_into_the_key_at_its_speed(model):
    # at a film rate the gap is generated on the model's 30 fps grid and resampled; B's first
    # frame is followed by B's own, so the blend matches B's velocity there: the root enters B at
    # the speed it leaves it (within 10 %), and no joint changes speed at the key by more than the
    # capture ever does from one frame to the next
    from usdinbetween.interchange.resample import resample
    from usdinbetween.runtime.cli import transition_clip
    from usdinbetween.runtime.inbetween import Inbetweener
    walk = resample(read_bvh(WALK), 24.0)
    ab = transition_clip(walk.slice(0, 64), walk.slice(96, 160), 24, Inbetweener(model))
    k = 64 + 24                                                       # B's first frame
    p = ab.positions[:, 0]
    v_in, v_out = p[k] - p[k - 1], p[k + 1] - p[k]
    assert np.linalg.norm(v_in - v_out) < 0.1 * np.linalg.norm(v_out)
    _, g = clip_fk(ab)
    _, gw = clip_fk(walk)
    change = np.abs(np.linalg.norm(g[k + 1] - g[k], axis=-1) - np.linalg.norm(g[k] - g[k - 1], axis=-1)).max()
    capture = np.abs(np.diff(np.linalg.norm(np.diff(gw, axis=0), axis=-1), axis=0)).max()
    assert change < capture
