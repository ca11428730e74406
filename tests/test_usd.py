"""UsdSkel reader/writer: round trips, validators, templates, variants, bad input."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt  # noqa: E402

from usdinbetween.interchange import quat  # noqa: E402
from usdinbetween.interchange.clip import Clip  # noqa: E402
from usdinbetween.interchange.errors import InputError  # noqa: E402
from usdinbetween.interchange.kinematics import fk  # noqa: E402
from usdinbetween.interchange.skeleton import Skeleton  # noqa: E402
from usdinbetween.interchange.usd import read_usd, write_usd  # noqa: E402

from clipcheck import POS_TOL, ROT_TOL, assert_same_clip, rot_error  # noqa: E402


def synthetic_clip(T: int = 24, seed: int = 0, rest: bool = True) -> Clip:
    """A small rig: branching hierarchy, a name USD cannot use as a path element,
    non-identity rest rotations, animated translations on a non-root joint."""
    rng = np.random.default_rng(seed)
    names = ["Hips", "Spine", "Chest", "Head", "Left:UpLeg", "LeftLeg", "RightUpLeg", "RightLeg", "LeftArm"]
    parents = [-1, 0, 1, 2, 0, 4, 0, 6, 2]
    offsets = rng.normal(size=(9, 3)) * 10.0
    offsets[0] = [0.0, 95.0, 0.0]
    rest_rot = quat.normalize(rng.normal(size=(9, 4))) if rest else None
    skel = Skeleton(names, parents, offsets, rest_rotations=rest_rot, name="Synth")
    rot = quat.unroll(quat.normalize(rng.normal(size=(T, 9, 4))), axis=0)
    pos = np.repeat(offsets[None], T, axis=0)
    pos[:, 0] += np.cumsum(rng.normal(size=(T, 3)), axis=0) * 3.0
    pos[:, 8] += rng.normal(size=(T, 3))
    keys = np.zeros(T, dtype=bool)
    keys[[0, 1, 2, T // 2, T - 2, T - 1]] = True
    return Clip(skel, rot, pos, fps=30.0, keys=keys, name="synthetic")


def validation_errors(path) -> list:
    stage = Usd.Stage.Open(str(path))
    reg = UsdValidation.ValidationRegistry()
    errs = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators()).Validate(stage)
    return [(e.GetName(), e.GetMessage()) for e in errs]


def check_stage(path, frames: int):
    """Opens, validates, has a valid topology, rest and bind poses, one sample per frame."""
    assert validation_errors(path) == []
    stage = Usd.Stage.Open(str(path))
    assert not stage.GetCompositionErrors()
    assert UsdGeom.GetStageUpAxis(stage) in ("Y", "Z")
    assert stage.GetRootLayer().HasDefaultPrim()
    skels = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    assert len(skels) == 1
    cache = UsdSkel.Cache()
    root = UsdSkel.Root.Find(skels[0])
    assert root
    cache.Populate(root, Usd.PrimDefaultPredicate)
    sq = cache.GetSkelQuery(UsdSkel.Skeleton(skels[0]))
    assert sq and sq.HasRestPose() and sq.HasBindPose()
    ok, why = sq.GetTopology().Validate()
    assert ok, why
    anim = UsdSkel.Animation(sq.GetAnimQuery().GetPrim())
    J = len(anim.GetJointsAttr().Get())
    assert len(anim.GetRotationsAttr().GetTimeSamples()) == frames
    assert len(anim.GetTranslationsAttr().GetTimeSamples()) == frames
    assert anim.GetScalesAttr().GetNumTimeSamples() == 0 and len(anim.GetScalesAttr().Get()) == J
    assert len(anim.GetTransforms(Usd.TimeCode(stage.GetStartTimeCode()))) == J
    return stage


@pytest.mark.parametrize("ext", [".usda", ".usdc"])
def test_round_trip_standalone(tmp_path, ext):
    clip = synthetic_clip()
    out = tmp_path / f"clip{ext}"
    write_usd(clip, out)
    stage = check_stage(out, clip.num_frames)
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetFramesPerSecond() == 30
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    back = read_usd(out)
    assert_same_clip(clip, back)
    assert back.meta["skeleton_path"] == "/Synth/Skeleton"
    assert back.meta["animation_path"] == "/Synth/Skeleton/inbetween"
    # The joint USD cannot spell as a path element keeps its name through jointNames.
    assert "Left:UpLeg" in back.skeleton.names


def test_keys_from_time_samples(tmp_path):
    """Without our customData the authored time samples are the keys (sparse samples
    between them are interpolated by USD)."""
    clip = synthetic_clip(T=11)
    out = tmp_path / "sparse.usda"
    write_usd(clip, out)
    layer = Sdf.Layer.FindOrOpen(str(out))
    anim_path = Sdf.Path("/Synth/Skeleton/inbetween")
    spec = layer.GetPrimAtPath(anim_path)
    spec.ClearInfo("customData")
    for attr in ("rotations", "translations"):
        p = anim_path.AppendProperty(attr)
        for t in range(11):
            if t not in (0, 4, 10):
                layer.EraseTimeSample(p, t)
    layer.Save()
    back = read_usd(out)
    assert back.num_frames == 11
    assert np.nonzero(back.keys)[0].tolist() == [0, 4, 10]
    assert rot_error(back.rotations[[0, 4, 10]], clip.rotations[[0, 4, 10]]) < ROT_TOL
    mid = quat.slerp(clip.rotations[0], clip.rotations[4], 0.5)
    assert rot_error(back.rotations[2], mid) < 1e-4


def make_template(path: Path, up: str = "Y", mpu: float = 0.01, xform=None, multi_root=False) -> None:
    """A stage with a skinned mesh, a Skeleton and its own animation (12 frames from
    time code 1), built with pxr."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    UsdGeom.SetStageMetersPerUnit(stage, mpu)
    stage.SetTimeCodesPerSecond(30)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(12)
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    if xform is not None:
        UsdGeom.Xformable(root).AddTransformOp().Set(Gf.Matrix4d(*xform))
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    tokens = ["Hips", "Hips/Spine", "Hips/Spine/Head"] + (["Prop"] if multi_root else [])
    J = len(tokens)
    skel.CreateJointsAttr(tokens)
    rng = np.random.default_rng(5)
    rest_t = rng.normal(size=(J, 3))
    rest_q = quat.normalize(rng.normal(size=(J, 4)))
    m = np.zeros((J, 4, 4))
    m[:, :3, :3] = np.swapaxes(quat.to_matrix(rest_q), 1, 2)
    m[:, 3, :3] = rest_t
    m[:, 3, 3] = 1
    rest = Vt.Matrix4dArray.FromNumpy(m)
    skel.CreateRestTransformsAttr(rest)
    skel.CreateBindTransformsAttr(UsdSkel.ConcatJointTransforms(UsdSkel.Topology(tokens), rest))
    anim = UsdSkel.Animation.Define(stage, "/Char/Anim")
    anim.CreateJointsAttr(tokens)
    rot = quat.normalize(rng.normal(size=(12, J, 4)))
    tr = rest_t[None] + rng.normal(size=(12, J, 3)) * 0.1
    for f in range(12):
        anim.CreateTranslationsAttr().Set(Vt.Vec3fArray.FromNumpy(tr[f].astype(np.float32)), f + 1)
        qx = np.concatenate([rot[f, :, 1:], rot[f, :, :1]], axis=1).astype(np.float32)
        anim.CreateRotationsAttr().Set(Vt.QuatfArray.FromNumpy(qx), f + 1)
    anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((J, 3), np.float16)))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPrim().GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Char/Body")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    mesh.CreateExtentAttr([(0, 0, 0), (1, 1, 0)])
    b = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    b.CreateSkeletonRel().SetTargets([skel.GetPrim().GetPath()])
    b.CreateJointIndicesPrimvar(False, 1).Set([0, 1, 2])
    b.CreateJointWeightsPrimvar(False, 1).Set([1.0, 1.0, 1.0])
    b.CreateGeomBindTransformAttr(Gf.Matrix4d(1))
    stage.GetRootLayer().Save()


def raw_samples(path, anim_path, attr, t):
    stage = Usd.Stage.Open(str(path))
    return np.asarray(stage.GetPrimAtPath(anim_path).GetAttribute(attr).Get(t), dtype=np.float64)


def test_template_keeps_stage_and_overrides_animation(tmp_path):
    src = tmp_path / "char.usda"
    make_template(src)
    clip = read_usd(src)
    assert clip.num_frames == 12 and clip.meta["start_time_code"] == 1
    assert clip.meta["animation_path"] == "/Char/Anim"
    edited = clip.copy(rotations=clip.rotations[::-1].copy())
    out = tmp_path / "char.inbetween.usda"
    write_usd(edited, out, template=src)
    check_stage(out, 12)
    text = out.read_text()
    assert "./char.usda" in text and "Body" not in text  # the mesh comes from the template
    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/Char/Body").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/Char/Anim")  # the original animation is kept
    back = read_usd(out)
    assert back.meta["animation_path"] == "/Char/Skel/inbetween"
    assert_same_clip(edited, back)
    # The original animation is untouched.
    orig = read_usd(src)
    assert_same_clip(clip, orig)


def test_z_up_meters_and_xform(tmp_path):
    """Z-up, metersPerUnit 1, a transformed SkelRoot: read gives cm / Y up / world;
    writing back with the template restores the file's own values."""
    src = tmp_path / "zup.usda"
    xf = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), 30)) * Gf.Matrix4d().SetTranslate(Gf.Vec3d(1, 2, 3))
    flat = [xf[i][j] for i in range(4) for j in range(4)]
    make_template(src, up="Z", mpu=1.0, xform=flat)
    clip = read_usd(src)
    stage = Usd.Stage.Open(str(src))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Char")), Usd.PrimDefaultPredicate)
    sq = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Char/Skel")))
    world = np.asarray(sq.ComputeJointWorldTransforms(UsdGeom.XformCache(5)))[:, 3, :3]  # metres, Z up
    expected = np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1) * 100.0
    _, gpos = fk(clip.rotations[4], clip.positions[4], clip.skeleton.parents)
    assert np.abs(gpos - expected).max() < 1e-3
    out = tmp_path / "zup.out.usdc"
    write_usd(clip, out, template=src)
    s2 = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(s2) == "Z" and UsdGeom.GetStageMetersPerUnit(s2) == 1.0
    for attr in ("translations", "rotations"):
        a = raw_samples(src, "/Char/Anim", attr, 5)
        b = raw_samples(out, "/Char/Skel/inbetween", attr, 5)
        if attr == "rotations":
            assert rot_error(a, b) < ROT_TOL
        else:
            assert np.abs(a - b).max() < 1e-6
    assert_same_clip(clip, read_usd(out))


def test_multi_root_skeleton(tmp_path):
    src = tmp_path / "multi.usda"
    make_template(src, multi_root=True)
    clip = read_usd(src)
    assert clip.meta["synthetic_root"] and clip.skeleton.names[0] == "Skel"
    assert clip.skeleton.names[1:] == ["Hips", "Spine", "Head", "Prop"]
    assert clip.skeleton.parents.tolist() == [-1, 0, 1, 2, 0]
    out = tmp_path / "multi.out.usda"
    write_usd(clip, out, template=src)
    assert raw_samples(out, "/Char/Skel/inbetween", "rotations", 3).shape == (4, 4)
    assert_same_clip(clip, read_usd(out))


def test_rest_from_bind_and_sparse_animation(tmp_path):
    """No restTransforms: the rest pose comes from bindTransforms; joints the animation
    leaves out take it."""
    src = tmp_path / "bind.usda"
    make_template(src)
    stage = Usd.Stage.Open(str(src))
    stage.GetPrimAtPath("/Char/Skel").RemoveProperty("restTransforms")
    stage.GetRootLayer().Save()
    with pytest.warns(UserWarning, match="derived from bindTransforms"):
        full = read_usd(src)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Char/Anim"))
    anim.GetJointsAttr().Set(["Hips/Spine"])
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr()):
        for t in attr.GetTimeSamples():
            attr.Set(attr.Get(t)[1:2], t)
    anim.GetScalesAttr().Set(Vt.Vec3hArray.FromNumpy(np.ones((1, 3), np.float16)))
    stage.GetRootLayer().Save()
    with pytest.warns(UserWarning):
        sparse = read_usd(src)
    assert rot_error(sparse.rotations[:, 1], full.rotations[:, 1]) < ROT_TOL
    for j in (0, 2):
        assert rot_error(sparse.rotations[:, j], np.broadcast_to(full.skeleton.rest_rotations[j], (12, 4))) < ROT_TOL
        assert np.abs(sparse.positions[:, j] - full.skeleton.offsets[j]).max() < POS_TOL


def test_variations_variant_set(tmp_path):
    clip = synthetic_clip(T=10)
    var = [clip, clip.copy(rotations=clip.rotations[::-1].copy()), clip.copy(positions=clip.positions + 1.0)]
    out = tmp_path / "vars.usda"
    write_usd(clip, out, variations=var)
    check_stage(out, 10)
    stage = Usd.Stage.Open(str(out))
    vs = stage.GetPrimAtPath("/Synth/Skeleton").GetVariantSets().GetVariantSet("clip")
    assert vs.GetVariantNames() == ["inbetween_0", "inbetween_1", "inbetween_2"]
    assert vs.GetVariantSelection() == "inbetween_0"
    assert_same_clip(var[0], read_usd(out))
    for k in (1, 2):
        sel = tmp_path / f"sel{k}.usda"
        sel.write_text(f'#usda 1.0\n(\n    subLayers = [@./vars.usda@]\n    timeCodesPerSecond = 30\n)\n\n'
                       f'over "Synth"\n{{\n    over "Skeleton" (\n        variants = {{\n'
                       f'            string clip = "inbetween_{k}"\n        }}\n    )\n    {{\n    }}\n}}\n')
        assert_same_clip(var[k], read_usd(sel))


def test_usdz_input(tmp_path):
    from pxr import UsdUtils
    clip = synthetic_clip(T=5)
    c = tmp_path / "pkg.usdc"
    write_usd(clip, c)
    z = tmp_path / "pkg.usdz"
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(c)), str(z))
    assert_same_clip(clip, read_usd(z))
    with pytest.raises(InputError, match="usdz"):
        write_usd(clip, tmp_path / "out.usdz")


def test_near_unit_quaternions_normalised(tmp_path):
    clip = synthetic_clip(T=4)
    out = tmp_path / "q.usda"
    write_usd(clip, out)
    stage = Usd.Stage.Open(str(out))
    attr = stage.GetPrimAtPath("/Synth/Skeleton/inbetween").GetAttribute("rotations")
    q = np.asarray(attr.Get(2)) * 1.002
    attr.Set(Vt.QuatfArray.FromNumpy(q.astype(np.float32)), 2)
    stage.GetRootLayer().Save()
    back = read_usd(out)
    assert np.allclose(np.linalg.norm(back.rotations, axis=-1), 1.0)
    assert rot_error(back.rotations, clip.rotations) < ROT_TOL


# --- bad input ----------------------------------------------------------------------

def _stage_with(tmp_path, name, body: str) -> Path:
    p = tmp_path / name
    p.write_text("#usda 1.0\n(\n    metersPerUnit = 0.01\n    upAxis = \"Y\"\n)\n" + body)
    return p


def test_no_skeleton(tmp_path):
    p = _stage_with(tmp_path, "empty.usda", 'def Xform "World"\n{\n}\n')
    with pytest.raises(InputError, match="no UsdSkel Skeleton"):
        read_usd(p)


def test_several_skeletons(tmp_path):
    body = ('def SkelRoot "A"\n{\n    def Skeleton "S1"\n    {\n        uniform token[] joints = ["a"]\n'
            '        uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1))]\n    }\n'
            '    def Skeleton "S2"\n    {\n        uniform token[] joints = ["b"]\n'
            '        uniform matrix4d[] restTransforms = [((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1))]\n    }\n'
            '    def SkelAnimation "Anim"\n    {\n        uniform token[] joints = ["b"]\n'
            '        quatf[] rotations = [(1,0,0,0)]\n        float3[] translations = [(0,0,0)]\n    }\n}\n')
    p = _stage_with(tmp_path, "two.usda", body)
    with pytest.raises(InputError, match=r"2 Skeleton prims \(/A/S1, /A/S2\); choose one with --skeleton PATH"):
        read_usd(p)
    with pytest.raises(InputError, match="no skel:animationSource.*SkelAnimations in the stage: /A/Anim"):
        read_usd(p, skeleton_path="/A/S2")
    clip = read_usd(p, skeleton_path="/A/S2", animation="/A/Anim")
    assert clip.skeleton.names == ["b"] and clip.num_frames == 1
    with pytest.raises(InputError, match="no Skeleton prim at /A/S3"):
        read_usd(p, skeleton_path="/A/S3")


def test_the_animation_named_picks_its_skeleton(tmp_path):
    """Two characters in one stage: naming one's SkelAnimation (its path) picks the Skeleton
    bound to it (it was refused as '2 Skeleton prims', with no way from transition / info)."""
    rest = "[((1,0,0,0),(0,1,0,0),(0,0,1,0),(0,0,0,1))]"
    body = ""
    for c, j in (("A", "a"), ("B", "b")):
        body += (f'def SkelRoot "{c}"\n{{\n    def Skeleton "S" (\n        prepend apiSchemas = ["SkelBindingAPI"]\n    )\n    {{\n'
                 f'        uniform token[] joints = ["{j}"]\n        uniform matrix4d[] restTransforms = {rest}\n'
                 f'        rel skel:animationSource = </{c}/S/Anim>\n'
                 f'        def SkelAnimation "Anim"\n        {{\n            uniform token[] joints = ["{j}"]\n'
                 f'            quatf[] rotations = [(1,0,0,0)]\n            float3[] translations = [(0,0,0)]\n        }}\n    }}\n}}\n')
    p = _stage_with(tmp_path, "two.usda", body)
    assert read_usd(p, animation="/B/S/Anim").skeleton.names == ["b"]
    assert read_usd(p, animation="/A/S/Anim").skeleton.names == ["a"]
    with pytest.raises(InputError, match="2 Skeleton prims"):
        read_usd(p)


def _sparse_stage(tmp_path, name, tcps=24.0, fps=None, key_tcs=(1001, 1011, 1021), scale=None) -> Path:
    """A 3-joint stage keyed at ``key_tcs`` (time codes), optional framesPerSecond and a
    constant non-unit scale on joint 1."""
    path = tmp_path / name
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(tcps)
    if fps is not None:
        stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(key_tcs[0])
    stage.SetEndTimeCode(key_tcs[-1])
    root = UsdSkel.Root.Define(stage, "/Char")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Char/Skel")
    tokens = ["Hips", "Hips/Spine", "Hips/Spine/Head"]
    skel.CreateJointsAttr(tokens)
    m = np.tile(np.eye(4), (3, 1, 1))
    m[1:, 3, 1] = 20.0
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(m))
    anim = UsdSkel.Animation.Define(stage, "/Char/Skel/Anim")
    anim.CreateJointsAttr(tokens)
    rng = np.random.default_rng(1)
    for k, tc in enumerate(key_tcs):
        q = quat.normalize(np.array([[1, 0, 0, 0]] * 3) + rng.normal(size=(3, 4)) * 0.1)
        anim.CreateRotationsAttr().Set(Vt.QuatfArray.FromNumpy(np.concatenate([q[:, 1:], q[:, :1]], 1).astype(np.float32)), tc)
        anim.CreateTranslationsAttr().Set(Vt.Vec3fArray.FromNumpy(np.array([[k * 5.0, 90, 0], [0, 20, 0], [0, 20, 0]], np.float32)), tc)
        if scale is not None:
            s = np.ones((3, 3), np.float16)
            s[1] = scale
            anim.CreateScalesAttr().Set(Vt.Vec3hArray.FromNumpy(s), tc)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPrim().GetPath()])
    stage.GetRootLayer().Save()
    return path


def test_a_key_between_frames_is_refused(tmp_path):
    """A key at time code 1013.5 (24 per second from 1001) was moved to 1013 (5 cm, exit 0)."""
    p = _sparse_stage(tmp_path, "sub.usda", key_tcs=(1001, 1013.5, 1026))
    with pytest.raises(InputError, match=r"a key at time code 1013.5 is between frames .*from 1001, 24 per second"):
        read_usd(p)


def test_frames_per_second_and_scales_are_kept(tmp_path):
    """The output layer keeps the input's framesPerSecond (60 time codes per second played at
    30: it was set to 60) and its authored joint scales at the keys (they were written as 1:
    the keys moved by the scale's share), linear between them."""
    src = _sparse_stage(tmp_path, "s.usda", tcps=60.0, fps=30.0, key_tcs=(0, 10, 20), scale=1.2)
    clip = read_usd(src)
    clip.rotations[1:10] = clip.rotations[0]          # any in-between motion
    out = tmp_path / "out.usda"
    write_usd(clip, out, template=str(src), replace=True)
    st = Usd.Stage.Open(str(out))
    assert st.GetTimeCodesPerSecond() == 60.0 and st.GetFramesPerSecond() == 30.0
    a = UsdSkel.Animation(st.GetPrimAtPath("/Char/Skel/Anim"))
    for tc in (0, 5, 10, 20):
        assert np.allclose(np.asarray(a.GetScalesAttr().Get(tc), np.float64)[1], 1.2, atol=1e-3)
    assert np.allclose(np.asarray(a.GetScalesAttr().Get(5), np.float64)[0], 1.0)


def test_animation_bound_to_nothing(tmp_path):
    src = tmp_path / "c.usda"
    make_template(src)
    text = src.read_text().replace("rel skel:animationSource = </Char/Anim>", "rel skel:animationSource = </Char/Gone>")
    src.write_text(text)
    with pytest.raises(InputError, match="targets /Char/Gone, which is not a SkelAnimation"):
        read_usd(src)


@pytest.mark.parametrize("bad", ["nan", "scale"])
def test_bad_quaternions(tmp_path, bad):
    clip = synthetic_clip(T=4)
    out = tmp_path / "bad.usda"
    write_usd(clip, out)
    stage = Usd.Stage.Open(str(out))
    attr = stage.GetPrimAtPath("/Synth/Skeleton/inbetween").GetAttribute("rotations")
    q = np.asarray(attr.Get(2)).copy()
    if bad == "nan":
        q[3, 1] = np.nan
    else:
        q[3] *= 1.5
    attr.Set(Vt.QuatfArray.FromNumpy(q.astype(np.float32)), 2)
    stage.GetRootLayer().Save()
    what = "non-finite" if bad == "nan" else r"non-unit \(\|q\| = 1.5\)"
    with pytest.raises(InputError, match=f"{what} rotation at time code 2, joint 'Hips/Spine/Chest/Head'"):
        read_usd(out)


def test_unresolvable_sublayer_and_reference(tmp_path):
    p = _stage_with(tmp_path, "holes.usda", "")
    p.write_text('#usda 1.0\n(\n    subLayers = [@./missing.usda@]\n)\n')
    with pytest.raises(InputError, match=r"composition error: .*missing\.usda.*holes\.usda"):
        read_usd(p)
    q = tmp_path / "ref.usda"
    q.write_text('#usda 1.0\ndef Xform "A" (\n    references = @./nope.usda@\n)\n{\n}\n')
    with pytest.raises(InputError, match=r"composition error: .*nope\.usda"):
        read_usd(q)


def test_not_what_the_extension_says(tmp_path):
    glb = tmp_path / "fake.usda"
    glb.write_bytes(b"glTF\x02\x00\x00\x00" + b"\x00" * 40)
    with pytest.raises(InputError, match="not a .usda file.*binary glTF"):
        read_usd(glb)
    txt = tmp_path / "fake.usdc"
    txt.write_text("#usda 1.0\n")
    with pytest.raises(InputError, match="not a .usdc file.*text USD"):
        read_usd(txt)
    junk = tmp_path / "junk.usda"
    junk.write_text("#usda 1.0\ndef Xform \"A\" {{{ garbage\n")
    with pytest.raises(InputError, match="cannot open as USD"):
        read_usd(junk)
    with pytest.raises(InputError, match="no such file"):
        read_usd(tmp_path / "absent.usda")


def test_output_is_never_the_input(tmp_path):
    src = tmp_path / "c.usda"
    make_template(src)
    clip = read_usd(src)
    before = src.read_bytes()
    with pytest.raises(InputError, match="output path is the input"):
        write_usd(clip, src, template=src)
    with pytest.raises(InputError, match="output path is the input"):
        write_usd(clip, src)  # the clip's own source
    assert src.read_bytes() == before


def test_failed_write_leaves_previous_file(tmp_path, monkeypatch):
    clip = synthetic_clip(T=6)
    out = tmp_path / "keep.usda"
    write_usd(clip, out)
    before = out.read_bytes()
    bad = clip.copy()
    bad.positions[3, 2, 1] = np.nan
    with pytest.raises(InputError, match="non-finite translation at frame 3"):
        write_usd(bad, out)
    assert out.read_bytes() == before

    import usdinbetween.interchange.usd as usd_mod

    def boom(*a, **k):
        raise OSError("disk full")
    monkeypatch.setattr(usd_mod, "_author_animation", boom)
    with pytest.raises(OSError, match="disk full"):
        write_usd(clip, out)
    assert out.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["keep.usda"]  # no temporary file left behind
    monkeypatch.undo()
    assert_same_clip(clip, read_usd(out))


def test_samples_on_a_finer_grid_are_frames(tmp_path):
    """Samples every 0.8 time codes at 24 per second (a 30 fps layer composed into a 24 fps
    stage) are 30 fps frames, written back at their own time codes (they were rounded onto
    whole time codes: keys moved)."""
    tcs = [0.8 * k for k in range(11)]
    src = _sparse_stage(tmp_path, "grid.usda", tcps=24.0, key_tcs=tcs)
    clip = read_usd(src)
    assert clip.fps == pytest.approx(30.0) and clip.num_frames == 11 and clip.keys.all()
    clip.keys[4] = False
    out = tmp_path / "out.usda"
    write_usd(clip, out, template=str(src), replace=True)
    st = Usd.Stage.Open(str(out))
    a = UsdSkel.Animation(st.GetPrimAtPath("/Char/Skel/Anim"))
    assert np.allclose(a.GetRotationsAttr().GetTimeSamples(), tcs)
    back = read_usd(out)
    assert np.nonzero(back.keys)[0].tolist() == [0, 1, 2, 3, 5, 6, 7, 8, 9, 10]
    assert rot_error(back.rotations, clip.rotations) < ROT_TOL


def test_half_precision_rotations_an_exporter_wrote_fill_and_keep_their_keys(tmp_path):
    """An animation whose rotations were written as quath[] (UsdSkel's schema says quatf[]):
    read fine, then the fill failed at the very end, naming the output, with a dump of
    quaternions (found by QA). The keys come back with their values, as float quaternions."""
    from usdinbetween.runtime.cli import main
    src = tmp_path / "half.usda"
    text = (Path(__file__).resolve().parents[1] / "samples" / "stage.usda").read_text()
    assert text.count("quatf[] rotations") == 1
    src.write_text(text.replace("quatf[] rotations", "quath[] rotations"))
    out = tmp_path / "half.out.usda"
    assert main([str(src), "-o", str(out)]) == 0
    s_out, s_src = Usd.Stage.Open(str(out)), Usd.Stage.Open(str(src))
    a = UsdSkel.Animation(next(p for p in s_out.Traverse() if p.IsA(UsdSkel.Animation)))
    b = UsdSkel.Animation(next(p for p in s_src.Traverse() if p.IsA(UsdSkel.Animation)))
    keys = b.GetRotationsAttr().GetTimeSamples()
    assert len(a.GetRotationsAttr().GetTimeSamples()) > len(keys) > 2
    for t in keys:
        got = np.array([[q.GetReal(), *q.GetImaginary()] for q in a.GetRotationsAttr().Get(t)])
        want = np.array([[q.GetReal(), *q.GetImaginary()] for q in b.GetRotationsAttr().Get(t)], dtype=np.float64)
        assert np.array_equal(got, want), t          # half -> float is exact


def test_info_names_the_files_own_units_and_up_axis(tmp_path, capsys):
    """`info` said "(centimeters, Y up)", the clip's internal space, for a metre, Z-up file
    (found by QA)."""
    from usdinbetween.runtime.cli import main
    stage = Usd.Stage.CreateNew(str(tmp_path / "m.usda"))
    src = Usd.Stage.Open(str(Path(__file__).resolve().parents[1] / "samples" / "stage.usda"))
    stage.GetRootLayer().TransferContent(src.GetRootLayer())
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    stage.Save()
    assert main(["info", str(tmp_path / "m.usda")]) == 0
    assert "(metres, Z up)" in capsys.readouterr().out.splitlines()[0]
