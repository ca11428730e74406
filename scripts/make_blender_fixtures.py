"""Make ``tests/fixtures/blender/walk_ue5_blender.usda``: a walk on the UE5-style sample rig, as
Blender 5.0's USD exporter writes it (armature only, frames 0-60 at 30 fps, every frame sampled).

Blender writes the Skeleton's ``restTransforms`` as an animated pose, not the armature's rest
(that is in ``bindTransforms``), which is what the fixture is for. Run with Blender's Python
(``bpy`` 5.0.1, the ``.blender-venv`` the README's test command makes)::

    usdinbetween convert samples/walk_lafan1.bvh /tmp/walk_ue5.glb --template samples/stage.glb
    .blender-venv/bin/python scripts/make_blender_usd_fixture.py /tmp/walk_ue5.glb tests/fixtures/blender/walk_ue5_blender.usda
"""
import sys

import bpy

src, out = sys.argv[-2], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = 30, 1.0
bpy.ops.import_scene.gltf(filepath=src)
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
arm.animation_data.action = bpy.data.actions["walk_lafan1"]
for o in [o for o in bpy.data.objects if o.type == "MESH"]:
    bpy.data.objects.remove(o)
scene.frame_start, scene.frame_end = 0, 60
scene.frame_set(30)
bpy.ops.wm.usd_export(filepath=out, export_animation=True, export_materials=False)
