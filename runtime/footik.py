"""Foot locking from the predicted contacts, with an analytic two-bone leg IK.

The generator predicts contact probabilities for [LeftFoot, LeftToe, RightFoot, RightToe]
with every frame. Where a foot is in contact (probability > 0.5) it should not move; a
learned transition usually lets it drift a little ("foot sliding"). :func:`lock_feet`:

- for each run of contact frames of a foot joint, the joint is locked at its position on
  the first frame of the run (the anchor);
- every decision is soft (:func:`~usdinbetween.interchange.features.smooth_below`): a contact probability near the threshold, or a
  foot near the speed or height limit of :func:`planted`, holds its joint partly, so a tiny
  change of the input (float32 keys from another tool, a key nudged by a millimetre) gives a
  tiny change of the output, never a foot that jumps because a threshold flipped;
- the leg (UpLeg - Leg - Foot) is solved with the analytic two-bone IK of Daniel Holden's
  "Simple Two Joint IK", which keeps the knee in its plane: the knee only bends or
  straightens in the plane of hip, knee and foot, and the whole leg then swings the foot
  onto the target. The foot keeps its global orientation;
- a toe in contact is locked too, by turning the foot about its own joint so the toe lands
  on its anchor (with the foot itself free, e.g. the heel lifting, the leg follows the toe);
- the lock fades in and out over ``blend`` frames around each run, and towards frames that
  may not be edited (authored keys), so nothing pops: the correction (how far the lock moves
  the joint from where the motion has it) changes by at most :data:`LOCK_SLEW_CM` per frame,
  and towards a key shrinks by at most :data:`LOCK_RATE_CM` per frame, so a hold the motion
  has drifted far from is let go over several frames, ahead of a key, never dropped at once.

:func:`foot_sliding` measures the sliding (cm per contact frame) before and after.
All numpy, vectorised over frames; never imports torch.
"""
from __future__ import annotations

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.features import smooth_below

# (UpLeg, Leg, Foot, Toe) joints and (foot, toe) contact channels of each leg
LEGS = (((1, 2, 3, 4), (0, 1)), ((5, 6, 7, 8), (2, 3)))
CONTACT_JOINTS = (3, 4, 7, 8)
THRESHOLD = 0.5


def quat_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), w first."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def global_positions(rot, lpos, parents) -> np.ndarray:
    """Global joint positions (..., J, 3) from local rotations (..., J, 4) and local
    translations (..., J, 3): the positions of ``interchange.kinematics.fk``, computed with
    rotation matrices (several times faster on the short clips the runtime handles)."""
    rot = np.asarray(rot, dtype=np.float64)
    lpos = np.asarray(lpos, dtype=np.float64)
    shape = np.broadcast_shapes(rot.shape[:-1], lpos.shape[:-1])
    lm = quat_matrices(rot)
    lpos = np.broadcast_to(lpos, shape + (3,))
    gm = np.empty(shape + (3, 3))
    gp = np.empty(shape + (3,))
    gm[..., 0, :, :] = lm[..., 0, :, :]
    gp[..., 0, :] = lpos[..., 0, :]
    for j in range(1, len(parents)):
        p = parents[j]
        gp[..., j, :] = np.matmul(gm[..., p, :, :], lpos[..., j, :, None])[..., 0] + gp[..., p, :]
        gm[..., j, :, :] = np.matmul(gm[..., p, :, :], lm[..., j, :, :])
    return gp


def global_rotation(rot, parents, j: int) -> np.ndarray:
    """Global rotation (..., 4) of joint ``j``: the product of the local rotations along its
    chain from the root."""
    chain = []
    while j >= 0:
        chain.append(j)
        j = int(parents[j])
    g = np.asarray(rot[..., chain[-1], :], dtype=np.float64)
    for k in reversed(chain[:-1]):
        g = quat.mul(g, rot[..., k, :])
    return g


def _lpos(root, offsets, T):
    offsets = np.asarray(offsets, dtype=np.float64)
    lpos = (offsets if offsets.ndim == 3 else np.broadcast_to(offsets, (T,) + offsets.shape)).copy()
    lpos[:, 0] = root
    return lpos


PLANTED_SPEED_CM = 1.0       # cm/frame (3D) below which a low foot is held (30 fps: 30 cm/s)
PLANTED_HEIGHT_CM = 3.0      # within this of the joint's lowest height in the window
LOCK_HEIGHT_CM = 5.0         # a predicted contact holds a foot only within this of its lowest height in the window
LOCK_SPEED_CM = 2.5          # ... and only while the foot, unlocked, moves slower than this per frame (3D)
LOCK_RATE_CM = 1.5           # towards a key a hold's correction shrinks by at most this per frame (cm)
LOCK_SLEW_CM = 4.0           # anywhere it grows or shrinks by at most this per frame (a lift-off's extra speed)
SOFT = 0.25                  # the planted weight ramps from 1 to 0 between (1 - SOFT) and (1 + SOFT) of each limit
CONTACT_BAND = 0.25          # a contact probability counts fully above threshold + band, not at all below - band


def contact_strength(contacts, threshold: float = THRESHOLD) -> np.ndarray:
    """How firmly (0..1) each contact probability holds its joint: 0 below ``threshold -
    CONTACT_BAND``, 1 above ``threshold + CONTACT_BAND`` (labels 0 / 1 stay 0 / 1)."""
    return 1.0 - smooth_below(contacts, threshold - CONTACT_BAND, threshold + CONTACT_BAND)


def _slow(gpos, speed_cm: float) -> np.ndarray:
    """(T, 4), 0..1: each contact joint moving slower than ``speed_cm`` per frame in 3D (soft,
    :data:`SOFT`); frame t: the motion from frame t-1."""
    p = np.asarray(gpos, dtype=np.float64)[:, list(CONTACT_JOINTS)]
    v = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    v = np.concatenate([v[:1], v], axis=0)
    return smooth_below(v, speed_cm * (1 - SOFT), speed_cm * (1 + SOFT))


def _low(gpos, height_cm: float) -> np.ndarray:
    """(T, 4), 0..1: each contact joint within ``height_cm`` (soft) of its lowest height in the window."""
    h = np.asarray(gpos, dtype=np.float64)[:, list(CONTACT_JOINTS), 1]
    h = h - h.min(axis=0, keepdims=True)
    return smooth_below(h, height_cm * (1 - SOFT), height_cm * (1 + SOFT))


def planted(gpos, speed_cm: float = PLANTED_SPEED_CM, height_cm: float = PLANTED_HEIGHT_CM) -> np.ndarray:
    """(T, 4) contacts of the motion itself, 0..1: a contact joint [LeftFoot, LeftToe,
    RightFoot, RightToe] near its lowest height in the window that moves slower than
    ``speed_cm`` per frame (3D: a toe still landing, moving down fast, is not planted yet;
    holding it where it first came within reach dipped the knee 2.4 cm for a frame): a
    foot that should be planted but slides. The foot
    lock holds these as well as the model's predicted contacts, so a model that predicts too
    few contacts (or none, on motion unlike its training data) still gets planted feet. Both
    limits are soft (:data:`SOFT`): a foot just at a limit is half held."""
    if len(gpos) < 2:
        return np.zeros((len(gpos), len(CONTACT_JOINTS)))
    return _slow(gpos, speed_cm) * _low(gpos, height_cm)


def lockable(gpos, speed_cm: float = LOCK_SPEED_CM, height_cm: float = LOCK_HEIGHT_CM) -> np.ndarray:
    """(T, 4), 0..1: where a predicted contact may hold its joint: within ``height_cm`` of
    the joint's lowest height in the window and moving slower than ``speed_cm`` per frame
    (3D) before the lock. The lock corrects a planted foot's slide (on capture the feet under
    predicted contacts move under 1.1 cm/frame in 99 % of frames, under 3 cm above their
    lowest); a foot the model calls planted while it hangs in the air or travels (raised
    and still at the end of the context, then lowered into the key) is left to its own
    motion instead of being pinned and dropped into the key."""
    if len(gpos) < 2:
        return np.ones((len(gpos), len(CONTACT_JOINTS)))
    return _slow(gpos, speed_cm) * _low(gpos, height_cm)


def lock_contacts(predicted, gpos) -> np.ndarray:
    """(T, 4) contacts the lock holds in a window of global positions ``gpos``: the model's
    ``predicted`` ones where the foot may be held (:func:`lockable`), and the feet that are
    low and nearly still whatever the model says (:func:`planted`)."""
    return np.maximum(np.asarray(predicted, dtype=np.float64) * lockable(gpos), planted(gpos))


def foot_sliding(gpos, contacts, threshold: float = THRESHOLD, frames=None) -> float:
    """Mean horizontal (XZ) displacement in cm, from the previous frame, of the contact
    joints [LeftFoot, LeftToe, RightFoot, RightToe] over the frames where each is in
    contact (``contacts`` (T, 4) probabilities or labels, > ``threshold``). ``frames``: an
    optional (T,) mask of the frames to count. 0.0 when no frame is in contact."""
    gpos = np.asarray(gpos, dtype=np.float64)
    c = np.asarray(contacts, dtype=np.float64) > threshold
    p = gpos[:, list(CONTACT_JOINTS)][..., [0, 2]]
    d = np.linalg.norm(p[1:] - p[:-1], axis=-1)          # (T-1, 4): frame t vs t-1
    m = c[1:]
    if frames is not None:
        m = m & np.asarray(frames, dtype=bool)[1:, None]
    return float(d[m].mean()) if m.any() else 0.0


def _weights_and_anchors(strength, pos, editable, blend: int):
    """Per-frame lock weight (T,) and anchor position (T, 3) of one joint from its contact
    ``strength`` (T,) in 0..1. Both change continuously with the strength and the motion:

    - weight: the strength dilated over ``blend`` frames with a linear fade (1 inside a
      contact, fading to 0 over ``blend`` frames after and before it), and fading to 0
      towards frames that may not be edited (authored keys);
    - anchor: where the joint is held. It is carried from frame to frame as firmly as the
      strongest contact of the last ``blend + 1`` frames, and otherwise follows the joint:
      a contact run holds the joint where it was on the run's first frame, keeps holding it
      through the fade after the run, and lets go smoothly as the strength drops; the frames
      just before a run lean towards the run's anchor. A frame that may not be edited starts
      a new hold at its own position."""
    s = np.clip(np.asarray(strength, dtype=np.float64), 0.0, 1.0)
    pos = np.asarray(pos, dtype=np.float64)
    T = len(s)
    w = s.copy()                                       # the strength dilated with a linear fade: O(T * blend)
    for d in range(1, min(blend, T - 1) + 1):
        f = 1.0 - d / (blend + 1.0)
        w[d:] = np.maximum(w[d:], f * s[:T - d])
        w[:T - d] = np.maximum(w[:T - d], f * s[d:])
    ed = np.ones(T, dtype=bool) if editable is None else np.asarray(editable, dtype=bool)
    # the strongest contact of the blend + 1 frames before / after each frame
    before, after = np.zeros(T), np.zeros(T)
    for d in range(1, min(blend + 1, T - 1) + 1):
        before[d:] = np.maximum(before[d:], s[:T - d])
        after[:T - d] = np.maximum(after[:T - d], s[d:])
    # forward: carried as firmly as the strongest recent contact; a fixed frame is held at
    # its own position
    held = np.where(ed, before, 1.0)
    held[:1] = 0.0                                  # nothing before the first frame
    fwd = pos.copy()
    for t in range(1, T):
        if ed[t]:
            fwd[t] = held[t] * fwd[t - 1] + (1.0 - held[t]) * pos[t]
    # backward, where the past holds nothing: the frames before a contact lean towards
    # where it will hold the joint (the lock fades in)
    lean = after * (1.0 - held)
    anchor = fwd.copy()
    for t in range(T - 2, -1, -1):
        anchor[t] = lean[t] * anchor[t + 1] + (1.0 - lean[t]) * fwd[t]
    fixed = np.flatnonzero(~ed)
    if len(fixed):                                     # distance to the nearest fixed frame: O(T log F)
        idx = np.arange(T)
        i = np.searchsorted(fixed, idx)
        dk = np.minimum(np.abs(idx - fixed[np.clip(i - 1, 0, len(fixed) - 1)]),
                        np.abs(fixed[np.clip(i, 0, len(fixed) - 1)] - idx))
        w = np.minimum(w, np.clip(dk / (blend + 1.0), 0.0, 1.0))
        # towards a fixed frame the correction w |anchor - pos| shrinks by at most
        # LOCK_RATE_CM per frame: a hold the motion has drifted far from (a long wrong contact
        # before a key) is let go ahead of the key instead of dropped into it
        w = np.minimum(w, LOCK_RATE_CM * dk / np.maximum(np.linalg.norm(anchor - pos, axis=-1), 1e-9))
    w = np.where(ed, w, 0.0)
    # anywhere, the correction grows or shrinks by at most LOCK_SLEW_CM per frame (the
    # largest such envelope below it): a hold the motion has left far behind is let go over
    # as many frames as that takes, not in the fade's last frame
    drift = np.linalg.norm(anchor - pos, axis=-1)
    c = w * drift
    for t in range(1, T):
        c[t] = min(c[t], c[t - 1] + LOCK_SLEW_CM)
    for t in range(T - 2, -1, -1):
        c[t] = min(c[t], c[t + 1] + LOCK_SLEW_CM)
    w = np.minimum(w, c / np.maximum(drift, 1e-9))
    return w, anchor


def _unit(v, fallback):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-8, v / np.maximum(n, 1e-12), fallback)


def _angle(u, v):
    return np.arccos(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0))


def two_bone_ik(a, b, c, t, a_gr, b_gr, a_lr, b_lr, eps: float = 1e-3):
    """Analytic two-joint IK (D. Holden, "Simple Two Joint IK"). ``a``, ``b``, ``c`` the
    global positions (..., 3) of the root, middle and end joints (hip, knee, foot), ``t``
    the target of ``c``; ``a_gr``/``b_gr`` their global and ``a_lr``/``b_lr`` their local
    rotations (..., 4). Returns new local rotations of ``a`` and ``b``. The middle joint
    bends in the plane of (a, b, c); an unreachable target is approached as far as the
    limb allows."""
    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(b - c, axis=-1)
    lat = np.clip(np.linalg.norm(t - a, axis=-1), eps, lab + lcb - eps)
    x = np.array([1.0, 0.0, 0.0])
    ac = _unit(c - a, x)
    ab = _unit(b - a, x)
    ba = -ab
    bc = _unit(c - b, x)
    at = _unit(t - a, ac)
    ac_ab_0 = _angle(ac, ab)
    ba_bc_0 = _angle(ba, bc)
    ac_at_0 = _angle(ac, at)
    ac_ab_1 = np.arccos(np.clip((lcb ** 2 - lab ** 2 - lat ** 2) / (-2.0 * lab * lat), -1.0, 1.0))
    ba_bc_1 = np.arccos(np.clip((lat ** 2 - lab ** 2 - lcb ** 2) / (-2.0 * lab * lcb), -1.0, 1.0))
    knee_fallback = quat.rotate(b_gr, np.array([0.0, 0.0, 1.0]))   # straight leg: the knee's local z
    axis0 = _unit(np.cross(ac, ab), knee_fallback)
    axis1 = _unit(np.cross(ac, at), axis0)
    r0 = quat.from_angle_axis(ac_ab_1 - ac_ab_0, quat.inv_rotate(a_gr, axis0))
    r1 = quat.from_angle_axis(ba_bc_1 - ba_bc_0, quat.inv_rotate(b_gr, axis0))
    r2 = quat.from_angle_axis(ac_at_0, quat.inv_rotate(a_gr, axis1))
    # bend (r0, r1) keeps the direction a -> c and sets its length; then swing (r2)
    return quat.mul(a_lr, quat.mul(r2, r0)), quat.mul(b_lr, r1)


def lock_feet(rot, root, contacts, offsets, parents, editable=None, threshold: float = THRESHOLD,
              blend: int = 2):
    """Local rotations (T, 22, 4) with the feet locked during contact (see the module
    docstring). ``rot`` (T, 22, 4), ``root`` (T, 3), ``contacts`` (T, 4), the skeleton's
    ``offsets`` (22, 3) and ``parents``; ``editable`` (T,) marks the frames that may change
    (default: all). Root positions are not changed."""
    rot = np.array(rot, dtype=np.float64, copy=True)
    root = np.asarray(root, dtype=np.float64)
    contacts = np.asarray(contacts, dtype=np.float64)
    T = rot.shape[0]
    if T == 0:
        return rot
    lpos = _lpos(root, offsets, T)
    gpos0 = global_positions(rot, lpos, parents)
    touched = np.zeros(T, dtype=bool)
    strength = contact_strength(contacts, threshold)
    for (hip, knee, foot, toe), (cf, ct) in LEGS:
        wf, af = _weights_and_anchors(strength[:, cf], gpos0[:, foot], editable, blend)
        wt, at = _weights_and_anchors(strength[:, ct], gpos0[:, toe], editable, blend)
        act = (wf > 0) | (wt > 0)
        if not act.any():
            continue
        f = np.flatnonzero(act)
        touched[f] = True
        r, lp = rot[f], lpos[f]
        gpos = global_positions(r, lp, parents)
        wf_, wt_ = wf[f, None], wt[f, None]
        # the foot towards its anchor; where the toe is held more firmly than the foot, the leg
        # also carries the toe towards its anchor by the difference
        target = (gpos[:, foot] + wf_ * (af[f] - gpos[:, foot])
                  + np.maximum(wt_ - wf_, 0.0) * (at[f] - gpos[:, toe]))
        foot_g = global_rotation(r, parents, foot)
        a_lr, b_lr = two_bone_ik(gpos[:, hip], gpos[:, knee], gpos[:, foot], target,
                                 global_rotation(r, parents, hip), global_rotation(r, parents, knee),
                                 r[:, hip], r[:, knee])
        r[:, hip], r[:, knee] = a_lr, b_lr
        # keep the foot's global orientation, then turn it so a held toe stays put
        knee_g = global_rotation(r, parents, knee)
        r[:, foot] = quat.mul(quat.inv(knee_g), foot_g)
        held = wt[f] > 0
        if held.any():
            gpos = global_positions(r[held], lp[held], parents)
            cur = gpos[:, toe] - gpos[:, foot]
            want = gpos[:, toe] + wt[f][held, None] * (at[f][held] - gpos[:, toe]) - gpos[:, foot]
            g = quat.mul(quat.between(cur, want), foot_g[held])
            r[held, foot] = quat.mul(quat.inv(knee_g[held]), g)
        rot[f] = r
    rot[touched] = quat.normalize(rot[touched])
    return rot


FLOOR_MARGIN_CM = 1.0        # a foot may dip this far below the floor the known frames show (capture does)


def floor_height(gpos, frames) -> float:
    """The floor under a transition: the lowest foot or toe joint (Y up) over the known
    ``frames`` (its context and its key) of global positions ``gpos`` (T, 22, 3)."""
    return float(np.asarray(gpos)[np.asarray(frames)][:, CONTACT_JOINTS, 1].min())


def keep_above_floor(rot, root, offsets, parents, floor: float, editable=None, margin: float = FLOOR_MARGIN_CM):
    """Local rotations (T, 22, 4) with no foot or toe joint below ``floor - margin`` on the
    ``editable`` frames: where one is, the leg (two-bone IK, the knee in its plane) lifts the
    ankle by as much, and the foot keeps its global orientation. The model, unsure of long
    gaps, lets a toe sink 6-12 cm into the floor the keys stand on (found by QA)."""
    rot = np.array(rot, dtype=np.float64, copy=True)
    T = rot.shape[0]
    if T == 0:
        return rot
    ed = np.ones(T, dtype=bool) if editable is None else np.asarray(editable, dtype=bool)
    lpos = _lpos(np.asarray(root, dtype=np.float64), offsets, T)
    gpos = global_positions(rot, lpos, parents)
    level = float(floor) - float(margin)
    for (hip, knee, foot, toe), _ in LEGS:
        lift = np.maximum(level - np.minimum(gpos[:, foot, 1], gpos[:, toe, 1]), 0.0)
        f = np.flatnonzero(ed & (lift > 1e-9))
        if not len(f):
            continue
        r, g = rot[f], gpos[f]      # this leg's joints: the other leg's IK did not move them
        target = g[:, foot] + lift[f, None] * np.array([0.0, 1.0, 0.0])
        foot_g = global_rotation(r, parents, foot)
        r[:, hip], r[:, knee] = two_bone_ik(g[:, hip], g[:, knee], g[:, foot], target,
                                            global_rotation(r, parents, hip), global_rotation(r, parents, knee),
                                            r[:, hip], r[:, knee])
        r[:, foot] = quat.mul(quat.inv(global_rotation(r, parents, knee)), foot_g)
        rot[f] = quat.normalize(r)      # the other leg's joints do not move: gpos stays valid for it
    return rot


def apply_foot_ik(clip, contacts, editable=None, threshold: float = THRESHOLD, blend: int = 2):
    """A copy of a LaFAN1 ``clip`` with :func:`lock_feet` applied (its own bone offsets,
    from the first frame's local translations), and the sliding ``(before, after)`` in cm
    per contact frame over the editable frames."""
    rot = lock_feet(clip.rotations, clip.root_positions, contacts, clip.positions, clip.skeleton.parents,
                    editable, threshold, blend)
    out = clip.copy(rotations=rot)
    g0 = global_positions(clip.rotations, clip.positions, clip.skeleton.parents)
    g1 = global_positions(out.rotations, out.positions, clip.skeleton.parents)
    return out, (foot_sliding(g0, contacts, threshold, editable), foot_sliding(g1, contacts, threshold, editable))
