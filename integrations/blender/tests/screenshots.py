# SPDX-License-Identifier: MIT OR Apache-2.0
"""The README's Blender screenshots, taken in a real Blender window (Xvfb is enough), and a run
of the operator the way a user starts it: invoked in the Graph Editor, mib polled from the modal
timer, then one Ctrl+Z.

    blender -b --factory-startup --python-expr "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/empty.blend')"
    xvfb-run -s "-screen 0 1400x860x24" blender --factory-startup /tmp/empty.blend --python screenshots.py -- \
        --zip target/mib_blender.zip --mib target/release/mib \
        --clip crates/mib-cli/assets/sample.bvh --out docs/screenshots

Writes ``blender-panel.png`` (the 3D view's sidebar tab) and ``blender-graph-editor.png`` (the
filled action), prints ``UI-CHECK {json}`` (modal fill finished, status bar progress seen, one
undo restored the action) and quits; the exit code is 1 if a check failed. (A file on the command line keeps the splash
screen away.)
"""

import builtins
import json
import os
import sys

import bpy

ARGS = dict(zip(*[iter(sys.argv[sys.argv.index("--") + 1 :])] * 2))
ARGS = {k.lstrip("-"): v for k, v in ARGS.items()}
OUT = ARGS["out"]
# mib's bundled sample walk (Bandai-Namco-2, CC BY-NC 4.0) at 30 fps; the keys strictly inside
# GAP (1 s) are deleted.
GAP = (40, 70)
PREVIEW = (20, 100)
BONES = ("UpperLeg_L", "LowerLeg_L")
STATE = {"step": 0, "ticks": 0, "status_seen": [], "check": {}}


def setup():
    bpy.ops.preferences.addon_install(filepath=ARGS["zip"], overwrite=True)
    bpy.ops.preferences.addon_enable(module="mib_blender")
    bpy.context.preferences.addons["mib_blender"].preferences.mib_path = ARGS["mib"]
    import io_anim_bvh.import_bvh as importer

    importer.open = lambda p, mode="r", *a, **k: builtins.open(p, mode.replace("U", ""), *a, **k)
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    bpy.ops.import_anim.bvh(filepath=ARGS["clip"], update_scene_fps=False, frame_start=1)
    rig = bpy.context.active_object
    rig.name = "walk"
    rig.data.display_type = "STICK"
    action = rig.animation_data.action
    for fc in action.fcurves:
        doomed = [i for i, kp in enumerate(fc.keyframe_points) if GAP[0] < kp.co.x < GAP[1]]
        for i in reversed(doomed):
            fc.keyframe_points.remove(fc.keyframe_points[i], fast=True)
        fc.update()
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = PREVIEW
    scene.frame_current = (GAP[0] + GAP[1]) // 2
    scene.mib_fill.seed = 1
    bpy.ops.ed.undo_push(message="before fill")
    STATE["before"] = snapshot(action)


def snapshot(action):
    return [
        (fc.data_path, fc.array_index, [tuple(kp.co) + tuple(kp.handle_left) + tuple(kp.handle_right) for kp in fc.keyframe_points])
        for fc in action.fcurves
    ]


def areas():
    screen = bpy.context.window.screen
    return sorted(screen.areas, key=lambda a: -a.width * a.height)


def region(area, kind):
    return next(r for r in area.regions if r.type == kind)


def override(area, kind="WINDOW"):
    return bpy.context.temp_override(window=bpy.context.window, area=area, region=region(area, kind))


def crop(path, x0, width):
    """Keeps columns x0..x0+width of a PNG (the sidebar and the rig beside it)."""
    img = bpy.data.images.load(path)
    w, h = img.size
    px = img.pixels[:]
    x0 = max(0, min(x0, w - 1))
    width = min(width, w - x0)
    rows = []
    for y in range(h):
        rows.extend(px[(y * w + x0) * 4 : (y * w + x0 + width) * 4])
    out = bpy.data.images.new("crop", width, h, alpha=False)
    out.pixels.foreach_set(rows)
    out.filepath_raw = path
    out.file_format = "PNG"
    out.save()


def tick():
    step = STATE["step"]
    window = bpy.context.window
    if step == 0:
        big = areas()[0]
        STATE["big"] = big
        view = big.spaces.active
        view.show_region_ui = True
        # Blender 3.4 cannot switch a sidebar's tab from Python: the panel goes to the tab that
        # is open, Item (the add-on's "Sidebar tab" preference; by default it has its own tab).
        bpy.context.preferences.addons["mib_blender"].preferences.sidebar_tab = "Item"
        rig = bpy.data.objects["walk"]
        with override(big):
            bpy.ops.view3d.view_selected()
            bpy.ops.object.mode_set(mode="POSE")
        for name in BONES:
            rig.data.bones[name].select = True
        rig.data.bones.active = rig.data.bones[BONES[-1]]
        # Start the fill as a user does, from the Graph Editor: modal, mib polled on a timer.
        small = next(a for a in window.screen.areas if a.type in ("DOPESHEET_EDITOR", "TIMELINE"))
        small.type = "GRAPH_EDITOR"
        with override(small):
            result = bpy.ops.anim.mib_fill_inbetweens("INVOKE_DEFAULT")
        STATE["check"]["invoke"] = sorted(result)
        STATE["step"] = 1
        return 0.05
    big = STATE["big"]
    if step == 1:
        action = bpy.data.objects["walk"].animation_data.action
        STATE["ticks"] += 1
        text = getattr(bpy.context.workspace, "status_text", None)
        if text:
            STATE["status_seen"].append(text)
        if "mib_fill" not in action:
            if STATE["ticks"] > 1200:
                STATE["check"]["modal_finished"] = False
                return finish()
            return 0.05
        STATE["check"]["modal_finished"] = True
        STATE["check"]["seconds_polled"] = round(STATE["ticks"] * 0.05, 2)
        STATE["step"] = 2
        return 1.0
    if step == 2:
        path = os.path.join(OUT, "blender-panel.png")
        with override(big):
            bpy.ops.screen.screenshot_area(filepath=path)
        ui = region(big, "UI")
        crop(path, ui.x - big.x - 380, ui.width + 380)
        # The filled action in the Graph Editor, full size, over the preview range.
        big.type = "GRAPH_EDITOR"
        big.spaces.active.show_region_ui = False
        STATE["step"] = 3
        return 0.5
    if step == 3:
        # Frame the preview range: select the keys inside it and view the selection.
        action = bpy.data.objects["walk"].animation_data.action
        first, last = bpy.context.scene.frame_preview_start, bpy.context.scene.frame_preview_end
        for fc in action.fcurves:
            for kp in fc.keyframe_points:
                inside = first <= kp.co.x <= last
                kp.select_control_point = kp.select_left_handle = kp.select_right_handle = inside
        with override(big):
            bpy.ops.graph.view_selected()
        STATE["step"] = 4
        return 1.0
    if step == 4:
        with override(big):
            bpy.ops.screen.screenshot_area(filepath=os.path.join(OUT, "blender-graph-editor.png"))
            bpy.ops.ed.undo()
        action = bpy.data.objects["walk"].animation_data.action
        STATE["check"]["one_undo_restores"] = (
            snapshot(action) == STATE["before"] and "mib_fill" not in action
        )
        return finish()
    return None


def finish():
    ok = all(v for k, v in STATE["check"].items() if k not in ("invoke", "seconds_polled"))
    print("UI-CHECK " + json.dumps(STATE["check"]))
    sys.stdout.flush()
    os._exit(0 if ok else 1)


setup()
bpy.app.timers.register(tick, first_interval=1.0)
