"""A root-motion bone above the hips (UE's ``root``, a Biped's ``Bip01``) travels with the
character between keys. It used to keep frame 0's transform on every generated frame and
jump back to its authored value at each key: a 1.4-2.8 m teleport per key for an engine
that moves the capsule with it (found by QA on a UE-style UsdSkel export)."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.kinematics import clip_fk, fk
from usdinbetween.interchange.rootmotion import follow_between_keys
from usdinbetween.interchange.skeleton import Skeleton
from usdinbetween.runtime.cli import main


def test_follow_between_keys_by_hand():
    """root -> hips, Y up. Keys 0 and 4; the fill walks the hips 10 cm/frame along +X at
    height 90 while the root (on the ground, 2 cm behind the hips at key 0, 6 cm at key 4)
    was left at the origin by the rig map. Hand-computed: root x = 10 t - (2 + t), height 0;
    the root turns 0 -> 40 deg about Y (10 deg a frame); the hips keep their world place."""
    parents = np.array([-1, 0])
    T = 5
    rot = np.tile(quat.identity((2,)), (T, 1, 1))
    pos = np.zeros((T, 2, 3))
    pos[:, 1] = np.stack([10.0 * np.arange(T), np.full(T, 90.0), np.zeros(T)], axis=1)   # hips world (root at origin)
    keyed_rot, keyed_pos = rot.copy(), pos.copy()
    yaw = lambda deg: quat.from_angle_axis(np.radians(deg), np.array([0.0, 1.0, 0.0]))
    for t, back, deg in ((0, 2.0, 0.0), (4, 6.0, 40.0)):
        keyed_rot[t, 0] = yaw(deg)
        keyed_pos[t, 0] = [10.0 * t - back, 0.0, 0.0]
        keyed_rot[t, 1] = quat.inv(yaw(deg))                                        # hips world: identity
        keyed_pos[t, 1] = quat.inv_rotate(yaw(deg), np.array([back, 90.0, 0.0]))
    keys = np.array([True, False, False, False, True])
    r, p = follow_between_keys(rot, pos, keyed_rot, keyed_pos, keys, parents, 1, [0.0, 1.0, 0.0])
    G, P = fk(r, p, parents)
    np.testing.assert_allclose(P[:, 0], np.stack([10.0 * np.arange(T) - (2.0 + np.arange(T)), np.zeros(T), np.zeros(T)], 1),
                               atol=1e-9)
    for t in range(T):
        assert abs(np.degrees(quat.angle(G[t, 0], yaw(10.0 * t)))) < 1e-6
    np.testing.assert_allclose(P[:, 1], pos[:, 1], atol=1e-9)                     # the fill's hips, unchanged
    np.testing.assert_allclose(quat.abs_w(G[:, 1]), quat.abs_w(rot[:, 1]), atol=1e-9)
    # a root that stands still between the keys stays where it was authored
    still_rot, still_pos = keyed_rot.copy(), keyed_pos.copy()
    still_rot[4, 0], still_pos[4, 0] = keyed_rot[0, 0], keyed_pos[0, 0]
    _, P = fk(*follow_between_keys(rot, pos, still_rot, still_pos, keys, parents, 1, [0.0, 1.0, 0.0]), parents)
    np.testing.assert_allclose(P[:, 0], np.tile(keyed_pos[0, 0], (T, 1)), atol=1e-9)


def _root_motion_walk():
    """The sample walk on LaFAN1 plus a ``root`` joint on the ground under the hips that
    carries the travel (the hips local to it), as UE rigs do."""
    c = read_bvh("samples/walk_lafan1.bvh")
    sk = c.skeleton
    T, J = c.num_frames, len(sk)
    parents = np.concatenate([[-1], np.asarray(sk.parents) + 1])
    parents[1] = 0
    names = ["root"] + list(sk.names)
    offsets = np.concatenate([[[0.0, 0.0, 0.0]], sk.offsets])
    rest = np.concatenate([quat.identity((1,)), sk.rest_rotations])
    rig = Skeleton(names=names, parents=parents, offsets=offsets, rest_rotations=rest, name="ue_like")
    _, P = clip_fk(c)
    ground = P[:, 0] * np.array([1.0, 0.0, 1.0])
    rot = np.concatenate([np.tile(quat.identity((1,)), (T, 1, 1)), c.rotations], axis=1)
    pos = np.concatenate([ground[:, None], c.positions], axis=1)
    pos[:, 1] = P[:, 0] - ground
    return c, Clip(rig, rot, pos, fps=c.fps)


def test_root_motion_bone_travels_with_the_character(tmp_path, capsys):
    lafan, rig_clip = _root_motion_walk()
    src = tmp_path / "rootmotion.bvh"
    write_bvh(rig_clip, src)
    out = tmp_path / "out.bvh"
    assert main(["fill", str(src), "--keys", "0-9,40,70,100,130", "-o", str(out)]) == 0, capsys.readouterr().err
    filled = read_bvh(out)
    _, P = clip_fk(filled)
    root, hips = P[:, 0], P[:, 1]
    # the root stays on the ground under the hips (as authored at every key), never jumping
    flat = np.linalg.norm((hips - root)[:, [0, 2]], axis=-1)
    assert flat.max() < 1.0, flat.max()
    assert np.abs(root[:, 1]).max() < 1e-3
    step = np.linalg.norm(np.diff(root, axis=0), axis=-1)
    assert step.max() < 8.0, step.max()                         # cm per frame; the walk itself moves about 4
    # and the body is where the same keys put it without a root bone
    ref = tmp_path / "lafan.bvh"
    write_bvh(lafan, ref)
    assert main(["fill", str(ref), "--keys", "0-9,40,70,100,130", "-o", str(tmp_path / "ref.bvh")]) == 0
    _, Pr = clip_fk(read_bvh(tmp_path / "ref.bvh"))
    assert np.abs(P[:, 1:] - Pr).max() < 1.0


def test_ik_target_bones_stay_on_the_feet_and_hands(tmp_path, capsys):
    """UE's ik_foot_l / ik_foot_r (under ik_foot_root under root) and ik_hand_gun copy the
    feet's and the right hand's world transforms; in generated frames they were left to
    their parents, up to a metre off the feet (found by QA)."""
    lafan, rig_clip = _root_motion_walk()
    sk = rig_clip.skeleton
    copies = {"ik_foot_l": "LeftFoot", "ik_foot_r": "RightFoot", "ik_hand_gun": "RightHand"}
    names = list(sk.names) + ["ik_foot_root"] + list(copies)
    n0 = len(sk)
    parents = np.concatenate([sk.parents, [0, n0, n0, 0]])
    offsets = np.concatenate([sk.offsets, np.zeros((4, 3))])
    rest = np.concatenate([sk.rest_rotations, quat.identity((4,))])
    rig = Skeleton(names=names, parents=parents, offsets=offsets, rest_rotations=rest, name="ue_ik")
    G, P = clip_fk(rig_clip)
    T = rig_clip.num_frames
    rot = np.concatenate([rig_clip.rotations, np.tile(quat.identity((4,)), (T, 1, 1))], axis=1)
    pos = np.concatenate([rig_clip.positions, np.zeros((T, 4, 3))], axis=1)
    root_g, root_p = G[:, 0], P[:, 0]
    for k, (ik, body) in enumerate(copies.items()):
        j, b = n0 + 1 + k, sk.names.index(body)
        rot[:, j] = quat.inv_mul(root_g, G[:, b])                  # ik_foot_root sits on root, at rest
        pos[:, j] = quat.inv_rotate(root_g, P[:, b] - root_p)
    src = tmp_path / "ik.bvh"
    write_bvh(Clip(rig, rot, pos, fps=rig_clip.fps), src)
    out = tmp_path / "out.bvh"
    assert main(["fill", str(src), "--keys", "0-9,40,70,100,130", "-o", str(out)]) == 0, capsys.readouterr().err
    Go, Po = clip_fk(read_bvh(out))
    for k, (ik, body) in enumerate(copies.items()):
        j, b = n0 + 1 + k, names.index(body)
        assert np.linalg.norm(Po[:, j] - Po[:, b], axis=-1).max() < 1e-3, ik            # on the joint it copies
        assert np.degrees(quat.angle(Go[:, j], Go[:, b])).max() < 1e-3, ik


def test_hips_that_never_translate_keep_their_offset():
    """3ds Max Biped BVH: Bip01 carries the position, Bip01 Pelvis only turns (no position
    channels). The root takes the hips' whole path, their height included; interpolating
    its height put the hips up to 6 cm off between keys (found by QA)."""
    parents = np.array([-1, 0])
    T = 5
    rot = np.tile(quat.identity((2,)), (T, 1, 1))
    pos = np.zeros((T, 2, 3))
    bob = np.array([0.0, 2.0, -1.0, 3.0, 0.0])
    pos[:, 1] = np.stack([10.0 * np.arange(T), 90.0 + bob, np.zeros(T)], axis=1)   # the fill's hips (root at origin)
    keyed_rot, keyed_pos = rot.copy(), np.zeros((T, 2, 3))
    keyed_pos[:, 0] = np.stack([10.0 * np.arange(T), bob, np.zeros(T)], axis=1)
    keyed_pos[:, 1] = [0.0, 90.0, 0.0]                                                 # never translates
    keys = np.array([True, False, False, False, True])
    r, p = follow_between_keys(rot, pos, keyed_rot, keyed_pos, keys, parents, 1, [0.0, 1.0, 0.0])
    np.testing.assert_allclose(p[:, 1], np.tile([0.0, 90.0, 0.0], (T, 1)), atol=1e-9)   # the offset kept
    _, P = fk(r, p, parents)
    np.testing.assert_allclose(P[:, 1], pos[:, 1], atol=1e-9)                          # the fill's hips, height too


def test_hips_keyed_at_one_height_off_their_rest_offset_still_translate():
    """A UE pelvis keyed at the same height at both keys (not its rest offset) is not a Biped
    pelvis without position channels: the root stays on the ground (found by review)."""
    parents = np.array([-1, 0])
    T = 5
    rot = np.tile(quat.identity((2,)), (T, 1, 1))
    pos = np.zeros((T, 2, 3))
    bob = np.array([0.0, 2.0, -1.0, 3.0, 0.0])
    pos[:, 1] = np.stack([10.0 * np.arange(T), 95.0 + bob, np.zeros(T)], axis=1)
    keyed_rot, keyed_pos = rot.copy(), np.zeros((T, 2, 3))
    keyed_pos[:, 0] = np.stack([10.0 * np.arange(T), np.zeros(T), np.zeros(T)], axis=1)
    keyed_pos[:, 1] = [0.0, 95.0, 0.0]                              # both keys at 95, the rest offset is 90
    keys = np.array([True, False, False, False, True])
    r, p = follow_between_keys(rot, pos, keyed_rot, keyed_pos, keys, parents, 1, [0.0, 1.0, 0.0],
                               hips_offset=np.array([0.0, 90.0, 0.0]))
    _, P = fk(r, p, parents)
    np.testing.assert_allclose(P[:, 0, 1], 0.0, atol=1e-9)        # the root on the ground
    np.testing.assert_allclose(P[:, 1], pos[:, 1], atol=1e-9)      # the hips where the fill has them


def test_an_ik_bone_off_its_joint_at_one_key_is_still_followed_elsewhere(tmp_path, capsys):
    """ik_foot_l moved 20 cm off the foot at one key: following was switched off for the
    whole clip (38-42 cm off the foot in gaps whose keys both have it on; found by QA). Now
    only the gaps next to that key are left alone."""
    lafan, rig_clip = _root_motion_walk()
    sk = rig_clip.skeleton
    n0 = len(sk)
    names = list(sk.names) + ["ik_foot_l"]
    rig = Skeleton(names=names, parents=np.concatenate([sk.parents, [0]]),
                   offsets=np.concatenate([sk.offsets, np.zeros((1, 3))]),
                   rest_rotations=np.concatenate([sk.rest_rotations, quat.identity((1,))]), name="ue_ik1")
    G, P = clip_fk(rig_clip)
    T = rig_clip.num_frames
    b = sk.names.index("LeftFoot")
    rot = np.concatenate([rig_clip.rotations, quat.inv_mul(G[:, 0], G[:, b])[:, None]], axis=1)
    pos = np.concatenate([rig_clip.positions, quat.inv_rotate(G[:, 0], P[:, b] - P[:, 0])[:, None]], axis=1)
    pos[100, n0] += [20.0, 0.0, 0.0]                              # off the foot at key 100 only
    write_bvh(Clip(rig, rot, pos, fps=rig_clip.fps), tmp_path / "ik1.bvh")
    out = tmp_path / "o.bvh"
    assert main(["fill", str(tmp_path / "ik1.bvh"), "--keys", "0-9,40,70,100,130,160", "-o", str(out)]) == 0, \
        capsys.readouterr().err
    _, Po = clip_fk(read_bvh(out))
    off = np.linalg.norm(Po[:, n0] - Po[:, names.index("LeftFoot")], axis=-1)
    assert off[10:70].max() < 1e-3 and off[131:160].max() < 1e-3, (off[10:70].max(), off[131:160].max())
    # and the user is told which key and what it means (it was silent)
    err = capsys.readouterr().err
    assert "IK bone 'ik_foot_l' is off 'LeftFoot' at key frame 100:" in err and err.count("ik_foot_l") == 1
