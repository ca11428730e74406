"""usdinbetween for Blender: learned in-betweening on the active armature's action.

Three operators (Dope Sheet / Action editor sidebar, tab "In-Between"):

- Fill In-Betweens: every gap between the keyframes of the armature's action is filled by
  the model; the keys stay as they are; the result is a new action (or replaces the old
  one);
- Transition: action A, N generated frames, action B (moved to continue A), as a new action;
- Variations: K alternative fills (target noise sigma, seeds seed .. seed + K - 1), K actions.

Each is one undo step. Problems (no armature, fewer than two keys, a rig that does not map,
constraints, a missing model) are reported in one line and change nothing.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

_IMPORT_ERROR = None
try:
    from usdinbetween.interchange.errors import UsdInbetweenError
except Exception as e:     # a wheel missing or built for another Python
    _IMPORT_ERROR = f"{type(e).__name__}: {e}"

    class UsdInbetweenError(Exception):
        pass


class Settings(bpy.types.PropertyGroup):
    model: StringProperty(name="Model", subtype="FILE_PATH", default="",
                          description="ONNX model file (empty: the shipped default model)")
    rig_map: StringProperty(name="Rig Map", subtype="FILE_PATH", default="",
                            description="JSON rig map, or a preset name (empty: detect the rig from its bone names)")
    sigma: FloatProperty(name="Sigma", default=0.0, min=0.0, soft_max=2.0,
                         description="Target noise: 0 gives the model's most likely motion; variations use 0.5 when 0")
    seed: IntProperty(name="Seed", default=0, min=0, description="Seed of the target noise")
    blend: BoolProperty(name="Blend", default=True,
                        description="Blend into each key: spread the model's residual over the last frames, and match the key's velocity where the frame after it is a key")
    foot_lock: BoolProperty(name="Foot Lock", default=True, description="Lock the feet while they are in contact (IK)")
    replace: BoolProperty(name="Replace Action", default=False,
                          description="Write the filled motion into the action itself instead of a new one")
    align: BoolProperty(name="Align B", default=True,
                        description="Move and turn B so that it continues A's path (off: B stays where it is)")
    frames: IntProperty(name="Frames", default=30, min=1, soft_max=120, description="Length of the transition")
    count: IntProperty(name="Count", default=3, min=1, soft_max=16, description="Number of variations")
    action_a: PointerProperty(name="A", type=bpy.types.Action, description="The action the transition starts from")
    action_b: PointerProperty(name="B", type=bpy.types.Action, description="The action the transition leads to")


def _options(s):
    from . import ops
    return ops.Options(model=bpy.path.abspath(s.model) if s.model else "",
                       rig_map=(bpy.path.abspath(s.rig_map) if s.rig_map.lower().endswith(".json") else s.rig_map),
                       sigma=float(s.sigma), seed=int(s.seed), blend=bool(s.blend), foot_lock=bool(s.foot_lock))


class _Progress:
    """Blender's progress indicator and a status-bar line, advanced once per gap."""

    def __init__(self, context, total: int, what: str):
        self.wm, self.n, self.total, self.what = context.window_manager, 0, max(int(total), 1), what
        self.ws = getattr(context, "workspace", None)
        self.wm.progress_begin(0, self.total)
        self._status()

    def _status(self):
        if self.ws is not None:
            self.ws.status_text_set(f"usdinbetween: {self.what} {self.n}/{self.total}")

    def update(self, k: int = 1, postfix=None):
        self.n += k
        self.wm.progress_update(min(self.n, self.total))
        self._status()

    def end(self):
        self.wm.progress_end()
        if self.ws is not None:
            self.ws.status_text_set(None)


def _in_blender(msg: str) -> str:
    """The command line's advice in Blender's words: a map goes in the Rig Map field."""
    return (msg.replace("pass it with --rig-map map.json", "set it in the Rig Map field")
            .replace("pass a corrected one with --rig-map", "set a corrected one in the Rig Map field")
            .replace("--rig-map", "the Rig Map field"))


class _Base:
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        if _IMPORT_ERROR:
            self.report({"ERROR"}, f"usdinbetween could not be loaded ({_IMPORT_ERROR}); reinstall the extension "
                                   f"for this Blender version")
            return {"CANCELLED"}
        prog = None
        try:
            prog = _Progress(context, self.total(context), self.bl_label)
            msg = self.run(context, _options(context.scene.usdinbetween), prog)
        except UsdInbetweenError as e:
            self.report({"ERROR"}, _in_blender(str(e)))
            return {"CANCELLED"}
        except Exception as e:       # never a traceback in the user's face; nothing was written
            self.report({"ERROR"}, f"{self.bl_label} failed: {type(e).__name__}: {e}")
            return {"CANCELLED"}
        finally:
            if prog is not None:
                prog.end()
        self.report({"INFO"}, msg)
        return {"FINISHED"}

    def total(self, context) -> int:
        return 1


class USDINBETWEEN_OT_fill(_Base, bpy.types.Operator):
    """Fill every gap between the keys of the active armature's action with learned motion"""
    bl_idname = "usdinbetween.fill"
    bl_label = "Fill In-Betweens"

    def total(self, context):
        from . import ops
        return ops.n_gaps(context.active_object, context.scene) if context.active_object else 1

    def run(self, context, opts, prog):
        from . import ops
        act, rep = ops.fill(context.active_object, context.scene, opts, replace=context.scene.usdinbetween.replace,
                            progress=prog)
        return f"filled {len(rep.gaps)} gaps into action {act.name!r}"


class USDINBETWEEN_OT_variations(_Base, bpy.types.Operator):
    """Fill the gaps K times with different target noise: K new actions"""
    bl_idname = "usdinbetween.variations"
    bl_label = "Variations"

    def total(self, context):
        from . import ops
        n = ops.n_gaps(context.active_object, context.scene) if context.active_object else 1
        return n * context.scene.usdinbetween.count

    def run(self, context, opts, prog):
        from . import ops
        made = ops.variations(context.active_object, context.scene, opts, context.scene.usdinbetween.count,
                              progress=prog)
        return f"{len(made)} variations: {', '.join(a.name for a in made)}"


class USDINBETWEEN_OT_transition(_Base, bpy.types.Operator):
    """A new action: action A, a generated transition of N frames, then action B"""
    bl_idname = "usdinbetween.transition"
    bl_label = "Transition"

    def run(self, context, opts, prog):
        from . import ops
        s = context.scene.usdinbetween
        act = ops.transition(context.active_object, context.scene, opts, s.action_a, s.action_b, s.frames,
                             align=s.align, progress=prog)
        return f"transition written to action {act.name!r}"


class USDINBETWEEN_PT_panel(bpy.types.Panel):
    bl_label = "In-Between"
    bl_idname = "USDINBETWEEN_PT_panel"
    bl_space_type = "DOPESHEET_EDITOR"
    bl_region_type = "UI"
    bl_category = "In-Between"

    def draw(self, context):
        s = context.scene.usdinbetween
        col = self.layout.column()
        col.prop(s, "model")
        col.prop(s, "rig_map")
        row = col.row(align=True)
        row.prop(s, "sigma")
        row.prop(s, "seed")
        row = col.row(align=True)
        row.prop(s, "blend")
        row.prop(s, "foot_lock")
        col.separator()
        col.prop(s, "replace")
        col.operator(USDINBETWEEN_OT_fill.bl_idname, icon="IPO_EASE_IN_OUT")
        col.separator()
        row = col.row(align=True)
        row.prop(s, "count")
        row.operator(USDINBETWEEN_OT_variations.bl_idname)
        col.separator()
        col.prop(s, "action_a")
        col.prop(s, "action_b")
        col.prop(s, "align")
        row = col.row(align=True)
        row.prop(s, "frames")
        row.operator(USDINBETWEEN_OT_transition.bl_idname)


CLASSES = (Settings, USDINBETWEEN_OT_fill, USDINBETWEEN_OT_variations, USDINBETWEEN_OT_transition,
           USDINBETWEEN_PT_panel)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Scene.usdinbetween = PointerProperty(type=Settings)


def unregister():
    del bpy.types.Scene.usdinbetween
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
