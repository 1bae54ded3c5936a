# SPDX-License-Identifier: MIT OR Apache-2.0
"""mib for Blender: fill the frames between an armature's keys with mib's diffusion model.

The operator ``anim.mib_fill_inbetweens`` (Dope Sheet and Graph Editor: Key ▸ Fill In-betweens;
3D view, Graph Editor and Dope Sheet sidebars: the mib tab) exports the active armature's action
as a BVH file, runs ``mib fill`` on it as a child process polled from a modal timer, and writes
one key per generated frame back into the action (see ``fill.py`` and ``keys.py``).
"""

bl_info = {
    "name": "mib: fill in-betweens",
    "author": "mib contributors",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "Dope Sheet / Graph Editor ▸ Key ▸ Fill In-betweens; 3D View ▸ Sidebar ▸ mib",
    "description": "Fill the frames between an armature's keys with mib's diffusion model",
    "category": "Animation",
    "doc_url": "https://example.invalid/mib#in-blender",
}

import bpy  # noqa: E402
from bpy.props import (  # noqa: E402
    BoolProperty,
    EnumProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import fill, keys, runner  # noqa: E402

_RANGE_ITEMS = (
    ("PREVIEW", "Preview range", "The scene's preview range (or its frame range without one)"),
    ("CUSTOM", "Frames", "The frames typed below, both included"),
)
_TARGET_ITEMS = (
    ("ACTION", "Action", "Write the keys into the armature's action"),
    ("COPY", "Copy", "Write into a copy of the action (named ACTION.mib) and assign it"),
)
#: Options shared by the scene settings (what the panel shows) and the operator.
_OPTIONS = (
    "range",
    "first",
    "last",
    "selected",
    "model",
    "steps",
    "seed",
    "cleanup",
    "target",
    "joint_map",
    "any_gap",
)


def _option_props(cls):
    """Adds the fill options as annotations to a PropertyGroup or Operator class."""
    ann = cls.__dict__.get("__annotations__", {})
    ann.update(
        range=EnumProperty(name="Range", items=_RANGE_ITEMS, default="PREVIEW"),
        first=IntProperty(name="First", description="First frame of the range", default=1),
        last=IntProperty(name="Last", description="Last frame of the range", default=250),
        selected=BoolProperty(
            name="Selected key pairs only",
            description="Fill only between two keyed frames that both have a selected key",
            default=False,
        ),
        model=StringProperty(
            name="Model",
            description="Model bundle (.mib.safetensors); empty: mib's embedded default model",
            subtype="FILE_PATH",
        ),
        steps=IntProperty(
            name="DDIM steps",
            description="Network evaluations of the DDIM sampler; 0: mib's default",
            default=0,
            min=0,
            max=1000,
        ),
        seed=IntProperty(name="Seed", description="Seed of the sampler's noise", default=0, min=0),
        cleanup=BoolProperty(
            name="Clean-up",
            description="Pin feet in contact and keep them above the floor (mib --cleanup feet)",
            default=True,
        ),
        target=EnumProperty(name="Write into", items=_TARGET_ITEMS, default="ACTION"),
        joint_map=StringProperty(
            name="Joint map",
            description="JSON file of humanoid role → bone name for rigs mib cannot map itself "
            '(e.g. {"left_upper_leg": "thigh.L"}; `mib info --humanoid` lists the roles)',
            subtype="FILE_PATH",
        ),
        any_gap=BoolProperty(
            name="Any gap",
            description="Also accept gaps at the start or end of the range (extrapolated from one side; gaps longer than the model's are filled without it)",
            default=False,
        ),
    )
    cls.__annotations__ = ann
    return cls


@_option_props
class MibFillSettings(bpy.types.PropertyGroup):
    """The fill options the panel shows (per scene)."""


class MibPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    mib_path: StringProperty(
        name="mib binary",
        description="Path of the mib executable; empty: `mib` on PATH",
        subtype="FILE_PATH",
    )
    sidebar_tab: StringProperty(
        name="Sidebar tab",
        description="Tab of the 3D view and Graph Editor sidebars that shows the mib panel",
        default="mib",
        update=lambda self, context: _set_tab(self.sidebar_tab),
    )

    def draw(self, context):
        self.layout.prop(self, "mib_path")
        self.layout.prop(self, "sidebar_tab")
        try:
            self.layout.label(text="Using " + runner.find_mib(self.mib_path))
        except runner.MibNotFound as e:
            self.layout.label(text=str(e), icon="ERROR")


def _mib_path(context):
    addon = context.preferences.addons.get(__package__)
    return addon.preferences.mib_path if addon else ""


@_option_props
class MIB_OT_fill_inbetweens(bpy.types.Operator):
    """Fill every frame without a key between the active armature's keyed frames with mib"""

    bl_idname = "anim.mib_fill_inbetweens"
    bl_label = "Fill In-betweens"
    bl_options = {"REGISTER", "UNDO"}

    keep_dir: StringProperty(
        name="Keep files",
        description="Copy the exchanged BVH files here (for debugging and tests)",
        options={"HIDDEN", "SKIP_SAVE"},
    )

    _timer = None
    _job = None
    _run = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def _options(self, context):
        settings = context.scene.mib_fill
        out = {}
        for name in _OPTIONS:
            if self.properties.is_property_set(name):
                out[name] = getattr(self, name)
            else:
                out[name] = getattr(settings, name)
        out["model"] = bpy.path.abspath(out["model"]) if out["model"] else ""
        out["joint_map"] = bpy.path.abspath(out["joint_map"]) if out["joint_map"] else ""
        out["keep_dir"] = self.keep_dir
        return out

    def _start(self, context):
        try:
            mib = runner.find_mib(_mib_path(context))
            job = fill.prepare(context, self._options(context), mib)
        except (runner.MibNotFound, fill.FillError) as e:
            self.report({"ERROR"}, str(e))
            return None
        return job

    def _end(self, context, job, result):
        code, out, err = result
        try:
            summary = fill.finish(context, job, code, out, err)
        except fill.FillError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, summary)
        return {"FINISHED"}

    def execute(self, context):
        # Scripts and background mode: wait for mib.
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        try:
            run = runner.Run(job.cmd)
        except OSError as e:
            fill.cleanup(job)
            self.report({"ERROR"}, f"mib could not be started: {e}")
            return {"CANCELLED"}
        return self._end(context, job, run.wait())

    def invoke(self, context, event):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        try:
            self._run = runner.Run(job.cmd)
        except OSError as e:
            fill.cleanup(job)
            self.report({"ERROR"}, f"mib could not be started: {e}")
            return {"CANCELLED"}
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        context.workspace.status_text_set(self._run.status())
        return {"RUNNING_MODAL"}

    def _stop(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        if event.type == "ESC":
            self._run.cancel()
            fill.cleanup(self._job)
            self._stop(context)
            self.report({"WARNING"}, "mib: fill cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        result = self._run.poll()
        if result is None:
            context.workspace.status_text_set(self._run.status())
            if self._run.steps:
                context.window_manager.progress_update(100 * self._run.step // self._run.steps)
            return {"RUNNING_MODAL"}
        self._stop(context)
        return self._end(context, self._job, result)


def _draw_settings(layout, context):
    settings = context.scene.mib_fill
    obj = context.active_object
    col = layout.column()
    if obj is None or obj.type != "ARMATURE":
        col.label(text="Make an armature active", icon="INFO")
    else:
        action = obj.animation_data.action if obj.animation_data else None
        col.label(text=f"{obj.name}: {action.name if action else 'no action'}", icon="ARMATURE_DATA")
        if action is not None:
            rec = keys.load_record(action)
            for f in rec["fills"][-3:]:
                col.label(
                    text=f"Filled {f['first']}..{f['last']} · seed {f['seed']}", icon="KEYTYPE_BREAKDOWN_VEC"
                )
    col.prop(settings, "range")
    if settings.range == "CUSTOM":
        row = col.row(align=True)
        row.prop(settings, "first")
        row.prop(settings, "last")
    col.prop(settings, "selected")
    col.prop(settings, "seed")
    col.prop(settings, "steps")
    col.prop(settings, "cleanup")
    row = col.row(align=True)
    row.label(text="Write into")
    row.prop(settings, "target", expand=True)
    col.label(text="Model bundle (empty: mib's default)")
    col.prop(settings, "model", text="")
    col.label(text="Joint map (empty: mib's own)")
    col.prop(settings, "joint_map", text="")
    col.prop(settings, "any_gap")
    col.separator()
    col.operator(MIB_OT_fill_inbetweens.bl_idname, icon="IPO_BEZIER")


class _MibPanel:
    bl_label = "Fill In-betweens"
    bl_region_type = "UI"
    bl_category = "mib"

    def draw(self, context):
        _draw_settings(self.layout, context)


class MIB_PT_view3d(_MibPanel, bpy.types.Panel):
    bl_idname = "MIB_PT_view3d"
    bl_space_type = "VIEW_3D"


class MIB_PT_graph(_MibPanel, bpy.types.Panel):
    bl_idname = "MIB_PT_graph"
    bl_space_type = "GRAPH_EDITOR"


class MIB_PT_dopesheet(_MibPanel, bpy.types.Panel):
    bl_idname = "MIB_PT_dopesheet"
    bl_space_type = "DOPESHEET_EDITOR"


def _set_tab(tab):
    """Moves the sidebar panels to another tab (they are registered again)."""
    for cls in _PANELS:
        if getattr(cls, "is_registered", False):
            bpy.utils.unregister_class(cls)
        cls.bl_category = tab or "mib"
        bpy.utils.register_class(cls)


def _menu(self, context):
    self.layout.separator()
    self.layout.operator(MIB_OT_fill_inbetweens.bl_idname, icon="IPO_BEZIER")


_PANELS = (MIB_PT_view3d, MIB_PT_graph, MIB_PT_dopesheet)
_CLASSES = (MibFillSettings, MibPreferences, MIB_OT_fill_inbetweens) + _PANELS


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.mib_fill = PointerProperty(type=MibFillSettings)
    addon = bpy.context.preferences.addons.get(__package__)
    if addon is not None and addon.preferences.sidebar_tab not in ("", "mib"):
        _set_tab(addon.preferences.sidebar_tab)
    bpy.types.DOPESHEET_MT_key.append(_menu)
    bpy.types.GRAPH_MT_key.append(_menu)


def unregister():
    bpy.types.GRAPH_MT_key.remove(_menu)
    bpy.types.DOPESHEET_MT_key.remove(_menu)
    del bpy.types.Scene.mib_fill
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
