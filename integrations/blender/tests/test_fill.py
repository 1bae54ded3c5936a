# SPDX-License-Identifier: MIT OR Apache-2.0
"""The add-on's test, run inside Blender (``crates/mib-cli/tests/blender_addon.rs`` starts it).

    blender -b --factory-startup --python-exit-code 1 --python test_fill.py -- \
        --zip target/mib_blender.zip --mib target/release/mib \
        --fixture crates/mib-core/tests/data/test_mocapbank.bvh \
        --sample crates/mib-cli/assets/sample.bvh \
        --foreign ../shared/data/foreign --work /tmp/mib-blender-test

It installs and enables the zip, imports real clips with Blender's own BVH importer, makes the
rigs an animator has (the BVH import itself, of the MocapBank fixture and of mib's sample walk,
whose trajectory is on the hips below a bookkeeping root; a Mixamo-named FBX-like rig with bones along their
children, random rolls, a 90° X rotation and 0.01 scale on the object, quaternions; a Rigify
`DEF-` rig in Euler ZXY on a moved, turned object), deletes the keys of a 1 s range, runs the
operator and checks:

* every key that was there is still there with the same frame, value, interpolation, handle
  types, easing and type, bit for bit, and so are its handles unless they are automatic (Blender
  recomputes those from the keys around them, with its default 'CONT_ACCEL' smoothing from the
  whole curve);
  every curve evaluates bit-identically on every keyed frame, and the bones' pose matrices on
  the frames around the gap are bit-identical;
* on every generated frame every bone's world head equals that of the same frame of what
  ``mib fill`` writes when this script runs it itself on the BVH the add-on exported, imported
  with Blender's BVH importer (tolerance 1e-3 of the body height), and the exported BVH
  reproduces the rig's world joint positions on its keyed frames;
* one undo restores the action exactly (and redo brings the fill back);
* a second fill with another seed changes the generated keys and only them;
* the errors (no armature, no keys on both sides, mib not found, a rig mib cannot map) are
  reported with mib's message.

Prints ``RESULT {json}`` with the measured worst differences; exits non-zero on any failure.
"""

import builtins
import json
import math
import os
import random
import subprocess
import sys
import time

import bpy
from mathutils import Matrix, Vector

TOLERANCE = 1e-3  # of body height
RESULTS = {"blender": bpy.app.version_string, "cases": {}}
FAILURES = []


def args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    out = {}
    for i in range(0, len(argv), 2):
        out[argv[i].lstrip("-")] = argv[i + 1]
    return out


ARGS = args()
WORK = ARGS["work"]
os.makedirs(WORK, exist_ok=True)


def check(cond, message):
    if not cond:
        FAILURES.append(message)
        print("FAIL:", message)
    return cond


# --- set-up ---------------------------------------------------------------------------------


def install():
    bpy.ops.preferences.addon_install(filepath=ARGS["zip"], overwrite=True)
    bpy.ops.preferences.addon_enable(module="mib_blender")
    bpy.context.preferences.addons["mib_blender"].preferences.mib_path = ARGS["mib"]


def patch_bvh_importer():
    """Blender 3.4's importer opens files with mode 'rU', which Python 3.11 refuses."""
    import io_anim_bvh.import_bvh as importer

    def open_without_u(path, mode="r", *a, **k):
        return builtins.open(path, mode.replace("U", ""), *a, **k)

    importer.open = open_without_u


def clear_scene():
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    for a in list(bpy.data.actions):
        bpy.data.actions.remove(a)
    for a in list(bpy.data.armatures):
        bpy.data.armatures.remove(a)


def set_fps(fps):
    bpy.context.scene.render.fps = fps
    bpy.context.scene.render.fps_base = 1.0


def import_bvh(path, name, frame_start=1):
    bpy.ops.object.select_all(action="DESELECT")
    bpy.ops.import_anim.bvh(
        filepath=path,
        frame_start=frame_start,
        use_fps_scale=False,
        update_scene_fps=False,
        update_scene_duration=False,
        rotate_mode="NATIVE",
    )
    obj = bpy.context.active_object
    obj.name = name
    return obj


def make_active(obj):
    for o in bpy.context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def rebuild(src, names, first, last, rotation_mode, matrix_world, seed):
    """A new rig following `src` in the world: its bones renamed, pointing at their first child,
    with random rolls, on an object with `matrix_world`, keyed on every frame (Bezier keys) from
    Blender's own pose-to-basis conversion (``Bone.convert_local_to_pose``)."""
    rng = random.Random(seed)
    data = bpy.data.armatures.new(names["__name__"])
    rig = bpy.data.objects.new(names["__name__"], data)
    bpy.context.scene.collection.objects.link(rig)
    rig.matrix_world = matrix_world
    make_active(rig)
    bpy.context.view_layer.update()
    inv = rig.matrix_world.inverted()
    sw = src.matrix_world
    bpy.ops.object.mode_set(mode="EDIT")
    edit = data.edit_bones
    for b in src.data.bones:
        e = edit.new(names.get(b.name, b.name))
        e.head = inv @ (sw @ b.head_local)
        if b.children:
            tail = inv @ (sw @ b.children[0].head_local)
        else:
            tail = inv @ (sw @ b.tail_local)
        if (tail - e.head).length < 1e-6:
            tail = e.head + Vector((0.0, 0.0, 0.05 / matrix_world.to_scale()[0]))
        e.tail = tail
        e.roll = rng.uniform(-math.pi, math.pi)
    for b in src.data.bones:
        if b.parent is not None:
            edit[names.get(b.name, b.name)].parent = edit[names.get(b.parent.name, b.parent.name)]
    bpy.ops.object.mode_set(mode="OBJECT")
    order = []
    stack = [b for b in src.data.bones if b.parent is None]
    while stack:
        b = stack.pop()
        order.append(b)
        stack.extend(b.children)
    for pb in rig.pose.bones:
        pb.rotation_mode = rotation_mode
    rig.animation_data_create()
    rig.animation_data.action = bpy.data.actions.new(names["__name__"] + "Action")
    scene = bpy.context.scene
    previous = {}
    rw = rig.matrix_world
    for f in range(first, last + 1):
        scene.frame_set(f)
        posed = {}
        for b in order:
            name = names.get(b.name, b.name)
            nb = data.bones[name]
            delta = (sw @ src.pose.bones[b.name].matrix) @ (sw @ b.matrix_local).inverted()
            pose = rw.inverted() @ delta @ (rw @ nb.matrix_local)
            posed[name] = pose
            if nb.parent is None:
                basis = nb.convert_local_to_pose(pose, nb.matrix_local, invert=True)
            else:
                basis = nb.convert_local_to_pose(
                    pose,
                    nb.matrix_local,
                    parent_matrix=posed[nb.parent.name],
                    parent_matrix_local=nb.parent.matrix_local,
                    invert=True,
                )
            loc, rot, _ = basis.decompose()
            pb = rig.pose.bones[name]
            if rotation_mode == "QUATERNION":
                if name in previous:
                    rot.make_compatible(previous[name])
                previous[name] = rot.copy()
                pb.rotation_quaternion = rot
                pb.keyframe_insert("rotation_quaternion", frame=f, group=name)
            else:
                e = rot.to_euler(rotation_mode, previous[name]) if name in previous else rot.to_euler(rotation_mode)
                previous[name] = e.copy()
                pb.rotation_euler = e
                pb.keyframe_insert("rotation_euler", frame=f, group=name)
            if nb.parent is None:
                pb.location = loc
                pb.keyframe_insert("location", frame=f, group=name)
    return rig


def delete_keys(action, after, before):
    """Deletes every key strictly between frames `after` and `before`."""
    for fc in action.fcurves:
        doomed = [i for i, kp in enumerate(fc.keyframe_points) if after < kp.co.x < before]
        for i in reversed(doomed):
            fc.keyframe_points.remove(fc.keyframe_points[i], fast=True)
        fc.update()


# --- measurements ---------------------------------------------------------------------------


def snapshot(action):
    out = {}
    for fc in action.fcurves:
        out[(fc.data_path, fc.array_index)] = [
            (
                kp.co.x,
                kp.co.y,
                kp.interpolation,
                kp.handle_left_type,
                kp.handle_right_type,
                kp.easing,
                kp.type,
                tuple(kp.handle_left),
                tuple(kp.handle_right),
            )
            for kp in fc.keyframe_points
        ]
    return out


AUTO = {"AUTO", "AUTO_CLAMPED", "VECTOR"}


def compare_kept(before, after, label):
    """Every key of `before` in `after`, unchanged; returns (keys, recomputed auto handles)."""
    kept = 0
    auto = 0
    for curve, keys_before in before.items():
        now = after.get(curve)
        if not check(now is not None, f"{label}: curve {curve} disappeared"):
            continue
        by_frame = {k[0]: (i, k) for i, k in enumerate(now)}
        for k in keys_before:
            hit = by_frame.get(k[0])
            if not check(hit is not None, f"{label}: key {curve} @ {k[0]} disappeared"):
                continue
            i, n = hit
            check(n[:7] == k[:7], f"{label}: key {curve} @ {k[0]} changed: {k[:7]} -> {n[:7]}")
            if n[7:] != k[7:]:
                # Automatic handles are Blender's to recompute from the keys around them (with
                # 'CONT_ACCEL' smoothing, from the whole curve); free and aligned ones are data.
                ok = k[3] in AUTO and k[4] in AUTO
                check(ok, f"{label}: handles of {curve} @ {k[0]} changed ({k[3]}/{k[4]})")
                auto += 1
            kept += 1
    return kept, auto


def heads(obj):
    mw = obj.matrix_world
    return {pb.name: mw @ pb.head for pb in obj.pose.bones}


def body_height(obj, frame):
    bpy.context.scene.frame_set(frame)
    zs = [h.z for h in heads(obj).values()]
    return max(zs) - min(zs)


def world_diff(a, b, frames, names=None):
    """Worst distance between the world heads of the same-named bones of a and b."""
    worst = 0.0
    scene = bpy.context.scene
    for f in frames:
        scene.frame_set(f)
        ha, hb = heads(a), heads(b)
        for n in names or ha:
            worst = max(worst, (ha[n] - hb[n]).length)
    return worst


def evaluate_all(action, frames):
    return {
        (fc.data_path, fc.array_index, f): fc.evaluate(f)
        for fc in action.fcurves
        for f in frames
    }


def pose_matrices(obj, frames):
    out = {}
    for f in frames:
        bpy.context.scene.frame_set(f)
        for pb in obj.pose.bones:
            out[(pb.name, f)] = tuple(tuple(r) for r in pb.matrix)
    return out


def keyed_frames(action):
    return sorted({int(round(kp.co.x)) for fc in action.fcurves for kp in fc.keyframe_points})


def run_mib(source, output, known, seed, extra=()):
    cmd = [ARGS["mib"], "fill", source, "-o", output, "--keyframes", known, "--seed", str(seed)]
    cmd += ["--force", "--json", *extra]
    done = subprocess.run(cmd, capture_output=True, text=True)
    check(done.returncode == 0, f"mib fill failed: {done.stderr.strip()}")
    return done


def ranges(frames):
    frames = sorted(frames)
    out, start, prev = [], None, None
    for f in frames:
        if start is None:
            start = prev = f
        elif f == prev + 1:
            prev = f
        else:
            out.append(f"{start}..{prev}")
            start = prev = f
    out.append(f"{start}..{prev}")
    return ",".join(out)


# --- one case -------------------------------------------------------------------------------


def fill_case(label, rig, first, last, gap_after, gap_before, seed, refill_seed=None, undo=False, copy=False, original=None):
    """Deletes the keys strictly between gap_after and gap_before, fills, checks. `original`:
    (BVH path, first Blender frame of its frame 0) to compare with mib on the file itself."""
    scene = bpy.context.scene
    res = {"fps": scene.render.fps, "bones": len(rig.pose.bones)}
    action = rig.animation_data.action
    delete_keys(action, gap_after, gap_before)
    generated = list(range(gap_after + 1, gap_before))
    keyed = [f for f in keyed_frames(action) if first <= f <= last]
    before = snapshot(action)
    values_before = evaluate_all(action, keyed)
    around = [gap_after - 1, gap_after, gap_before, gap_before + 1]
    poses_before = pose_matrices(rig, around)
    height = body_height(rig, gap_after)
    res["body_height"] = height
    make_active(rig)
    keep = os.path.join(WORK, label)
    if undo:
        bpy.ops.ed.undo_push(message="before mib fill")
    t = time.monotonic()
    opts = dict(range="CUSTOM", first=first, last=last, seed=seed, keep_dir=keep)
    if copy:
        opts["target"] = "COPY"
    result = bpy.ops.anim.mib_fill_inbetweens(**opts)
    if undo:
        # In the UI Blender pushes the operator's undo step when it finishes (UNDO flag); an
        # operator called from a script in background mode does not, so push it as the UI does.
        bpy.ops.ed.undo_push(message="Fill In-betweens")
    res["fill_seconds"] = round(time.monotonic() - t, 2)
    check(result == {"FINISHED"}, f"{label}: operator returned {result}")
    rig = bpy.data.objects[rig.name]
    filled = rig.animation_data.action
    if copy:
        check(filled.name == action.name + ".mib", f"{label}: the copy is {filled.name}")
        check(snapshot(action) == before, f"{label}: the original action changed")
    after = snapshot(filled)
    kept, auto = compare_kept(before, after, label)
    res["kept_keys"] = kept
    res["auto_handles_recomputed"] = auto
    values_after = evaluate_all(filled, keyed)
    changed = [k for k, v in values_before.items() if values_after[k] != v]
    check(not changed, f"{label}: {len(changed)} curve values on keyed frames changed, e.g. {changed[:3]}")
    poses_after = pose_matrices(rig, around)
    check(poses_after == poses_before, f"{label}: pose matrices around the gap changed")
    res["keyed_pose_max_diff"] = max(
        max(abs(x - y) for ra, rb in zip(poses_before[k], poses_after[k]) for x, y in zip(ra, rb))
        for k in poses_before
    )
    # Every rotation curve has a key on every generated frame.
    missing = 0
    for pb in rig.pose.bones:
        attr = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
            pb.rotation_mode, "rotation_euler"
        )
        for i in range(4 if attr != "rotation_euler" else 3):
            fc = filled.fcurves.find(f'pose.bones["{pb.name}"].{attr}', index=i)
            frames = {kp.co.x for kp in fc.keyframe_points} if fc else set()
            missing += sum(1 for f in generated if float(f) not in frames)
    check(missing == 0, f"{label}: {missing} rotation keys missing on generated frames")

    # mib fill, run here on the BVH the add-on exported, with the known frames this test deleted.
    source = os.path.join(keep, "in.bvh")
    span0 = keyed[0]
    known = ranges([f - span0 for f in keyed])
    ref_path = os.path.join(keep, "reference.bvh")
    run_mib(source, ref_path, known, seed)
    with open(ref_path, "rb") as a, open(os.path.join(keep, "out.bvh"), "rb") as b:
        res["addon_output_equals_rerun"] = a.read() == b.read()
    ref = import_bvh(ref_path, label + "-reference", frame_start=span0)
    exported = import_bvh(source, label + "-exported", frame_start=span0)
    names = [pb.name for pb in rig.pose.bones]
    d = world_diff(rig, ref, generated, names)
    res["generated_world_max_diff"] = d / height
    check(d / height <= TOLERANCE, f"{label}: generated frames off mib's by {d / height:.2e} of body height")
    sample = sorted(set(keyed[::10]) | {gap_after, gap_before})
    e = world_diff(rig, exported, sample, names)
    res["export_world_max_diff"] = e / height
    check(e / height <= 1e-5, f"{label}: the exported BVH is off the rig by {e / height:.2e}")
    if original is not None:
        path, start = original
        orig_out = os.path.join(keep, "original.filled.bvh")
        run_mib(path, orig_out, ranges([f - start for f in keyed]), seed)
        o = import_bvh(orig_out, label + "-original", frame_start=start)
        od = world_diff(rig, o, generated, names)
        res["vs_mib_on_original_file"] = od / height
        check(od / height <= TOLERANCE, f"{label}: off mib on the original file by {od / height:.2e}")
        bpy.data.objects.remove(o)
    for obj in (ref, exported):
        bpy.data.objects.remove(obj)
    make_active(rig)

    if refill_seed is not None:
        record1 = json.loads(filled["mib_fill"])
        first_fill = snapshot(filled)
        result = bpy.ops.anim.mib_fill_inbetweens(
            range="CUSTOM", first=first, last=last, seed=refill_seed, keep_dir=keep + "-refill"
        )
        check(result == {"FINISHED"}, f"{label}: refill returned {result}")
        second = snapshot(filled)
        check(
            {c: [k[0] for k in v] for c, v in second.items()}
            == {c: [k[0] for k in v] for c, v in first_fill.items()},
            f"{label}: the refill keyed other frames",
        )
        kept2, _ = compare_kept(before, second, label + " refill")
        gen_set = {float(f) for f in generated}
        changed = sum(
            1
            for c in second
            for k1, k2 in zip(first_fill[c], second[c])
            if k1[0] in gen_set and k1[1] != k2[1]
        )
        res["refill_changed_generated_keys"] = changed
        check(changed > 0, f"{label}: the refill changed no generated key")
        record2 = json.loads(filled["mib_fill"])
        check(len(record2["fills"]) == 1 and record2["fills"][0]["seed"] == refill_seed,
              f"{label}: fill record after refill: {record2['fills']}")
        check(record1["keys"] == record2["keys"], f"{label}: the refill recorded other keys")
        ref2 = os.path.join(keep, "reference-seed2.bvh")
        run_mib(os.path.join(keep + "-refill", "in.bvh"), ref2, known, refill_seed)
        r2 = import_bvh(ref2, label + "-reference2", frame_start=span0)
        d2 = world_diff(rig, r2, generated, names)
        res["refill_world_max_diff"] = d2 / height
        check(d2 / height <= TOLERANCE, f"{label}: refill off mib's by {d2 / height:.2e}")
        bpy.data.objects.remove(r2)
        make_active(rig)

    if undo:
        filled_state = snapshot(filled)
        action_name = action.name
        bpy.ops.ed.undo()
        act = bpy.data.actions[action_name]
        restored = snapshot(act)
        res["undo_restores_exactly"] = restored == before and "mib_fill" not in act
        check(res["undo_restores_exactly"], f"{label}: one undo did not restore the action")
        bpy.ops.ed.redo()
        act = bpy.data.actions[action_name]
        res["redo_restores_fill"] = snapshot(act) == filled_state
        check(res["redo_restores_fill"], f"{label}: redo did not bring the fill back")
    RESULTS["cases"][label] = res
    print(label, json.dumps(res))


# --- errors ---------------------------------------------------------------------------------


def expect_error(label, words, **opts):
    try:
        result = bpy.ops.anim.mib_fill_inbetweens(**opts)
    except RuntimeError as e:
        message = str(e)
        ok = all(w in message for w in words)
        check(ok, f"error {label}: message {message!r} lacks {words}")
        RESULTS.setdefault("errors", {})[label] = message.strip().splitlines()[-1]
        return
    check(False, f"error {label}: the operator returned {result} instead of an error")


def errors_case():
    clear_scene()
    set_fps(30)
    bpy.ops.mesh.primitive_cube_add()
    expect_error("no armature", ["no armature"])
    # A chain of bones: nothing humanoid about it.
    data = bpy.data.armatures.new("Chain")
    chain = bpy.data.objects.new("Chain", data)
    bpy.context.scene.collection.objects.link(chain)
    make_active(chain)
    bpy.ops.object.mode_set(mode="EDIT")
    parent = None
    for i in range(6):
        e = data.edit_bones.new(f"b{i}")
        e.head = (0, 0, i)
        e.tail = (0, 0, i + 1)
        e.parent = parent
        parent = e
    bpy.ops.object.mode_set(mode="OBJECT")
    for f, angle in ((1, 0.0), (30, 1.0)):
        for pb in chain.pose.bones:
            pb.rotation_quaternion = (math.cos(angle / 2), math.sin(angle / 2), 0, 0)
            pb.keyframe_insert("rotation_quaternion", frame=f)
        chain.pose.bones["b0"].location = (angle, 0, 0)
        chain.pose.bones["b0"].keyframe_insert("location", frame=f)
    expect_error("no keys on both sides", ["nothing to fill"], range="CUSTOM", first=1, last=20)
    expect_error("rig mib cannot map", ["joint map"], range="CUSTOM", first=1, last=30)
    prefs = bpy.context.preferences.addons["mib_blender"].preferences
    prefs.mib_path = os.path.join(WORK, "no-such-mib")
    expect_error("mib not found", ["mib not found"], range="CUSTOM", first=1, last=30)
    prefs.mib_path = ARGS["mib"]


# --- the cases ------------------------------------------------------------------------------

MIXAMO = lambda n: "mixamorig:" + n.split(":", 1)[-1]  # noqa: E731
RIGIFY = {
    "Hips": "DEF-spine", "Chest": "DEF-spine.001", "Chest2": "DEF-spine.003",
    "Neck": "DEF-spine.004", "Head": "DEF-spine.006",
    "LeftCollar": "DEF-shoulder.L", "LeftShoulder": "DEF-upper_arm.L",
    "LeftElbow": "DEF-forearm.L", "LeftWrist": "DEF-hand.L",
    "RightCollar": "DEF-shoulder.R", "RightShoulder": "DEF-upper_arm.R",
    "RightElbow": "DEF-forearm.R", "RightWrist": "DEF-hand.R",
    "LeftHip": "DEF-thigh.L", "LeftKnee": "DEF-shin.L", "LeftAnkle": "DEF-foot.L",
    "RightHip": "DEF-thigh.R", "RightKnee": "DEF-shin.R", "RightAnkle": "DEF-foot.R",
}  # fmt: skip


def main():
    install()
    patch_bvh_importer()
    fixture = ARGS["fixture"]
    only = ARGS.get("only", "")

    if not only or "bvh" in only:
        # The MocapBank fixture as Blender's BVH importer makes it (linear Euler keys), 30 fps.
        clear_scene()
        set_fps(30)
        rig = import_bvh(fixture, "mocapbank", frame_start=1)
        n = len(keyed_frames(rig.animation_data.action))
        fill_case("bvh-import-mocapbank-30fps", rig, 1, n, 200, 230, seed=1, undo=True,
                  original=(fixture, 1))

    if not only or "bvh" in only:
        # mib's sample walk: a bookkeeping root above the hips, which carry the trajectory.
        clear_scene()
        set_fps(30)
        rig = import_bvh(ARGS["sample"], "sample", frame_start=1)
        fill_case("bvh-import-bandai-sample-30fps", rig, 1, 115, 40, 70, seed=4,
                  original=(ARGS["sample"], 1))

    if not only or "selected" in only:
        # Only between selected key pairs: two gaps, the keys bounding the second selected.
        clear_scene()
        set_fps(30)
        rig = import_bvh(ARGS["sample"], "sample", frame_start=1)
        action = rig.animation_data.action
        delete_keys(action, 30, 45)
        delete_keys(action, 70, 90)
        for fc in action.fcurves:
            for kp in fc.keyframe_points:
                kp.select_control_point = kp.co.x in (70.0, 90.0)
        make_active(rig)
        result = bpy.ops.anim.mib_fill_inbetweens(range="CUSTOM", first=1, last=115, selected=True)
        check(result == {"FINISHED"}, f"selected: operator returned {result}")
        frames = keyed_frames(rig.animation_data.action)
        ok = all(f in frames for f in range(71, 90)) and not any(f in frames for f in range(31, 45))
        check(ok, "selected: filled other frames than 71..89")
        RESULTS["selected_pairs_only"] = ok

    if not only or "mixamo" in only:
        # A Mixamo clip on an FBX-like rig at 60 fps (quaternions, Bezier keys).
        clear_scene()
        set_fps(60)
        src = import_bvh(os.path.join(ARGS["foreign"], "joe_walk_in_circle.bvh"), "source")
        names = {b.name: MIXAMO(b.name) for b in src.data.bones}
        names["__name__"] = "Armature"
        world = Matrix.Rotation(math.radians(90), 4, "X") @ Matrix.Scale(0.01, 4)
        rig = rebuild(src, names, 100, 400, "QUATERNION", world, seed=7)
        bpy.data.objects.remove(src)
        fill_case("fbx-like-mixamo-60fps", rig, 100, 400, 250, 310, seed=1, refill_seed=2)

    if not only or "rigify" in only:
        # The MocapBank clip on a Rigify-named deform rig at 24 fps (Euler ZXY), into a copy.
        clear_scene()
        set_fps(24)
        src = import_bvh(fixture, "source")
        names = dict(RIGIFY)
        names["__name__"] = "rig"
        world = Matrix.Translation((3.0, -2.0, 0.5)) @ Matrix.Rotation(math.radians(30), 4, "Z")
        rig = rebuild(src, names, 100, 400, "ZXY", world, seed=11)
        bpy.data.objects.remove(src)
        fill_case("rigify-def-24fps", rig, 100, 400, 300, 324, seed=3, copy=True)

    if not only or "errors" in only:
        errors_case()

    RESULTS["failures"] = FAILURES
    print("RESULT " + json.dumps(RESULTS))
    if FAILURES:
        sys.exit(1)


main()
