"""Rig matching by structure (interchange/rigmap/structure.py): one row per rig of the
README's rig table. Each rig is built from its convention's published joint list and
hierarchy on human proportions (tests/rigs.py) with random local frames, and tested
named and with every joint renamed j0, j1, ... (structure and rest pose only):

- the map found equals the expected one (written out per convention);
- a preset that fits the names gives the same map as structure alone;
- a clip on the rig carried onto LaFAN1 and back reproduces the mapped joints' world
  positions to 1e-3 of body height;
- physical facts of the rest pose carried onto LaFAN1: left hand and foot on +X, facing +Z
  (toes ahead of the ankles), head above the hips.
Also the real CMU "Daz-friendly" files of ../shared/data/cmu, IK-style rigs (feet and
hands parented to the root), the output check, and rigs that are not one humanoid."""
import json
import tarfile

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import RigMapError
from usdinbetween.interchange.kinematics import clip_fk, fk
from usdinbetween.interchange.rigmap import RigMap, check_output, choose_preset, load_preset, match_structure
from usdinbetween.interchange.skeleton import lafan1

import rigs
from conftest_shared import SHARED

LAFAN = lafan1()


def _first_names(preset, prefix=""):
    return {k: (prefix + v[0] if v else None) for k, v in load_preset(preset)["joints"].items()}


def _row_mixamo(rng):
    return rigs.mixamo_rig(rng), _first_names("mixamo", "mixamorig:")


def _row_ue5(rng):
    return rigs.ue5_rig(rng), _first_names("ue5")


def _row_bandai(rng):
    return rigs.bandai_shaped_rig(rng), _first_names("bandai")


ROWS = {
    "lafan1": lambda rng: rigs.preset_rig("lafan1", rng),
    "mixamo": _row_mixamo,
    "ue4": lambda rng: rigs.preset_rig("ue4", rng, 1.1),
    "ue5": _row_ue5,
    "unity": lambda rng: rigs.preset_rig("unity", rng),
    "vrm": lambda rng: rigs.preset_rig("vrm", rng, 0.8),
    "cmu-cgspeed": lambda rng: rigs.preset_rig("cmu", rng),
    "bandai": _row_bandai,
    "daz-cmu": lambda rng: rigs.preset_rig("daz", rng),
    "rigify-preset": lambda rng: rigs.preset_rig("rigify", rng),
    "3dsmax-biped": rigs.biped_rig,
    "maya-humanik": rigs.humanik_rig,
    "character-creator": rigs.character_creator_rig,
    "daz-genesis8": rigs.genesis_rig,
    "makehuman-mpfb": rigs.makehuman_rig,
    "rigify-twist": rigs.rigify_rig,
}
NAME_FREE = ["named", "opaque"]


def _row(name, variant, seed=0):
    sk, exp = ROWS[name](np.random.default_rng(seed))
    idx = {k: (sk.names.index(v) if v is not None else None) for k, v in exp.items()}
    if variant == "opaque":
        sk = rigs.opaque(sk)
    return sk, idx


def _names(sk, mapping):
    return {k: (sk.names[v] if v is not None else None) for k, v in mapping.items()}


def _height(sk):
    _, p = fk(sk.rest_rotations, sk.offsets, sk.parents)
    return float(p[:, 1].max() - p[:, 1].min())


def _physical(lf: Clip, frame=0):
    """Left hand and foot on +X of the hips, toes ahead (+Z) of the ankles, head up."""
    _, p = clip_fk(lf)
    p = p[frame]
    i = {n: k for k, n in enumerate(LAFAN.names)}
    hips = p[i["Hips"]]
    assert p[i["LeftHand"], 0] - hips[0] > 20 and p[i["RightHand"], 0] - hips[0] < -20
    assert p[i["LeftFoot"], 0] - hips[0] > 3 and p[i["RightFoot"], 0] - hips[0] < -3
    for s in ("Left", "Right"):
        assert p[i[s + "Toe"], 2] - p[i[s + "Foot"], 2] > 5          # faces +Z
    assert p[i["Head"], 1] - hips[1] > 40                              # head up


@pytest.mark.parametrize("variant", NAME_FREE)
@pytest.mark.parametrize("name", list(ROWS))
def test_rig_table_row(name, variant):
    """One row of the README rig table: map, round trip, physical rest pose."""
    sk, expected = _row(name, variant)
    # the map found by structure alone (no names at all for the opaque rig) ...
    st = match_structure(sk, hints={} if variant == "opaque" else None)
    assert _names(sk, st.mapping) == _names(sk, expected)
    for k, jm in st.detail.items():
        assert 0 < jm.confidence <= 1 and jm.reason, k
    mapped = {v for v in st.mapping.values() if v is not None}
    assert set(st.skipped) == set(range(len(sk))) - mapped    # every other joint says why it is skipped
    # ... and with presets in play
    rm = RigMap.build(sk)
    assert _names(sk, rm.mapping) == _names(sk, expected)
    # a clip on the rig, onto LaFAN1 and back: the mapped joints' world positions
    on_rig = rm.from_lafan1(rigs.random_lafan1_motion(np.random.default_rng(1), T=16))
    lf = rm.to_lafan1(on_rig)
    back = rm.from_lafan1(lf)
    cols = sorted(mapped)
    _, p0 = clip_fk(on_rig)
    _, p1 = clip_fk(back)
    assert np.abs(p0[:, cols] - p1[:, cols]).max() < 1e-3 * _height(sk)
    assert check_output(rm, on_rig, lf) <= 0.05
    # the rest pose on LaFAN1 is a person facing +Z with the left side on +X
    rest = Clip(sk, sk.rest_rotations[None], sk.offsets[None], fps=30)
    _physical(rm.to_lafan1(rest))


@pytest.mark.parametrize("name", list(ROWS))
def test_preset_gives_the_structure_map(name):
    sk, expected = _row(name, "named")
    pname, pmap = choose_preset(sk.names)
    if not pname:
        pytest.skip(f"no preset fits {name}'s names: structure alone")
    assert pmap == expected, pname


def test_structure_wins_over_misleading_names():
    """A rig that calls its upper arm 'Shoulder', its clavicle 'Collar' and has a helper
    between the hips and the thigh named like a thigh."""
    sk, exp = rigs.preset_rig("mixamo", np.random.default_rng(2))
    ren = {"LeftShoulder": "LeftCollar", "RightShoulder": "RightCollar", "LeftArm": "LeftShoulder", "RightArm": "RightShoulder"}
    names = [ren.get(n, n) for n in sk.names]
    sk = sk.copy(names=names)
    st = match_structure(sk)
    got = _names(sk, st.mapping)
    assert got["LeftShoulder"] == "LeftCollar" and got["LeftArm"] == "LeftShoulder"
    # names read naively (a joint called LeftShoulder is the LaFAN1 LeftShoulder): reported, overruled
    st = match_structure(sk, hints={"LeftShoulder": sk.names.index("LeftShoulder")})
    assert sk.names[st.mapping["LeftShoulder"]] == "LeftCollar"
    assert "names suggest 'LeftShoulder'" in st.detail["LeftShoulder"].reason and "structure wins" in st.detail["LeftShoulder"].reason


# ----------------------------------------------------------------- the CMU files

CMU = SHARED / "cmu" / "cmu-daz-subjects-01-14.tar.xz"
CMU_EXPECTED = {"Hips": "hip", "Spine": "abdomen", "Spine1": None, "Spine2": "chest", "Neck": "neck", "Head": "head",
                **{s + k: v.format(c=s[0].lower()) for s in ("Left", "Right") for k, v in (
                    ("UpLeg", "{c}Thigh"), ("Leg", "{c}Shin"), ("Foot", "{c}Foot"), ("Shoulder", "{c}Collar"),
                    ("Arm", "{c}Shldr"), ("ForeArm", "{c}ForeArm"), ("Hand", "{c}Hand"))},
                "LeftToe": None, "RightToe": None}


def _head_frames(text, n):
    """The BVH text with only its first ``n`` frames (fast: the hierarchy is what is tested)."""
    head, _, motion = text.partition("MOTION")
    lines = motion.strip().splitlines()
    ft = next(l for l in lines[:3] if l.lower().startswith("frame time"))
    body = [l for l in lines[2:2 + n]]
    return f"{head}MOTION\nFrames: {len(body)}\n{ft}\n" + "\n".join(body) + "\n"


@pytest.fixture(scope="module")
def cmu_texts():
    if not CMU.exists():
        pytest.skip(f"CMU data not found at {CMU} (the shared data folder beside the checkout)")
    out = {}
    with tarfile.open(CMU) as tf:
        for m in tf.getmembers():
            if m.isfile() and m.name.endswith(".bvh"):
                out[m.name] = _head_frames(tf.extractfile(m).read(120_000).decode("utf-8", "replace"), 40)
    return out


@pytest.mark.data
@pytest.mark.slow
def test_every_cmu_file_maps_and_converts_with_no_map(cmu_texts):
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.convert import to_rig
    assert len(cmu_texts) == 142
    for k, (name, text) in enumerate(sorted(cmu_texts.items())):
        clip = read_bvh(name, text=text)
        if k % 10 == 0:  # structure alone, no names
            st = match_structure(clip.skeleton, [(clip.skeleton.rest_rotations, "rest pose")], hints={})
            assert _names(clip.skeleton, st.mapping) == CMU_EXPECTED, name
        out, rm = to_rig(clip, None)
        assert _names(clip.skeleton, rm.mapping) == CMU_EXPECTED, name
        _physical(rm.to_lafan1(clip.slice(0, 1)))   # frame 0 of every file is the T-pose


@pytest.mark.data
def test_cmu_round_trip(cmu_texts):
    from usdinbetween.interchange.bvh import read_bvh
    for name in sorted(cmu_texts)[::30]:
        clip = read_bvh(name, text=cmu_texts[name]).slice(1, 40)
        rm = RigMap.build(clip.skeleton)
        back = rm.from_lafan1(rm.to_lafan1(clip), like=clip)
        cols = [v for v in rm.mapping.values() if v is not None]
        # the CMU rig's moving joints are all mapped (collars, buttocks, fingers stay constant)
        _, p0 = clip_fk(clip)
        _, p1 = clip_fk(back)
        assert np.abs(p0[:, cols] - p1[:, cols]).max() < 1e-3 * _height(clip.skeleton) * 2, name


# ----------------------------------------------------------------- IK-style rigs and the check

def ik_style_rig(rng, prefix="mixamorig:"):
    """Mixamo-named rig whose feet and hands are children of a root at the ground (as IK
    controls), not of the shins and forearms."""
    sk = LAFAN
    P = rigs._tpose(0.9)
    name = {n: prefix + ("LeftToeBase" if n == "LeftToe" else "RightToeBase" if n == "RightToe" else n) for n in sk.names}
    rows = [("root", None, np.zeros(3))]
    for i, n in enumerate(sk.names):
        p = sk.parents[i]
        par = "root" if n in ("LeftFoot", "RightFoot", "LeftHand", "RightHand") or p < 0 else name[sk.names[p]]
        rows.append((name[n], par, P[n]))
    return rigs.rig_from_rows(rows, rng, name="ik-style")


def test_ik_style_rig_is_filled_through_global_transforms():
    rng = np.random.default_rng(5)
    ik = ik_style_rig(rng)
    chain = rigs.mixamo_rig(np.random.default_rng(6))   # same proportions, feet below the shins
    rm_ik, rm_chain = RigMap.build(ik), RigMap.build(chain)
    assert rm_ik.placements and not rm_chain.placements
    clip = rigs.random_lafan1_motion(rng, T=30)
    out_ik, out_chain = rm_ik.from_lafan1(clip), rm_chain.from_lafan1(clip)
    _, pi = clip_fk(out_ik)
    _, pc = clip_fk(out_chain)
    for n in ("LeftFoot", "RightFoot", "LeftHand", "RightHand", "LeftToe", "Head"):
        a = pi[:, ik.index("mixamorig:" + ("LeftToeBase" if n == "LeftToe" else n))]
        b = pc[:, chain.index("mixamorig:" + ("LeftToeBase" if n == "LeftToe" else n))]
        assert np.abs(a - b).max() < 1e-3 * _height(chain), n
    assert check_output(rm_ik, out_ik, clip) <= 0.05
    # what the issue saw: the feet left at their first-frame place; the check refuses it
    frozen = out_ik.copy()
    for n in ("mixamorig:LeftFoot", "mixamorig:RightFoot"):
        frozen.positions[:, ik.index(n)] = frozen.positions[:1, ik.index(n)]
    with pytest.raises(RigMapError, match="mixamorig:(Left|Right)Foot.*% of body height.*rig map is wrong"):
        check_output(rm_ik, frozen, clip, where="ik.glb")


def test_ik_style_rig_without_names_is_refused_in_one_line():
    sk = rigs.opaque(ik_style_rig(np.random.default_rng(7)))
    with pytest.raises(RigMapError) as e:
        RigMap.build(sk, source_name="ik.bvh")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("ik.bvh: ") and "IK-style" in msg and "usdinbetween rigmap" in msg


def test_ik_style_bvh_without_position_channels_is_refused():
    sk = ik_style_rig(np.random.default_rng(8))
    sk = sk.copy(channels=[["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"] if j == 0
                           else ["Zrotation", "Yrotation", "Xrotation"] for j in range(len(sk))])
    with pytest.raises(RigMapError, match="no position channels"):
        RigMap.build(sk, source_name="ik.bvh")


def test_broken_map_is_caught_by_the_output_check(tmp_path):
    """A hand-written map with the feet swapped: the fill's output check refuses it."""
    from usdinbetween.interchange.rigmap import onto_rig
    sk = rigs.mixamo_rig(np.random.default_rng(9))
    m = {n: "mixamorig:" + ("LeftToeBase" if n == "LeftToe" else "RightToeBase" if n == "RightToe" else n) for n in LAFAN.names}
    good = RigMap.build(sk, dict(joints=m))
    clip = rigs.random_lafan1_motion(np.random.default_rng(10), T=30)
    original = good.from_lafan1(clip)
    original.keys[:] = False
    original.keys[[0, -1]] = True
    assert onto_rig(clip, good, original).num_frames == 30           # the right map passes
    m["LeftFoot"], m["RightFoot"] = m["RightFoot"], m["LeftFoot"]
    p = tmp_path / "broken.json"
    p.write_text(json.dumps({"joints": m}))
    broken = RigMap.build(sk, str(p))
    with pytest.raises(RigMapError, match="rig map is wrong") as e:
        onto_rig(clip, broken, original)
    assert str(e.value).startswith("output: ")        # an in-memory clip with no file: "output"
    original.source = "walk.glb"                      # a clip read from a file: that file
    with pytest.raises(RigMapError, match=r"^walk\.glb: .*rig map is wrong"):
        onto_rig(clip, broken, original)


# ----------------------------------------------------------------- not one humanoid

def _quadruped(rng):
    rows = [("pelvis", None, np.array([0, 60.0, -40])), ("spine", "pelvis", np.array([0, 62.0, 0])),
            ("chest", "spine", np.array([0, 62.0, 40])), ("neck", "chest", np.array([0, 75.0, 55])),
            ("head", "neck", np.array([0, 85.0, 70])), ("tail", "pelvis", np.array([0, 60.0, -70]))]
    for s, x in (("l", 10.0), ("r", -10.0)):
        for end, z, par in (("hind", -40.0, "pelvis"), ("front", 40.0, "chest")):
            rows += [(f"{end}_thigh_{s}", par, np.array([x, 55.0, z])), (f"{end}_knee_{s}", f"{end}_thigh_{s}", np.array([x, 30.0, z + 5])),
                     (f"{end}_ankle_{s}", f"{end}_knee_{s}", np.array([x, 8.0, z])), (f"{end}_toe_{s}", f"{end}_ankle_{s}", np.array([x, 0.0, z + 8]))]
    return rigs.rig_from_rows(rows, rng, name="quadruped")


def _two_humanoids(rng):
    sk = rigs.mixamo_rig(rng)
    a = rigs.rig_from_positions(["a_" + n for n in sk.names], list(sk.parents), rigs.lafan1_tpose_positions(0.9), rng)
    b_pos = rigs.lafan1_tpose_positions(0.9) + np.array([150.0, 0, 0])
    rows = [("stage", None, np.zeros(3))]
    for pre, pos in (("a_", rigs.lafan1_tpose_positions(0.9)), ("b_", b_pos)):
        for i, n in enumerate(sk.names):
            p = sk.parents[i]
            rows.append((pre + n, "stage" if p < 0 else pre + sk.names[p], pos[i]))
    del a
    return rigs.rig_from_rows(rows, rng, name="two")


@pytest.mark.parametrize("make,why", [
    (_quadruped, "no humanoid structure"),
    (lambda rng: rigs.rig_from_rows([(f"b{i}", f"b{i - 1}" if i else None, np.array([0, 10.0 * i, 0])) for i in range(8)], rng),
     "no humanoid structure"),
    (lambda rng: rigs.rig_from_rows([("prop", None, np.zeros(3)), ("lid", "prop", np.array([0, 5.0, 0])),
                                     ("handle", "prop", np.array([5.0, 0, 0]))], rng), "no humanoid structure"),
    (_two_humanoids, "two candidate skeletons"),
])
def test_not_one_humanoid_fails_in_one_line(make, why, tmp_path):
    from usdinbetween.interchange.bvh import write_bvh
    from usdinbetween.runtime.cli import main
    sk = make(np.random.default_rng(11))
    with pytest.raises(RigMapError, match=why):
        RigMap.build(sk, source_name="x.bvh")
    # the command line: one line, exit 2, nothing written
    clip = Clip(sk, np.repeat(sk.rest_rotations[None], 3, 0), np.repeat(sk.offsets[None], 3, 0), fps=30)
    src = tmp_path / "x.bvh"
    write_bvh(clip, src)
    out = tmp_path / "map.json"
    import contextlib
    import io
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["rigmap", str(src), "-o", str(out)])
    assert rc == 2 and not out.exists()
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and why in lines[0] and str(src) in lines[0] and "usdinbetween rigmap" in lines[0]


def test_rigmap_command_writes_the_editable_map(tmp_path, capsys):
    from usdinbetween.interchange.bvh import write_bvh
    from usdinbetween.runtime.cli import main
    sk, exp = rigs.genesis_rig(np.random.default_rng(12))
    clip = Clip(sk, np.repeat(sk.rest_rotations[None], 3, 0), np.repeat(sk.offsets[None], 3, 0), fps=30)
    write_bvh(clip, tmp_path / "g.bvh")
    assert main(["rigmap", str(tmp_path / "g.bvh"), "-o", str(tmp_path / "map.json")]) == 0
    text = capsys.readouterr().out
    assert "lShldrBend" in text and "conf" in text and "twist" in text.lower()
    data = json.loads((tmp_path / "map.json").read_text())
    assert data["joints"] == exp and set(data["confidence"]) == set(exp)
    # the JSON is what --rig-map takes; an edit is honoured
    data["joints"]["Neck"] = "neckUpper"
    (tmp_path / "map.json").write_text(json.dumps(data))
    rm = RigMap.build(sk, str(tmp_path / "map.json"))
    assert sk.names[rm.mapping["Neck"]] == "neckUpper"


def test_bvh_keeps_a_rig_whose_joints_are_not_in_depth_first_order(tmp_path):
    """The rigs above list joints in no particular order (as glTF and USD files may): the
    BVH writer writes the hierarchy depth first, and the motion columns must follow it."""
    from usdinbetween.interchange.bvh import read_bvh, write_bvh
    sk, _ = rigs.genesis_rig(np.random.default_rng(13))
    clip = rm_clip = RigMap.build(sk).from_lafan1(rigs.random_lafan1_motion(np.random.default_rng(14), T=5))
    write_bvh(clip, tmp_path / "g.bvh")
    back = read_bvh(tmp_path / "g.bvh")
    assert back.skeleton.names != sk.names                     # reordered depth first
    idx = [sk.names.index(n) for n in back.skeleton.names]
    assert np.abs(clip_fk(rm_clip)[1][:, idx] - clip_fk(back)[1]).max() < 1e-3


def test_mixamo_bvh_head_top_joint_is_not_the_head(tmp_path):
    """Mixamo's BVH export writes HeadTop_End as a JOINT with its own End Site; it was taken
    for the head (the fill 35 cm off, found by QA). The same rig as glTF has no End Sites and
    mapped right."""
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.skeleton import Skeleton
    sk, _ = rigs.preset_rig("mixamo", np.random.default_rng(4))
    head = next(i for i, n in enumerate(sk.names) if n.endswith("Head"))
    g, _ = fk(sk.rest_rotations, sk.offsets, sk.parents)
    up = quat.inv_rotate(g[head], np.array([0.0, 18.5, 0.0]))      # 18.5 cm above the head, in its own axes
    names = list(sk.names) + ["mixamorig:HeadTop_End"]
    parents = np.concatenate([sk.parents, [head]])
    offsets = np.concatenate([sk.offsets, [up]])
    rest = np.concatenate([sk.rest_rotations, quat.identity((1,))])
    top = Skeleton(names=names, parents=parents, offsets=offsets, rest_rotations=rest, name="mixamo",
                   end_sites={len(names) - 1: [np.array([0.0, 1.0, 0.0])]})
    st = match_structure(top)
    assert top.names[st.mapping["Head"]] == sk.names[head]
    assert RigMap.build(top).mapping["Head"] == head


def test_a_face_root_named_so_ends_the_neck_chain():
    """Character Creator's CC_Base_FacialBone placed 5 cm up and 5 cm forward of the head
    (45 deg off the neck: the sharp-turn rule lets it through) was taken for the head, so
    the head was calibrated toward the jaw (found by QA). A face rig's root by its name ends
    the chain."""
    sk, expected = rigs.character_creator_rig(np.random.default_rng(5))
    g, p = fk(sk.rest_rotations, sk.offsets, sk.parents)
    head, face = sk.index("CC_Base_Head"), sk.index("CC_Base_FacialBone")
    p = p.copy()
    p[face] = p[head] + np.array([0.0, 5.0, 5.0])
    offsets = sk.offsets.copy()
    for j in range(len(sk)):
        if j == face or sk.parents[j] == face:
            offsets[j] = quat.inv_rotate(g[sk.parents[j]], p[j] - p[sk.parents[j]])
    moved = sk.copy(offsets=offsets)
    st = match_structure(moved)
    assert moved.names[st.mapping["Head"]] == "CC_Base_Head"
    assert moved.names[st.mapping["Neck"]] == expected["Neck"]


def test_a_crouched_rest_pose_does_not_shift_the_legs():
    """A Mixamo-named rig whose rest (bind) pose is a deep crouch (thighs 75 deg up, knees
    bent 75 deg, the trunk leaning 30 deg): structure shifted every leg joint one down with
    confidence 0.5-0.66 and rigmap accepted it (found by QA). Unsure structure gives way to
    a whole preset's names (a crouch too deep to stand is then refused as no standing pose)."""
    from usdinbetween.interchange.kinematics import local_from_global_rotations
    from usdinbetween.interchange.skeleton import Skeleton
    sk, _ = rigs.preset_rig("mixamo", np.random.default_rng(8))
    g, p = fk(sk.rest_rotations, sk.offsets, sk.parents)
    names = list(sk.names)
    parents = list(sk.parents)
    offsets = list(sk.offsets)
    rest_g = list(g)
    for side in ("Left", "Right"):                       # Mixamo's toe end joints
        toe = next(i for i, n in enumerate(names) if n.endswith(side + "ToeBase"))
        names.append(names[toe].replace("ToeBase", "Toe_End"))
        parents.append(toe)
        offsets.append(quat.inv_rotate(g[toe], np.array([0.0, 0.0, 8.0])))
        rest_g.append(g[toe])
    G = np.array(rest_g)
    lat = np.array([1.0, 0.0, 0.0])
    idx = {n.split(":")[-1]: i for i, n in enumerate(names)}
    bend = lambda deg: quat.from_angle_axis(np.radians(deg), lat)
    kids = {j: [c for c in range(len(names)) if parents[c] == j] for j in range(len(names))}

    def turn(j, q):                                     # the joint and everything below it
        G[j] = quat.mul(q, G[j])
        for c in kids[j]:
            turn(c, q)
    for side in ("Left", "Right"):
        turn(idx[side + "UpLeg"], bend(-75.0))
        turn(idx[side + "Leg"], bend(150.0))
    turn(idx["Spine"], bend(30.0))
    crouch = Skeleton(names, np.array(parents), np.array(offsets),
                      rest_rotations=local_from_global_rotations(G, np.array(parents)), name="crouch")
    rm = RigMap.build(crouch)
    for side in ("Left", "Right"):
        for part, name in (("UpLeg", "UpLeg"), ("Leg", "Leg"), ("Foot", "Foot"), ("Toe", "ToeBase")):
            assert names[rm.mapping[side + part]].endswith(side + name), (side + part, names[rm.mapping[side + part]])
    assert any("structure unsure" in n for n in rm.notes)


@pytest.mark.parametrize("face", [(1.0, 5.0), (5.0, 5.0), (6.0, 5.0), (8.0, 3.0)])
def test_the_head_of_a_face_rig_is_not_calibrated_towards_its_face_root(face):
    """CC's head has one child, its face root (jaw and eyes below it) a little up and 5 cm
    forward; taken for the head's bone it turned the head 79 deg (found by review). A face
    root as far up as forward (45 deg off the neck line, or less) was still taken for it: the
    head went to LaFAN1 pitched 40-45 deg at every frame and the model's fill of a CC4 rig
    moved the toes 22 cm and the thighs 27 deg (found by QA). On LaFAN1 the rest T-pose's
    head stands like the neck, upright."""
    from usdinbetween.interchange.clip import Clip
    sk, expected = rigs.character_creator_rig(np.random.default_rng(5), face=face)
    rm = RigMap.build(sk)
    rest = Clip(sk, sk.rest_rotations[None], sk.offsets[None], fps=30)
    on = rm.to_lafan1(rest)
    g, p = fk(on.rotations, on.positions, on.skeleton.parents)
    head, neck = on.skeleton.index("Head"), on.skeleton.index("Neck")
    assert np.degrees(quat.angle(g[0, head], g[0, neck])) < 15.0
