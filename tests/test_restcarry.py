"""LaFAN1's skeleton inside another rig whose rest pose is LaFAN1's zero pose but whose
joints have axes of their own, under an extra root (a LaFAN1 BVH imported into Blender:
every bone its own rest orientation, the armature object as joint 0). It is carried
exactly: calibrated through a T-pose instead, toes, head and a forearm came out about
90 deg off and the Blender fill was up to 60 cm from the command line's on the same keys
(found by QA)."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.kinematics import clip_fk, fk, local_from_global_rotations
from usdinbetween.interchange.rigmap import RigMap
from usdinbetween.interchange.skeleton import Skeleton, lafan1
from usdinbetween.runtime.cli import main


def _own_axes_rig(walk, rng, turn_deg=90.0, scale=0.01):
    """The walk on LaFAN1's skeleton with each joint's axes turned by its own constant C_j,
    the whole figure turned (Z up) and scaled (metres), under an extra root joint."""
    lf = lafan1()
    J = len(lf)
    C = quat.normalize(rng.normal(size=(J, 4)))
    R = quat.from_angle_axis(np.radians(turn_deg), np.array([1.0, 0.0, 0.0]))
    g, p = fk(walk.rotations, walk.positions, lf.parents)
    g0, p0 = fk(lf.rest_rotations, lf.offsets, lf.parents)
    names = ["<armature>"] + list(lf.names)
    parents = np.concatenate([[-1], np.asarray(lf.parents) + 1])
    parents[1] = 0
    # rest: LaFAN1's zero pose, turned, scaled, in each joint's own axes
    Gr = quat.mul(quat.mul(np.broadcast_to(R, g0.shape), g0), C)
    Pr = scale * quat.rotate(np.broadcast_to(R, (J, 4)), p0)
    Grest = np.concatenate([quat.identity((1,)), Gr])
    Prest = np.concatenate([np.zeros((1, 3)), Pr])
    offs = np.array([Prest[j] if parents[j] < 0 else quat.inv_rotate(Grest[parents[j]], Prest[j] - Prest[parents[j]])
                     for j in range(J + 1)])
    rig = Skeleton(names, parents, offs, rest_rotations=local_from_global_rotations(Grest, parents), name="armature")
    T = walk.num_frames
    G = np.concatenate([np.tile(quat.identity((1,)), (T, 1, 1)),
                        quat.mul(quat.mul(np.broadcast_to(R, g.shape), g), C[None])], axis=1)
    pos = np.repeat(offs[None], T, axis=0)
    pos[:, 1] = scale * quat.rotate(np.broadcast_to(R, (T, 4)), p[:, 0])
    return Clip(rig, local_from_global_rotations(G, parents), pos, fps=walk.fps)


def test_carried_exactly_both_ways():
    walk = read_bvh("samples/walk_lafan1.bvh")
    on_rig = _own_axes_rig(walk, np.random.default_rng(2))
    rm = RigMap.build(on_rig.skeleton, calibration_pose=on_rig.rotations[0])
    assert rm.rest_carry is not None and any("carried exactly" in n for n in rm.notes)
    back = rm.to_lafan1(on_rig)
    assert np.degrees(quat.angle(back.rotations, walk.rotations)).max() < 1e-4
    assert np.abs(back.positions[:, 0] - walk.positions[:, 0]).max() < 1e-6
    again = rm.from_lafan1(back, like=on_rig)
    _, p0 = clip_fk(on_rig)
    _, p1 = clip_fk(again)
    assert np.abs(p0 - p1).max() < 1e-8                        # metres


def test_fill_on_the_rig_is_the_lafan1_fill(tmp_path, capsys):
    walk = read_bvh("samples/walk_lafan1.bvh")
    on_rig = _own_axes_rig(walk, np.random.default_rng(3))
    """As glTF (rest rotations per node, as Blender's exporter writes them) beside the BVH walk."""
    from usdinbetween.interchange import formats
    keys = np.zeros(walk.num_frames, bool)
    keys[[*range(10), 40, 70, 100, 130]] = True
    formats.write_clip(on_rig.copy(keys=keys), tmp_path / "rig.glb")
    write_bvh(walk, tmp_path / "lafan.bvh")
    assert main(["fill", str(tmp_path / "rig.glb"), "-o", str(tmp_path / "rig.out.glb")]) == 0, capsys.readouterr().err
    assert main(["fill", str(tmp_path / "lafan.bvh"), "--keys", "0-9,40,70,100,130", "-o",
                 str(tmp_path / "lafan.out.bvh")]) == 0
    ref = read_bvh(tmp_path / "lafan.out.bvh")
    out = formats.read_clip(tmp_path / "rig.out.glb")
    got = RigMap.build(out.skeleton, calibration_pose=out.rotations[0]).to_lafan1(out)
    _, pr = clip_fk(ref)
    _, pg = clip_fk(got)
    assert np.abs(pr - pg).max() < 0.5                          # cm: BVH rounding of a metre-scale file
