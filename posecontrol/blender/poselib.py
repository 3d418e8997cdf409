"""Pose-library entries as graph states: pose assets (actions marked as assets) in the file.

A pose asset holds one key per channel; its angles are read straight from the F-curves
(no need to apply it to the rig), and new ones are written the same layered way in 4.5 and
5.x (``action.layers[i].strips[j].channelbag(slot)``)."""

from __future__ import annotations

import re

import bpy
from bpy_extras import anim_utils

from .rig import Rig

_PATH = re.compile(r'^pose\.bones\["(.+)"\]\.(rotation_euler|rotation_quaternion)$')


def new_channelbag(action, ob):
    """A keyframe strip's channelbag for ``ob`` on a fresh action."""
    slot = action.slots.new("OBJECT", ob.name)
    strip = action.layers.new("Layer").strips.new(type="KEYFRAME")
    return slot, strip.channelbag(slot, ensure=True)


def channelbag(action, ob):
    """``action``'s first slot and its keyframe channelbag, made where they are missing."""
    slot = action.slots[0] if len(action.slots) else action.slots.new("OBJECT", ob.name)
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    if bag is None:
        layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
        strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
        bag = strip.channelbag(slot, ensure=True)
    return slot, bag


def new_fcurve(channelbag, path: str, index: int, group: str):
    try:  # 5.x groups the curve by name itself
        return channelbag.fcurves.new(path, index=index, group_name=group)
    except TypeError:  # 4.5: no group_name argument
        fc = channelbag.fcurves.new(path, index=index)
        grp = channelbag.groups.get(group) or channelbag.groups.new(group)
        fc.group = grp
        return fc


def fcurves(action):
    """Every F-curve of a layered action (all layers, strips and slots)."""
    for layer in action.layers:
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                yield from bag.fcurves


def write_pose(ob, rig: Rig, name: str, angles, *, frame: float = 1.0):
    """A new pose asset ``name`` with ``angles`` (rad, per joint in the creature's order)."""
    action = bpy.data.actions.new(name)
    _, bag = new_channelbag(action, ob)
    for channel, angle in zip(rig.joint_channels, angles):
        for index, value in channel.rotation_values(float(angle)):
            fc = new_fcurve(bag, channel.rotation_path, index, channel.bone)
            fc.keyframe_points.insert(frame, value)
    action.asset_mark()
    return action


def read_pose(action, rig: Rig) -> tuple[float, ...]:
    """Joint angles (rad, creature order) of a pose asset; channels it lacks are at rest."""
    values: dict[str, dict[int, float]] = {}
    for fc in fcurves(action):
        match = _PATH.match(fc.data_path)
        if not match or not len(fc.keyframe_points):
            continue
        bone, prop = match.groups()
        frame = fc.keyframe_points[0].co[0]
        values.setdefault((bone, prop), {})[fc.array_index] = fc.evaluate(frame)
    angles = []
    for channel in rig.joint_channels:
        prop = "rotation_euler" if channel.mode == "EULER" else "rotation_quaternion"
        angles.append(channel.angle_from_values(values.get((channel.bone, prop), {})))
    return tuple(angles)


def current_pose(ob, rig: Rig) -> tuple[float, ...]:
    """Joint angles (rad) of the armature's current pose."""
    angles = []
    for channel in rig.joint_channels:
        pbone = ob.pose.bones[channel.bone]
        if channel.mode == "EULER":
            if pbone.rotation_mode in ("QUATERNION", "AXIS_ANGLE"):
                euler = pbone.matrix_basis.to_euler("XYZ")
            else:
                euler = pbone.rotation_euler
            values = {channel.axis: euler[channel.axis]}
        else:
            q = pbone.matrix_basis.to_quaternion()
            values = {0: q.w, 1: q.x, 2: q.y, 3: q.z}
        angles.append(channel.angle_from_values(values))
    return tuple(angles)


def apply_pose(ob, rig: Rig, angles) -> None:
    """Set the pose bones to ``angles`` (rad), switching each to its hinge channel's mode."""
    for channel, angle in zip(rig.joint_channels, angles):
        pbone = ob.pose.bones[channel.bone]
        if channel.mode == "EULER":
            if pbone.rotation_mode in ("QUATERNION", "AXIS_ANGLE"):
                pbone.rotation_mode = "XYZ"
            pbone.rotation_euler[channel.axis] = channel.sign * angle
        else:
            pbone.rotation_mode = "QUATERNION"
            for index, value in channel.rotation_values(angle):
                pbone.rotation_quaternion[index] = value


def unique_action_name(base: str) -> str:
    if base not in bpy.data.actions:
        return base
    k = 2
    while f"{base}.{k}" in bpy.data.actions:
        k += 1
    return f"{base}.{k}"
