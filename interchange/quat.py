"""Vectorised quaternion maths, (w, x, y, z) layout, Hamilton convention.

Every function broadcasts over leading axes: ``mul(a, b)`` works for ``(4,)`` and
``(T, J, 4)`` alike. Rotations act on column vectors: ``rotate(q, v) = q v q*``.
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-12


def identity(shape=()) -> np.ndarray:
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def normalize(q: np.ndarray, eps: float = _EPS) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), eps)


def conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def inv(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (its conjugate)."""
    return conj(q)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def inv_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """inv(a) * b."""
    return mul(inv(a), b)


def mul_inv(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * inv(b)."""
    return mul(a, inv(b))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate 3-vectors ``v`` by unit quaternions ``q``."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def inv_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return rotate(inv(q), v)


def from_angle_axis(angle: np.ndarray, axis: np.ndarray) -> np.ndarray:
    angle = np.asarray(angle, dtype=np.float64)[..., None]
    axis = normalize(axis)
    return np.concatenate([np.cos(angle / 2.0), np.sin(angle / 2.0) * axis], axis=-1)


def to_angle_axis(q: np.ndarray):
    q = normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    axis = q[..., 1:] / np.maximum(s, _EPS)[..., None]
    return angle, axis


def from_scaled_angle_axis(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    axis = np.where(angle[..., None] > _EPS, v / np.maximum(angle, _EPS)[..., None], [1.0, 0.0, 0.0])
    return from_angle_axis(angle, axis)


def to_scaled_angle_axis(q: np.ndarray) -> np.ndarray:
    angle, axis = to_angle_axis(q)
    return angle[..., None] * axis


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking direction ``a`` onto direction ``b``."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _EPS)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), _EPS)
    c = np.cross(a, b)
    d = np.sum(a * b, axis=-1, keepdims=True)
    q = np.concatenate([1.0 + d, c], axis=-1)
    # Opposite vectors: rotate by pi about any axis orthogonal to a.
    opposite = (1.0 + d[..., 0]) < 1e-9
    if np.any(opposite):
        ortho = np.cross(a, [1.0, 0.0, 0.0])
        small = np.linalg.norm(ortho, axis=-1, keepdims=True) < 1e-6
        ortho = np.where(small, np.cross(a, [0.0, 1.0, 0.0]), ortho)
        alt = np.concatenate([np.zeros_like(d), ortho], axis=-1)
        q = np.where(opposite[..., None], alt, q)
    return normalize(q)


def twist(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The twist of ``q`` about ``axis`` (swing-twist split, q = swing * twist, the swing
    leaving ``axis`` where twist keeps it); the identity where ``q`` turns ``axis`` by 180 deg."""
    q = np.asarray(q, dtype=np.float64)
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), _EPS)
    axis = np.broadcast_to(axis, q.shape[:-1] + (3,))
    p = np.sum(q[..., 1:] * axis, axis=-1, keepdims=True) * axis
    t = np.concatenate([q[..., :1], p], axis=-1)
    n = np.linalg.norm(t, axis=-1, keepdims=True)
    return np.where(n > 1e-9, t / np.maximum(n, 1e-12), identity(q.shape[:-1]))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(np.asarray(a) * np.asarray(b), axis=-1)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (radians, in [0, pi]) of the rotation between ``a`` and ``b``; q and -q agree."""
    return 2.0 * np.arccos(np.clip(np.abs(dot(a, b)), 0.0, 1.0))


def slerp(a: np.ndarray, b: np.ndarray, t) -> np.ndarray:
    """Spherical interpolation along the shortest arc; ``t`` broadcasts (``t[..., None]``)."""
    a = normalize(a)
    b = normalize(b)
    t = np.asarray(t, dtype=np.float64)
    d = dot(a, b)
    b = np.where(d[..., None] < 0, -b, b)
    d = np.abs(d)
    lin = d > 0.9995
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_theta = np.sin(theta)
    safe = np.where(lin, 1.0, sin_theta)
    wa = np.where(lin, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(lin, t, np.sin(t * theta) / safe)
    return normalize(wa[..., None] * a + wb[..., None] * b)


def unroll(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Hemisphere continuity over time: flip signs so consecutive quaternions along
    ``axis`` have a non-negative dot product (LaFAN1's remove_quat_discontinuities)."""
    q = np.array(q, dtype=np.float64, copy=True)
    if q.shape[axis] < 2:
        return q
    q = np.moveaxis(q, axis, 0)
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(d < 0, axis=0) % 2
    sign = np.concatenate([np.ones_like(flips[:1]), 1 - 2 * flips], axis=0)
    q = q * sign[..., None]
    return np.moveaxis(q, 0, axis)


def abs_w(q: np.ndarray) -> np.ndarray:
    """Sign convention with a non-negative real part."""
    q = np.asarray(q)
    return np.where(q[..., :1] < 0, -q, q)


# --- matrices -------------------------------------------------------------------

def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) acting on column vectors."""
    q = normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Quaternions from rotation matrices (..., 3, 3) (column-vector convention)."""
    m = np.asarray(m, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([
        np.stack([1 + tr, m21 - m12, m02 - m20, m10 - m01], axis=-1),
        np.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], axis=-1),
        np.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], axis=-1),
        np.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], axis=-1),
    ], axis=-2)
    pick = np.argmax(np.stack([tr, m00, m11, m22], axis=-1), axis=-1)
    q = np.take_along_axis(cand, pick[..., None, None], axis=-2)[..., 0, :]
    return abs_w(normalize(q))


# --- Euler angles ---------------------------------------------------------------

_AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}


def from_euler(angles: np.ndarray, order: str = "zyx", degrees: bool = False) -> np.ndarray:
    """Intrinsic Euler angles as BVH writes them: ``angles[..., i]`` is the rotation
    about axis ``order[i]``, composed left to right (q = R_order[0] * R_order[1] * R_order[2])."""
    angles = np.asarray(angles, dtype=np.float64)
    if degrees:
        angles = np.radians(angles)
    order = order.lower()
    if len(order) != 3 or any(c not in _AXES for c in order):
        raise ValueError(f"bad Euler order {order!r}")
    q = from_angle_axis(angles[..., 0], _AXES[order[0]])
    for i in (1, 2):
        q = mul(q, from_angle_axis(angles[..., i], _AXES[order[i]]))
    return q


def to_euler(q: np.ndarray, order: str = "zyx", degrees: bool = False) -> np.ndarray:
    """Inverse of :func:`from_euler` for any of the 12 orders (6 Tait-Bryan, 6 proper)."""
    order = order.lower()
    m = to_matrix(q)
    i, j, k = ("xyz".index(c) for c in order)
    if i == k:
        # Proper Euler (e.g. zxz): R = Ri(a) Rj(b) Ri(c).
        k = 3 - i - j
        parity = 1.0 if (j - i) % 3 == 1 else -1.0
        sb = np.sqrt(m[..., i, j] ** 2 + m[..., i, k] ** 2)
        b = np.arctan2(sb, m[..., i, i])
        a = np.arctan2(m[..., j, i], -parity * m[..., k, i])
        c = np.arctan2(m[..., i, j], parity * m[..., i, k])
        gimbal = sb < 1e-9
        a = np.where(gimbal, np.arctan2(-parity * m[..., j, k], m[..., j, j]), a)
        c = np.where(gimbal, 0.0, c)
        out = np.stack([a, b, c], axis=-1)
    else:
        # Tait-Bryan: R = Ri(a) Rj(b) Rk(c).
        parity = 1.0 if (j - i) % 3 == 1 else -1.0
        sb = np.clip(parity * m[..., i, k], -1.0, 1.0)
        b = np.arcsin(sb)
        a = np.arctan2(-parity * m[..., j, k], m[..., k, k])
        c = np.arctan2(-parity * m[..., i, j], m[..., i, i])
        gimbal = np.abs(sb) > 1 - 1e-12
        a = np.where(gimbal, np.arctan2(parity * m[..., k, j], m[..., j, j]), a)
        c = np.where(gimbal, 0.0, c)
        out = np.stack([a, b, c], axis=-1)
    return np.degrees(out) if degrees else out
