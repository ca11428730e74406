"""The canonical frame the model was trained in, as small pure numpy functions.

The generator sees every transition in one frame (method.md §1, train/data.py):

- **facing**: rotated about +Y so that the root faces +X on the last context frame. The
  facing direction is the root's global rotation applied to its local +Y, projected on the
  XZ plane; the yaw is the rotation about +Y taking +X onto it
  (``usdinbetween.interchange.features.facing_yaw``, the one rule training uses too);
- **centring**: training windows are centred on their mean root XZ. The runtime instead
  puts the root XZ of the last context frame at the origin. The two are equivalent for the
  model: its features only contain root velocities (``root - prev_root``) and offsets
  (``target_root - root``), never an absolute horizontal position, so any XZ translation
  gives the same transition. Centring on the last frame keeps the float32 numbers the
  graph sees small whatever the world position (a character 50 m away gets the same
  transition to well under 1e-4 cm). Height (Y) is left as it is.

All functions broadcast over leading axes. ``rot`` is ``(..., J, 4)`` local quaternions
(w, x, y, z), joint 0 the root (its local rotation is global); ``root`` is ``(..., 3)``;
``yaw`` is ``(..., 4)`` and ``origin`` ``(..., 3)`` with the same leading axes as ``root``
(broadcastable: pass ``yaw[:, None]`` for ``(B, T, ...)`` data with one yaw per row).
"""
from __future__ import annotations

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.features import facing_yaw

_UP = np.array([0.0, 1.0, 0.0])


def frame_of(last_root_rot: np.ndarray, last_root: np.ndarray):
    """The canonical frame ``(yaw (..., 4), origin (..., 3))`` of a transition from its last
    context frame: the facing yaw of the root rotation, and the root's XZ (Y = 0)."""
    last_root = np.asarray(last_root, dtype=np.float64)
    origin = last_root * np.array([1.0, 0.0, 1.0])
    return facing_yaw(np.asarray(last_root_rot, dtype=np.float64)), origin


def points_to_canonical(p: np.ndarray, yaw: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """World points (..., 3) -> canonical: ``inv(yaw) (p - origin)``."""
    return quat.inv_rotate(yaw, np.asarray(p, dtype=np.float64) - origin)


def points_to_world(p: np.ndarray, yaw: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Canonical points (..., 3) -> world: ``yaw p + origin``."""
    return quat.rotate(yaw, np.asarray(p, dtype=np.float64)) + origin


def to_canonical(rot: np.ndarray, root: np.ndarray, yaw: np.ndarray, origin: np.ndarray):
    """World pose -> canonical pose: the root rotation is premultiplied by ``inv(yaw)`` (the
    other joints' local rotations do not change), the root position is moved and rotated."""
    rot = np.array(rot, dtype=np.float64, copy=True)
    rot[..., 0, :] = quat.mul(quat.inv(yaw), rot[..., 0, :])
    return rot, points_to_canonical(root, yaw, origin)


def to_world(rot: np.ndarray, root: np.ndarray, yaw: np.ndarray, origin: np.ndarray):
    """Canonical pose -> world pose, the inverse of :func:`to_canonical`."""
    rot = np.array(rot, dtype=np.float64, copy=True)
    rot[..., 0, :] = quat.mul(yaw, rot[..., 0, :])
    return rot, points_to_world(root, yaw, origin)


def align_hemisphere(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``q`` with each quaternion's sign flipped where it has a negative dot product with
    ``ref`` (broadcast). The model takes linear quaternion differences (target - current),
    so the target must lie in the same hemisphere as the current pose, as in training
    where every window is hemisphere-continuous over time."""
    q = np.asarray(q, dtype=np.float64)
    d = np.sum(q * ref, axis=-1, keepdims=True)
    return np.where(d < 0, -q, q)


def rigid_transform(rot: np.ndarray, root: np.ndarray, angle: float, translation) -> tuple:
    """Apply a rotation by ``angle`` radians about +Y followed by a translation to a pose
    (or a sequence of poses): handy to move a character around the world."""
    yaw = quat.from_angle_axis(np.asarray(angle, dtype=np.float64), _UP)
    return to_world(rot, root, yaw, np.asarray(translation, dtype=np.float64))
