"""Run with Blender's Python: export a glTF clip's action as FBX with several of Blender's FBX
export options (axes, bone axis, leaf bones, unit scaling), one file each, for the FBX reader's
tests (tests/test_fbx.py).

    python blender_fbx_export.py CLIP.glb ACTION OUT_DIR
"""
import sys
from pathlib import Path

import bpy

VARIANTS = {
    "zup": {"axis_forward": "Y", "axis_up": "Z"},
    "xfwd": {"axis_forward": "X", "axis_up": "Y"},
    "bone_x": {"primary_bone_axis": "X", "secondary_bone_axis": "Y"},
    "leaf": {"add_leaf_bones": True},
    "scale_all": {"apply_scale_options": "FBX_SCALE_ALL"},
}

src, action, out = sys.argv[-3], sys.argv[-2], Path(sys.argv[-1])
for tag, opts in VARIANTS.items():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    bpy.ops.import_scene.gltf(filepath=src)
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    arm.animation_data.action = bpy.data.actions[action]
    scene.frame_start, scene.frame_end = 0, 60
    bpy.ops.export_scene.fbx(filepath=str(out / f"{tag}.fbx"), bake_anim=True, bake_anim_use_all_actions=False,
                             bake_anim_use_nla_strips=False, **({"add_leaf_bones": False} | opts))
