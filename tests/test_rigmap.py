"""Rig maps: preset detection, name matching, JSON maps, and exact round trips
LaFAN1 -> engine rig -> LaFAN1 for synthetic rigs with different rest poses."""
import json

import numpy as np
import pytest

from usdinbetween.interchange import quat
from usdinbetween.interchange.errors import RigMapError
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import RigMap, choose_preset, preset_names
from usdinbetween.interchange.skeleton import Skeleton, lafan1

from rigs import bandai_shaped_rig, mixamo_rig, random_lafan1_motion, ue5_rig


def angle_deg(a, b):
    return np.degrees(2 * np.arccos(np.clip(np.abs(quat.dot(quat.normalize(a), quat.normalize(b))), 0, 1)))


def test_presets_ship_as_data():
    assert {"lafan1", "mixamo", "ue4", "ue5", "unity", "rigify", "vrm", "cmu", "bandai"} <= set(preset_names())


@pytest.mark.parametrize("spelling", ["mixamorig:", "mixamorig_", "mixamorig", "mixamorig1:", ""])
def test_mixamo_spellings_detected(spelling):
    rig = mixamo_rig(np.random.default_rng(0), spelling)
    name, m = choose_preset(rig.names)
    assert name == "mixamo"
    assert rig.names[m["LeftToe"]] == spelling + "LeftToeBase"


@pytest.mark.parametrize("names,expected", [
    (["pelvis", "spine_01", "spine_02", "spine_03", "spine_04", "spine_05", "neck_01", "head", "thigh_l", "calf_l", "foot_l",
      "thigh_r", "calf_r", "foot_r", "upperarm_l", "lowerarm_l", "hand_l", "upperarm_r", "lowerarm_r", "hand_r"], "ue5"),
    (["pelvis", "spine_01", "spine_02", "spine_03", "neck_01", "head", "thigh_l", "calf_l", "foot_l", "ball_l",
      "thigh_r", "calf_r", "foot_r", "upperarm_l", "lowerarm_l", "hand_l", "upperarm_r", "lowerarm_r", "hand_r"], "ue4"),
    (["Hips", "Spine", "Chest", "UpperChest", "Neck", "Head", "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "RightUpperLeg",
      "RightLowerLeg", "RightFoot", "LeftUpperArm", "LeftLowerArm", "LeftHand", "RightUpperArm", "RightLowerArm", "RightHand"], "unity"),
    (["hips", "spine", "chest", "neck", "head", "leftUpperLeg", "leftLowerLeg", "leftFoot", "rightUpperLeg", "rightLowerLeg",
      "rightFoot", "leftUpperArm", "leftLowerArm", "leftHand", "rightUpperArm", "rightLowerArm", "rightHand", "leftToes"], "unity"),
    (["J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_Neck", "J_Bip_C_Head", "J_Bip_L_UpperLeg", "J_Bip_L_LowerLeg",
      "J_Bip_L_Foot", "J_Bip_R_UpperLeg", "J_Bip_R_LowerLeg", "J_Bip_R_Foot", "J_Bip_L_UpperArm", "J_Bip_L_LowerArm",
      "J_Bip_L_Hand", "J_Bip_R_UpperArm", "J_Bip_R_LowerArm", "J_Bip_R_Hand"], "vrm"),
    (["DEF-spine", "DEF-spine.001", "DEF-spine.002", "DEF-spine.003", "DEF-spine.004", "DEF-spine.005", "DEF-spine.006",
      "DEF-thigh.L", "DEF-shin.L", "DEF-foot.L", "DEF-toe.L", "DEF-thigh.R", "DEF-shin.R", "DEF-foot.R", "DEF-toe.R",
      "DEF-upper_arm.L", "DEF-forearm.L", "DEF-hand.L", "DEF-upper_arm.R", "DEF-forearm.R", "DEF-hand.R"], "rigify"),
    (["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot",
      "RightToeBase", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", "LeftShoulder", "LeftArm", "LeftForeArm",
      "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand"], "cmu"),
    (["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L", "Shoulder_R",
      "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R",
      "Foot_R", "Toes_R"], "bandai"),
    (lafan1().names, "lafan1"),
])
def test_preset_chosen_by_joint_names(names, expected):
    assert choose_preset(names)[0] == expected


def _chain_skeleton(names, parents):
    offs = np.tile([0.0, 10.0, 0.0], (len(names), 1))
    return Skeleton(names, parents, offs)


def test_auto_match_without_preset():
    names = ["root_jnt", "pelvis_jnt", "spine_a", "spine_b", "neck_jnt", "head_jnt",
             "l_thigh", "l_knee", "l_ankle", "r_thigh", "r_knee", "r_ankle",
             "l_clavicle", "l_upperarm", "l_elbow", "l_wrist", "r_clavicle", "r_upperarm", "r_elbow", "r_wrist"]
    parents = [-1, 0, 1, 2, 3, 4, 1, 6, 7, 1, 9, 10, 3, 12, 13, 14, 3, 16, 17, 18]
    from usdinbetween.interchange.rigmap import auto_match
    m = auto_match(names, parents)
    got = {k: names[v] for k, v in m.items() if v is not None}
    assert got["LeftUpLeg"] == "l_thigh" and got["RightLeg"] == "r_knee" and got["LeftHand"] == "l_wrist"
    assert got["Head"] == "head_jnt" and got["Neck"] == "neck_jnt"
    assert got["Spine"] == "spine_a" and got["Spine2"] == "spine_b"


def test_unmappable_rig_names_what_is_missing():
    sk = _chain_skeleton(["a", "b", "c"], [-1, 0, 1])
    with pytest.raises(RigMapError, match=r"weird\.bvh: .*no humanoid structure.*hips.*usdinbetween rigmap"):
        RigMap.build(sk, None, source_name="weird.bvh")


def test_json_map_with_unknown_joint(tmp_path):
    rig = mixamo_rig(np.random.default_rng(1))
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"joints": {"Hips": "mixamorig:Hips", "LeftHand": "NoSuchJoint"}}))
    with pytest.raises(RigMapError, match="NoSuchJoint"):
        RigMap.build(rig, str(p))
    p.write_text(json.dumps({"joints": {"Pelvis": "mixamorig:Hips"}}))
    with pytest.raises(RigMapError, match="Pelvis"):
        RigMap.build(rig, str(p))


def test_json_map_works(tmp_path):
    rig = mixamo_rig(np.random.default_rng(2))
    mapping = {n: "mixamorig:" + ("LeftToeBase" if n == "LeftToe" else "RightToeBase" if n == "RightToe" else n) for n in lafan1().names}
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"joints": mapping}))
    rm = RigMap.build(rig, str(p))
    assert rm.preset.startswith("json")
    assert rig.names[rm.mapping["LeftToe"]] == "mixamorig:LeftToeBase"


def _swap(name: str) -> str:
    return name.replace("Left", "@").replace("Right", "Left").replace("@", "Right")


@pytest.mark.parametrize("what", ["all", "arms"])
def test_json_map_with_sides_swapped_is_refused(tmp_path, what):
    """A map that puts LaFAN1's left limbs on the body's right (left = up x forward, the
    feet pointing forward) fails loudly (it was accepted: the fill ran mirrored, 10-18 cm off
    on the CMU walk); the right map of the same rig passes."""
    rig = mixamo_rig(np.random.default_rng(2))
    toe = {"LeftToe": "LeftToeBase", "RightToe": "RightToeBase"}
    good = {n: "mixamorig:" + toe.get(n, n) for n in lafan1().names}
    arms = ("Shoulder", "Arm", "ForeArm", "Hand")
    bad = {n: (_swap(v) if what == "all" or n.endswith(arms) else v) for n, v in good.items()}
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"joints": bad}))
    with pytest.raises(RigMapError, match=r"left and right swapped: .*LeftArm 'mixamorig:RightArm' is right of"):
        RigMap.build(rig, str(p))
    p.write_text(json.dumps({"joints": good}))
    RigMap.build(rig, str(p))


@pytest.mark.parametrize("make", [mixamo_rig, ue5_rig, bandai_shaped_rig])
def test_round_trip_lafan1_rig_lafan1(make):
    rng = np.random.default_rng(3)
    rig = make(rng)
    rm = RigMap.build(rig, None)
    assert rm.preset in ("mixamo", "ue5", "bandai")
    clip = random_lafan1_motion(rng, absorb_spine1=True)
    on_rig = rm.from_lafan1(clip)
    back = rm.to_lafan1(on_rig)
    g0, p0 = clip_fk(clip)
    g1, p1 = clip_fk(back)
    assert angle_deg(g0, g1).max() < 1e-4 * 180 / np.pi  # 1e-4 rad-equivalent on quaternions
    assert np.abs(quat.abs_w(g0) - quat.abs_w(g1)).max() < 1e-4
    assert np.abs(p0 - p1).max() < 1e-3


def test_reference_pose_makes_rest_orientations_irrelevant():
    """The same physical motion on two rigs with different random local frames gives the
    same LaFAN1 clip: rest orientations are calibrated away."""
    clip = random_lafan1_motion(np.random.default_rng(4))
    outs = []
    for seed in (10, 11):
        rig = mixamo_rig(np.random.default_rng(seed))
        rm = RigMap.build(rig, None)
        outs.append(clip_fk(rm.to_lafan1(rm.from_lafan1(clip)))[1])
    assert np.abs(outs[0] - outs[1]).max() < 1e-3


def test_ue5_a_pose_maps_arm_directions():
    """A UE5 rig in its A-pose rest: the rest pose must map to LaFAN1 arms pointing 45
    degrees down, not to a T-pose."""
    rig = ue5_rig(np.random.default_rng(5), a_pose=45.0)
    rm = RigMap.build(rig, None)
    from usdinbetween.interchange.clip import Clip
    rest = Clip(rig, rig.rest_rotations[None], rig.offsets[None], fps=30)
    lf = rm.to_lafan1(rest)
    _, p = clip_fk(lf)
    sk = lafan1()
    arm = p[0, sk.index("LeftHand")] - p[0, sk.index("LeftArm")]
    up = p[0, sk.index("Head")] - p[0, sk.index("Hips")]
    cosang = np.dot(arm, up) / np.linalg.norm(arm) / np.linalg.norm(up)
    assert abs(np.degrees(np.arccos(cosang)) - 135.0) < 2.0


def test_root_scaled_by_leg_length():
    rng = np.random.default_rng(6)
    rig = mixamo_rig(rng)  # 0.9 x LaFAN1 proportions
    rm = RigMap.build(rig, None)
    assert rm.scale == pytest.approx(1 / 0.9, rel=1e-6)
    clip = random_lafan1_motion(rng)
    on_rig = rm.from_lafan1(clip)
    travel_l = np.linalg.norm(clip.root_positions[-1] - clip.root_positions[0])
    _, prig = clip_fk(on_rig)
    travel_r = np.linalg.norm(prig[-1, 0] - prig[0, 0])
    assert travel_r == pytest.approx(travel_l * 0.9, rel=0.02)


def test_body_frame_by_hand():
    """The body frame of a standing pose: head above the hips, left hip on +X. It maps the
    pose's up (hips -> head) exactly onto +Y and its hip axis into the XY plane with x > 0,
    whatever the pose's place in the world or a tilted pelvis (left hip 6 cm higher)."""
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.rigmap.reference import body_frame
    g = np.zeros((4, 3))
    g[0] = [0.0, 95.0, 0.0]           # hips
    g[1] = [0.0, 165.0, 0.0]          # head
    g[2] = [10.0, 94.0, 0.0]          # left hip
    g[3] = [-10.0, 94.0, 0.0]         # right hip
    turn = quat.from_angle_axis(np.radians(90.0), np.array([0.0, 1.0, 0.0]))      # facing +X instead of +Z
    for pose, tilt in ((g, 0.0), (g + [500.0, 0.0, -300.0], 0.0), (g.copy(), 6.0), (quat.rotate(turn, g) + 40.0, 6.0)):
        pose = pose.copy()
        left_hip = 2
        pose[left_hip] = pose[left_hip] + [0.0, tilt, 0.0]
        r = body_frame(pose, 0, 1, 2, 3)
        up = quat.rotate(r, (pose[1] - pose[0]) / np.linalg.norm(pose[1] - pose[0]))
        np.testing.assert_allclose(up, [0.0, 1.0, 0.0], atol=1e-9)
        hip_axis = quat.rotate(r, pose[2] - pose[3])
        assert abs(hip_axis[2]) < 1e-9 and hip_axis[0] > 19.0
    # the same standing pose anywhere in the world: the same frame
    np.testing.assert_allclose(body_frame(g + [500.0, 0.0, -300.0], 0, 1, 2, 3), body_frame(g, 0, 1, 2, 3), atol=1e-12)


def test_bind_pose_rotations_by_hand():
    """A chain of three 10 cm bones along +X at rest; bound with the middle joint turned 90 deg
    about +Z (the last bone then points along +Y). Its local rotation is (cos 45, 0, 0, sin 45),
    the others are identity. Matrices that are not a pose of the chain (identity ones, as some
    exporters write, or bones of another length) and the rest pose itself give None."""
    from usdinbetween.interchange.kinematics import bind_pose_rotations
    parents = np.array([-1, 0, 1])
    rest_t = np.array([[0.0, 0, 0], [10.0, 0, 0], [10.0, 0, 0]])
    rest_q = np.tile([1.0, 0, 0, 0], (3, 1))
    w = np.tile(np.eye(4), (3, 1, 1))
    w[1][:3, 3] = [10, 0, 0]
    w[1][:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    w[2][:3, :3] = w[1][:3, :3]
    w[2][:3, 3] = [10, 10, 0]
    got = bind_pose_rotations(w, parents, rest_t, rest_q)
    s = np.sqrt(0.5)
    assert np.allclose(got, [[1, 0, 0, 0], [s, 0, 0, s], [1, 0, 0, 0]], atol=1e-12)
    assert bind_pose_rotations(np.tile(np.eye(4), (3, 1, 1)), parents, rest_t, rest_q) is None
    longer = w.copy()
    longer[2][:3, 3] = [10, 13, 0]
    assert bind_pose_rotations(longer, parents, rest_t, rest_q) is None
    at_rest = np.tile(np.eye(4), (3, 1, 1))
    at_rest[1][:3, 3], at_rest[2][:3, 3] = [10, 0, 0], [20, 0, 0]
    assert bind_pose_rotations(at_rest, parents, rest_t, rest_q) is None
    # a joint with no matrix (a node between skin joints) stands at rest under its parent
    known = np.array([True, True, False])
    assert np.allclose(bind_pose_rotations(w, parents, rest_t, rest_q, known), got, atol=1e-12)


def test_one_bone_with_a_junk_bind_matrix_does_not_spoil_the_others():
    """A twelve-bone chain along +X bound with every joint turned 10 deg about +Z more than its
    parent, except that joint 5's matrix is the identity (an exporter's matrix for an unweighted
    bone): joint 5 keeps its rest rotation, the others get their 10 deg (joint 6: 20 deg, as it
    is 10 deg past joint 4's frame in which joint 5 stands at rest)."""
    from usdinbetween.interchange.kinematics import bind_pose_rotations
    J = 12
    parents = np.arange(J) - 1
    rest_t = np.tile([10.0, 0, 0], (J, 1))
    rest_t[0] = 0
    rest_q = np.tile([1.0, 0, 0, 0], (J, 1))
    step = quat.from_angle_axis(np.radians(10.0), np.array([0.0, 0, 1]))
    local = np.tile(step, (J, 1))
    g, p = (lambda r, t: __import__("usdinbetween.interchange.kinematics", fromlist=["fk"]).fk(r, t, parents))(local, rest_t)
    world = np.tile(np.eye(4), (J, 1, 1))
    world[:, :3, :3], world[:, :3, 3] = quat.to_matrix(g), p
    world[5] = np.eye(4)
    got = bind_pose_rotations(world, parents, rest_t, rest_q)
    assert got is not None
    deg = np.degrees(quat.angle(got, rest_q))
    assert np.allclose(deg[[1, 2, 3, 4, 7, 8, 9, 10, 11]], 10, atol=1e-6), deg
    assert deg[5] < 1e-6 and abs(deg[6] - 20) < 1e-6, deg
