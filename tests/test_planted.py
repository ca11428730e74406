"""footik.planted: the feet the lock holds besides the model's predicted contacts (hand-built
motions: a still foot on the floor, a sliding one, a lifted one)."""
import numpy as np

from usdinbetween.runtime import footik


def test_low_slow_feet_are_planted_fast_or_lifted_ones_are_not():
    T = 10
    g = np.zeros((T, 22, 3))
    lf, lt, rf, rt = footik.CONTACT_JOINTS
    g[:, lf] = [10.0, 8.0, 0.0]                                   # still, at its lowest height
    g[:, lt, 0] = np.arange(T) * 0.5                              # sliding slowly (0.5 cm/frame) on the floor
    g[:, rf, 2] = np.arange(T) * 4.0                              # striding (4 cm/frame): swing
    g[:, rt, 1] = np.r_[0.0, np.full(T - 1, 20.0)]                # lifted 20 cm after the first frame
    p = footik.planted(g)
    assert p.shape == (T, 4)
    assert p[:, 0].all() and p[:, 1].all()
    assert not p[:, 2].any()
    assert p[0, 3] == 1 and not p[1:, 3].any()
