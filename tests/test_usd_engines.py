"""UsdSkel as engines and real-time tools write it (found by QA on UE / Omniverse style
stages): authored keys come back bit for bit, an animation's own joint list and order are
kept, a file's animation variants and instanceable characters are left working, an existing
`clip` variant set is not merged into, a .usdz input gets a .usda layer beside it, and
`info` lists every character of a stage."""
import shutil

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Sdf, Usd, UsdSkel, Vt  # noqa: E402

from usdinbetween.runtime.cli import main  # noqa: E402

SAMPLE = "samples/stage.usda"
ANIM = "/Character/Skeleton/Anim"


def _flat(tmp_path, name="in.usda"):
    p = tmp_path / name
    Usd.Stage.Open(SAMPLE).Export(str(p))
    return p


def _samples(path, attr):
    st = Usd.Stage.Open(str(path))
    a = st.GetPrimAtPath(ANIM).GetAttribute(attr)
    return {t: np.asarray(a.Get(t)) for t in a.GetTimeSamples()}


def test_keys_come_back_bit_for_bit_and_z_up_too(tmp_path):
    for up in ("Y", "Z"):
        src = _flat(tmp_path, f"in_{up}.usda")
        if up == "Z":
            st = Usd.Stage.Open(str(src))
            st.SetMetadata("upAxis", "Z")
            st.GetRootLayer().Save()
        out = tmp_path / f"out_{up}.usda"
        assert main([str(src), "-o", str(out)]) == 0
        for attr in ("rotations", "translations"):
            before, after = _samples(src, attr), _samples(out, attr)
            assert len(after) == 221
            for t, v in before.items():
                assert np.array_equal(v, after[t]), (up, attr, t)     # the float32 bits the file had


def test_an_animation_of_some_joints_in_its_own_order(tmp_path):
    src = _flat(tmp_path)
    st = Usd.Stage.Open(str(src))
    anim = UsdSkel.Animation(st.GetPrimAtPath(ANIM))
    tokens = list(anim.GetJointsAttr().Get())
    left_out = [i for i, t in enumerate(tokens) if t.split("/")[-1] in ("spine_02", "ball_l")]
    keep = [i for i in range(len(tokens)) if i not in left_out][::-1]
    times = anim.GetRotationsAttr().GetTimeSamples()
    rot = {t: np.asarray(anim.GetRotationsAttr().Get(t)) for t in times}
    tr = {t: np.asarray(anim.GetTranslationsAttr().Get(t)) for t in anim.GetTranslationsAttr().GetTimeSamples()}
    sc = anim.GetScalesAttr()
    anim.GetJointsAttr().Set([tokens[i] for i in keep])
    for t in times:
        anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(np.ascontiguousarray(rot[t][keep])), t)
    for t in tr:
        anim.GetTranslationsAttr().Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(tr[t][keep])), t)
    if sc.HasValue():
        sc.Clear()
    st.GetRootLayer().Save()
    out = tmp_path / "out.usda"
    assert main([str(src), "-o", str(out)]) == 0
    ost = Usd.Stage.Open(str(out))
    oa = UsdSkel.Animation(ost.GetPrimAtPath(ANIM))
    assert list(oa.GetJointsAttr().Get()) == [tokens[i] for i in keep]      # its own joints, its own order
    assert len(oa.GetRotationsAttr().Get(25)) == len(keep)


def _variants(tmp_path):
    """The sample with its animation in a variant set `animation` {walk, still} at one path."""
    src = _flat(tmp_path)
    st = Usd.Stage.Open(str(src))
    layer = st.GetRootLayer()
    skel = st.GetPrimAtPath("/Character/Skeleton")
    spec = layer.GetPrimAtPath(ANIM)
    vset = skel.GetVariantSets().AddVariantSet("animation")
    for name in ("walk", "still"):
        vset.AddVariant(name)
        vpath = Sdf.Path("/Character/Skeleton").AppendVariantSelection("animation", name)
        Sdf.CopySpec(layer, spec.path, layer, vpath.AppendChild("Anim"))
    still = layer.GetPrimAtPath(Sdf.Path("/Character/Skeleton").AppendVariantSelection("animation", "still").AppendChild("Anim"))
    for a in ("rotations", "translations"):   # one pose, not time-sampled
        attr = still.attributes[a]
        first = layer.QueryTimeSample(attr.path, layer.ListTimeSamplesForPath(attr.path)[0])
        for t in list(layer.ListTimeSamplesForPath(attr.path)):
            layer.EraseTimeSample(attr.path, t)
        attr.default = first
    del layer.GetPrimAtPath("/Character/Skeleton").nameChildren["Anim"]
    vset.SetVariantSelection("walk")
    layer.Save()
    return src


def test_the_fill_goes_into_the_selected_variant_only(tmp_path):
    src = _variants(tmp_path)
    out = tmp_path / "out.usda"
    assert main([str(src), "-o", str(out)]) == 0
    st = Usd.Stage.Open(str(out))
    a = st.GetPrimAtPath(ANIM).GetAttribute("rotations")
    assert len(a.GetTimeSamples()) == 221                        # walk: filled
    st.GetPrimAtPath("/Character/Skeleton").GetVariantSets().GetVariantSet("animation").SetVariantSelection("still")
    assert st.GetPrimAtPath(ANIM).GetAttribute("rotations").GetTimeSamples() == []   # still: as the file has it


def test_variations_beside_an_existing_clip_variant_set(tmp_path):
    src = _flat(tmp_path)
    st = Usd.Stage.Open(str(src))
    vs = st.GetPrimAtPath("/Character/Skeleton").GetVariantSets().AddVariantSet("clip")
    for n in ("walk", "idle"):
        vs.AddVariant(n)
    vs.SetVariantSelection("walk")
    st.GetRootLayer().Save()
    out = tmp_path / "out.usda"
    assert main([str(src), "--variations", "2", "-o", str(out)]) == 0
    ost = Usd.Stage.Open(str(out))
    sets = ost.GetPrimAtPath("/Character/Skeleton").GetVariantSets()
    assert sorted(sets.GetVariantSet("clip").GetVariantNames()) == ["idle", "walk"]     # the user's, untouched
    assert len(sets.GetVariantSet("clip_1").GetVariantNames()) == 2


def test_an_instanceable_character(tmp_path):
    """The character as an instance (crowd scenes), the animation outside it and bound on
    the instance: the fill writes the animation only (it failed after the whole fill:
    authoring to an instance proxy)."""
    proto = _flat(tmp_path, "character.usda")
    cst = Usd.Stage.Open(str(proto))                    # the character binds nothing itself
    cst.GetPrimAtPath("/Character/Skeleton").GetRelationship("skel:animationSource").ClearTargets(True)
    cst.RemovePrim(ANIM)
    cst.GetRootLayer().Save()
    st = Usd.Stage.CreateNew(str(tmp_path / "scene.usda"))
    world = st.DefinePrim("/World", "Xform")
    st.SetDefaultPrim(world)
    st.SetStartTimeCode(0)
    st.SetEndTimeCode(220)
    st.SetTimeCodesPerSecond(30)
    st.SetMetadata("metersPerUnit", 0.01)
    st.SetMetadata("upAxis", "Y")
    pst = Usd.Stage.Open(SAMPLE)
    src_anim = pst.GetPrimAtPath(ANIM)
    anim = UsdSkel.Animation.Define(st, "/World/Anim")
    for name in ("joints", "rotations", "translations", "scales"):
        sa, da = src_anim.GetAttribute(name), anim.GetPrim().GetAttribute(name)
        if sa.GetTimeSamples():
            for t in sa.GetTimeSamples():
                da.Set(sa.Get(t), t)
        elif sa.HasValue():
            da.Set(sa.Get())
    ch = st.DefinePrim("/World/Character")
    ch.GetReferences().AddReference("./character.usda")
    ch.SetInstanceable(True)
    UsdSkel.BindingAPI.Apply(ch).CreateAnimationSourceRel().SetTargets(["/World/Anim"])
    st.GetRootLayer().Save()
    out = tmp_path / "scene.out.usda"
    assert main(["fill", str(tmp_path / "scene.usda"), "--animation", "/World/Anim", "-o", str(out)]) == 0
    o = Usd.Stage.Open(str(out))
    assert len(o.GetPrimAtPath("/World/Anim").GetAttribute("rotations").GetTimeSamples()) == 221
    assert o.GetPrimAtPath("/World/Character").IsInstance()


def test_usdz_input_gets_a_usda_layer_and_info_lists_every_character(tmp_path, capsys):
    from pxr import UsdUtils
    src = _flat(tmp_path, "c.usdc")
    pkg = tmp_path / "c.usdz"
    assert UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(src)), str(pkg))
    assert main([str(pkg)]) == 0
    assert (tmp_path / "c.inbetween.usda").exists()
    assert main([str(pkg), "-o", str(tmp_path / "x.usdz")]) == 2
    assert "packages are read, not written" in capsys.readouterr().err
    two = Usd.Stage.CreateNew(str(tmp_path / "two.usda"))
    for who in ("A", "B"):
        two.DefinePrim(f"/World/{who}").GetReferences().AddReference("./c.usdc", "/Character")
    two.GetRootLayer().Save()
    assert main(["info", str(tmp_path / "two.usda")]) == 0
    text = capsys.readouterr().out
    assert "/World/A/Skeleton/Anim" in text and "/World/B/Skeleton/Anim" in text and "--skeleton" in text


def test_joint_tokens_that_are_not_usd_paths(tmp_path, capsys):
    """Joint tokens with spaces or colons (``Bip01/Bip01 Pelvis``, ``mixamorig:Hips``) are not
    USD paths: UsdSkel reads no hierarchy from them, and the tool said "no chest with two
    arms" of a standing rig (found by QA). One line names the joint and the fix."""
    src = _flat(tmp_path)
    st = Usd.Stage.Open(str(src))
    skel = UsdSkel.Skeleton(st.GetPrimAtPath("/Character/Skeleton"))
    tokens = list(skel.GetJointsAttr().Get())
    bad = [t.replace("pelvis", "my pelvis") for t in tokens]
    skel.GetJointsAttr().Set(bad)
    UsdSkel.Animation(st.GetPrimAtPath(ANIM)).GetJointsAttr().Set(bad)
    st.GetRootLayer().Save()
    assert main(["info", str(src)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is not a valid USD path" in err and "my_pelvis" in err, err


def test_bad_samples_are_named_at_their_authored_time_and_joints_listed_twice_refused(tmp_path, capsys):
    """A NaN key at time code 70 was reported at 41 (an interpolated frame); an animation
    listing a joint twice was taken, UsdSkel keeping the last (found by QA)."""
    src = _flat(tmp_path)
    st = Usd.Stage.Open(str(src))
    anim = UsdSkel.Animation(st.GetPrimAtPath(ANIM))
    attr = anim.GetRotationsAttr()
    t = [x for x in attr.GetTimeSamples() if x > 40][0]
    v = np.asarray(attr.Get(t)).copy()
    v[3] = np.nan
    attr.Set(Vt.QuatfArray.FromNumpy(v), t)
    st.GetRootLayer().Save()
    assert main([str(src), "-o", str(tmp_path / "o.usda")]) == 2
    assert f"non-finite rotation at time code {t:g}," in capsys.readouterr().err
    src2 = _flat(tmp_path, "twice.usda")
    st = Usd.Stage.Open(str(src2))
    anim = UsdSkel.Animation(st.GetPrimAtPath(ANIM))
    tokens = list(anim.GetJointsAttr().Get())
    anim.GetJointsAttr().Set(tokens[:-1] + [tokens[1]])
    st.GetRootLayer().Save()
    assert main(["info", str(src2)]) == 2
    assert "twice" in capsys.readouterr().err


def test_an_animation_inside_an_instance_is_refused_before_the_work(tmp_path, capsys):
    """The whole character instanceable, its animation inside: no layer may author there;
    it failed after the fill with a USD message naming the output (found by QA)."""
    _flat(tmp_path, "character.usda")
    st = Usd.Stage.CreateNew(str(tmp_path / "wrap.usda"))
    w = st.DefinePrim("/W")
    w.GetReferences().AddReference("./character.usda", "/Character")
    w.SetInstanceable(True)
    st.SetDefaultPrim(w)
    st.GetRootLayer().Save()
    assert main([str(tmp_path / "wrap.usda"), "-o", str(tmp_path / "o.usda")]) == 2
    err = capsys.readouterr().err
    assert "wrap.usda: the animation" in err and "instanceable" in err and not (tmp_path / "o.usda").exists()
    assert main([str(tmp_path / "wrap.usda"), "-o", str(tmp_path / "o.glb")]) == 0     # another format is fine


BLENDER_USD = "tests/fixtures/blender/walk_ue5_blender.usda"   # scripts/make_blender_fixtures.py


def _gap_error(path, out, keys):
    """Mean joint distance (cm) of ``out``'s frames between the keys from ``path``'s (the capture)."""
    from usdinbetween.interchange.formats import read_clip
    from usdinbetween.interchange.kinematics import clip_fk
    gt, got = clip_fk(read_clip(str(path)))[1], clip_fk(read_clip(str(out)))[1]
    return float(np.linalg.norm(got - gt, axis=-1)[~keys].mean())


def test_a_blender_usd_export_is_calibrated_on_its_bind_pose(tmp_path, capsys):
    """Blender 5.0 writes a Skeleton's restTransforms as a frame of the animation (here the
    walk's first frame, pelvis 93.2 cm up and turned 9 deg) and the armature's rest only in
    bindTransforms. The rig map calibrates on the bind pose: the fill is the one of the same
    file with its restTransforms deleted (UsdSkel then derives the rest from the bind), and it
    is closer to the capture than a fill calibrated on the animated "rest"."""
    st = Usd.Stage.Open(BLENDER_USD)
    skel = next(UsdSkel.Skeleton(p) for p in st.Traverse() if p.IsA(UsdSkel.Skeleton))
    anim = next(UsdSkel.Animation(p) for p in st.Traverse() if p.IsA(UsdSkel.Animation))
    rest, bind = skel.GetRestTransformsAttr().Get(), skel.GetBindTransformsAttr().Get()
    # the file is as described: its rest pose's pelvis is the first frame's, not the bind pose's
    q0 = anim.GetRotationsAttr().Get(0.0)[1]
    assert np.allclose(Gf_quat(rest[1]), [q0.GetReal(), *q0.GetImaginary()], atol=1e-5)
    assert not np.allclose(Gf_quat(rest[1]), Gf_quat(np.asarray(bind[1]) @ np.linalg.inv(bind[0])), atol=1e-2)

    def variant(name, edit):
        p = tmp_path / name
        stage = Usd.Stage.Open(BLENDER_USD)
        stage.Flatten().Export(str(p))
        stage = Usd.Stage.Open(str(p))
        s = UsdSkel.Skeleton(stage.GetPrimAtPath(skel.GetPath()))
        edit(s)
        stage.GetRootLayer().Save()
        return p

    no_rest = variant("no_rest.usda", lambda s: s.GetRestTransformsAttr().Block())
    rest_as_bind = variant("rest_as_bind.usda", lambda s: s.GetBindTransformsAttr().Set(
        UsdSkel.ConcatJointTransforms(UsdSkel.Topology(s.GetJointsAttr().Get()), rest)))
    keys = np.zeros(61, bool)
    keys[[*range(10), 30, 60]] = True
    err = {}
    for name, src in (("blender", BLENDER_USD), ("no_rest", no_rest), ("rest_as_bind", rest_as_bind)):
        out = tmp_path / f"{name}.out.usda"
        assert main([str(src), "--keys", "0-9,30,60", "-o", str(out)]) == 0
        err[name] = _gap_error(BLENDER_USD, out, keys)
    assert abs(err["blender"] - err["no_rest"]) < 0.01, err
    assert err["blender"] < err["rest_as_bind"] - 0.5, err
    capsys.readouterr()
    assert main(["info", BLENDER_USD]) == 0
    assert "calibrated on the bind pose" in capsys.readouterr().out
    # written as a file of its own (glTF), the rig's rest pose is the bind pose, not the animated one
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.formats import read_clip
    glb = tmp_path / "blender.glb"
    assert main([BLENDER_USD, "--keys", "0-9,30,60", "-o", str(glb)]) == 0
    src, got = read_clip(BLENDER_USD), read_clip(str(glb))
    assert np.degrees(quat.angle(got.skeleton.rest_rotations, src.skeleton.bind_rotations)).max() < 0.01
    assert np.degrees(quat.angle(got.skeleton.rest_rotations, src.skeleton.rest_rotations)).max() > 5


def Gf_quat(m):
    """(w, x, y, z) of a row-vector Gf.Matrix4d's rotation."""
    from pxr import Gf
    q = Gf.Matrix4d(m).ExtractRotationQuat()
    return [q.GetReal(), *q.GetImaginary()]


def test_a_clip_sampled_on_every_frame_says_how_to_choose_keys(tmp_path, capsys):
    """Blender's USD export samples every frame: nothing to fill, no file, and the way out named
    (--keys), in the fill and in info."""
    out = tmp_path / "o.usda"
    assert main([BLENDER_USD, "-o", str(out)]) == 0
    said = capsys.readouterr().out
    assert "every frame is a key" in said and "--keys" in said and "sampled" in said and not out.exists()
    assert main(["info", BLENDER_USD]) == 0
    assert "gaps to fill: 0 (every frame is a key" in capsys.readouterr().out


def test_a_pose_edited_between_the_stored_keys_is_kept_when_filled_again(tmp_path, capsys):
    """A filled file keeps its key list in customData, and so does a tool that edits it (Houdini,
    Omniverse). A pose changed at a generated frame (25, between keys 10 and 40) is found by the
    frame fingerprints written beside the list: filled again, it is kept as a key, bit for bit,
    with a warning naming its time code; an unedited refill warns of nothing."""
    src = _flat(tmp_path)
    a = tmp_path / "a.usda"
    assert main([str(src), "-o", str(a)]) == 0
    capsys.readouterr()
    assert main([str(a), "-o", str(tmp_path / "again.usda")]) == 0
    assert "edited since" not in capsys.readouterr().err
    st = Usd.Stage.Open(str(a))
    rot = UsdSkel.Animation(st.GetPrimAtPath(ANIM)).GetRotationsAttr()
    v = np.asarray(rot.Get(25.0)).copy()
    v[3] = [0.0, 0.0, 0.2588190, 0.9659258]
    rot.Set(Vt.QuatfArray.FromNumpy(v.astype(np.float32)), 25.0)
    edited = tmp_path / "edited.usda"
    st.GetRootLayer().Export(str(edited))
    out = tmp_path / "out.usda"
    assert main([str(edited), "-o", str(out)]) == 0
    msgs = [ln for ln in capsys.readouterr().err.splitlines() if "edited since" in ln]
    assert len(msgs) == 1 and "edited.usda" in msgs[0] and "time codes 25)" in msgs[0], msgs
    assert np.array_equal(_samples(out, "rotations")[25.0], v.astype(np.float32))
    assert not np.array_equal(_samples(out, "rotations")[26.0], _samples(edited, "rotations")[26.0])
