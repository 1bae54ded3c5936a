# SPDX-License-Identifier: MIT OR Apache-2.0
"""Which frames of an action are keyed, which are to be generated, and the keys a fill writes.

A frame is *keyed* when any F-curve of a bone of the armature's main hierarchy has a key on it
(keys at sub-frames count for their nearest frame). The frames to generate are the frames without
a key strictly between two keyed frames inside the chosen range (or only between two keyed
frames that both have a selected key). A fill writes, on every bone of the BVH:

* one key per generated frame on its rotation channels (in the bone's own rotation mode) and, on
  the bones whose location the BVH carries, on its location channels, and
* a key holding the curve's current value on a keyed frame where that curve has no key of its
  own but would otherwise change (its neighbouring keys are about to include generated ones), so
  that every keyed frame keeps its pose bit for bit.

Existing keys are never moved or re-valued. Everything a fill added is recorded in the action's
``mib_fill`` custom property (JSON), so a later fill over the same frames first removes exactly
those keys (and the curves it created), then fills again.
"""

import json

RECORD = "mib_fill"
#: Key type of generated keys: 'GENERATED' where Blender has it (4.2+), else 'BREAKDOWN'.
_TOLERANCE = 1e-4


def generated_key_type():
    import bpy

    items = bpy.types.Keyframe.bl_rna.properties["type"].enum_items
    return "GENERATED" if "GENERATED" in items else "BREAKDOWN"


def bone_path(name):
    import bpy

    return f'pose.bones["{bpy.utils.escape_identifier(name)}"]'


def bone_curves(action, names):
    """F-curves of `action` on the named bones: {bone name: [fcurve, ...]}."""
    prefixes = {bone_path(n) + ".": n for n in names}
    out = {n: [] for n in names}
    for fc in action.fcurves:
        path = fc.data_path
        cut = path.find("].")
        if cut < 0:
            continue
        name = prefixes.get(path[: cut + 2])
        if name is not None:
            out[name].append(fc)
    return out


def keyed_frames(curves, selected_only=False):
    """The keyed frames (ints) of the curves, or those with a selected key."""
    frames = set()
    for fcs in curves.values():
        for fc in fcs:
            for kp in fc.keyframe_points:
                if selected_only and not kp.select_control_point:
                    continue
                frames.add(int(round(kp.co.x)))
    return frames


def plan(keyed, first, last, selected=None):
    """Gaps to generate inside [first, last] (both included) as (first, last) pairs.

    `keyed` is every keyed frame; with `selected`, only gaps whose two keyed neighbours are both
    in `selected` are filled.
    """
    inside = sorted(f for f in keyed if first <= f <= last)
    gaps = []
    for a, b in zip(inside, inside[1:]):
        if b - a < 2:
            continue
        if selected is not None and not (a in selected and b in selected):
            continue
        gaps.append((a + 1, b - 1))
    return gaps


def ranges_text(frames):
    """Comma-separated runs ``A..B`` / ``A`` (both ends included) of sorted ints."""
    out = []
    start = prev = None
    for f in frames:
        if start is None:
            start = prev = f
        elif f == prev + 1:
            prev = f
        else:
            out.append(f"{start}..{prev}" if prev > start else f"{start}")
            start = prev = f
    if start is not None:
        out.append(f"{start}..{prev}" if prev > start else f"{start}")
    return ",".join(out)


def load_record(action):
    raw = action.get(RECORD)
    if not raw:
        return {"version": 1, "fills": [], "keys": [], "created": []}
    try:
        rec = json.loads(raw)
    except (TypeError, ValueError):
        return {"version": 1, "fills": [], "keys": [], "created": []}
    rec.setdefault("fills", [])
    rec.setdefault("keys", [])
    rec.setdefault("created", [])
    return rec


def save_record(action, rec):
    action[RECORD] = json.dumps(rec, separators=(",", ":"))


def _find_key(fc, frame):
    for kp in fc.keyframe_points:
        if abs(kp.co.x - frame) < _TOLERANCE:
            return kp
    return None


def clear_previous(armature, action, first, last):
    """Removes the keys earlier fills added at frames in [first, last]; returns how many."""
    rec = load_record(action)
    removed = 0
    kept_keys = []
    for path, index, frames in rec["keys"]:
        fc = action.fcurves.find(path, index=index)
        keep = [f for f in frames if not first <= f <= last]
        if fc is not None:
            doomed = [f for f in frames if first <= f <= last]
            for f in doomed:
                kp = _find_key(fc, f)
                if kp is not None:
                    fc.keyframe_points.remove(kp, fast=True)
                    removed += 1
            fc.update()
        if keep:
            kept_keys.append([path, index, keep])
    kept_created = []
    for path, index, value in rec["created"]:
        fc = action.fcurves.find(path, index=index)
        if fc is not None and len(fc.keyframe_points) == 0:
            action.fcurves.remove(fc)
            # The property goes back to the value it had before the curve existed.
            try:
                prop, _, attr = path.rpartition(".")
                owner = armature.path_resolve(prop)
                getattr(owner, attr)[index] = value
            except (ValueError, AttributeError, TypeError, IndexError):
                pass
        elif fc is not None:
            kept_created.append([path, index, value])
    rec["keys"] = kept_keys
    rec["created"] = kept_created
    rec["fills"] = [
        f for f in rec["fills"] if f["last"] < first or f["first"] > last
    ]
    save_record(action, rec)
    return removed


def rotation_channel(pose_bone):
    """(data path attribute, channel count) of a pose bone's rotation in its rotation mode."""
    mode = pose_bone.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    return "rotation_euler", 3


def write_keys(armature, action, channels, keyed, generated, fill_info):
    """Writes a fill into `action`.

    `channels` is a list of (bone name, attribute, index, {frame: value}) for the generated
    frames; `keyed` is every keyed frame of the action (ints); `generated` the generated frames.
    Returns the number of keys written.
    """
    key_type = generated_key_type()
    rec = load_record(action)
    gen_sorted = sorted(generated)
    keyed_sorted = sorted(keyed)
    written = 0
    for bone, attr, index, values in channels:
        path = f"{bone_path(bone)}.{attr}"
        fc = action.fcurves.find(path, index=index)
        added = []
        if fc is None or len(fc.keyframe_points) == 0:
            constant = getattr(armature.pose.bones[bone], attr)[index]
            if fc is None:
                fc = action.fcurves.new(path, index=index, action_group=bone)
                rec["created"].append([path, index, float(constant)])
            # A new curve holds the old constant on every keyed frame.
            preserve = {f: constant for f in keyed_sorted}
        else:
            existing = sorted(kp.co.x for kp in fc.keyframe_points)
            preserve = {}
            for f in keyed_sorted:
                if _find_key(fc, f) is not None:
                    continue
                before = [x for x in existing if x < f]
                after = [x for x in existing if x > f]
                lo = before[-1] if before else float("-inf")
                hi = after[0] if after else float("inf")
                if any(lo < g < hi for g in gen_sorted):
                    preserve[f] = fc.evaluate(f)
        points = fc.keyframe_points
        for f, v in preserve.items():
            kp = points.insert(f, v, options={"FAST"}, keyframe_type=key_type)
            added.append(f)
        for f in gen_sorted:
            kp = points.insert(f, values[f], options={"FAST"}, keyframe_type=key_type)
            added.append(f)
        written += len(added)
        fc.update()
        _merge_keys(rec, path, index, added)
    rec["fills"].append(fill_info)
    save_record(action, rec)
    return written


def _merge_keys(rec, path, index, frames):
    for entry in rec["keys"]:
        if entry[0] == path and entry[1] == index:
            entry[2] = sorted(set(entry[2]) | set(frames))
            return
    rec["keys"].append([path, index, sorted(frames)])
