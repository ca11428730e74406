"""Make the Blender-written fixtures in ``tests/fixtures/blender/``: a walk on the UE5-style
sample rig as Blender 5.0 exports it (frames 0-60 at 30 fps):

- ``walk_ue5_blender.usda`` by its USD exporter (armature only), which samples every frame and writes the
  Skeleton's ``restTransforms`` as an animated pose, not the armature's rest (that is in
  ``bindTransforms``);
- ``walk_ue5_blender.fbx`` by its FBX exporter, with the sample's two skinned meshes (binary
  FBX 7.4, baked on every frame, curves simplified where they are linear; a bind pose and
  skin clusters).

Run with Blender's Python (``bpy`` 5.0.1, the ``.blender-venv`` the README's test command
makes)::

    usdinbetween convert samples/walk_lafan1.bvh /tmp/walk_ue5.glb --template samples/stage.glb
    .blender-venv/bin/python scripts/make_blender_fixtures.py /tmp/walk_ue5.glb tests/fixtures/blender
"""
import sys
from pathlib import Path

import bpy

src, out = sys.argv[-2], Path(sys.argv[-1])
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = 30, 1.0
bpy.ops.import_scene.gltf(filepath=src)
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
arm.animation_data.action = bpy.data.actions["walk_lafan1"]
scene.frame_start, scene.frame_end = 0, 60
scene.frame_set(30)
bpy.ops.export_scene.fbx(filepath=str(out / "walk_ue5_blender.fbx"), bake_anim=True, bake_anim_use_all_actions=False,
                         bake_anim_use_nla_strips=False, add_leaf_bones=False)
for o in [o for o in bpy.data.objects if o.type == "MESH"]:
    bpy.data.objects.remove(o)
bpy.ops.wm.usd_export(filepath=str(out / "walk_ue5_blender.usda"), export_animation=True, export_materials=False)
