"""Comparing clips in the format tests: sign-agnostic rotation error and one assertion
for "same skeleton, frames, rotations, translations, rest pose and keys"."""
import numpy as np
import pytest

ROT_TOL = 1e-5   # radians
POS_TOL = 1e-4   # cm


def rot_error(a: np.ndarray, b: np.ndarray) -> float:
    """Largest rotation angle (radians) between two quaternion arrays, sign-agnostic."""
    d = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    return float((4.0 * np.arcsin(np.clip(d / 2.0, 0.0, 1.0))).max())


def assert_same_clip(a, b, keys: bool = True):
    assert a.skeleton.names == b.skeleton.names
    assert np.array_equal(a.skeleton.parents, b.skeleton.parents)
    assert a.num_frames == b.num_frames
    assert a.fps == pytest.approx(b.fps)
    assert rot_error(a.rotations, b.rotations) < ROT_TOL
    assert np.abs(a.positions - b.positions).max() < POS_TOL
    assert np.abs(a.skeleton.offsets - b.skeleton.offsets).max() < POS_TOL
    assert rot_error(a.skeleton.rest_rotations, b.skeleton.rest_rotations) < ROT_TOL
    if keys:
        assert np.array_equal(a.keys, b.keys)
