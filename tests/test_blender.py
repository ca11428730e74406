"""The Blender extension in Blender itself (``bpy`` from PyPI, the ``blender`` extra).

The extension zip is built with ``scripts/build_blender_extension.py`` and installed into
a fresh headless Blender (a temporary extensions folder); each scenario runs in its own
Blender process (this file run as a script), which writes what it saw to a JSON file:

- the UE5-style sample (``samples/stage.glb``, 30 fps) filled in Blender gives the same
  joints' world positions as the command line on the same file (to 1e-3 of body height);
  the keys are untouched; replace mode, variations and undo;
- a transition between two actions, against ``usdinbetween transition A B --frames N``;
- a Mixamo-style armature built here at 24 fps, its action thinned to keys;
- bad input: no armature, fewer than two keys, a rig that does not map, constraints, a
  missing and a corrupt model: one clear report, the scene unchanged.

Runs Blender from ``.blender-venv`` (made by the README's test command: ``bpy`` 5.0 needs
Python 3.11 and numpy < 2), or the interpreter ``USDINBETWEEN_BLENDER_PYTHON`` names, or this
one; skips with a reason when none of them has ``bpy``.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODULE = "bl_ext.user_default.usdinbetween_blender"

# ====================================================================== in Blender

def _bl_setup(fps: int = 30):
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_enable(module=MODULE)
    bpy.context.scene.render.fps = fps
    bpy.context.scene.render.fps_base = 1.0
    return bpy


def _bl_import_glb(bpy, path):
    bpy.ops.import_scene.gltf(filepath=str(path))
    return next(o for o in bpy.data.objects if o.type == "ARMATURE")


def _bl_run(bpy, op, undo=False, **settings):
    """Run an operator with scene settings; (result, [report lines]). ``undo``: as from the
    user interface, with the operator's own undo step (Python calls skip it by default)."""
    s = bpy.context.scene.usdinbetween
    for k, v in settings.items():
        setattr(s, k, v)
    try:
        r = getattr(bpy.ops.usdinbetween, op)("EXEC_DEFAULT", undo)
        return sorted(r), []
    except RuntimeError as e:          # bpy turns an ERROR report of an operator into RuntimeError
        return ["CANCELLED"], [str(e)]


def _bl_world(bpy, obj, frames):
    """World joint positions (Y up, cm) of every bone head on ``frames``: (T, B, 3)."""
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        mw = obj.matrix_world
        out.append([[(mw @ pb.head)[0] * 100, (mw @ pb.head)[2] * 100, -(mw @ pb.head)[1] * 100] for pb in obj.pose.bones])
    return out


def _bl_keys(action, obj):
    from bl_ext.user_default.usdinbetween_blender import adapter
    fcs = adapter._fcurves(action, obj)
    return {f"{fc.data_path}[{fc.array_index}]": [list(k.co) for k in fc.keyframe_points] for fc in fcs}


def _bl_state(bpy):
    """A fingerprint of every action and the armatures' assignments (to show nothing changed)."""
    d = {"actions": sorted(a.name for a in bpy.data.actions)}
    for o in bpy.data.objects:
        if o.animation_data and o.animation_data.action:
            d[o.name] = [o.animation_data.action.name, _bl_keys(o.animation_data.action, o)]
    return d


def scenario_install(out, zip_path):
    import bpy
    r = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default", enable_on_install=True)
    import usdinbetween
    out.update(result=sorted(r), has_fill=hasattr(bpy.ops.usdinbetween, "fill"), usdinbetween=usdinbetween.__file__)


def scenario_sample(out, glb, model=""):
    bpy = _bl_setup(30)
    obj = _bl_import_glb(bpy, glb)
    # the shipped default (int8 LSTM) first, as a user runs it; then everything with ``model``
    out["fill_default"] = _bl_run(bpy, "fill", replace=False)
    out["world_default"] = _bl_world(bpy, obj, range(0, 221))
    bpy.data.actions.remove(obj.animation_data.action)
    obj.animation_data.action = next(a for a in bpy.data.actions if not a.name.endswith(".inbetween"))
    bpy.context.scene.usdinbetween.model = model
    src = obj.animation_data.action
    src_name = src.name
    before = _bl_keys(src, obj)
    out["bones"] = [pb.name for pb in obj.pose.bones]
    out["fill"] = _bl_run(bpy, "fill", replace=False)
    act = obj.animation_data.action
    out["new_action"] = act.name
    out["src_users"] = [bpy.data.actions[src_name].users, bpy.data.actions[src_name].use_fake_user]
    out["src_unchanged"] = _bl_keys(bpy.data.actions[src_name], obj) == before
    out["world"] = _bl_world(bpy, obj, range(0, 221))
    keys = sorted({int(k[0]) for v in before.values() for k in v})
    out["key_frames"] = keys
    new = _bl_keys(act, obj)
    # key frames keep their exact values (every channel keyed before, at its key frames)
    diffs = []
    for path, kps in before.items():
        got = dict((round(f), v) for f, v in new.get(path, []))
        diffs += [abs(got[round(f)] - v) for f, v in kps if round(f) in got]
    out["key_value_max_diff"] = max(diffs) if diffs else None
    out["new_frames"] = sorted({int(round(k[0])) for v in new.values() for k in v})
    # undo: back to the state before the fill
    obj.animation_data.action = bpy.data.actions[src_name]
    bpy.data.actions.remove(act)
    # two undo steps that differ (the current frame), then the operator: one undo goes back to
    # the second one only if the operator pushed its own step
    bpy.ops.ed.undo_push(message="frame 0")
    bpy.context.scene.frame_set(5)
    bpy.ops.ed.undo_push(message="frame 5")
    state0 = _bl_state(bpy)
    oname = obj.name
    out["fill_replace"] = _bl_run(bpy, "fill", undo=True, replace=True)
    obj = bpy.data.objects[oname]
    out["replace_same_action"] = obj.animation_data.action.name == src_name
    out["replace_changed"] = _bl_keys(obj.animation_data.action, obj) != before
    bpy.context.scene.frame_set(5)
    bpy.ops.ed.undo()
    out["undo_restores"] = _bl_state(bpy) == state0
    out["undo_frame"] = bpy.context.scene.frame_current
    obj = bpy.data.objects[oname]
    bpy.ops.ed.redo()
    obj = bpy.data.objects[oname]
    out["replace_world"] = _bl_world(bpy, obj, [25, 55])
    bpy.ops.ed.undo()
    # variations
    obj = bpy.data.objects[oname]
    n0 = len(bpy.data.actions)
    out["variations"] = _bl_run(bpy, "variations", count=2, sigma=0.5, seed=3, replace=False)
    out["variation_actions"] = sorted(a.name for a in bpy.data.actions)[:10]
    out["n_new_actions"] = len(bpy.data.actions) - n0
    worlds = []
    for i in (1, 2):
        obj.animation_data.action = bpy.data.actions[f"{src_name}.var{i}"]
        worlds.append(_bl_world(bpy, obj, [25, 55, 85]))
    out["variation_world"] = worlds


def scenario_transition(out, a_glb, b_glb, frames, align=True):
    bpy = _bl_setup(30)
    obj = _bl_import_glb(bpy, a_glb)
    act_a = obj.animation_data.action
    bpy.ops.import_scene.gltf(filepath=str(b_glb))
    other = next(o for o in bpy.data.objects if o.type == "ARMATURE" and o != obj)
    act_b = other.animation_data.action
    bpy.context.view_layer.objects.active = obj
    out["transition"] = _bl_run(bpy, "transition", action_a=act_a, action_b=act_b, frames=frames, align=align)
    act = obj.animation_data.action
    out["action"] = act.name
    n = int(round(max(k.co[0] for fc in __import__("bl_ext.user_default.usdinbetween_blender.adapter",
                                                           fromlist=["x"])._fcurves(act, obj)
                      for k in fc.keyframe_points))) + 1
    out["world"] = _bl_world(bpy, obj, range(n))
    out["bones"] = [pb.name for pb in obj.pose.bones]


def scenario_mixamo(out, bvh_keys, clip_out=None):
    """A Mixamo-named armature at 24 fps (Z up, metres, bones like Blender's own), given the
    sample walk, its action thinned to keys, then filled."""
    import numpy as np
    bpy = _bl_setup(24)
    from usdinbetween.interchange import quat
    from usdinbetween.interchange.bvh import read_bvh
    from usdinbetween.interchange.kinematics import fk
    from usdinbetween.interchange.resample import resample
    from usdinbetween.interchange.rigmap import RigMap
    from bl_ext.user_default.usdinbetween_blender import adapter
    walk = read_bvh(str(REPO / "samples" / "walk_lafan1.bvh"))
    walk = resample(walk, 24.0).slice(0, 97)                      # 4 s at 24 fps
    names = {"Hips": "Hips", "LeftUpLeg": "LeftUpLeg", "LeftLeg": "LeftLeg", "LeftFoot": "LeftFoot",
             "LeftToe": "LeftToeBase", "RightUpLeg": "RightUpLeg", "RightLeg": "RightLeg", "RightFoot": "RightFoot",
             "RightToe": "RightToeBase", "Spine": "Spine", "Spine1": "Spine1", "Spine2": "Spine2", "Neck": "Neck",
             "Head": "Head", "LeftShoulder": "LeftShoulder", "LeftArm": "LeftArm", "LeftForeArm": "LeftForeArm",
             "LeftHand": "LeftHand", "RightShoulder": "RightShoulder", "RightArm": "RightArm",
             "RightForeArm": "RightForeArm", "RightHand": "RightHand"}
    sk = walk.skeleton
    _, gp = fk(walk.rotations[:1], walk.positions[:1], sk.parents)        # standing first frame as the rest pose
    gp = gp[0] / 100.0
    zup = np.stack([gp[:, 0], -gp[:, 2], gp[:, 1]], -1)                    # Y up cm -> Z up m
    bpy.ops.object.armature_add(enter_editmode=True)
    obj = bpy.context.active_object
    obj.name = "MixamoRig"
    eb = obj.data.edit_bones
    for b in list(eb):
        eb.remove(b)
    made = []
    for j, n in enumerate(sk.names):
        b = eb.new("mixamorig:" + names[n])
        b.head = zup[j]
        kids = [c for c in range(len(sk.names)) if sk.parents[c] == j]
        tail = zup[kids[0]] if kids and np.linalg.norm(zup[kids[0]] - zup[j]) > 1e-3 else zup[j] + np.array([0, 0, 0.08])
        b.tail = tail
        if sk.parents[j] >= 0:
            b.parent = made[sk.parents[j]]
        made.append(b)
    bpy.ops.object.mode_set(mode="OBJECT")
    rig = adapter.rig_of(obj)
    clip_sk = rig.skeleton
    rm = RigMap.build(clip_sk, "mixamo")
    on_rig = rm.from_lafan1(walk)
    action = bpy.data.actions.new("walk24")
    adapter.assign(obj, action)
    if hasattr(action, "slots") and hasattr(action, "layers"):
        slot = action.slots.new(id_type="OBJECT", name=obj.name)
        obj.animation_data.action_slot = slot
        layer = action.layers.new("Layer")
        strip = layer.strips.new(type="KEYFRAME")
        strip.channelbags.new(slot)
    keys = np.zeros(on_rig.num_frames, bool)
    keys[bvh_keys] = True
    adapter.write_action(rig, action, None, on_rig, np.arange(on_rig.num_frames))
    # thin to the keys: delete every other keyframe
    for fc in adapter._fcurves(action, obj):
        for kp in reversed(list(fc.keyframe_points)):
            if not keys[int(round(kp.co[0]))]:
                fc.keyframe_points.remove(kp)
        fc.update()
    out["thinned_frames"] = sorted({int(round(k.co[0])) for fc in adapter._fcurves(action, obj) for k in fc.keyframe_points})
    out["truth"] = _bl_world(bpy, obj, bvh_keys)
    if clip_out:     # the same input for the command line: the armature's clip (rest pose included) as glTF
        from usdinbetween.interchange import formats
        c = adapter.clip_of(rig, adapter.read_action(rig, action), 24.0)
        formats.write_clip(c.copy(skeleton=c.skeleton.copy(names=["Armature"] + c.skeleton.names[1:])), clip_out)
    out["fill"] = _bl_run(bpy, "fill")
    out["fps"] = bpy.context.scene.render.fps
    out["world"] = _bl_world(bpy, obj, range(on_rig.num_frames))
    out["bones"] = [pb.name for pb in obj.pose.bones]


def scenario_bad(out, glb, corrupt):
    bpy = _bl_setup(30)
    res = {}
    # no armature at all
    res["no_armature"] = _bl_run(bpy, "fill")
    bpy.ops.mesh.primitive_cube_add()
    res["mesh_active"] = _bl_run(bpy, "fill")
    obj = _bl_import_glb(bpy, glb)
    bpy.context.view_layer.objects.active = obj
    act = obj.animation_data.action
    from bl_ext.user_default.usdinbetween_blender import adapter
    state = _bl_state(bpy)
    res["missing_model"] = _bl_run(bpy, "fill", model="/nonexistent/model.onnx")
    res["missing_model_unchanged"] = _bl_state(bpy) == state
    res["corrupt_model"] = _bl_run(bpy, "fill", model=str(corrupt))
    res["corrupt_model_unchanged"] = _bl_state(bpy) == state
    bpy.context.scene.usdinbetween.model = ""
    # constraints on a bone
    c = obj.pose.bones["calf_l"].constraints.new("COPY_ROTATION")
    res["constraint"] = _bl_run(bpy, "fill")
    res["constraint_unchanged"] = _bl_state(bpy) == state
    obj.pose.bones["calf_l"].constraints.remove(c)
    # a constraint on a bone the map does not drive (an eye's Damped Track) does not block the fill
    bpy.ops.object.mode_set(mode="EDIT")
    head = obj.data.edit_bones["head"]
    eye = obj.data.edit_bones.new("eye_l")
    eye.head = head.tail
    eye.tail = head.tail + (head.tail - head.head) * 0.3
    eye.parent = head
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.pose.bones["eye_l"].constraints.new("DAMPED_TRACK")
    res["eye_constraint"] = _bl_run(bpy, "fill", replace=False)
    made = obj.animation_data.action
    if made is not act:
        obj.animation_data.action = act
        bpy.data.actions.remove(made)
    # the action edited in NLA tweak mode: a new action cannot be assigned (it failed with a raw
    # AttributeError and left the new actions behind)
    track = obj.animation_data.nla_tracks.new()
    track.strips.new(act.name, 50, act)
    obj.animation_data.action = None
    obj.animation_data.use_tweak_mode = True
    state = _bl_state(bpy)
    res["tweak_fill"] = _bl_run(bpy, "fill", replace=False)
    res["tweak_variations"] = _bl_run(bpy, "variations", count=2)
    res["tweak_unchanged"] = _bl_state(bpy) == state and sorted(a.name for a in bpy.data.actions) == state["actions"]
    obj.animation_data.use_tweak_mode = False
    obj.animation_data.nla_tracks.remove(track)
    obj.animation_data.action = act
    # keys only on bones the rig map does not drive (neck_02 is absorbed by the UE5 map)
    only = act.copy()
    cb = adapter.channelbag(only, obj)
    for fc in list(cb.fcurves):
        if 'pose.bones["neck_02"]' not in fc.data_path:
            cb.fcurves.remove(fc)
    obj.animation_data.action = only
    state = _bl_state(bpy)
    res["unmapped_keys"] = _bl_run(bpy, "fill")
    res["unmapped_keys_unchanged"] = _bl_state(bpy) == state
    obj.animation_data.action = act
    bpy.data.actions.remove(only)
    # a rig that does not map: a chain of four bones
    bpy.ops.object.armature_add(enter_editmode=True)
    chain = bpy.context.active_object
    eb = chain.data.edit_bones
    prev = eb[0]
    for i in range(3):
        b = eb.new(f"link{i}")
        b.head, b.tail, b.parent = prev.tail, (0, 0, prev.tail[2] + 1), prev
        prev = b
    bpy.ops.object.mode_set(mode="OBJECT")
    for f, ang in ((0, 0.0), (10, 0.5)):
        for pb in chain.pose.bones:
            pb.rotation_quaternion = (1, ang, 0, 0)
            pb.keyframe_insert("rotation_quaternion", frame=f)
    state = _bl_state(bpy)
    res["bad_rig"] = _bl_run(bpy, "fill")
    res["bad_rig_unchanged"] = _bl_state(bpy) == state
    bpy.data.objects.remove(chain)
    bpy.context.view_layer.objects.active = obj
    # fewer than two keys: keep frame 0 only
    for fc in adapter._fcurves(act, obj):
        for kp in reversed(list(fc.keyframe_points)[1:]):
            fc.keyframe_points.remove(kp)
    state = _bl_state(bpy)
    res["one_key"] = _bl_run(bpy, "fill")
    res["one_key_unchanged"] = _bl_state(bpy) == state
    out.update(res)


def _bl_import_thinned_bvh(bpy, bvh, keys, **import_options):
    """A BVH imported with Blender's own importer (metres), its action thinned to ``keys``
    (Blender frames from 1): (armature object, action)."""
    from bl_ext.user_default.usdinbetween_blender import adapter
    bpy.ops.import_anim.bvh(filepath=str(bvh), global_scale=0.01, update_scene_fps=True, update_scene_duration=True,
                            **import_options)
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bpy.context.view_layer.objects.active = obj
    act = obj.animation_data.action
    keep = {k + 1 for k in keys}
    for fc in adapter._fcurves(act, obj):
        for kp in [kp for kp in fc.keyframe_points if int(round(kp.co[0])) not in keep][::-1]:
            fc.keyframe_points.remove(kp, fast=True)
        fc.update()
    return obj, act


def scenario_lafan1_bvh(out, bvh, keys, model=""):
    """The LaFAN1 sample walk imported with Blender's own BVH importer (every bone gets a rest
    orientation of its own, the armature object is a joint above the hips), its action
    thinned to ``keys`` (Blender frames from 1), then filled."""
    bpy = _bl_setup(30)
    obj, _ = _bl_import_thinned_bvh(bpy, bvh, keys)
    bpy.context.scene.usdinbetween.model = model
    out["fill"] = _bl_run(bpy, "fill", replace=False)
    out["bones"] = [pb.name for pb in obj.pose.bones]
    out["world"] = _bl_world(bpy, obj, range(1, 222))


def scenario_quat_modifiers(out, bvh, keys, model=""):
    """The LaFAN1 walk imported with quaternion rotation modes (keys in either hemisphere),
    thinned to ``keys``, a Noise modifier on the hips' height; filled. Reports world joint
    positions on whole frames (keys) and the largest world rotation step of any bone over
    half frames."""
    import numpy as np
    bpy = _bl_setup(30)
    from bl_ext.user_default.usdinbetween_blender import adapter
    obj, act = _bl_import_thinned_bvh(bpy, bvh, keys, rotate_mode="QUATERNION")
    for fc in adapter._fcurves(act, obj):
        if fc.data_path.endswith("location") and fc.array_index == 2 and '"Hips"' in fc.data_path:
            noise = fc.modifiers.new("NOISE")
            noise.strength = 0.2
    out["before"] = _bl_world(bpy, obj, [k + 1 for k in keys])
    bpy.context.scene.usdinbetween.model = model
    out["fill"] = _bl_run(bpy, "fill", replace=False)
    out["after"] = _bl_world(bpy, obj, [k + 1 for k in keys])
    worst = 0.0
    prev = None
    for f2 in range(2 * (keys[0] + 1), 2 * (keys[-1] + 1) + 1):
        bpy.context.scene.frame_set(f2 // 2, subframe=0.5 * (f2 % 2))
        cur = [np.array(pb.matrix.to_quaternion()) for pb in obj.pose.bones]
        if prev is not None:
            worst = max(worst, max(float(np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(a, b))))))) for a, b in zip(prev, cur)))
        prev = cur
    out["worst_half_frame_step_deg"] = worst


def scenario_muted(out, bvh, keys, model=""):
    """The LaFAN1 walk with the left arm's rotation F-curves muted (Blender plays the arm at
    its pose value) and its key at frame 71 turned 90 degrees: what the adapter reads of the
    arm and of a leg, then the fill; the muted curves' keys before and after."""
    import numpy as np
    bpy = _bl_setup(30)
    from bl_ext.user_default.usdinbetween_blender import adapter
    obj, act = _bl_import_thinned_bvh(bpy, bvh, keys)
    muted = [fc for fc in adapter._fcurves(act, obj) if '"LeftArm"' in fc.data_path and "rotation" in fc.data_path]
    for fc in muted:
        for kp in fc.keyframe_points:
            if int(round(kp.co[0])) == 71:
                kp.co[1] += np.radians(90.0)
                kp.handle_left[1] += np.radians(90.0)
                kp.handle_right[1] += np.radians(90.0)
        fc.mute = True
        fc.update()
    # one component only of the right arm's rotation: the whole rotation is left as it was
    part = [fc for fc in adapter._fcurves(act, obj) if '"RightArm"' in fc.data_path and "rotation" in fc.data_path]
    part[0].mute = True
    names = [pb.name for pb in obj.pose.bones]
    out["bones"] = names
    out["muted_before"] = [[list(k.co) for k in fc.keyframe_points] for fc in muted + part]
    rig = adapter.rig_of(obj)
    data = adapter.read_action(rig, act)
    b = rig.bones.index("LeftArm")
    out["read_arm_spread"] = float(np.ptp(data.rot[:, b], axis=0).max())
    out["read_arm_keyed"] = "LeftArm" in data.keyed
    out["read_leg_spread"] = float(np.ptp(data.rot[:, rig.bones.index("LeftUpLeg")], axis=0).max())
    bpy.context.scene.usdinbetween.model = model
    out["fill"] = _bl_run(bpy, "fill", replace=False)
    cb = adapter.channelbag(obj.animation_data.action, obj)
    out["muted_after"] = [[list(k.co) for k in cb.fcurves.find(fc.data_path, index=fc.array_index).keyframe_points]
                          for fc in muted + part]


def scenario_all(out, zip_path, runs):
    """Install the extension, then every scenario in ``runs`` ([name, key, args]) in this one
    Blender process (each starts from factory settings); a failure is kept per scenario."""
    import traceback
    scenario_install(out.setdefault("install", {}), zip_path)
    for name, key, args in runs:
        res = out.setdefault(key, {})
        try:
            globals()["scenario_" + name](res, **args)
        except Exception:
            res["traceback"] = traceback.format_exc()


if __name__ == "__main__":
    name, out_path, args = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
    result: dict = {}
    try:
        globals()["scenario_" + name](result, **args)
    except Exception:
        import traceback
        result["traceback"] = traceback.format_exc()
    Path(out_path).write_text(json.dumps(result))
    sys.exit(0)

# ====================================================================== pytest side

import numpy as np   # noqa: E402
import pytest        # noqa: E402

_VENV_PY = REPO / ".blender-venv" / "bin" / "python"      # made by the README's test command
BLENDER_PY = str(Path(os.environ.get("USDINBETWEEN_BLENDER_PYTHON")
                      or (_VENV_PY if _VENV_PY.exists() else sys.executable)).absolute())


def _has_bpy() -> str | None:
    code = "import numpy, bpy; print(numpy.__version__)"
    try:
        r = subprocess.run([BLENDER_PY, "-c", code], capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"cannot run {BLENDER_PY}: {e}"
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["?"])[-1]
        return f"bpy is not importable by {BLENDER_PY} ({last}); make .blender-venv as the README's test command does"
    if int(r.stdout.strip().split(".")[0]) >= 2:
        return f"bpy 5.0 needs numpy < 2, {BLENDER_PY} has numpy {r.stdout.strip()}"
    return None


_WHY = _has_bpy()
pytestmark = [pytest.mark.slow, pytest.mark.skipif(_WHY is not None, reason=_WHY or "")]


MIXAMO_KEYS = list(range(0, 8)) + [32, 56, 80, 96]
LAFAN1_KEYS = list(range(0, 10)) + [40, 70, 100, 130, 160, 190, 220]
# The parity checks to 1e-3 of body height run the default model's float32 twin: the int8
# LSTM quantises its inputs dynamically (the scale of each step's int8 rounding follows the
# input), so the float32 rounding of Blender's F-curves against the glTF file changes its
# output by ~0.01 cm, and the foot lock can carry that to a few millimetres. The int8 model
# itself is compared too, to 1 % of body height.
PORTABLE = REPO / "runtime" / "models" / "default-portable.onnx"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The files the scenarios read: the sample, two clips to join (cut from the command line's
    fill of the sample), a corrupt model."""
    from usdinbetween.interchange import formats
    d = tmp_path_factory.mktemp("inputs")
    full = d / "full.glb"
    _cli(REPO / "samples" / "stage.glb", "-o", full)          # every frame
    clip = formats.read_clip(str(full))
    a, b = d / "a.glb", d / "b.glb"
    formats.write_clip(clip.slice(0, 40).copy(keys=np.ones(40, bool)), a)
    formats.write_clip(clip.slice(130, 170).copy(keys=np.ones(40, bool)), b)
    corrupt = d / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07 not an onnx model")
    return {"glb": REPO / "samples" / "stage.glb", "a": a, "b": b, "corrupt": corrupt, "mixamo": d / "mixamo24.glb"}


@pytest.fixture(scope="module")
def blender(tmp_path_factory, inputs):
    """What each scenario saw, from ONE headless Blender with the freshly built extension
    installed (into a temporary extensions folder)."""
    root = tmp_path_factory.mktemp("blender")
    env = dict(os.environ, BLENDER_USER_EXTENSIONS=str(root / "extensions"), BLENDER_USER_CONFIG=str(root / "config"),
               BLENDER_USER_SCRIPTS=str(root / "scripts"), PYTHONNOUSERSITE="1")
    r = subprocess.run([BLENDER_PY, str(REPO / "scripts" / "build_blender_extension.py"), "-o", str(root / "dist")],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    zips = list((root / "dist").glob("usdinbetween_blender-*.zip"))
    assert len(zips) == 1
    runs = [("sample", "sample", {"glb": str(inputs["glb"]), "model": str(PORTABLE)}),
            ("transition", "transition_noalign", {"a_glb": str(inputs["a"]), "b_glb": str(inputs["b"]), "frames": 20,
                                                  "align": False}),
            ("transition", "transition_align", {"a_glb": str(inputs["a"]), "b_glb": str(inputs["b"]), "frames": 20,
                                                "align": True}),
            ("mixamo", "mixamo", {"bvh_keys": MIXAMO_KEYS, "clip_out": str(inputs["mixamo"])}),
            ("lafan1_bvh", "lafan1_bvh", {"bvh": str(REPO / "samples" / "walk_lafan1.bvh"), "keys": LAFAN1_KEYS,
                                          "model": str(PORTABLE)}),
            ("quat_modifiers", "quat_modifiers", {"bvh": str(REPO / "samples" / "walk_lafan1.bvh"),
                                                  "keys": LAFAN1_KEYS, "model": str(PORTABLE)}),
            ("muted", "muted", {"bvh": str(REPO / "samples" / "walk_lafan1.bvh"), "keys": LAFAN1_KEYS,
                                "model": str(PORTABLE)}),
            ("bad", "bad", {"glb": str(inputs["glb"]), "corrupt": str(inputs["corrupt"])})]
    out = root / "all.json"
    p = subprocess.run([BLENDER_PY, __file__, "all", str(out), json.dumps({"zip_path": str(zips[0]), "runs": runs})],
                       capture_output=True, text=True, env=env, timeout=900, cwd=str(root))
    assert out.is_file(), p.stderr[-3000:]
    d = json.loads(out.read_text())
    inst = d["install"]
    assert "traceback" not in inst, inst["traceback"]
    assert inst["result"] == ["FINISHED"] and inst["has_fill"]
    assert str(root / "extensions") in inst["usdinbetween"]      # the wheel's copy, not this checkout

    def get(key):
        res = d[key]
        assert "traceback" not in res, res["traceback"]
        return res
    return get


def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "usdinbetween.runtime.cli", *map(str, args)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


def _world_of(path, names=None, animation=None):
    from usdinbetween.interchange import formats
    from usdinbetween.interchange.kinematics import clip_fk
    clip = formats.read_clip(str(path), **({"animation": animation} if animation else {}))
    _, gp = clip_fk(clip)
    if names is not None:
        gp = gp[:, [clip.skeleton.names.index(n) for n in names]]
    return gp, clip


def _height(gp):
    return float(gp[0, :, 1].max() - gp[0, :, 1].min())


def test_fill_matches_the_command_line_and_keeps_the_keys(blender, tmp_path):
    glb = REPO / "samples" / "stage.glb"
    d = blender("sample")
    assert d["fill_default"] == [["FINISHED"], []]
    # the animator's keyed action survives a save: it keeps a fake user once the fill replaces it
    # (with no user Blender dropped it on save, found by QA)
    assert d["src_users"][1] is True and d["src_users"][0] >= 1, d["src_users"]
    out = tmp_path / "cli_default.glb"
    _cli(glb, "-o", out)                                      # the shipped int8 default on both sides
    gp, clip = _world_of(out, d["bones"])
    h = _height(gp)
    err = np.linalg.norm(np.array(d["world_default"]) - gp, axis=-1)
    assert err.max() < 1e-2 * h and np.median(err) < 1e-3 * h, (err.max(), np.median(err))
    assert d["fill"] == [["FINISHED"], []]
    assert d["src_unchanged"] and d["new_action"].endswith(".inbetween")
    assert d["key_frames"] == list(range(10)) + [40, 70, 100, 130, 160, 190, 220]
    assert d["new_frames"] == list(range(221))              # every gap filled, every frame keyed
    assert d["key_value_max_diff"] < 1e-6                    # the keys untouched
    out = tmp_path / "cli.glb"
    _cli(glb, "-o", out, "--model", PORTABLE)
    gp, clip = _world_of(out, d["bones"])
    bl = np.array(d["world"])
    h = _height(gp)
    assert 150 < h < 200                                     # a person, in cm
    err = np.linalg.norm(bl - gp, axis=-1).max()
    assert err < 1e-3 * h, (err, h)
    # and the motion between keys is the model's, not the importer's slerp: the hips travel
    assert np.abs(gp[25, 1] - gp[10, 1]).max() > 5
    # replace mode: the same motion written into the action itself; undo restores it
    assert d["fill_replace"] == [["FINISHED"], []] and d["replace_same_action"] and d["replace_changed"]
    assert np.linalg.norm(np.array(d["replace_world"]) - gp[[25, 55]], axis=-1).max() < 1e-3 * h
    assert d["undo_restores"] and d["undo_frame"] == 5          # one undo step, the operator's
    # variations: two new actions, different from each other, matching the command line's seeds
    assert d["variations"] == [["FINISHED"], []] and d["n_new_actions"] == 2
    v = np.array(d["variation_world"])
    assert np.linalg.norm(v[0] - v[1], axis=-1).max() > 0.5   # cm: sigma 0.5 gives other motion
    out_v = tmp_path / "cli_var.glb"
    _cli(glb, "-o", out_v, "--sigma", "0.5", "--seed", "3", "--model", PORTABLE)
    gpv, _ = _world_of(out_v, d["bones"])
    assert np.linalg.norm(v[0] - gpv[[25, 55, 85]], axis=-1).max() < 1e-3 * h


def test_transition_matches_the_command_line(blender, inputs, tmp_path):
    from usdinbetween.interchange import formats
    a, b = inputs["a"], inputs["b"]
    for align in (False, True):
        d = blender("transition_align" if align else "transition_noalign")
        assert d["transition"] == [["FINISHED"], []], d["transition"]
        bl = np.array(d["world"])
        gb, _ = _world_of(b, d["bones"])
        hips = d["bones"].index("pelvis")
        assert bl.shape[0] == 100
        h = _height(gb)
        if not align:      # B stays where it is: the command line with --no-align, to 1e-3 of body height
            t = tmp_path / "t.glb"
            _cli("transition", a, b, "--frames", 20, "--no-align", "-o", t)
            gp, tc = _world_of(t, d["bones"], animation=formats.list_animations(t)[0][-1])   # the transition
            assert tc.num_frames == 100
            err = np.linalg.norm(bl - gp, axis=-1).max()
            assert err < 1e-3 * h, err
        else:              # B moved to continue A: its joints keep their motion relative to the hips
            body = [i for i, n in enumerate(d["bones"]) if n != "root"]      # the UE root stays at the origin
            rel_b = (gb - gb[:, hips:hips + 1])[:, body]
            rel = (bl[60:] - bl[60:, hips:hips + 1])[:, body]
            # a turn about the vertical moves the joints around the hips; their distances and heights
            # stay (up to the round trip of B through LaFAN1 and back, as on the command line)
            dd = np.abs(np.linalg.norm(rel, axis=-1) - np.linalg.norm(rel_b, axis=-1)).max()
            dy = np.abs(rel[..., 1] - rel_b[..., 1]).max()
            assert dd < 5e-3 * h and dy < 5e-3 * h, (dd, dy)
            gap = np.linalg.norm(bl[60, hips] - bl[39, hips])      # hips travel over the 20 generated frames
            assert 5 < gap < 200, gap


def test_mixamo_armature_at_24_fps(blender, inputs, tmp_path):
    keys = MIXAMO_KEYS
    src = inputs["mixamo"]
    d = blender("mixamo")
    assert d["fill"] == [["FINISHED"], []], d["fill"]
    assert d["fps"] == 24 and d["thinned_frames"] == keys
    w = np.array(d["world"])
    truth = np.array(d["truth"])
    assert np.abs(w[keys] - truth).max() < 1e-3             # keys kept (cm)
    hips = w[:, 0]
    # the character walks between the keys (the sample walk moves along +Z, about 1.3 m/s)
    speed = np.linalg.norm(np.diff(hips[:, [0, 2]], axis=0), axis=-1) * 24 / 100
    assert 0.5 < np.median(speed[8:32]) < 2.5
    # no frame jumps by more than twice the fastest key-to-key step
    step = np.linalg.norm(np.diff(w, axis=0), axis=-1).max(axis=-1)
    assert step[8:].max() < 30, step.max()                  # cm per 1/24 s
    # the command line on the same armature's clip at 24 fps gives the same joints
    out = tmp_path / "mixamo24.out.glb"
    _cli(src, "--keys", "0-7,32,56,80,96", "-o", out)
    gp, clip = _world_of(out, d["bones"])
    assert clip.fps == 24 and clip.num_frames == w.shape[0]
    h = _height(gp)
    err = np.linalg.norm(w - gp, axis=-1).max()
    assert err < 1e-3 * h, (err, h)
    assert d["bones"][0] == "mixamorig:Hips"


def test_a_lafan1_bvh_imported_by_blender_fills_as_the_command_line(blender, tmp_path):
    """Blender's BVH importer gives every bone its own rest orientation; the armature is
    LaFAN1's skeleton, carried exactly (it was calibrated through a T-pose: the fill 29-60 cm
    from the command line's on the same keys, found by QA)."""
    d = blender("lafan1_bvh")
    assert d["fill"] == [["FINISHED"], []], d["fill"]
    w = np.array(d["world"])
    out = tmp_path / "walk.out.bvh"
    _cli(REPO / "samples" / "walk_lafan1.bvh", "--keys", ",".join(map(str, LAFAN1_KEYS)), "--model", PORTABLE,
         "-o", out)
    gp, clip = _world_of(out, d["bones"])
    assert np.linalg.norm(w[LAFAN1_KEYS] - gp[LAFAN1_KEYS], axis=-1).max() < 0.05       # keys (cm)
    err = np.linalg.norm(w - gp, axis=-1)
    assert err.max() < 1e-2 * _height(gp), err.max()                                      # 1 % of body height
    assert err.mean() < 0.1, err.mean()


def test_quaternion_keys_in_either_hemisphere_and_a_noise_modifier(blender):
    """Keys stay where they were with a Noise modifier on the hips (it was read with the
    noise and written under it again: keys up to 6.7 cm off); no bone spins between frames
    where a key is stored in the other quaternion hemisphere than the fill reaching it
    (177-180 deg at half frames before keys), found by QA."""
    d = blender("quat_modifiers")
    assert d["fill"] == [["FINISHED"], []], d["fill"]
    before, after = np.array(d["before"]), np.array(d["after"])
    assert np.abs(before - after).max() < 1e-3, np.abs(before - after).max()     # cm, the noise once
    assert d["worst_half_frame_step_deg"] < 30.0, d["worst_half_frame_step_deg"]


def test_muted_f_curves_are_left_out_as_blender_plays_them(blender):
    """A muted F-curve does not play in Blender: the fill reads that channel at its pose value
    (it was read as if it played: the fill's arm went where the muted keys said) and leaves
    the muted keys as the user had them (they were overwritten with the fill)."""
    d = blender("muted")
    assert d["fill"] == [["FINISHED"], []], d["fill"]
    # read as Blender plays it: the muted arm holds its pose value, an unmuted leg moves
    assert d["read_arm_spread"] < 1e-9 and not d["read_arm_keyed"], d["read_arm_spread"]
    assert d["read_leg_spread"] > 0.05
    # the muted keys (one turned 90 degrees) are the user's, untouched in the filled action, and so
    # is every component of a rotation with one component muted (the others would play mixed with it)
    assert d["muted_after"] == d["muted_before"] and len(d["muted_before"]) >= 6


def test_bad_input_is_one_clear_report_and_changes_nothing(blender):
    d = blender("bad")

    def one(key, *words):
        res, msgs = d[key]
        assert res == ["CANCELLED"] and len(msgs) == 1, (key, d[key])
        text = msgs[0].lower()
        assert "traceback" not in text and all(w.lower() in text for w in words), (key, msgs[0])
    one("no_armature", "no armature")
    one("mesh_active", "no armature")
    one("missing_model", "/nonexistent/model.onnx", "no such model file")
    one("corrupt_model", "corrupt.onnx", "not a readable onnx model")
    one("constraint", "calf_l", "constraints", "not baked")
    assert d["eye_constraint"][0] == ["FINISHED"], d["eye_constraint"]
    one("bad_rig", "cannot map the rig")
    one("unmapped_keys", "keys only bones the rig map does not drive", "neck_02")
    one("one_key", "1 keyed frame", "at least two keys")
    one("tweak_fill", "tweak mode", "replace action")
    one("tweak_variations", "tweak mode")
    for k in ("missing_model", "corrupt_model", "constraint", "bad_rig", "unmapped_keys", "one_key", "tweak"):
        assert d[k + "_unchanged"], k
