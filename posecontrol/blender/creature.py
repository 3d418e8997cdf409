"""The creature's side of an armature (``core.creature`` in Blender): each bone's link
settings (the Bone properties' Pose Control Link panel) and what the rig makes of them, the
creature's own settings, its fall rules and where it stands. ``rig`` reads them into a
``Creature``; ``props`` assembles the settings onto ``ob.posecontrol``.
"""

from __future__ import annotations

import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, PointerProperty, StringProperty

from ..core.creature import DEFAULT_FALL_TURN, RESTING_CONTACT, Creature
from .rig import ROLL_FIX, RigError, limited_axes, read_rig


class POSECONTROL_PG_bone(bpy.types.PropertyGroup):
    mass: FloatProperty(name="Mass", description="Link mass; 0: from the capsule's volume "
                        "at the density of water", min=0.0, soft_max=100.0, unit="MASS")
    radius: FloatProperty(name="Radius", description="Collision capsule radius; 0: a tenth "
                          "of the bone's length", min=0.0, soft_max=1.0, unit="LENGTH")
    ground_contact: EnumProperty(
        name="May Touch Ground",
        description="Whether this link may touch the ground; any other link touching it is "
                    "a fall",
        items=[("AUTO", "At Rest", "Yes if the link touches the ground at rest (its lowest "
                f"point within {RESTING_CONTACT * 1000:.0f} mm of the rig's), else no"),
               ("YES", "Yes", "A foot or base: touching the ground is fine"),
               ("NO", "No", "Touching the ground means the creature fell")],
        default="AUTO")
    use_gains: BoolProperty(name="Custom Gains", description="Use these PD gains instead "
                            "of defaults scaled by the carried mass and lever")
    kp: FloatProperty(name="Stiffness (kp)", description="N m / rad", min=1e-6, default=100.0)
    kd: FloatProperty(name="Damping (kd)", description="N m s / rad", min=0.0, default=5.0)
    torque_limit: FloatProperty(name="Torque Limit", description="N m", min=1e-6,
                                default=100.0)
    rotor_inertia: FloatProperty(name="Rotor Inertia", description="kg m^2: armature "
                                 "inertia that steadies stiff gains on light links",
                                 min=0.0, default=0.0, precision=4)


class CreatureSettings:
    """The creature's side of ``ob.posecontrol`` (assembled in ``props``)."""

    creature_name: StringProperty(name="Creature", description="Name stored with results; "
                                  "empty: the object's name")
    description: StringProperty(name="Description")
    timestep: FloatProperty(name="Timestep", default=0.004, min=1e-4, max=0.02,
                            precision=4, unit="TIME_ABSOLUTE")
    friction: FloatProperty(name="Friction", default=1.0, min=0.0)
    # the fall rules: FallRuleSettings


MIN_FALL_ANGLE = math.radians(1.0)  # rad: a fall rule tighter than this falls standing still
MIN_FALL_HEIGHT = 1e-3  # m


class FallRuleSettings:
    """When a creature has fallen, on ``ob.posecontrol`` (assembled in ``props``); the links
    that may touch the ground are per bone (``POSECONTROL_PG_bone.ground_contact``)."""

    use_fall_pitch: BoolProperty(name="Fall Pitch", description="The root tilting further "
                                 "than this is a fall")
    fall_pitch: FloatProperty(name="Fall Pitch", default=1.2, min=MIN_FALL_ANGLE,
                              soft_max=math.pi, unit="ROTATION")
    use_fall_height: BoolProperty(name="Fall Height", description="The root's head lower "
                                  "than this is a fall")
    fall_height: FloatProperty(name="Fall Height", default=0.5, min=MIN_FALL_HEIGHT,
                               unit="LENGTH")
    use_fall_turn: BoolProperty(
        name="Fall Turn", default=True,
        description="The root turning further than this from its start is a fall (a "
                    "cartwheel or a flip); an Uprightness objective turns it off")
    fall_turn: FloatProperty(name="Fall Turn", default=DEFAULT_FALL_TURN, min=MIN_FALL_ANGLE,
                             soft_max=2 * math.pi, unit="ROTATION")


def store_fall_rules(settings, creature: Creature) -> None:
    """``creature``'s fall rules on the armature's settings (a rule that is off keeps the
    value shown, for when the user turns it on)."""
    for rule in ("fall_pitch", "fall_height", "fall_turn"):
        value = getattr(creature, rule)
        setattr(settings, f"use_{rule}", value is not None)
        if value is not None:
            setattr(settings, rule, value)


class PlacementSettings:
    """Where the creature stands (assembled into ``ob.posecontrol`` in ``props``)."""

    ground_object: PointerProperty(
        name="Ground", type=bpy.types.Object,
        description="The object whose top is the ground; empty: the rig's rest floor (the "
                    "lowest point of its bones at rest)")


def describe_bone(ob, bone_name: str) -> list[tuple[str, str]]:
    """(icon, line) pairs for the Bone panel: the link's hinge axis, joint range and whether
    it may touch the ground, or why the rig cannot be read."""
    try:
        rig = read_rig(ob)
    except RigError as exc:
        return [("ERROR", str(exc))]
    channel = next(c for c in rig.channels if c.bone == bone_name)
    link = rig.creature.link(channel.link)
    lines = []
    if link.parent is None:
        lines.append(("EMPTY_AXIS", "Root link: moves freely in the x/z plane"))
    elif channel.hinge_axis:
        turn = "" if channel.sign > 0 else " (negated)"  # the axis points to -y
        lines.append(("ORIENTATION_LOCAL", f"Hinge: the bone's {channel.hinge_axis} axis{turn};"
                                            " limit it in Local Space"))
    else:
        lines.append(("ERROR", f"Hinge: no bone axis (roll); {ROLL_FIX}"))
    if link.parent is not None:
        lo, hi = (math.degrees(a) for a in link.joint_range)
        pbone = ob.pose.bones[bone_name]
        limited = (any(c.type == "LIMIT_ROTATION" and not c.mute for c in pbone.constraints)
                   or limited_axes(pbone, "use_ik_limit_"))
        lines.append(("CON_ROTLIMIT", f"Range: {lo:.0f}° to {hi:.0f}°"
                      + ("" if limited else " (default: no limit set)")))
    setting = ob.data.bones[bone_name].posecontrol.ground_contact
    how = "" if setting != "AUTO" else " (touches it at rest)" if (
        link.ground_contact_allowed) else " (clear of it at rest)"
    lines.append(("CHECKMARK" if link.ground_contact_allowed else "INFO",
                  ("May touch the ground" if link.ground_contact_allowed
                   else "Touching the ground is a fall") + how))
    return lines
