"""convert-dataset: a leading reference-pose frame is dropped (the CMU release's T-pose),
genuine first frames are kept, and the input folder is never the output."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.convert import leading_reference_frames, leading_rest_frame
from usdinbetween.interchange.resample import resample
from usdinbetween.runtime.cli import main


def _walk(T=40):
    clip = read_bvh("samples/walk_lafan1.bvh")
    return clip.copy(rotations=clip.rotations[:T], positions=clip.positions[:T], keys=clip.keys[:T])


def test_a_prepended_rest_pose_frame_is_detected():
    c = _walk()
    assert not leading_rest_frame(c)                       # real capture from frame 0
    rest = c.skeleton.rest_rotations[None]
    with_tpose = c.copy(rotations=np.concatenate([rest, c.rotations]), positions=np.concatenate([c.positions[:1], c.positions]),
                        keys=np.concatenate([[True], c.keys]))
    assert leading_rest_frame(with_tpose)
    # a clip that really starts at the rest pose and moves slowly keeps its first frame
    slow = np.stack([quat.slerp(rest[0], c.rotations[20], t) for t in np.linspace(0, 0.3, 40)])
    assert not leading_rest_frame(c.copy(rotations=slow))


def test_the_blend_out_of_the_reference_pose_is_dropped_too():
    """The cgspeed CMU files ease from the T-pose into the capture over four frames at 120
    fps (largest joint change 25, 26, 23, 16, 6 deg, then 1-3 deg of capture; measured on
    02_01, 07_01, 09_01); only the T-pose was dropped, and the blend left a first frame
    55-75 cm off in 78 of the 142 converted files."""
    c = resample(_walk(), 120.0)
    rest = c.skeleton.rest_rotations
    blend = np.cumsum([25, 26, 23, 16, 6.3]) / 96.3             # the measured profile, as fractions of the way
    frames = [rest] + [quat.slerp(rest, c.rotations[0], t) for t in blend[:-1]]
    n_lead = len(frames)
    r = np.concatenate([np.stack(frames), c.rotations])
    p = np.concatenate([np.repeat(c.positions[:1], n_lead, axis=0), c.positions])
    k = np.concatenate([np.ones(n_lead, bool), c.keys])
    lead = c.copy(rotations=r, positions=p, keys=k)
    assert leading_reference_frames(lead) == n_lead             # the T-pose and its blend: capture from frame 5
    # a reference pose followed directly by capture loses only the reference frame
    direct = c.copy(rotations=np.concatenate([rest[None], c.rotations]), positions=np.concatenate([c.positions[:1], c.positions]),
                    keys=np.concatenate([[True], c.keys]))
    assert leading_reference_frames(direct) == 1
    assert leading_reference_frames(c) == 0                     # capture from frame 0


def test_dataset_conversion_drops_the_tpose_and_never_writes_into_its_input(tmp_path, capsys):
    c = _walk()
    rest = c.skeleton.rest_rotations[None]
    src = tmp_path / "src"
    src.mkdir()
    write_bvh(c.copy(rotations=np.concatenate([rest, c.rotations]), positions=np.concatenate([c.positions[:1], c.positions]),
                     keys=np.concatenate([[True], c.keys])), src / "01_01.bvh")
    before = (src / "01_01.bvh").read_bytes()
    assert main(["convert-dataset", str(src), str(src), "--workers", "1"]) == 2
    assert "output folder is the input folder" in capsys.readouterr().err
    assert (src / "01_01.bvh").read_bytes() == before
    assert main(["convert-dataset", str(src), str(src / "converted"), "--workers", "1"]) == 2
    assert "inside the input folder" in capsys.readouterr().err   # the next run would convert its own output
    assert not (src / "converted").exists()
    assert main(["convert-dataset", str(src), str(tmp_path / "out"), "--workers", "1"]) == 0
    said = capsys.readouterr().out
    assert "1 files started with a reference pose" in said and "blend" not in said      # only the T-pose went
    assert read_bvh(tmp_path / "out" / "01_01.bvh").num_frames == c.num_frames
    assert main(["convert-dataset", str(src), str(tmp_path / "keep"), "--workers", "1", "--keep-first-frame"]) == 0
    assert read_bvh(tmp_path / "keep" / "01_01.bvh").num_frames == c.num_frames + 1


def test_transition_on_an_engine_rig_with_alignment(tmp_path, capsys):
    """B moved to continue A on a UE5-style glTF: the output check compares with the moved B
    (it used to compare with B as authored and refuse every aligned transition on a rig)."""
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.kinematics import clip_fk
    out = tmp_path / "t.glb"
    assert main(["transition", "samples/stage.glb", "samples/stage.glb", "--frames", "20", "-o", str(out)]) == 0, \
        capsys.readouterr().err
    names, _ = formats.list_animations(out)
    assert any("_to_" in n for n in names), names                      # the transition, beside the file's own clip
    clip = formats.read_clip(out, animation=next(n for n in names if "_to_" in n))
    hips = clip_fk(clip)[1][:, 0]
    assert np.linalg.norm(np.diff(hips, axis=0), axis=-1).max() < 30.0          # cm per frame: no jump at the joins


def test_convert_onto_another_rig_with_a_template(tmp_path, capsys):
    """A LaFAN1 clip onto the UE5-style sample's rig (it could not be done: the message asked
    for a template that no option took, found by QA): the walk comes back onto LaFAN1 from
    the written glTF, and its hips travel as the walk's do, scaled by the rigs' legs."""
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.kinematics import clip_fk
    from usdinbetween.interchange.rigmap import RigMap
    out = tmp_path / "walk_on_ue.glb"
    assert main(["convert", "samples/walk_lafan1.bvh", str(out), "--template", "samples/stage.glb"]) == 0, \
        capsys.readouterr().err
    names, _ = formats.list_animations(out)
    assert "walk_lafan1" in names and len(names) == 2           # beside the template's own animation
    on_ue = formats.read_clip(str(out), animation="walk_lafan1")
    walk = read_bvh("samples/walk_lafan1.bvh")
    assert on_ue.num_frames == walk.num_frames and on_ue.fps == walk.fps
    rm = RigMap.build(on_ue.skeleton, calibration_pose=on_ue.rotations[0])
    back = rm.to_lafan1(on_ue)
    _, pw = clip_fk(walk)
    _, pb = clip_fk(back)
    assert np.abs(pb - pw).max() < 1.0                          # cm
    _, pu = clip_fk(on_ue)
    hips = on_ue.skeleton.names.index("pelvis")
    travel_ue = np.linalg.norm(pu[-1, hips, [0, 2]] - pu[0, hips, [0, 2]])
    travel = np.linalg.norm(pw[-1, 0, [0, 2]] - pw[0, 0, [0, 2]])
    assert abs(travel_ue * rm.scale - travel) < 0.01 * travel


def test_a_named_preset_still_converts_at_lafan1_rate_and_upper_case_bvh_counts(tmp_path, capsys):
    """With --rig PRESET, `convert --fps` and convert-dataset's 30 fps were ignored (a 25 fps
    UE clip stayed 25 fps); a .BVH file in a folder was skipped without a word (found by QA)."""
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.resample import resample
    ue = formats.read_clip("samples/stage.usda")
    ue25 = resample(ue.copy(keys=np.ones(ue.num_frames, bool)), 25.0)
    src = tmp_path / "src"
    src.mkdir()
    write_bvh(ue25, src / "UE_RUN.BVH")
    out = tmp_path / "one.bvh"
    assert main(["convert", str(src / "UE_RUN.BVH"), str(out), "--rig", "ue5", "--fps", "30"]) == 0
    assert read_bvh(out).fps == 30.0
    assert main(["convert", str(src / "UE_RUN.BVH"), str(tmp_path / "keep.bvh"), "--rig", "ue5"]) == 0
    assert read_bvh(tmp_path / "keep.bvh").fps == 25.0                   # the source's rate unless told
    assert main(["convert-dataset", str(src), str(tmp_path / "ds"), "--rig", "ue5", "--workers", "1"]) == 0
    assert "converted 1 files" in capsys.readouterr().out
    conv = read_bvh(tmp_path / "ds" / "UE_RUN.bvh")
    assert conv.fps == 30.0 and abs(conv.num_frames - round((ue25.num_frames - 1) * 30 / 25) - 1) <= 1
