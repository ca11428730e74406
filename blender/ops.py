"""What the three operators do, as plain functions of Blender data (the operators in
``__init__`` add the reports, progress and undo step). The motion work is the command
line's: ``usdinbetween.runtime.cli`` maps the rig (``_to_lafan``) and aligns a transition's
second clip (``_align_start``), ``usdinbetween.interchange.rigmap.onto_rig`` carries the result
back, and
``usdinbetween.runtime.inbetween.Inbetweener`` fills the gaps. Everything is computed
before anything is written, so a problem leaves the scene as it was."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdinbetween.interchange.errors import InputError
from usdinbetween.interchange.rigmap import onto_rig
from usdinbetween.runtime import cli
from usdinbetween.runtime.inbetween import Inbetweener, gaps_of

from . import adapter


@dataclass
class Options:
    model: str = ""          # "" : the shipped default model
    rig_map: str = ""        # "" : detect the rig (preset by bone names, else name matching)
    sigma: float = 0.0
    seed: int = 0
    blend: bool = True
    foot_lock: bool = True


def _model(opts: Options):
    return opts.model or None


def _rig_map(opts: Options):
    return opts.rig_map or None


_INBETWEENERS: dict = {}


def inbetweener(opts: Options) -> Inbetweener:
    """One Inbetweener per model file (loading the ONNX session takes a moment)."""
    key = opts.model or ""
    ib = _INBETWEENERS.get(key)
    if ib is None:
        ib = _INBETWEENERS[key] = Inbetweener(_model(opts))
    return ib


def _with_ancestors(obj, bones: set) -> set:
    """``bones`` and every bone above them: what moves the mapped bones."""
    out = set()
    for name in bones:
        b = obj.pose.bones.get(name)
        while b is not None and b.name not in out:
            out.add(b.name)
            b = b.parent
    return out


def _mapped_bones(rig: adapter.Rig, rm) -> set:
    if rm is None:
        return set(rig.bones)
    names = rig.skeleton.names
    return {names[j] for j in rm.mapping.values() if j is not None}


def _prepared(obj, scene):
    """(rig, action data, clip) of the active armature's action, checked."""
    rig = adapter.rig_of(obj)
    action = obj.animation_data.action if obj.animation_data else None
    data = adapter.read_action(rig, action)
    clip = adapter.clip_of(rig, data, adapter.scene_fps(scene), name=action.name)
    return rig, action, data, clip


def _fill_clip(rig, data, clip, opts: Options, seed, sigma, progress=None):
    if not gaps_of(clip.keys):
        raise InputError(f"{clip.source}: every frame from the first key to the last is a key; nothing to fill "
                         "(a fill's result keys every frame: assign the keyed action again to fill it anew)")
    lafan, rm = cli._to_lafan(clip, _rig_map(opts), clip.source)
    mapped = _mapped_bones(rig, rm)
    adapter.check_drivers_and_constraints(rig.obj, _with_ancestors(rig.obj, mapped))
    if not (data.keyed & mapped):
        raise InputError(f"{clip.source}: the action keys only bones the rig map does not drive "
                         f"({', '.join(sorted(data.keyed)[:6])}); key the body bones (hips, spine, legs, arms)")
    ib = inbetweener(opts)
    src = adapter.to_model_rate(lafan)
    filled, report = ib.fill(src, sigma=sigma, seed=seed, blend=opts.blend, foot_ik=opts.foot_lock, progress=progress)
    filled = adapter.from_model_rate(filled, lafan)
    return onto_rig(filled, rm, clip), report


def n_gaps(obj, scene) -> int:
    try:
        _, _, _, clip = _prepared(obj, scene)
    except Exception:
        return 0
    return len(gaps_of(clip.keys))


def fill(obj, scene, opts: Options, replace: bool = False, progress=None):
    """Fill every gap of the active armature's action; returns (action, report)."""
    rig, action, data, clip = _prepared(obj, scene)
    if not replace:
        adapter.check_assignable(obj, "a new action")
    out, report = _fill_clip(rig, data, clip, opts, seed=opts.seed, sigma=opts.sigma, progress=progress)
    target = action if replace else adapter.new_action_like(action, f"{action.name}.inbetween")
    try:
        adapter.write_action(rig, target, data, out, data.frames)
        if target is not action:
            target.use_fake_user = True          # kept on save like the variations, whatever is assigned later
            adapter.assign(obj, target)
    except BaseException:
        if target is not action:
            import bpy
            bpy.data.actions.remove(target)
        raise
    return target, report


def variations(obj, scene, opts: Options, k: int, progress=None):
    """K alternatives of the fill (target noise ``sigma``, 0.5 when 0; seeds seed .. seed + K - 1),
    as K new actions; the first is assigned to the armature."""
    import bpy
    if k < 1:
        raise InputError(f"variations: K must be at least 1 (got {k})")
    rig, action, data, clip = _prepared(obj, scene)
    adapter.check_assignable(obj, "the variations")
    sigma = opts.sigma if opts.sigma > 0 else 0.5
    results = [_fill_clip(rig, data, clip, opts, seed=opts.seed + i, sigma=sigma, progress=progress)[0]
               for i in range(k)]
    made = []
    try:
        for i, out in enumerate(results):
            act = adapter.new_action_like(action, f"{action.name}.var{i + 1}")
            made.append(act)
            adapter.write_action(rig, act, data, out, data.frames)
            act.use_fake_user = True
        adapter.assign(obj, made[0])
    except BaseException:
        for act in made:
            bpy.data.actions.remove(act)
        raise
    return made


def transition(obj, scene, opts: Options, action_a, action_b, frames: int, align: bool = True, progress=None):
    """A new action: A, ``frames`` generated frames, then B, as the command line's
    ``usdinbetween transition A B --frames N`` (``align``: B moved and turned to continue A;
    off: ``--no-align``, B where it is)."""
    if frames < 1:
        raise InputError(f"transition: the number of frames must be at least 1 (got {frames})")
    if action_a is None or action_b is None:
        raise InputError("transition: choose the two actions (A, then B)")
    rig = adapter.rig_of(obj)
    adapter.check_assignable(obj, "the transition")
    fps = adapter.scene_fps(scene)
    da = adapter.read_action(rig, action_a, all_keys=True)
    db = adapter.read_action(rig, action_b, all_keys=True)
    A = adapter.clip_of(rig, da, fps, name=action_a.name)
    B = adapter.clip_of(rig, db, fps, name=action_b.name)
    _, rm = cli._to_lafan(A, _rig_map(opts), A.source)      # the bones that matter, as for Fill
    adapter.check_drivers_and_constraints(obj, _with_ancestors(obj, _mapped_bones(rig, rm)))
    n = int(frames)
    if abs(fps - adapter.MODEL_FPS) > 1e-6 and not adapter.any_rate_fill():
        raise InputError(f"transition: the scene runs at {fps:g} fps; this version of usdinbetween fills 30 fps "
                         f"transitions only: set the scene to 30 fps")
    name = f"{action_a.name}_to_{action_b.name}"
    out = cli.transition_clip(A, B, n, inbetweener(opts), rig_map=_rig_map(opts), align=align, name=name,
                              source=A.source, sigma=opts.sigma, seed=opts.seed, blend=opts.blend,
                              foot_ik=opts.foot_lock, progress=progress)
    import bpy
    act = adapter.new_action_like(action_a, name)
    try:
        frames_out = da.frames[0] + np.arange(out.num_frames)
        adapter.write_action(rig, act, None, out, frames_out)
        adapter.assign(obj, act)
    except BaseException:
        bpy.data.actions.remove(act)
        raise
    return act
