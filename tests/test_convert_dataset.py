"""convert-dataset: a leading reference-pose frame is dropped (the CMU release's T-pose),
genuine first frames are kept, and the input folder is never the output."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh, write_bvh
from usdinbetween.interchange.convert import leading_rest_frame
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
    assert main(["convert-dataset", str(src), str(tmp_path / "out"), "--workers", "1"]) == 0
    assert "1 files started with a reference pose" in capsys.readouterr().out
    assert read_bvh(tmp_path / "out" / "01_01.bvh").num_frames == c.num_frames
    assert main(["convert-dataset", str(src), str(tmp_path / "keep"), "--workers", "1", "--keep-first-frame"]) == 0
    assert read_bvh(tmp_path / "keep" / "01_01.bvh").num_frames == c.num_frames + 1
