# SPDX-License-Identifier: MIT OR Apache-2.0
"""An armature as a BVH skeleton, its poses as BVH frames, and mib's frames back as bone poses.

The BVH world is Blender's world turned Y-up (Blender ``(x, y, z)`` is BVH ``(x, z, -y)``, the
inverse of the axis conversion Blender's own BVH importer applies by default), in Blender units.
Every BVH joint's rest frame is aligned with the world axes, whatever the bone's rest orientation
and roll, so a joint's rotation is what the bone does in the world:

* ``D`` (a bone's world delta) is the rotation taking the bone's world rest frame to its posed
  world frame, ``rot(W_pose) @ rot(W_rest)^-1`` with ``W = object.matrix_world @ bone matrix``;
* a joint's BVH rotation is ``D_parent^-1 @ D`` (turned Y-up), its OFFSET the difference of the
  world rest heads, and a joint with position channels carries its posed head in its parent's
  frame (the root: the world head itself, with a zero OFFSET so that readers that add the OFFSET
  and readers that replace it agree).

Forward kinematics of such a file gives every bone's posed world head exactly (up to float
rounding), which is what mib fills and what the round trip is measured in.  Going back, a bone's
posed armature matrix is rebuilt from ``D`` and the head, and its ``matrix_basis`` from its
parent's rebuilt matrix by Blender's own relation
``pose = parent_pose @ parent_rest^-1 @ rest @ basis`` (default inheritance), so bones with any
rest orientation and roll receive the pose that gives those world positions.
"""

import math

from mathutils import Matrix, Quaternion, Vector

#: Rotation channel order written for every joint; ``Rz @ Rx @ Ry`` is mathutils' ``'YXZ'`` Euler.
ROTATION_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")

# Blender world (Z up) to BVH world (Y up) and back.
TO_BVH = Matrix(((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)))
FROM_BVH = TO_BVH.transposed()


class BvhError(Exception):
    """A BVH file that mib wrote and this module cannot read (it names the file and line)."""


class Joint:
    """One BVH joint: the bone it stands for and its channels."""

    __slots__ = ("name", "parent", "offset", "channels", "end_site")

    def __init__(self, name, parent, offset, channels, end_site=None):
        self.name = name
        self.parent = parent  # index into the joint list, -1 for the root
        self.offset = offset  # Vector, BVH (Y-up) world units
        self.channels = channels  # tuple of channel names
        self.end_site = end_site  # Vector or None


def bone_hierarchy(armature):
    """The bones of the armature's main hierarchy, parents before children.

    The root is the parentless bone with the most descendants; other root bones (IK targets,
    props) are not part of the BVH and are never keyed.
    """
    roots = [b for b in armature.data.bones if b.parent is None]
    if not roots:
        return []
    root = max(roots, key=lambda b: len(b.children_recursive))
    order = []
    stack = [root]
    while stack:
        bone = stack.pop()
        order.append(bone)
        # Depth first, children in their stored order.
        stack.extend(reversed(list(bone.children)))
    return order


def _rot(m):
    """The rotation of a 4x4 or 3x3 matrix with uniform scale, as an orthonormal 3x3 matrix."""
    return m.to_3x3().normalized().to_quaternion().to_matrix()


def skeleton(armature, bones, located):
    """BVH joints for `bones` (from :func:`bone_hierarchy`).

    `located` is the set of bone names that get position channels (the root always does).
    """
    world = armature.matrix_world
    index = {b.name: i for i, b in enumerate(bones)}
    heads = [TO_BVH @ (world @ b.head_local) for b in bones]
    joints = []
    for i, b in enumerate(bones):
        parent = index.get(b.parent.name, -1) if b.parent else -1
        if parent < 0:
            offset = Vector((0.0, 0.0, 0.0))
            channels = POSITION_CHANNELS + ROTATION_CHANNELS
        else:
            offset = heads[i] - heads[parent]
            channels = ROTATION_CHANNELS
            if b.name in located:
                channels = POSITION_CHANNELS + ROTATION_CHANNELS
        end = None
        if not b.children:
            end = TO_BVH @ (world @ b.tail_local) - heads[i]
        joints.append(Joint(b.name, parent, offset, channels, end))
    return joints


def rest_frames(armature, bones):
    """Each bone's world rest matrix (object matrix times armature rest)."""
    world = armature.matrix_world
    return [world @ b.matrix_local for b in bones]


def world_pose(armature, bones, rests):
    """The current pose: per bone, (world delta rotation D as 3x3, world head) in Blender axes."""
    world = armature.matrix_world
    pose = armature.pose.bones
    out = []
    for b, rest in zip(bones, rests):
        posed = world @ pose[b.name].matrix
        delta = _rot(posed) @ _rot(rest).transposed()
        out.append((delta, posed.translation.copy()))
    return out


def frame_values(joints, pose):
    """One BVH frame line's values (floats) for a pose from :func:`world_pose`."""
    values = []
    g = []  # per joint: BVH world rotation
    p = []  # per joint: BVH world position
    for j, (delta, head) in zip(joints, pose):
        gj = TO_BVH @ delta @ FROM_BVH
        pj = TO_BVH @ head
        if j.parent < 0:
            local = gj
            translation = pj
        else:
            gp = g[j.parent]
            local = gp.transposed() @ gj
            translation = gp.transposed() @ (pj - p[j.parent])
        g.append(gj)
        p.append(pj)
        if j.channels[0] == "Xposition":
            values.extend(translation)
        e = local.to_euler("YXZ")
        values.extend((math.degrees(e.z), math.degrees(e.x), math.degrees(e.y)))
    return values


def _num(v):
    return repr(float(v))


def write(path, joints, frames, frame_time):
    """Writes a BVH file: `frames` is a list of value lists from :func:`frame_values`."""
    lines = ["HIERARCHY"]
    children = [[] for _ in joints]
    for i, j in enumerate(joints):
        if j.parent >= 0:
            children[j.parent].append(i)

    def emit(i, depth):
        j = joints[i]
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if j.parent < 0 else 'JOINT'} {j.name}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {' '.join(_num(x) for x in j.offset)}")
        lines.append(f"{pad}\tCHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for c in children[i]:
            emit(c, depth + 1)
        if j.end_site is not None:
            lines.append(f"{pad}\tEnd Site")
            lines.append(pad + "\t{")
            lines.append(f"{pad}\t\tOFFSET {' '.join(_num(x) for x in j.end_site)}")
            lines.append(pad + "\t}")
        lines.append(pad + "}")

    # Iterative would be nicer for huge rigs; armatures are a few hundred bones deep at most.
    emit(0, 0)
    lines.append("MOTION")
    lines.append(f"Frames: {len(frames)}")
    lines.append(f"Frame Time: {_num(frame_time)}")
    for values in frames:
        lines.append(" ".join(_num(v) for v in values))
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write("\n".join(lines) + "\n")


def read(path):
    """Reads a BVH file: (joint names, parents, offsets, channel lists, frames as value lists).

    Enough of the format for what mib writes (its writer keeps the input's hierarchy and channel
    layout); any surprise is a :class:`BvhError` naming the line.
    """
    with open(path, encoding="utf-8") as f:
        text = f.read()
    tokens = []  # (token, line)
    for n, line in enumerate(text.splitlines(), 1):
        for t in line.replace("{", " { ").replace("}", " } ").split():
            tokens.append((t, n))
    names, parents, offsets, channels = [], [], [], []
    stack = []
    i = 0

    def fail(msg):
        line = tokens[i][1] if i < len(tokens) else "end"
        raise BvhError(f"{path}: line {line}: {msg}")

    if not tokens or tokens[0][0].upper() != "HIERARCHY":
        fail("no HIERARCHY")
    i = 1
    pending = None  # "joint" or "end"
    while i < len(tokens):
        t, line = tokens[i]
        up = t.upper()
        if up in ("ROOT", "JOINT"):
            # The name is the rest of the line.
            name_parts = []
            i += 1
            while i < len(tokens) and tokens[i][1] == line and tokens[i][0] != "{":
                name_parts.append(tokens[i][0])
                i += 1
            names.append(" ".join(name_parts))
            parents.append(stack[-1] if stack and stack[-1] >= 0 else -1)
            offsets.append(Vector((0.0, 0.0, 0.0)))
            channels.append(())
            pending = len(names) - 1
            continue
        if up == "END":
            i += 2  # "End Site"
            pending = -2
            continue
        if t == "{":
            if pending is None:
                fail("unexpected {")
            stack.append(pending)
            pending = None
        elif t == "}":
            if not stack:
                fail("unexpected }")
            stack.pop()
        elif up == "OFFSET":
            vals = [float(tokens[i + k][0]) for k in (1, 2, 3)]
            if stack and stack[-1] >= 0:
                offsets[stack[-1]] = Vector(vals)
            i += 4
            continue
        elif up == "CHANNELS":
            count = int(tokens[i + 1][0])
            channels[stack[-1]] = tuple(tokens[i + 2 + k][0] for k in range(count))
            i += 2 + count
            continue
        elif up == "MOTION":
            break
        else:
            fail(f"unexpected {t!r}")
        i += 1
    # MOTION / Frames: N / Frame Time: T / values
    lines = text.splitlines()
    start = tokens[i][1]  # 1-based line of MOTION
    rest = [ln for ln in lines[start:] if ln.strip()]
    count = int(rest[0].split(":")[-1].split()[-1])
    width = sum(len(c) for c in channels)
    frames = []
    for ln in rest[2 : 2 + count]:
        vals = [float(x) for x in ln.split()]
        if len(vals) != width:
            raise BvhError(f"{path}: a frame has {len(vals)} values, expected {width}")
        frames.append(vals)
    if len(frames) != count:
        raise BvhError(f"{path}: {len(frames)} frames, the header says {count}")
    return names, parents, offsets, channels, frames


_AXES = {"X": "X", "Y": "Y", "Z": "Z"}


def frame_world(parents, offsets, channels, values):
    """Forward kinematics of one frame: per joint (BVH world rotation 3x3, BVH world position)."""
    g, p = [], []
    k = 0
    for j, chans in enumerate(channels):
        local = Matrix.Identity(3)
        translation = offsets[j].copy()
        for c in chans:
            v = values[k]
            k += 1
            axis = c[0].upper()
            if c[1:].lower() == "rotation":
                local = local @ Matrix.Rotation(math.radians(v), 3, _AXES[axis])
            else:
                translation["XYZ".index(axis)] = v
        if parents[j] < 0:
            g.append(local)
            p.append(translation)
        else:
            gp = g[parents[j]]
            g.append(gp @ local)
            p.append(p[parents[j]] + gp @ translation)
    return g, p


def bone_bases(armature, bones, rests, frame_pose):
    """Per bone, its ``matrix_basis`` for a BVH frame's world pose.

    `frame_pose` is per joint (BVH world rotation, BVH world position) from :func:`frame_world`,
    joints in the order of `bones`. Returns 4x4 matrices (location, rotation, unit scale).
    """
    world_inv = armature.matrix_world.inverted()
    index = {b.name: i for i, b in enumerate(bones)}
    posed = []  # armature-space pose matrices
    bases = []
    for i, (b, rest) in enumerate(zip(bones, rests)):
        g, pos = frame_pose[i]
        delta = FROM_BVH @ g @ TO_BVH
        head = FROM_BVH @ pos
        rest_rs = rest.copy()
        rest_rs.translation = (0.0, 0.0, 0.0)
        pose_world = Matrix.Translation(head) @ delta.to_4x4() @ rest_rs
        pose_arm = world_inv @ pose_world
        posed.append(pose_arm)
        if b.parent is not None and b.parent.name in index:
            p = index[b.parent.name]
            local_rest = bones[p].matrix_local.inverted() @ b.matrix_local
            basis = (posed[p] @ local_rest).inverted() @ pose_arm
        else:
            local_rest = b.matrix_local
            basis = local_rest.inverted() @ pose_arm
        loc, rot, _ = basis.decompose()
        if not b.use_local_location:
            # The location is then along the parent's (or the armature's) axes.
            loc = local_rest.to_3x3().normalized() @ loc
        bases.append((loc, rot))
    return bases


def quaternion_compatible(q, previous):
    """`q` or `-q`, whichever is nearer `previous` (keeps a quaternion curve continuous)."""
    if previous is not None and q.dot(previous) < 0.0:
        return Quaternion((-q.w, -q.x, -q.y, -q.z))
    return q
