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
    assert "1 files started with a reference pose" in capsys.readouterr().out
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
