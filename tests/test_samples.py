"""The shipped samples (samples/, built by scripts/make_samples.py): they exist, are small,
read back with the library readers with the same skeleton and keys, keys one second apart
after a 10-frame context run, and pass UsdValidation and the Khronos glTF validator."""
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.gltf import read_gltf
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.interchange.usd import read_usd

TESTS = Path(__file__).resolve().parent
SAMPLES = TESTS.parent / "samples"
USDA, GLB, BVH = SAMPLES / "stage.usda", SAMPLES / "stage.glb", SAMPLES / "walk_lafan1.bvh"
FPS = 30
UE5_JOINTS = (["root", "pelvis"] + [f"spine_0{k}" for k in range(1, 6)] + ["neck_01", "neck_02", "head"]
              + [f"{b}_{s}" for s in "lr" for b in ("clavicle", "upperarm", "lowerarm", "hand")]
              + [f"{b}_{s}" for s in "lr" for b in ("thigh", "calf", "foot", "ball")])


@pytest.fixture(scope="module")
def usd_clip():
    return read_usd(USDA)


@pytest.fixture(scope="module")
def gltf_clip():
    return read_gltf(GLB)


def test_files_exist_and_are_small():
    for p in (USDA, GLB, BVH, SAMPLES / "README.md"):
        assert p.is_file(), f"{p} is missing: run python scripts/make_samples.py"
    for p in (USDA, GLB, BVH):
        assert 1000 < p.stat().st_size < 1_000_000, p


def test_keys_one_second_apart_after_context(usd_clip):
    keys = np.nonzero(usd_clip.keys)[0]
    assert usd_clip.fps == FPS
    assert list(keys[:10]) == list(range(10))  # a full 10-frame context before the first gap
    assert keys[10] == 40
    assert (np.diff(keys[10:]) == FPS).all() and len(keys) > 12
    assert keys[-1] == usd_clip.num_frames - 1  # the clip ends on a key
    assert 200 <= usd_clip.num_frames <= 300


def test_usd_authors_only_key_samples(usd_clip):
    from pxr import Usd, UsdGeom, UsdSkel
    stage = Usd.Stage.Open(str(USDA))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert stage.GetTimeCodesPerSecond() == FPS
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == usd_clip.num_frames - 1
    assert stage.GetDefaultPrim().GetPath() == "/Character"
    assert stage.GetPrimAtPath("/Character").IsA(UsdSkel.Root)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Skeleton/Anim"))
    keys = list(np.nonzero(usd_clip.keys)[0])
    assert anim.GetRotationsAttr().GetTimeSamples() == keys
    assert anim.GetTranslationsAttr().GetTimeSamples() == keys
    assert not anim.GetPrim().GetCustomDataByKey("usdinbetween:keyTimeCodes")  # keys = samples
    # A skinned body bound to the skeleton.
    body = stage.GetPrimAtPath("/Character/Body")
    assert body.IsA(UsdGeom.Mesh) and body.HasAPI(UsdSkel.BindingAPI)
    b = UsdSkel.BindingAPI(body)
    assert b.GetSkeletonRel().GetTargets() == ["/Character/Skeleton"]
    idx = np.asarray(b.GetJointIndicesPrimvar().Get())
    assert len(idx) == len(UsdGeom.Mesh(body).GetPointsAttr().Get())
    assert idx.min() >= 0 and idx.max() < len(UE5_JOINTS)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    assert len(skel.GetRestTransformsAttr().Get()) == len(skel.GetBindTransformsAttr().Get()) == len(UE5_JOINTS)


def test_engine_rig_with_non_identity_rest(usd_clip):
    sk = usd_clip.skeleton
    assert sk.names == UE5_JOINTS
    rest = quat.abs_w(quat.normalize(sk.rest_rotations))
    assert (rest[:, 0] < 0.999).all(), "every rest orientation differs from identity"
    # A-pose: upper arms roughly 45 degrees below horizontal in the rest pose.
    from usdinbetween.interchange.kinematics import rest_fk
    _, p = rest_fk(sk)
    for s in "lr":
        v = p[sk.index(f"lowerarm_{s}")] - p[sk.index(f"upperarm_{s}")]
        down = np.degrees(np.arcsin(-v[1] / np.linalg.norm(v)))
        assert 30 < down < 60


def test_usd_and_gltf_agree(usd_clip, gltf_clip):
    assert gltf_clip.skeleton.names == usd_clip.skeleton.names
    assert np.array_equal(gltf_clip.skeleton.parents, usd_clip.skeleton.parents)
    assert gltf_clip.num_frames == usd_clip.num_frames and gltf_clip.fps == FPS
    assert np.array_equal(gltf_clip.keys, usd_clip.keys)
    k = np.nonzero(usd_clip.keys)[0]
    _, pu = clip_fk(usd_clip)
    _, pg = clip_fk(gltf_clip)
    assert np.abs(pu[k] - pg[k]).max() < 0.01  # cm
    assert pu[k][..., 1].min() > -3.0  # feet on (not under) the ground
    assert np.linalg.norm(pu[-1, 1, [0, 2]] - pu[0, 1, [0, 2]]) > 500  # it walks


def test_bvh_is_the_same_walk_on_lafan1(usd_clip):
    c = read_bvh(BVH)
    assert c.skeleton.same_topology(lafan1()) and c.num_frames == usd_clip.num_frames and c.fps == FPS
    _, pl = clip_fk(c)
    _, pu = clip_fk(usd_clip)
    L, U = c.skeleton.names, usd_clip.skeleton.names
    k = np.nonzero(usd_clip.keys)[0]
    for (a, b), (x, y) in [(("LeftArm", "LeftForeArm"), ("upperarm_l", "lowerarm_l")),
                           (("RightForeArm", "RightHand"), ("lowerarm_r", "hand_r")),
                           (("LeftUpLeg", "LeftLeg"), ("thigh_l", "calf_l")),
                           (("RightLeg", "RightFoot"), ("calf_r", "foot_r"))]:
        v1 = pl[k, L.index(b)] - pl[k, L.index(a)]
        v2 = pu[k, U.index(y)] - pu[k, U.index(x)]
        cos = (v1 * v2).sum(-1) / np.linalg.norm(v1, axis=-1) / np.linalg.norm(v2, axis=-1)
        assert cos.min() > np.cos(np.radians(2.0)), (a, b)


def test_usd_validation():
    from pxr import Usd, UsdValidation
    stage = Usd.Stage.Open(str(USDA))
    reg = UsdValidation.ValidationRegistry()
    errs = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators()).Validate(stage)
    assert [(e.GetName(), e.GetMessage()) for e in errs] == []


def test_glb_validates():
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator runs on Node.js")
    if not (TESTS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("gltf-validator is not installed: run `npm install --prefix tests`")
    import json
    p = subprocess.run([node, str(TESTS / "gltf_validate.mjs"), str(GLB)], capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 1), p.stderr
    issues = json.loads(p.stdout)["issues"]
    assert issues["numErrors"] == 0, issues["messages"][:5]
    assert issues["numWarnings"] == 0, issues["messages"][:5]


def test_readme_credits_the_data():
    text = (SAMPLES / "README.md").read_text()
    for s in ("CC BY-NC 4.0", "Bandai Namco Research Motion Dataset", "arXiv:2306.08861",
              "scripts/make_samples.py", "dataset-2_walk_youthful_003"):
        assert s in text
