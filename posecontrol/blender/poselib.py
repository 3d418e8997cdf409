"""Pose-library entries as graph states: pose assets (actions marked as assets) in the file.

A pose asset holds one key per channel; its angles are read straight from the F-curves
(no need to apply it to the rig), and new ones are written the same layered way in 4.5 and
5.x (``action.layers[i].strips[j].channelbag(slot)``)."""

from __future__ import annotations

import math
import re

import bpy
from bpy_extras import anim_utils
from mathutils import Euler, Quaternion, Vector

from .channels import Channel
from .rig import Rig

_PATH = re.compile(
    r'^pose\.bones\["(.+)"\]\.(rotation_quaternion|rotation_euler|rotation_axis_angle)$')
# Channel values of a bone at rest, per rotation property (what an unkeyed index holds).
_REST = {"rotation_quaternion": (1.0, 0.0, 0.0, 0.0), "rotation_euler": (0.0, 0.0, 0.0),
         "rotation_axis_angle": (0.0, 0.0, 1.0, 0.0)}
_PROPERTY_OF_MODE = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
# A hinge joint turns about one axis: a pose further off it than this (float32 keys and a
# steady hand in Front view stay far below) cannot be a state's pose.
OFF_HINGE_TOLERANCE = math.radians(0.5)


class PoseError(ValueError):
    """A pose that cannot be a state's: the message names the pose asset or the bone."""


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


def hinge_angle(channel: Channel, rotation: Quaternion, where: str) -> float:
    """The angle (rad) of a bone-space rotation about ``channel``'s hinge axis; a rotation
    with a part about any other axis is refused (``where`` names its source)."""
    q = rotation.normalized()
    if q.w < 0.0:  # the same rotation; keeps the angle in [-pi, pi]
        q.negate()
    axis, xyz = Vector(channel.hinge), Vector((q.x, q.y, q.z))
    along = xyz.dot(axis)
    off = 2.0 * math.asin(min(1.0, (xyz - along * axis).length))
    if off > OFF_HINGE_TOLERANCE:
        raise PoseError(
            f"{where}: bone {channel.bone!r} is rotated {math.degrees(off):.1f}\u00b0 off its "
            "hinge (a link turns only about the plane normal, +y); rotate it about the view "
            "axis in Front view, or clear its rotation (Alt R) and pose it again")
    return 2.0 * math.atan2(along, q.w)


def _bone_rotation(pbone, keyed: dict[str, dict[int, float]], where: str) -> Quaternion:
    """A pose bone's keyed rotation (unkeyed indices at rest) as a quaternion. Keys of the
    bone's own rotation mode win; Euler keys are read in the bone's Euler order (XYZ when
    the bone is in another mode)."""
    mode = pbone.rotation_mode
    own = _PROPERTY_OF_MODE.get(mode, "rotation_euler")
    if own in keyed:
        prop = own
    elif len(keyed) == 1:
        prop = next(iter(keyed))
    else:
        raise PoseError(f"{where}: bone {pbone.name!r} has rotation keys in several modes "
                        f"({', '.join(sorted(keyed))}) and none in its own ({mode})")
    values = list(_REST[prop])
    for index, value in keyed[prop].items():
        values[index] = value
    if prop == "rotation_quaternion":
        return Quaternion(values)
    if prop == "rotation_axis_angle":
        angle, axis = values[0], Vector(values[1:])
        return Quaternion() if axis.length == 0.0 else Quaternion(axis.normalized(), angle)
    return Euler(values, mode if mode not in _PROPERTY_OF_MODE else "XYZ").to_quaternion()


def read_pose(ob, rig: Rig, action) -> tuple[float, ...]:
    """Joint angles (rad, creature order) of a pose asset: quaternion, Euler or axis-angle
    keys, as Blender's pose library or a hand-keyed action holds them, read as each bone's
    angle about its hinge. Bones the asset does not key are at rest; an asset keying none of
    the joints, or a bone rotated off its hinge, raises ``PoseError``. (The root link's
    rotation is not part of a pose: the search never sets it.)"""
    where = f"pose asset {action.name!r}"
    frame = action.frame_range[0]
    keyed: dict[str, dict[str, dict[int, float]]] = {}
    for fc in fcurves(action):
        match = _PATH.match(fc.data_path)
        if match and len(fc.keyframe_points):
            bone, prop = match.groups()
            keyed.setdefault(bone, {}).setdefault(prop, {})[fc.array_index] = fc.evaluate(frame)
    joints = rig.joint_channels
    if not any(channel.bone in keyed for channel in joints):
        raise PoseError(f"{where} keys the rotation of none of the joint bones of {ob.name!r} "
                        f"({', '.join(c.bone for c in joints)}); is it another armature's?")
    return tuple(
        hinge_angle(channel, _bone_rotation(ob.pose.bones[channel.bone], keyed[channel.bone],
                                            where), where) if channel.bone in keyed else 0.0
        for channel in joints)


def current_pose(ob, rig: Rig) -> tuple[float, ...]:
    """Joint angles (rad) of the armature's current pose (``PoseError`` for a bone turned
    off its hinge)."""
    return tuple(hinge_angle(channel, ob.pose.bones[channel.bone].matrix_basis.to_quaternion(),
                             f"the current pose of {ob.name!r}")
                 for channel in rig.joint_channels)


def apply_pose(ob, rig: Rig, angles) -> None:
    """Set the pose bones to ``angles`` (rad), each in its own rotation mode."""
    rig = rig.in_rotation_modes(ob)
    for channel, angle in zip(rig.joint_channels, angles):
        channel.set_angle(ob.pose.bones[channel.bone], angle)


def unique_action_name(base: str) -> str:
    if base not in bpy.data.actions:
        return base
    k = 2
    while f"{base}.{k}" in bpy.data.actions:
        k += 1
    return f"{base}.{k}"
