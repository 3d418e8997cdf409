"""Armatures as creatures: read a side-view rig into a ``Creature`` (``creatures`` builds rigs).

A creature is drawn in the armature's x/z plane (Blender's front view): every bone is a
capsule link from its head to its tail, hinged at its head about the plane's normal (+y);
the root bone moves freely in the plane. The armature object may stand anywhere: its
location, its rotation about z and a uniform scale are honoured (the creature is simulated at
its size in the scene and walks along the armature's +x). The ground is the rig's rest floor
(the lowest point of its bones at rest) unless ``ob.posecontrol.ground_object`` names an
object, whose top (highest bounding-box point) is the ground then.

Each link hinges about one axis of its bone (``channels``); joint ranges are read from that
axis of a Local-Space Limit Rotation constraint or of the bone's IK limits, and a limit on
another axis is refused naming the hinge axis. The settings read are ``creature``'s.

``read_rig`` reads everything once into a frozen ``Rig`` (the creature plus how each link's
angle maps onto its pose bone's channels); the rest of the extension works on that.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

from mathutils import Vector

from ..core.creature import ROOT_JOINTS, Creature, CreatureError, Link, resting_contacts
from ..core.creatures import pd_gains
from .channels import Channel, read_channel

PLANE_TOLERANCE = 1e-3  # m: a bone's ends may leave the x/z plane by this much
MIN_LENGTH = 1e-3  # m: shorter bones cannot be links
PLACEMENT_TOLERANCE = 1e-4  # tilt (|cos| off 1) and scale mismatch an armature may have
DENSITY = 1000.0  # kg / m^3, for bones without a mass of their own (about water)
RADIUS_FRACTION = 0.1  # of the bone's length, for bones without a radius of their own
DEFAULT_RANGE = (-math.pi / 2, math.pi / 2)  # rad, for bones without rotation limits
# Automatic rotor inertia, in timesteps times the joint's kd at the least: the implicit step
# adds timestep * kd to a joint's inertia that MuJoCo's contact force does not allow for
# (mjcf.py), so a light foot on a stiff joint pushes through the ground. A drawn kangaroo's
# foot at 0.002 supported * lever^2 (1 g m^2, against timestep * kd = 34 g m^2) sank 9.3 mm.
ROTOR_STEPS = 4.0
SUPPORTED_CONSTRAINTS = {"LIMIT_ROTATION"}


class RigError(ValueError):
    """An armature that cannot be a creature; the message names the bone and the problem."""


@dataclass(frozen=True)
class Rig:
    object_name: str
    creature: Creature
    channels: tuple[Channel, ...]  # in creature.links order
    scale: float = 1.0  # the armature object's uniform scale: creature metres per rig unit
    ground: float = 0.0  # armature-space z of the ground

    def channel(self, link: str) -> Channel:
        return next(c for c in self.channels if c.link == link)

    @property
    def root(self) -> Channel:
        return self.channel(self.creature.root.name)

    @property
    def joint_channels(self) -> tuple[Channel, ...]:
        return tuple(self.channel(name) for name in self.creature.joint_names)

    def in_rotation_modes(self, ob) -> Rig:
        """This rig keyed in the rotation modes ``ob``'s pose bones have now."""
        channels = tuple(replace(c, rotation_mode=ob.pose.bones[c.bone].rotation_mode)
                         for c in self.channels)
        return self if channels == self.channels else replace(self, channels=channels)

    def root_location(self, dx: float, dz: float) -> list[float]:
        """The root's pose location for a simulated root displacement (dx, dz) (m, from
        the rest pose with the simulation's ground at z = 0)."""
        return self.root.location_values(dx / self.scale, dz / self.scale + self.ground)


def typed(value: float) -> float:
    """A float32 property as the decimal it was typed as (0.95, not 0.949999988)."""
    return float(f"{value:.7g}")


def _angle(value: float) -> float:
    """A float32 angle property as typed: in degrees in the UI (90 deg is pi / 2, not
    1.57079637), else as a decimal in radians (1.2)."""
    degrees = math.degrees(value)
    if abs(degrees - round(degrees, 1)) < 1e-4:
        return math.radians(round(degrees, 1))
    return typed(value)


FALL_RULES = {"fall_pitch": ("Fall Pitch", _angle), "fall_height": ("Fall Height", typed),
              "fall_turn": ("Fall Turn", _angle)}


def _fall_rules(settings) -> dict[str, float | None]:
    """The creature's fall rules from the panel; a rule that is on needs a positive value."""
    rules = {}
    for rule, (label, value_of) in FALL_RULES.items():
        value = getattr(settings, rule)
        if not getattr(settings, f"use_{rule}"):
            rules[rule] = None
        elif not (math.isfinite(value) and value > 0):
            raise RigError(f"{label} must be a positive number, not {value!r}; turn the rule "
                           "off to allow any value")
        else:
            rules[rule] = value_of(value)
    return rules


def link_name(bone_name: str) -> str:
    """A bone name as a link name: an identifier, never one of the reserved names."""
    name = re.sub(r"\W", "_", bone_name)
    if not name or name[0].isdigit():
        name = "b_" + name
    if name in ROOT_JOINTS or name == "ground":
        name += "_"
    return name


ROLL_FIX = ("set the bone's roll so its X or Z axis lies along the plane normal +y (Edit "
            "Mode, front view: Armature > Bone Roll > Recalculate Roll > View Axis)")


def limited_axes(source, prefix: str) -> list[str]:
    return [a for a in "xyz" if getattr(source, f"{prefix}{a}")]


def _limits(pbone, channel: Channel) -> tuple[float, float] | None:
    """Joint range from a Limit Rotation constraint or IK limits on the hinge axis; a limit
    on any other axis, or one not in Local Space, is refused with the fix in the message."""
    letter = "xyz"[channel.axis] if channel.mode == "EULER" else None
    hinge = f"its hinge is its {channel.hinge_axis} axis" if letter else ""
    found = None
    for con in pbone.constraints:
        if con.type != "LIMIT_ROTATION" or con.mute:
            continue
        axes = limited_axes(con, "use_limit_")
        if not axes:
            continue
        if letter is None:
            raise RigError(f"bone {pbone.name!r}: Limit Rotation {con.name!r} cannot set a "
                           f"joint range: no axis of the bone is its hinge; {ROLL_FIX}")
        if con.owner_space != "LOCAL":
            space = con.owner_space.replace("_", " ").title()
            raise RigError(
                f"bone {pbone.name!r}: Limit Rotation {con.name!r} works in {space} Space; "
                f"set its Owner space to Local Space (a joint range is the angle from the "
                f"parent), limiting {letter.upper()} ({hinge})")
        others = [a.upper() for a in axes if a != letter]
        if others:
            raise RigError(
                f"bone {pbone.name!r}: Limit Rotation {con.name!r} limits "
                f"{', '.join(others)}, but {hinge}; limit {letter.upper()} instead")
        if found is None:
            found = getattr(con, f"min_{letter}"), getattr(con, f"max_{letter}")
    axes = limited_axes(pbone, "use_ik_limit_")
    if axes and letter is None:
        raise RigError(f"bone {pbone.name!r}: IK limits cannot set a joint range: no axis of "
                       f"the bone is its hinge; {ROLL_FIX}")
    others = [a.upper() for a in axes if a != letter]
    if others:
        raise RigError(f"bone {pbone.name!r}: its IK limits are on {', '.join(others)}, but "
                       f"{hinge}; limit {letter.upper()} instead")
    if found is None and axes:
        found = getattr(pbone, f"ik_min_{letter}"), getattr(pbone, f"ik_max_{letter}")
    if found is None:
        return None
    lo, hi = sorted((channel.sign * typed(found[0]), channel.sign * typed(found[1])))
    return (lo, hi)


def _placement(ob) -> tuple[float, float]:
    """(scale, ground z in armature space) of the armature object; refuses a tilted or
    unevenly scaled one (gravity would no longer lie in the creature's plane)."""
    _, rotation, scale = ob.matrix_world.decompose()
    up = rotation @ Vector((0.0, 0.0, 1.0))
    if up.z < 1.0 - PLACEMENT_TOLERANCE:
        raise RigError(f"armature {ob.name!r} is tilted: only its rotation about Z is "
                       "honoured; clear the X and Y rotation (the ground stays level)")
    if ob.matrix_world.determinant() <= 0.0 or max(scale) - min(scale) > (
            PLACEMENT_TOLERANCE * max(scale)):
        raise RigError(f"armature {ob.name!r} has scale {tuple(round(v, 4) for v in scale)}: "
                       "only a uniform, positive scale is honoured; apply the scale "
                       "(Ctrl A > Scale) or make it uniform")
    size = typed(sum(scale) / 3.0)
    ground_ob = ob.posecontrol.ground_object
    if ground_ob is None:
        return size, None
    top = max((ground_ob.matrix_world @ Vector(corner)).z for corner in ground_ob.bound_box)
    return size, (top - ob.matrix_world.translation.z) / size


def _check_bones(ob) -> None:
    arm = ob.data
    bones = list(arm.bones)
    if not bones:
        raise RigError(f"armature {ob.name!r} has no bones; draw at least one in front view")
    roots = [b.name for b in bones if b.parent is None]
    if len(roots) > 1:
        raise RigError(f"armature {ob.name!r} has several root bones {roots}; parent all but "
                       "one of them (a creature has one free root link)")
    y0 = bones[0].head_local.y if bones[0].parent is None else arm.bones[roots[0]].head_local.y
    for bone in bones:
        for end, point in (("head", bone.head_local), ("tail", bone.tail_local)):
            if abs(point.y - y0) > PLANE_TOLERANCE:
                raise RigError(
                    f"bone {bone.name!r} leaves the x/z plane: its {end} is at y = "
                    f"{point.y:.4g}, the root at y = {y0:.4g} (draw creatures in front view)"
                )
        if bone.length < MIN_LENGTH:
            raise RigError(f"bone {bone.name!r} is too short ({bone.length:.2g} m); links "
                           f"need at least {MIN_LENGTH * 1000:.0f} mm")
        if bone.parent is not None and not bone.use_inherit_rotation:
            raise RigError(f"bone {bone.name!r}: Inherit Rotation must be on (a link turns "
                           "with its parent)")
    for pbone in ob.pose.bones:
        for con in pbone.constraints:
            if con.type not in SUPPORTED_CONSTRAINTS:
                raise RigError(f"bone {pbone.name!r}: constraint {con.name!r} ({con.type}) is "
                               "not supported; only Limit Rotation sets joint ranges")


def _subtree(bone) -> list:
    out, frontier = [], [bone]
    while frontier:
        b = frontier.pop()
        out.append(b)
        frontier.extend(b.children)
    return out


def read_rig(ob) -> Rig:
    """The armature object ``ob`` as a creature; raises ``RigError`` naming the bone."""
    if ob is None or ob.type != "ARMATURE":
        raise RigError("select an armature: only armatures can be creatures")
    _check_bones(ob)
    settings = ob.posecontrol
    arm = ob.data
    names: dict[str, str] = {}
    for bone in arm.bones:
        name = link_name(bone.name)
        if name in names.values():
            other = next(b for b, n in names.items() if n == name)
            raise RigError(f"bones {other!r} and {bone.name!r} both become link {name!r}; "
                           "rename one")
        names[bone.name] = name

    scale, ground = _placement(ob)

    def xz(v: Vector) -> tuple[float, float]:
        return (typed(v.x * scale), typed(v.z * scale))

    # Sizes first: automatic gains depend on the masses they carry. The creature lives at
    # its size in the scene (the object's scale); custom radii are in the rig's units.
    radius, mass = {}, {}
    for bone in arm.bones:
        s = bone.posecontrol
        length = bone.length * scale
        radius[bone.name] = (typed(s.radius * scale) if s.radius > 0
                             else max(RADIUS_FRACTION * length, 0.005))
        r = radius[bone.name]
        mass[bone.name] = typed(s.mass) if s.mass > 0 else DENSITY * math.pi * r * r * (
            length + 4.0 * r / 3.0)
    total = sum(mass.values())
    lowest = min(min(b.head_local.z, b.tail_local.z) * scale - radius[b.name]
                 for b in arm.bones)
    if ground is None:  # the rest floor: the rig stands where it was drawn
        ground = lowest / scale

    links, channels = [], []
    for bone in arm.bones:
        pbone = ob.pose.bones[bone.name]
        s = bone.posecontrol
        channel = read_channel(pbone, names[bone.name])
        channels.append(channel)
        fields = dict(name=names[bone.name], parent=names[bone.parent.name] if bone.parent
                      else None, head=xz(bone.head_local), tail=xz(bone.tail_local),
                      radius=radius[bone.name], mass=mass[bone.name],
                      ground_contact_allowed=s.ground_contact == "YES")
        if bone.parent is not None:
            limits = _limits(pbone, channel)
            fields["joint_range"] = limits if limits is not None else DEFAULT_RANGE
            sub = _subtree(bone)
            carried = sum(mass[b.name] for b in sub)
            supported = max(carried, total - carried)
            lever = scale * max(max((b.head_local - bone.head_local).length,
                                    (b.tail_local - bone.head_local).length) for b in sub)
            if s.use_gains:
                fields.update(kp=typed(s.kp), kd=typed(s.kd), torque_limit=typed(s.torque_limit),
                              armature=typed(s.rotor_inertia))
            else:
                gains = pd_gains(supported, lever)
                fields.update(gains, armature=max(
                    0.002 * supported * lever * lever,
                    ROTOR_STEPS * typed(settings.timestep) * gains["kd"]))
        links.append(Link(**fields))
    rules = _fall_rules(settings)
    try:
        creature = Creature(
            settings.creature_name or ob.name,
            tuple(links),
            timestep=typed(settings.timestep),
            friction=typed(settings.friction),
            description=settings.description,
            **rules,
        )
        # "At Rest" is the core's rule, so a rig and its exported creature agree on feet.
        automatic = {names[b.name] for b in arm.bones if b.posecontrol.ground_contact == "AUTO"}
        feet = automatic & set(resting_contacts(creature))
        if feet:
            creature = replace(creature, links=tuple(
                replace(link, ground_contact_allowed=True) if link.name in feet else link
                for link in creature.links))
    except CreatureError as exc:
        bone_of = {v: k for k, v in names.items()}
        message = str(exc)
        for link, bone in bone_of.items():
            message = message.replace(f"link {link!r}", f"bone {bone!r}")
        raise RigError(message) from None
    return Rig(ob.name, creature, tuple(channels), scale, ground)


def checked_rig(ob, controller) -> Rig:
    """``ob``'s rig, refused when its joints no longer match ``controller``'s."""
    rig = read_rig(ob)
    if rig.creature.joint_names != controller.creature.joint_names:
        raise RigError(f"the rig's joints {list(rig.creature.joint_names)} no longer match "
                       f"the controller's {list(controller.creature.joint_names)}")
    return rig


def rig_changes(before: Rig, ob) -> str | None:
    """What about ``ob`` differs from the rig ``before`` was read from (None: nothing that
    matters), in the user's terms: "bone 'shin.L' was deleted". Rotation modes and the
    object's name and location may change; anything the simulation or the bake depends on
    may not."""
    try:
        now = read_rig(ob)
    except RigError as exc:
        return f"the rig can no longer be read ({exc})"
    bones_before = [c.bone for c in before.channels]
    bones_now = [c.bone for c in now.channels]
    gone = [b for b in bones_before if b not in bones_now]
    added = [b for b in bones_now if b not in bones_before]
    if len(gone) == 1 and len(added) == 1:
        return f"bone {gone[0]!r} was renamed to {added[0]!r}"
    if gone or added:
        parts = [f"bone {b!r} was deleted" for b in gone]
        parts += [f"bone {b!r} was added" for b in added]
        return ", ".join(parts)
    links_before = {c.bone: before.creature.links[i] for i, c in enumerate(before.channels)}
    for i, channel in enumerate(now.channels):
        link, old = now.creature.links[i], links_before[channel.bone]
        fields = [f for f in old.__dataclass_fields__ if getattr(old, f) != getattr(link, f)]
        old_channel = before.channel(old.name)
        if replace(channel, rotation_mode="") != replace(old_channel, rotation_mode=""):
            fields.append("roll")
        if fields:
            return f"bone {channel.bone!r} changed ({', '.join(fields)})"
    def settings(c: Creature) -> tuple:
        return c.timestep, c.friction, c.fall_pitch, c.fall_height, c.fall_turn

    if settings(now.creature) != settings(before.creature):
        return "the creature's settings (timestep, friction or fall rules) changed"
    if (now.scale, now.ground) != (before.scale, before.ground):
        return "the armature's scale or its ground changed"
    return None


def armature_poll(cls, context) -> bool:
    """An operator's poll: the active object is an armature (else a message saying so)."""
    ob = context.active_object
    if ob is None or ob.type != "ARMATURE":
        cls.poll_message_set("Select an armature (a creature drawn in front view)")
        return False
    return True


def armature_poll_with(items, message: str):
    """A poll: an armature whose ``items(ob.posecontrol)`` is not empty, else ``message``."""
    def poll(cls, context) -> bool:
        if not armature_poll(cls, context):
            return False
        if not len(items(context.active_object.posecontrol)):
            cls.poll_message_set(message)
            return False
        return True

    return poll
