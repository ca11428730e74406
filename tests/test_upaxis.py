"""Z-up clips in a Y-up format (BVH from Blender / 3ds Max): found from the motion, turned Y up
for the model and back. References: hand-computed turns, and the same capture written Y up."""
import numpy as np
import pytest

from usdinbetween.interchange import quat, upaxis
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.skeleton import lafan1
from usdinbetween.runtime.cli import main

from test_cli import WALK

# +90 deg about X: Y up -> Z up (what a Z-up tool writes)
TO_Z = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])


def test_the_turn_by_hand():
    assert np.allclose(quat.rotate(upaxis.Z_UP_TO_Y_UP, [0.0, 0.0, 1.0]), [0, 1, 0])
    assert np.allclose(quat.rotate(upaxis.Z_UP_TO_Y_UP, [0.0, 1.0, 0.0]), [0, 0, -1])
    up = np.array([[0, 0, 1.0]] * 3 + [[1.0, 0, 0]])         # 3 of 4 frames along +Z, one lying along +X
    assert upaxis.is_z_up(up)
    assert not upaxis.is_z_up(up[[0, 3, 3, 3]])
    assert not upaxis.is_z_up(-up)                              # upside down is motion, not a convention
    # standing along +Y in 1 of 4 frames: Y up, however long the rest lies along +Z
    assert not upaxis.is_z_up(np.array([[0, 0, 1.0]] * 3 + [[0, 1.0, 0]]))
    assert upaxis.is_z_up(np.array([[0, 0, 1.0]] * 19 + [[0, 1.0, 0]]))   # 1 in 20 frames: not enough to say


def test_a_skeleton_turned_as_a_whole_is_found_with_its_scale():
    L = lafan1().offsets
    got = upaxis.bone_frame_rotation(quat.rotate(TO_Z, L) * 0.01, L)
    assert got is not None
    q, s = got
    assert s == pytest.approx(0.01)
    assert quat.angle(q, TO_Z) < 1e-9
    assert upaxis.bone_frame_rotation(L, L) is None             # not turned
    bent = quat.rotate(TO_Z, L)
    bent[5] = L[5] * 2                                          # one bone another way: not a whole turn
    assert upaxis.bone_frame_rotation(bent, L) is None


def _z_up_variants(walk):
    """The walk written Z up: only the root turned; and every bone turned (a Blender export)."""
    q = TO_Z
    root_only = upaxis.turn_clip(walk, q)
    baked = upaxis.rebase_bones(walk, q)
    return {"root": root_only, "baked": baked}


def test_rebased_bones_give_the_turned_positions():
    walk = read_bvh(WALK)
    baked = upaxis.rebase_bones(walk, TO_Z)
    assert np.allclose(clip_fk(baked)[1], quat.rotate(TO_Z, clip_fk(walk)[1]), atol=1e-9)


@pytest.mark.parametrize("variant", ["root", "baked"])
def test_z_up_lafan1_walk_fills_as_the_y_up_one(tmp_path, variant):
    """The sample walk written Z up fills exactly as written Y up (turned), and stays Z up;
    before, the model saw a character lying down (20+ cm off, exit 0)."""
    walk = read_bvh(WALK)
    z = _z_up_variants(walk)[variant]
    src = tmp_path / f"walk_z_{variant}.bvh"
    write_bvh(z, src)
    assert main([str(src), "--keys", "15", "-o", str(tmp_path / "z.bvh")]) == 0
    assert main([str(WALK), "--keys", "15", "-o", str(tmp_path / "y.bvh")]) == 0
    pz = clip_fk(read_bvh(tmp_path / "z.bvh"))[1]
    py = clip_fk(read_bvh(tmp_path / "y.bvh"))[1]
    assert np.abs(quat.rotate(upaxis.Z_UP_TO_Y_UP, pz) - py).max() < 0.5     # cm (BVH text rounding)
    head, hips = lafan1().index("Head"), 0
    assert np.all(pz[:, head, 2] - pz[:, hips, 2] > 30)                      # the output stands along +Z


def test_z_up_rig_with_a_standing_rest_pose(tmp_path):
    """A Mixamo-named rig whose rest pose is a standing T-pose, exported Z up (offsets and
    rotations in Z-up world, as Blender's BVH exporter writes): the same fill as Y up."""
    from rigs import mixamo_rig, random_lafan1_motion
    from usdinbetween.interchange.rigmap import RigMap
    rng = np.random.default_rng(3)
    rig = mixamo_rig(rng, frames="identity")
    motion = random_lafan1_motion(rng, T=61, amplitude=0.3)
    y = RigMap.build(rig, None).from_lafan1(motion)
    z = upaxis.rebase_bones(y, TO_Z)
    for name, c in (("y", y), ("z", z)):
        write_bvh(c, tmp_path / f"{name}.bvh")
        assert main([str(tmp_path / f"{name}.bvh"), "--keys", "20", "-o", str(tmp_path / f"{name}.out.bvh")]) == 0
    pz = clip_fk(read_bvh(tmp_path / "z.out.bvh"))[1]
    py = clip_fk(read_bvh(tmp_path / "y.out.bvh"))[1]
    assert np.abs(quat.rotate(upaxis.Z_UP_TO_Y_UP, pz) - py).max() < 0.5


def test_inbetweener_refuses_a_z_up_lafan1_clip():
    from usdinbetween.interchange.errors import InputError
    from usdinbetween.runtime.inbetween import Inbetweener
    walk = upaxis.turn_clip(read_bvh(WALK), TO_Z)
    walk.source = "walk_z.bvh"
    with pytest.raises(InputError, match="walk_z.bvh: LaFAN1's skeleton, but the character stands along"):
        Inbetweener().fill(walk)


def test_a_y_up_clip_lying_towards_plus_z_stays_y_up():
    """Lying prone with the head towards +Z for 80 % of a Y-up clip, then standing up: it is
    not a Z-up clip (it was taken for one, found by QA); Z-up capture is still found."""
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.upaxis import Z_UP_TO_Y_UP, clip_up_rotation, turn_clip
    walk = read_bvh("samples/walk_lafan1.bvh").slice(0, 100)
    lie = quat.from_angle_axis(np.radians(90.0), np.array([1.0, 0.0, 0.0]))     # head from +Y to +Z
    lying = turn_clip(walk, lie)
    rot = np.concatenate([lying.rotations[:80], walk.rotations[80:]])
    pos = np.concatenate([lying.positions[:80], walk.positions[80:]])
    clip = walk.copy(rotations=rot, positions=pos)
    assert clip_up_rotation(clip, 0, walk.skeleton.index("Head")) is None
    z_up = turn_clip(walk, quat.inv(Z_UP_TO_Y_UP))
    assert clip_up_rotation(z_up, 0, walk.skeleton.index("Head")) is not None


def test_a_z_up_clip_knocked_down_towards_plus_y_stays_z_up():
    """The mirror case (found by review): a Z-up clip whose rest pose stands along +Z, lying
    with the head towards +Y in an eighth of its frames, is still Z up."""
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.rigmap import RigMap
    from usdinbetween.interchange.skeleton import lafan1
    from usdinbetween.interchange.upaxis import Z_UP_TO_Y_UP, clip_up_rotation, rebase_bones, turn_clip
    import rigs
    sk = rigs.rig_from_positions(lafan1().names, list(lafan1().parents), rigs.lafan1_tpose_positions(),
                                 np.random.default_rng(0), frames="identity")   # a rest pose standing along +Y
    walk = read_bvh("samples/walk_lafan1.bvh").slice(0, 96)
    z_up = rebase_bones(RigMap.build(sk).from_lafan1(walk), quat.inv(Z_UP_TO_Y_UP))   # the rig and walk built along +Z
    down = turn_clip(z_up, quat.from_angle_axis(np.radians(-90.0), np.array([1.0, 0.0, 0.0])))   # head +Z -> +Y
    clip = z_up.copy(rotations=np.concatenate([z_up.rotations[:84], down.rotations[84:]]),
                     positions=np.concatenate([z_up.positions[:84], down.positions[84:]]))
    assert clip_up_rotation(clip, 0, sk.index("Head")) is not None
