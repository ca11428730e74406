"""Quaternion maths against hand-computed values."""
import numpy as np
import pytest

from usdinbetween.interchange import quat

S = np.sqrt(0.5)


def test_rotate_quarter_turn_about_z():
    q = np.array([S, 0, 0, S])  # 90 degrees about +Z
    assert np.allclose(quat.rotate(q, [1, 0, 0]), [0, 1, 0])
    assert np.allclose(quat.rotate(q, [0, 1, 0]), [-1, 0, 0])


def test_mul_composes_right_to_left():
    qz = np.array([S, 0, 0, S])     # 90 about Z
    qx = np.array([S, S, 0, 0])     # 90 about X
    # qz * qx applies qx first: +Y -> +Z (by qx) -> +Z (qz leaves it)
    assert np.allclose(quat.rotate(quat.mul(qz, qx), [0, 1, 0]), [0, 0, 1])
    assert np.allclose(quat.mul(qz, quat.inv(qz)), [1, 0, 0, 0])


def test_broadcasting_over_leading_axes():
    q = quat.normalize(np.random.default_rng(0).normal(size=(5, 3, 4)))
    v = np.ones((5, 3, 3))
    assert quat.rotate(q, v).shape == (5, 3, 3)
    assert quat.mul(q, q[0]).shape == (5, 3, 4)


def test_euler_bvh_order_zyx_matches_matrix_product():
    z, y, x = np.radians([30.0, 20.0, 10.0])
    Rz = np.array([[np.cos(z), -np.sin(z), 0], [np.sin(z), np.cos(z), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])
    q = quat.from_euler([30.0, 20.0, 10.0], "zyx", degrees=True)
    assert np.allclose(quat.to_matrix(q), Rz @ Ry @ Rx)


@pytest.mark.parametrize("order", ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx", "zxz", "xyx", "yzy"])
def test_euler_round_trip_every_order(order):
    q = quat.normalize(np.random.default_rng(1).normal(size=(200, 4)))
    q2 = quat.from_euler(quat.to_euler(q, order), order)
    assert np.abs(np.abs(quat.dot(q, q2)) - 1).max() < 1e-12


def test_matrix_round_trip_and_known_matrix():
    m = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])  # 90 about Z
    assert np.allclose(quat.from_matrix(m), [S, 0, 0, S])
    q = quat.normalize(np.random.default_rng(2).normal(size=(100, 4)))
    assert np.abs(np.abs(quat.dot(quat.from_matrix(quat.to_matrix(q)), q)) - 1).max() < 1e-12


def test_slerp_midpoint_is_half_angle():
    a = np.array([1.0, 0, 0, 0])
    b = quat.from_angle_axis(np.radians(90), [0, 1, 0])
    m = quat.slerp(a, b, 0.5)
    assert np.allclose(m, quat.from_angle_axis(np.radians(45), [0, 1, 0]))
    assert np.allclose(quat.slerp(a, -b, 0.5), m)  # shortest arc


def test_between_vectors_including_opposite():
    q = quat.between([1, 0, 0], [0, 0, 1])
    assert np.allclose(quat.rotate(q, [1, 0, 0]), [0, 0, 1])
    q = quat.between([0, 1, 0], [0, -1, 0])
    assert np.allclose(quat.rotate(q, [0, 1, 0]), [0, -1, 0])


def test_unroll_keeps_hemisphere():
    q = quat.from_angle_axis(np.linspace(0, 2 * np.pi, 50), [0, 0, 1])
    flipped = q * np.where(np.arange(50) % 2, -1, 1)[:, None]
    u = quat.unroll(flipped)
    assert (np.sum(u[1:] * u[:-1], axis=-1) >= 0).all()
    assert np.allclose(np.abs(quat.dot(u, q)), 1)


def test_between_broadcasts_with_an_opposite_row():
    b = np.array([[0.0, 0, 1], [-1.0, 0, 0], [0, 1.0, 0]])
    q = quat.between([1.0, 0, 0], b)
    assert np.allclose(quat.rotate(q, [1.0, 0, 0]), b)


def test_twist_is_the_part_about_the_axis():
    """A swing about Y after a 40-degree turn about X: the twist about X is the 40 degrees
    (hand-computed: the Y swing is perpendicular to X), about Y the 30; a half turn that
    flips the axis over has no twist (the identity)."""
    rx = quat.from_angle_axis(np.radians(40.0), [1, 0, 0])
    ry = quat.from_angle_axis(np.radians(30.0), [0, 1, 0])
    q = quat.mul(ry, rx)
    assert np.allclose(quat.twist(q, [1, 0, 0]), rx)
    assert np.allclose(quat.twist(q, [2, 0, 0]), rx)          # the axis need not be unit
    assert np.allclose(quat.twist(quat.mul(rx, ry), [0, 1, 0]), ry)
    flip = quat.from_angle_axis(np.pi, [0, 0, 1])
    assert np.allclose(quat.twist(flip, [1, 0, 0]), [1, 0, 0, 0])
    many = quat.twist(np.stack([q, quat.mul(rx, ry)]), [1, 0, 0])      # batched
    assert many.shape == (2, 4) and np.allclose(many[0], rx)
