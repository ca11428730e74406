"""Run with Blender's Python: import each FBX given with Blender's own FBX importer and write
the armature's bone heads (world space, Blender's Z-up metres) on every frame of its action to
a JSON file: the reference the FBX reader is checked against (tests/test_fbx.py).

    python blender_fbx_import.py OUT.json A.fbx [B.fbx ...]
"""
import json
import sys

import bpy

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
out, files = args[0], args[1:]
res = {}
for f in files:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=f)
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    act = arm.animation_data.action
    f0, f1 = (int(round(x)) for x in act.frame_range)
    frames = []
    for k in range(f0, f1 + 1):
        bpy.context.scene.frame_set(k)
        mw = arm.matrix_world
        frames.append([list(mw @ pb.head) for pb in arm.pose.bones])
    res[f] = {"names": [pb.name for pb in arm.pose.bones], "first_frame": f0, "frames": frames}
with open(out, "w") as fh:
    json.dump(res, fh)
