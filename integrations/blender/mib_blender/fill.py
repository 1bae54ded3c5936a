# SPDX-License-Identifier: MIT OR Apache-2.0
"""One fill, from the armature's action to keys: plan, export, run mib, read back, write keys.

:func:`prepare` reads the action (nothing is changed), writes the BVH and returns a :class:`Job`
with the ``mib fill`` command; :func:`finish` reads mib's output and writes the keys. The
operator runs the command in between, polled from a modal timer (or waiting, from a script).
"""

import os
import shutil
import tempfile
import time

from . import bvh, keys

#: Words of mib's refusal of a skeleton it cannot map onto a humanoid.
_MAP_WORDS = ("humanoid", "role")


class FillError(Exception):
    """A fill that cannot go ahead, with the one line to show the user."""


class Job:
    """Everything :func:`finish` needs once mib is done."""

    def __init__(self):
        self.armature_name = ""
        self.action_name = ""
        self.bones = []  # bone names in BVH joint order
        self.located = set()
        self.span = (0, 0)  # first and last frame of the BVH (keyed frames), both included
        self.gaps = []  # (first, last) generated runs, both included
        self.keyed = set()
        self.previous = {}  # gap index -> {bone: rotation values at the frame before the gap}
        self.workdir = ""
        self.keep_dir = ""
        self.source = ""
        self.output = ""
        self.cmd = []
        self.options = {}
        self.frame_range = (0, 0)

    @property
    def generated(self):
        return [f for a, b in self.gaps for f in range(a, b + 1)]


def active_armature(context):
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        raise FillError("no armature: make an armature the active object")
    if obj.animation_data is None or obj.animation_data.action is None:
        raise FillError(f"{obj.name}: the armature has no action to fill")
    return obj


def frame_range(context, options):
    scene = context.scene
    if options.get("range") == "CUSTOM":
        first, last = options["first"], options["last"]
    elif scene.use_preview_range:
        first, last = scene.frame_preview_start, scene.frame_preview_end
    else:
        first, last = scene.frame_start, scene.frame_end
    if last < first:
        raise FillError(f"the frame range {first}..{last} is empty")
    return first, last


def _rotation_values(pose_bone):
    attr, n = keys.rotation_channel(pose_bone)
    return tuple(getattr(pose_bone, attr)[i] for i in range(n))


def prepare(context, options, mib):
    """Plans the fill, writes the BVH and returns the :class:`Job` (the action is not changed)."""
    armature = active_armature(context)
    action = armature.animation_data.action
    bones = bvh.bone_hierarchy(armature)
    if len(bones) < 2:
        raise FillError(f"{armature.name}: the armature has too few bones for a humanoid")
    names = [b.name for b in bones]
    first, last = frame_range(context, options)

    # Keys of earlier fills inside the range do not count: this fill replaces them.
    rec = keys.load_record(action)
    earlier = {
        (path, index): {f for f in frames if first <= f <= last}
        for path, index, frames in rec["keys"]
    }
    curves = keys.bone_curves(action, names)
    keyed, selected = set(), set()
    for fcs in curves.values():
        for fc in fcs:
            skip = earlier.get((fc.data_path, fc.array_index), set())
            for kp in fc.keyframe_points:
                f = int(round(kp.co.x))
                if f in skip and abs(kp.co.x - f) < 1e-4:
                    continue
                keyed.add(f)
                if kp.select_control_point:
                    selected.add(f)
    gaps = keys.plan(keyed, first, last, selected if options.get("selected") else None)
    if not gaps:
        inside = sorted(f for f in keyed if first <= f <= last)
        what = "selected key pairs" if options.get("selected") else "keyed frames"
        raise FillError(
            f"nothing to fill in frames {first}..{last}: a gap needs {what} on both sides "
            f"({len(inside)} keyed frame{'s' if len(inside) != 1 else ''} in the range)"
        )

    job = Job()
    job.armature_name = armature.name
    job.action_name = action.name
    job.bones = names
    job.gaps = gaps
    job.keyed = keyed
    # The BVH runs over every keyed frame of the range: the model sees the motion around a gap.
    inside = [f for f in keyed if first <= f <= last]
    job.span = (min(inside), max(inside))
    job.options = dict(options)
    job.frame_range = (first, last)
    root = bones[0].name
    job.located = {root} | {
        n
        for n, fcs in curves.items()
        if any(fc.data_path.endswith(".location") and len(fc.keyframe_points) for fc in fcs)
        and not armature.data.bones[n].use_connect
    }

    joints = bvh.skeleton(armature, bones, job.located)
    rests = bvh.rest_frames(armature, bones)
    scene = context.scene
    current = scene.frame_current
    starts = {a - 1: i for i, (a, _) in enumerate(gaps)}
    frames = []
    try:
        for f in range(job.span[0], job.span[1] + 1):
            scene.frame_set(f)
            frames.append(bvh.frame_values(joints, bvh.world_pose(armature, bones, rests)))
            if f in starts:
                job.previous[starts[f]] = {
                    b: _rotation_values(armature.pose.bones[b]) for b in names
                }
    finally:
        scene.frame_set(current)

    job.workdir = tempfile.mkdtemp(prefix="mib_blender_")
    job.keep_dir = options.get("keep_dir") or ""
    job.source = os.path.join(job.workdir, "in.bvh")
    job.output = os.path.join(job.workdir, "out.bvh")
    fps = scene.render.fps / scene.render.fps_base
    bvh.write(job.source, joints, frames, 1.0 / fps)
    gen = set(job.generated)
    known = [i for i, f in enumerate(range(job.span[0], job.span[1] + 1)) if f not in gen]
    from . import runner

    job.cmd = runner.fill_command(mib, job.source, job.output, keys.ranges_text(known), options)
    return job


def explain(message, job=None):
    """mib's one-line error, about the armature instead of the exchanged file, with what to do
    in Blender when the rig could not be mapped."""
    if job is not None and job.source:
        message = message.replace(job.source + ": ", f"{job.armature_name}: ")
        message = message.replace(job.source, job.armature_name)
    if any(w in message for w in _MAP_WORDS):
        message += (
            " — in Blender: set a joint map (a JSON file of role → bone name, e.g. "
            '{"left_upper_leg": "thigh.L"}) in the fill options'
        )
    return message


def finish(context, job, code, stdout, error):
    """Writes mib's generated frames into the action; returns a one-line summary."""
    try:
        if code != 0:
            raise FillError(explain(error or f"mib fill exited with {code}", job))
        import bpy

        armature = bpy.data.objects.get(job.armature_name)
        action = bpy.data.actions.get(job.action_name)
        if armature is None or action is None:
            raise FillError("the armature or its action was removed while mib ran")
        names, parents, offsets, channels, frames = bvh.read(job.output)
        if names != job.bones:
            raise FillError("mib's output does not have the exported skeleton")
        bones = [armature.data.bones[n] for n in names]
        rests = bvh.rest_frames(armature, bones)
        pose_bones = armature.pose.bones
        rot = {n: keys.rotation_channel(pose_bones[n]) for n in names}
        located = [
            n for n in names if n in job.located and not armature.data.bones[n].use_connect
        ]
        values = {}  # (bone, attr, index) -> {frame: value}
        for gi, (a, b) in enumerate(job.gaps):
            previous = dict(job.previous.get(gi, {}))
            for f in range(a, b + 1):
                g, p = bvh.frame_world(parents, offsets, channels, frames[f - job.span[0]])
                bases = bvh.bone_bases(armature, bones, rests, list(zip(g, p)))
                for n, (loc, q) in zip(names, bases):
                    attr, count = rot[n]
                    pb = pose_bones[n]
                    if attr == "rotation_quaternion":
                        prev = previous.get(n)
                        prevq = None if prev is None else type(q)(prev)
                        q = bvh.quaternion_compatible(q, prevq)
                        v = (q.w, q.x, q.y, q.z)
                    elif attr == "rotation_axis_angle":
                        axis, angle = q.to_axis_angle()
                        v = (angle, axis.x, axis.y, axis.z)
                    else:
                        from mathutils import Euler

                        prev = previous.get(n)
                        compat = Euler(prev, pb.rotation_mode) if prev is not None else None
                        e = q.to_euler(pb.rotation_mode, compat) if compat else q.to_euler(
                            pb.rotation_mode
                        )
                        v = (e.x, e.y, e.z)
                    previous[n] = v
                    for i in range(count):
                        values.setdefault((n, attr, i), {})[f] = v[i]
                    if n in located:
                        for i in range(3):
                            values.setdefault((n, "location", i), {})[f] = loc[i]

        if job.options.get("target") == "COPY":
            copy = action.copy()
            copy.name = action.name + ".mib"
            armature.animation_data.action = copy
            action = copy
        first, last = job.frame_range
        keys.clear_previous(armature, action, first, last)
        info = {
            "first": job.gaps[0][0],
            "last": job.gaps[-1][1],
            "gaps": [{"first": a, "last": b} for a, b in job.gaps],
            "seed": job.options.get("seed", 0),
            "steps": job.options.get("steps", 0),
            "model": job.options.get("model") or "default",
            "cleanup": bool(job.options.get("cleanup", True)),
            "time": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        channels_out = [(n, attr, i, vals) for (n, attr, i), vals in values.items()]
        written = keys.write_keys(
            armature, action, channels_out, job.keyed, job.generated, info
        )
        context.scene.frame_set(context.scene.frame_current)
        gaps = ", ".join(f"{a}..{b}" for a, b in job.gaps)
        return (
            f"mib: filled {len(job.generated)} frames ({gaps}) on {len(names)} bones, "
            f"{written} keys, seed {info['seed']}, in action {action.name}"
        )
    finally:
        cleanup(job)


def cleanup(job):
    if not job.workdir:
        return
    if job.keep_dir:
        os.makedirs(job.keep_dir, exist_ok=True)
        for name in ("in.bvh", "out.bvh", "out.bvh.mask.json"):
            src = os.path.join(job.workdir, name)
            if os.path.exists(src):
                shutil.copy(src, os.path.join(job.keep_dir, name))
    shutil.rmtree(job.workdir, ignore_errors=True)
    job.workdir = ""
