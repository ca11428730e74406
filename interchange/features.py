"""Facts about motion features that training and the runtime must share (one place):
the facing rule of the canonical frame and the foot-contact rule (official LaFAN1 code)."""
from __future__ import annotations

import numpy as np

from . import quat
from .skeleton import lafan1_contact_joints

VELFACTOR = 0.02          # contact: squared displacement per frame below this (cm^2)
_UP = np.array([0.0, 1.0, 0.0])


def facing_direction(root_rot: np.ndarray) -> np.ndarray:
    """Unit facing vectors (..., 3) on the XZ plane: the root's global rotation applied to
    local +Y, projected on XZ (LaFAN1's hips have +Y forward). Zero where that projection
    vanishes."""
    fwd = quat.rotate(root_rot, _UP) * np.array([1.0, 0.0, 1.0])
    n = np.linalg.norm(fwd, axis=-1, keepdims=True)
    return np.where(n > 1e-12, fwd / np.maximum(n, 1e-12), 0.0)


def facing_yaw(root_rot: np.ndarray) -> np.ndarray:
    """Yaw quaternions (..., 4) about +Y taking +X onto the root's facing direction
    (a rotation by ``a`` about +Y maps +X to ``(cos a, 0, -sin a)``). Identity where the
    facing is undefined."""
    f = facing_direction(np.asarray(root_rot, dtype=np.float64))
    a = np.arctan2(-f[..., 2], f[..., 0])
    a = np.where(np.abs(f[..., 0]) + np.abs(f[..., 2]) > 0, a, 0.0)
    z = np.zeros_like(a)
    return np.stack([np.cos(a / 2), z, np.sin(a / 2), z], axis=-1)


def _contact_displacement2(gpos: np.ndarray, joints=None) -> np.ndarray | None:
    """Squared displacement (..., T, 4) of [LeftFoot, LeftToe, RightFoot, RightToe] from t to
    t + 1, the last frame repeating the one before; None for a single frame. The quantity
    the contact rule thresholds (one place for the rule's geometry)."""
    joints = lafan1_contact_joints() if joints is None else list(joints)
    p = np.asarray(gpos)[..., joints, :]
    if p.shape[-3] < 2:
        return None
    d2 = np.sum((p[..., 1:, :, :] - p[..., :-1, :, :]) ** 2, axis=-1)
    return np.concatenate([d2, d2[..., -1:, :]], axis=-2)


def foot_contacts(gpos: np.ndarray, joints=None, velfactor: float = VELFACTOR) -> np.ndarray:
    """Contacts (..., T, 4) bool from global positions (..., T, J, 3): squared displacement
    of [LeftFoot, LeftToe, RightFoot, RightToe] from t to t+1 below ``velfactor``; the last
    frame copies the previous one (a single frame has no contact)."""
    d2 = _contact_displacement2(gpos, joints)
    if d2 is None:
        return np.zeros(np.asarray(gpos).shape[:-2] + (4,), dtype=bool)
    return d2 < velfactor


def smooth_below(x, lo: float, hi: float) -> np.ndarray:
    """1 at or below ``lo``, 0 at or above ``hi``, smoothstep between: a threshold that a
    rounding error cannot flip (a small change of the input gives a small change out)."""
    u = np.clip((hi - np.asarray(x, dtype=np.float64)) / (hi - lo), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def soft_foot_contacts(gpos: np.ndarray, joints=None, velfactor: float = VELFACTOR, band: float = 0.5) -> np.ndarray:
    """:func:`foot_contacts` with a soft edge, floats (..., T, 4) in 0..1: 1 below
    ``(1 - band) * velfactor``, 0 above ``(1 + band) * velfactor``, 0.5 at the rule's own
    threshold. For the runtime, whose contacts feed the generator and the foot lock: a foot
    moving at just the threshold speed must not switch them on or off by a rounding error."""
    d2 = _contact_displacement2(np.asarray(gpos, dtype=np.float64), joints)
    if d2 is None:
        return np.zeros(np.asarray(gpos).shape[:-2] + (4,))
    return smooth_below(d2, (1 - band) * velfactor, (1 + band) * velfactor)
