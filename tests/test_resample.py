"""Frame-rate conversion against hand-computed motion."""
import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.resample import resample
from usdinbetween.interchange.skeleton import Skeleton


def _spin(fps, seconds=1.0):
    sk = Skeleton(["root", "arm"], [-1, 0], [[0, 0, 0], [10, 0, 0]])
    t = np.arange(int(seconds * fps) + 1) / fps
    ang = np.radians(90.0) * t                          # 90 degrees per second about +Y
    rot = np.stack([quat.from_angle_axis(ang, [0, 1, 0]), np.tile([1.0, 0, 0, 0], (len(t), 1))], axis=1)
    root = np.stack([100 * t, np.zeros_like(t), np.zeros_like(t)], axis=-1)   # 1 m/s along X
    keys = np.zeros(len(t), bool)
    keys[[0, len(t) - 1]] = True
    return Clip.from_root(sk, rot, root, fps=fps, keys=keys)


def test_60_to_30_fps_samples_the_same_times():
    c = resample(_spin(60), 30)
    assert c.fps == 30 and c.num_frames == 31
    t = np.arange(31) / 30
    assert np.allclose(c.root_positions[:, 0], 100 * t)
    angle, _ = quat.to_angle_axis(c.rotations[:, 0])
    assert np.allclose(angle, np.radians(90) * t, atol=1e-9)
    assert c.keys[[0, 30]].all() and c.keys.sum() == 2


def test_24_to_30_fps_interpolates_between_frames():
    c = resample(_spin(24), 30)
    assert c.num_frames == 31
    assert np.allclose(c.root_positions[:, 0], 100 * np.arange(31) / 30)
