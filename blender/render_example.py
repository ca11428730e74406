"""Render the README's Blender picture: the sample character filled by the extension.

    BLENDER_USER_EXTENSIONS=/tmp/ext python blender/render_example.py ZIP -o docs/blender-fill.png

(with a Python that has ``bpy``; ZIP from ``scripts/build_blender_extension.py``). Installs the
extension into the given extensions folder, imports ``samples/stage.glb`` at 30 fps, runs
Fill In-Betweens, and renders with the Workbench engine: the generated frame 25 (of the
gap 10-39) solid, with the keys around it (frames 9 and 40) as faint ghosts.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy
from mathutils import Vector

REPO = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("zip")
    ap.add_argument("-o", "--output", default=str(REPO / "docs" / "blender-fill.png"))
    ap.add_argument("--frame", type=int, default=25)
    a = ap.parse_args(argv)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.extensions.package_install_files(filepath=a.zip, repo="user_default", enable_on_install=True)
    sc = bpy.context.scene
    sc.render.fps, sc.render.fps_base = 30, 1.0
    bpy.ops.import_scene.gltf(filepath=str(REPO / "samples" / "stage.glb"))
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    body = next(o for o in bpy.data.objects if o.type == "MESH" and o.parent == arm)
    for o in list(bpy.data.objects):
        if o not in (arm, body):
            bpy.data.objects.remove(o)
    bpy.context.view_layer.objects.active = arm
    r = bpy.ops.usdinbetween.fill()
    assert r == {"FINISHED"}, r
    # ghosts of the keys around the frame: baked copies of the body at frames 9 and 40
    dg = bpy.context.evaluated_depsgraph_get()
    ghost = bpy.data.materials.new("ghost")
    ghost.diffuse_color = (0.55, 0.65, 0.85, 0.25)
    solid = bpy.data.materials.new("solid")
    solid.diffuse_color = (0.9, 0.55, 0.25, 1.0)
    heads = []
    for f in (9, 40):
        sc.frame_set(f)
        dg = bpy.context.evaluated_depsgraph_get()
        ev = body.evaluated_get(dg)
        me = bpy.data.meshes.new_from_object(ev)
        me.transform(body.matrix_world)
        o = bpy.data.objects.new(f"key{f}", me)
        o.data.materials.clear()
        o.data.materials.append(ghost)
        sc.collection.objects.link(o)
        heads += [arm.matrix_world @ pb.head for pb in arm.pose.bones]
    sc.frame_set(a.frame)
    body.data.materials.clear()
    body.data.materials.append(solid)
    heads += [arm.matrix_world @ pb.head for pb in arm.pose.bones]
    lo = Vector((min(p.x for p in heads), min(p.y for p in heads), min(p.z for p in heads)))
    hi = Vector((max(p.x for p in heads), max(p.y for p in heads), max(p.z for p in heads)))
    mid = (lo + hi) / 2
    bpy.ops.mesh.primitive_plane_add(size=20, location=(mid.x, mid.y, 0))
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    sc.collection.objects.link(cam)
    span = max((hi - lo).length, 1.0)
    aim = mid + Vector((0, 0, -0.05 * span))
    cam.location = aim + Vector((span * 2.3, -span * 0.9, span * 0.45))
    cam.rotation_euler = (aim - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = 50
    sc.camera = cam
    sc.render.engine = "BLENDER_WORKBENCH"
    sc.display.shading.light = "STUDIO"
    sc.display.shading.color_type = "MATERIAL"
    sc.display.shading.show_shadows = True
    sc.display.shading.show_xray = False
    sc.render.film_transparent = False
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 960, 540, 100
    sc.render.image_settings.file_format = "PNG"
    sc.render.filepath = str(Path(a.output).resolve())
    bpy.ops.render.render(write_still=True)
    print(f"wrote {a.output} (frame {a.frame} of action {arm.animation_data.action.name!r})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
