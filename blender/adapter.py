"""Blender <-> usdinbetween: an armature's action as a :class:`Clip`, and a clip written back
as keyframes. All the motion work is the project's own (``usdinbetween.runtime.cli``'s rig
mapping and in-betweener, the same functions the command line calls); this module only
moves numbers between Blender's data and the Clip type.

The clip of an armature is the one a file reader would give for the same character: Y up,
centimetres, one joint per bone plus joint 0, the armature object itself (its world
transform, constant, which the rig map treats like the extra root of a UE rig). A bone's
local transform is ``inv(rest_parent) @ rest_bone @ basis``: its rest offset from the
parent composed with the pose bone's loc / rot channels (pose scale is not carried).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import bpy
from mathutils import Euler, Quaternion

from usdinbetween.interchange import quat, resample
from usdinbetween.interchange.clip import Clip
from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.skeleton import Skeleton
from usdinbetween.interchange.upaxis import Z_UP_TO_Y_UP   # -90 deg about X: (x, y, z) -> (x, z, -y)

MODEL_FPS = 30.0
ROOT_JOINT = "<armature>"


def _rot_paths(mode: str):
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    return "rotation_euler", 3


def _to_quat(mode: str, v) -> np.ndarray:
    if mode == "QUATERNION":
        q = Quaternion(v)
        q.normalize()
    elif mode == "AXIS_ANGLE":
        q = Quaternion(v[1:4], v[0]) if np.linalg.norm(v[1:4]) > 0 else Quaternion()
    else:
        q = Euler(v, mode).to_quaternion()
    return np.array(q, dtype=np.float64)


def _from_quat(mode: str, q, prev=None) -> list:
    q = Quaternion(q)
    if mode == "QUATERNION":
        return list(q)
    if mode == "AXIS_ANGLE":
        axis, ang = q.to_axis_angle()
        return [ang, *axis]
    e = q.to_euler(mode, Euler(prev, mode)) if prev is not None else q.to_euler(mode)
    return list(e)


# ------------------------------------------------------------------ fcurves

def channelbag(action, obj=None):
    """The F-curve collection of ``action`` for ``obj``: the slot assigned to ``obj``, else
    the only slot (Blender 4.4+ layered actions), or the action itself (Blender 4.2/4.3)."""
    if not getattr(action, "layers", None) or not hasattr(action, "slots"):
        return action
    from bpy_extras import anim_utils
    slot = None
    ad = getattr(obj, "animation_data", None)
    if ad is not None and ad.action == action and getattr(ad, "action_slot", None) is not None:
        slot = ad.action_slot
    if slot is None and len(action.slots):
        slot = next((s for s in action.slots if obj is not None and s.name_display == obj.name), action.slots[0])
    if slot is None:
        return None
    return anim_utils.action_get_channelbag_for_slot(action, slot)


def _fcurves(action, obj=None):
    cb = channelbag(action, obj)
    return list(cb.fcurves) if cb is not None else []


def _bone_of(path: str):
    if not path.startswith('pose.bones["'):
        return None, None
    end = path.find('"]', 12)
    if end < 0:
        return None, None
    return path[12:end], path[end + 3:]


# ------------------------------------------------------------------ the armature

@dataclass
class Rig:
    """An armature's bones in parent-first order, with their rest transforms relative to
    the parent (armature space for root bones), and the object's world frame (Y up, cm)."""

    obj: object
    bones: list                     # bone names, parent-first; joint j + 1 of the skeleton
    parents: np.ndarray             # skeleton parents (joint 0 = the armature object)
    rest_rot: np.ndarray            # (J, 4) local rest rotations (joint 0: the object's, in Y up)
    rest_pos: np.ndarray            # (J, 3) local rest offsets, cm (joint 0: the object's position)
    scale_cm: float                 # Blender units -> cm (100 x the object's uniform scale)
    modes: list = field(default_factory=list)

    @property
    def skeleton(self) -> Skeleton:
        return Skeleton(names=[ROOT_JOINT] + self.bones, parents=self.parents, offsets=self.rest_pos,
                        rest_rotations=self.rest_rot, units="centimeters", up_axis="Y",
                        name=self.obj.name)


def rig_of(obj) -> Rig:
    if obj is None or obj.type != "ARMATURE":
        raise InputError("no armature selected: select an armature (the active object) whose action to use")
    bones = obj.data.bones
    if not len(bones):
        raise InputError(f"armature {obj.name!r} has no bones")
    order = []

    def visit(b):
        order.append(b)
        for c in b.children:
            visit(c)
    for b in bones:
        if b.parent is None:
            visit(b)
    names = [b.name for b in order]
    index = {n: i + 1 for i, n in enumerate(names)}
    parents = np.array([-1] + [index[b.parent.name] if b.parent else 0 for b in order], dtype=np.int64)
    mw = obj.matrix_world
    loc, rot, sc = mw.decompose()
    if max(sc) - min(sc) > 1e-4 * max(abs(max(sc)), 1e-9) or min(sc) <= 0:
        raise InputError(f"armature {obj.name!r} has a non-uniform or negative object scale {tuple(round(s, 4) for s in sc)}: "
                         f"apply the scale first (Object > Apply > Scale)")
    s = 100.0 * float(sc[0])
    J = len(order) + 1
    rest_rot = np.zeros((J, 4))
    rest_pos = np.zeros((J, 3))
    rest_rot[0] = quat.mul(Z_UP_TO_Y_UP, np.array(rot))
    rest_pos[0] = quat.rotate(Z_UP_TO_Y_UP, 100.0 * np.array(loc))
    for i, b in enumerate(order):
        m = b.matrix_local if b.parent is None else b.parent.matrix_local.inverted() @ b.matrix_local
        rest_rot[i + 1] = np.array(m.to_quaternion())
        rest_pos[i + 1] = s * np.array(m.to_translation())
    modes = [obj.pose.bones[n].rotation_mode for n in names]
    return Rig(obj=obj, bones=names, parents=parents, rest_rot=rest_rot, rest_pos=rest_pos, scale_cm=s, modes=modes)


def check_drivers_and_constraints(obj, bones=None) -> None:
    """Refuse bones moved by constraints or drivers: the action alone is not the motion.
    ``bones``: only these matter (the bones the rig map drives and those above them); a
    constraint elsewhere (an eye's Damped Track, a finger's limit) was refused too, with
    advice that led nowhere (found by QA)."""
    def counts(pb):
        return bones is None or pb.name in bones
    busy = [pb.name for pb in obj.pose.bones
            if counts(pb) and any(c.enabled and c.influence > 0 for c in pb.constraints)]
    if busy:
        raise InputError(f"armature {obj.name!r}: bones {', '.join(busy[:6])}{' ...' if len(busy) > 6 else ''} are driven by "
                         f"constraints, which are not baked: bake the action first (Pose > Animation > Bake Action, "
                         f"Visual Keying) or disable the constraints")
    ad = obj.animation_data
    if ad is not None:
        driven = sorted({_bone_of(d.data_path)[0] for d in ad.drivers if _bone_of(d.data_path)[0]
                         and (bones is None or _bone_of(d.data_path)[0] in bones)})
        if driven:
            raise InputError(f"armature {obj.name!r}: bones {', '.join(driven[:6])} are moved by drivers, which are not "
                             f"baked: bake the action first (Pose > Animation > Bake Action)")


@dataclass
class ActionData:
    """The values of an action's bone channels: per bone, the rotation (quaternion w-first,
    whatever the bone's rotation mode) and location on every frame of ``frames``."""

    frames: np.ndarray              # whole frames first .. last
    keys: np.ndarray                # (T,) frames holding a keyframe on some bone channel
    rot: np.ndarray                 # (T, B, 4) basis rotations
    loc: np.ndarray                 # (T, B, 3) basis locations (Blender units, bone space)
    raw_rot: dict                   # bone -> (T, 3|4) channel values as stored (for exact keys)
    keyed: set                      # bones with loc/rot F-curves
    keyed_loc: set                  # bones with location F-curves


def read_action(rig: Rig, action, all_keys: bool = False) -> ActionData:
    """Evaluate ``action``'s bone channels on every whole frame between its first and last
    key. ``all_keys``: every frame counts as a key (a clip to transition from)."""
    if action is None:
        raise InputError(f"armature {rig.obj.name!r} has no action: key a few poses first")
    fcs = _fcurves(action, rig.obj)
    by = {}
    unknown = set()
    muted = 0
    for fc in fcs:
        bone, prop = _bone_of(fc.data_path)
        if bone is None:
            continue
        if _muted(fc):      # Blender does not play it: the channel keeps its pose value
            muted += 1
            continue
        if bone not in rig.bones:
            unknown.add(bone)
            continue
        by[(bone, prop, fc.array_index)] = fc
    if not by:
        raise InputError(f"action {action.name!r} has no keyframes on the bones of armature {rig.obj.name!r}"
                         + (f" (it keys bones {', '.join(sorted(unknown)[:6])}, which this armature lacks)" if unknown else "")
                         + (f" ({muted} muted F-curve{'s' if muted != 1 else ''} not counted: unmute them to fill them)"
                            if muted else ""))
    times = set()
    for (bone, prop, _), fc in by.items():
        if prop in ("location", "rotation_quaternion", "rotation_euler", "rotation_axis_angle"):
            times.update(float(k.co[0]) for k in fc.keyframe_points)
    frac = sorted(t for t in times if abs(t - round(t)) > 1e-4)
    if frac:
        raise InputError(f"action {action.name!r} has keys between frames (e.g. frame {frac[0]:g}): snap them to whole "
                         f"frames first (Key > Snap > Selection to Nearest Frame)")
    kf = sorted({int(round(t)) for t in times})
    if len(kf) < 2:
        raise InputError(f"action {action.name!r} has {len(kf)} keyed frame{'s' if len(kf) != 1 else ''} on its bones; "
                         f"in-betweening needs at least two keys with frames between them")
    frames = np.arange(kf[0], kf[-1] + 1)
    T, B = len(frames), len(rig.bones)
    keys = np.zeros(T, dtype=bool) if not all_keys else np.ones(T, dtype=bool)
    keys[np.array(kf) - kf[0]] = True
    rot = np.zeros((T, B, 4))
    loc = np.zeros((T, B, 3))
    raw = {}
    keyed, keyed_loc = set(), set()
    for b, (name, mode) in enumerate(zip(rig.bones, rig.modes)):
        pb = rig.obj.pose.bones[name]
        rpath, n = _rot_paths(mode)
        cur_r = list(getattr(pb, rpath))
        vals = np.empty((T, n))
        for i in range(n):
            fc = by.get((name, rpath, i))
            vals[:, i] = _evaluate(fc, frames) if fc else cur_r[i]
            keyed |= {name} if fc else set()
        raw[name] = vals
        rot[:, b] = [_to_quat(mode, v) for v in vals]
        cur_l = list(pb.location)
        for i in range(3):
            fc = by.get((name, "location", i))
            loc[:, b, i] = _evaluate(fc, frames) if fc else cur_l[i]
            if fc:
                keyed.add(name)
                keyed_loc.add(name)
    return ActionData(frames=frames, keys=keys, rot=rot, loc=loc, raw_rot=raw, keyed=keyed, keyed_loc=keyed_loc)


def _evaluate(fc, frames) -> list:
    """The F-curve's own keys at ``frames``, its modifiers (Noise, Cycles, ...) muted: they stay
    on the curves written back, a layer on top of the fill (read with them, the noise was
    applied twice and the keys moved up to 6.7 cm, found by QA)."""
    mods = list(getattr(fc, "modifiers", []) or [])
    muted = [m.mute for m in mods]
    for m in mods:
        m.mute = True
    try:
        return [fc.evaluate(float(f)) for f in frames]
    finally:
        for m, was in zip(mods, muted):
            m.mute = was


def clip_of(rig: Rig, data: ActionData, fps: float, name: str = "") -> Clip:
    """The armature's motion as a Clip on :attr:`Rig.skeleton` (Y up, cm)."""
    T = len(data.frames)
    rr, rp = rig.rest_rot[1:], rig.rest_pos[1:]
    rot = np.empty((T, len(rig.bones) + 1, 4))
    pos = np.empty((T, len(rig.bones) + 1, 3))
    rot[:, 0], pos[:, 0] = rig.rest_rot[0], rig.rest_pos[0]
    rot[:, 1:] = quat.mul(rr[None], data.rot)
    pos[:, 1:] = rp[None] + quat.rotate(rr[None], data.loc * rig.scale_cm)
    return Clip(rig.skeleton, quat.unroll(rot), pos, fps=float(fps), keys=data.keys.copy(), name=name,
                source=f"armature {rig.obj.name!r}")


def basis_of(rig: Rig, clip: Clip):
    """Pose-bone basis rotations (T, B, 4) and locations (T, B, 3, Blender units) of a clip on
    :attr:`Rig.skeleton`: the inverse of :func:`clip_of`."""
    rr, rp = rig.rest_rot[1:], rig.rest_pos[1:]
    rot = quat.mul(quat.inv(rr)[None], clip.rotations[:, 1:])
    loc = quat.inv_rotate(rr[None], clip.positions[:, 1:] - rp[None]) / rig.scale_cm
    return rot, loc


# ------------------------------------------------------------------ writing

def _muted(fc) -> bool:
    """Whether Blender leaves the F-curve out of playback (muted, or its group muted)."""
    return bool(fc.mute or (fc.group is not None and getattr(fc.group, "mute", False)))


def _any_muted(cb, path: str, n: int) -> bool:
    return any((fc := cb.fcurves.find(path, index=i)) is not None and _muted(fc) for i in range(n))


def _set_curve(cb, path: str, index: int, group: str, frames, values, constant=()) -> None:
    fc = cb.fcurves.find(path, index=index)
    if fc is None:
        try:
            fc = cb.fcurves.new(path, index=index, group_name=group)        # Blender 4.4+ channelbag
        except TypeError:
            fc = cb.fcurves.new(path, index=index, action_group=group)      # Blender 4.2/4.3 action
    fc.keyframe_points.clear()
    fc.keyframe_points.add(len(frames))
    co = np.empty(2 * len(frames), dtype=np.float32)
    co[0::2], co[1::2] = frames, values
    fc.keyframe_points.foreach_set("co", co)
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    interp = [items["LINEAR"].value] * len(frames)
    for t in constant:                    # a segment across a sign / axis flip: no spin through it
        interp[t] = items["CONSTANT"].value
    fc.keyframe_points.foreach_set("interpolation", interp)
    fc.update()


def _closest_axis_angle(v, prev) -> np.ndarray:
    """Of the axis-angle values of one rotation, (a, n), (-a, -n), (2 pi - a, -n), (a - 2 pi, n),
    the one nearest ``prev`` (the frame before): generated frames stay continuous."""
    a, n = float(v[0]), np.asarray(v[1:4], float)
    cands = [np.r_[a, n], np.r_[-a, -n], np.r_[2 * np.pi - a, -n], np.r_[a - 2 * np.pi, n]]
    return min(cands, key=lambda c: float(np.abs(c - np.asarray(prev, float)).sum()))


def _representation_flips(mode: str, vals) -> list:
    """Frames t whose segment to t + 1 crosses a change of representation of about the same
    rotation (a quaternion's sign, an axis-angle's axis): a key's stored value in the other
    hemisphere than the fill reaching it. Interpolated linearly, such a segment spins about
    180 deg at sub-frames (found by QA); it is made constant."""
    vals = np.asarray(vals, float)
    if mode == "QUATERNION":
        return [int(t) for t in np.flatnonzero(np.sum(vals[:-1] * vals[1:], axis=1) < 0)]
    if mode == "AXIS_ANGLE":
        q = np.array([_to_quat(mode, v) for v in vals])
        same = np.abs(np.sum(q[:-1] * q[1:], axis=1)) > np.cos(np.radians(20.0) / 2)   # under 20 deg apart
        jump = np.abs(np.diff(vals, axis=0)).max(axis=1) > 1.0
        return [int(t) for t in np.flatnonzero(same & jump)]
    return []


def write_action(rig: Rig, action, data: ActionData, clip: Clip, frames) -> None:
    """Key every frame of ``clip`` (on :attr:`Rig.skeleton`, at Blender ``frames``) into
    ``action``'s bone rotation and location channels, in each bone's rotation mode; frames
    that are keys of ``data`` get their stored channel values back exactly."""
    rot, loc = basis_of(rig, clip)
    frames = np.asarray(frames, dtype=np.float64)
    T = len(frames)
    cb = channelbag(action, rig.obj)
    key_at = {int(f): i for i, f in enumerate(data.frames) if data.keys[i]} if data is not None else {}
    for b, (name, mode) in enumerate(zip(rig.bones, rig.modes)):
        moves_r = name in data.keyed if data is not None else True
        moves_l = (name in data.keyed_loc) if data is not None else False
        if not moves_r:
            moves_r = np.abs(np.abs(rot[:, b, 0]) - 1.0).max() > 1e-7 or np.ptp(rot[:, b], axis=0).max() > 1e-6
        if not moves_l:
            moves_l = np.ptp(loc[:, b], axis=0).max() > 1e-7
        rpath, n = _rot_paths(mode)
        # a channel with any component muted is left whole, the user's muted keys as they are
        # (the fill written into the others would play mixed with the muted one's pose value)
        moves_r = moves_r and not _any_muted(cb, f'pose.bones["{name}"].{rpath}', n)
        moves_l = moves_l and not _any_muted(cb, f'pose.bones["{name}"].location', 3)
        if moves_r:
            vals = np.empty((T, n))
            prev_q, prev_e = None, None
            for t in range(T):
                i = key_at.get(int(frames[t]))
                if i is not None and name in data.raw_rot:
                    v = data.raw_rot[name][i]
                else:
                    q = rot[t, b]
                    if mode == "QUATERNION" and prev_q is not None and np.dot(q, prev_q) < 0:
                        q = -q
                    v = np.array(_from_quat(mode, q, prev_e))
                    if mode == "AXIS_ANGLE" and t > 0:
                        v = _closest_axis_angle(v, vals[t - 1])
                vals[t] = v
                prev_q = v if mode == "QUATERNION" else None
                prev_e = v if mode not in ("QUATERNION", "AXIS_ANGLE") else None
            flips = _representation_flips(mode, vals)
            for i in range(n):
                _set_curve(cb, f'pose.bones["{name}"].{rpath}', i, name, frames, vals[:, i], flips)
        if moves_l:
            lv = loc[:, b].copy()
            for t in range(T):
                i = key_at.get(int(frames[t]))
                if i is not None:
                    lv[t] = data.loc[i, b]
            for i in range(3):
                _set_curve(cb, f'pose.bones["{name}"].location', i, name, frames, lv[:, i])


def new_action_like(src, name: str):
    """A copy of ``src`` (its other channels, markers and settings kept) named ``name``."""
    act = src.copy()
    act.name = name
    return act


def check_assignable(obj, what: str) -> None:
    """Refuse, before any work, a result that would have to be assigned while the armature's
    action is being edited in NLA tweak mode (Blender makes the assignment read-only then)."""
    ad = obj.animation_data
    if ad is not None and getattr(ad, "use_tweak_mode", False):
        raise InputError(f"{obj.name}: the action is being edited in NLA tweak mode, so {what} cannot be assigned; "
                         "leave tweak mode (Tab in the NLA editor) or use Replace Action")


def assign(obj, action) -> None:
    """Make ``action`` the armature's action. The action it replaces (the animator's keys)
    gets a fake user: left with no user, Blender dropped it when the file was saved."""
    if obj.animation_data is None:
        obj.animation_data_create()
    prev = obj.animation_data.action
    if prev is not None and prev != action:
        prev.use_fake_user = True
    obj.animation_data.action = action
    if hasattr(obj.animation_data, "action_slot") and len(getattr(action, "slots", [])):
        if obj.animation_data.action_slot is None:
            obj.animation_data.action_slot = action.slots[0]


def scene_fps(scene) -> float:
    return float(scene.render.fps) / float(scene.render.fps_base or 1.0)


# ------------------------------------------------------------------ frame rates

def any_rate_fill() -> bool:
    """Whether the in-betweener fills clips at any frame rate itself (resampling each gap
    onto the model's 30 fps grid, ``interchange.resample.gap_plan``); older versions take
    30 fps clips only and the adapter resamples around them."""
    return hasattr(resample, "gap_plan")


def to_model_rate(clip: Clip) -> Clip:
    if abs(clip.fps - MODEL_FPS) < 1e-6 or any_rate_fill():
        return clip
    return resample.resample(clip, MODEL_FPS)


def from_model_rate(filled: Clip, like: Clip) -> Clip:
    """``filled`` back on ``like``'s frames (and its keys, exactly)."""
    if abs(filled.fps - like.fps) < 1e-6:
        return filled
    out = resample.resample(filled, like.fps)
    T = like.num_frames
    if out.num_frames < T:
        pad = T - out.num_frames
        out = out.copy(rotations=np.concatenate([out.rotations, np.repeat(out.rotations[-1:], pad, 0)]),
                       positions=np.concatenate([out.positions, np.repeat(out.positions[-1:], pad, 0)]),
                       keys=np.concatenate([out.keys, np.zeros(pad, bool)]))
    out = out.slice(0, T)
    k = like.keys
    out.rotations[k], out.positions[k] = like.rotations[k], like.positions[k]
    out.keys = k.copy()
    return out
