"""The creature as MJCF and as a built MuJoCo model, with the ground contact it stands on.

``to_mjcf`` writes a ``Creature`` as an MJCF document (every element MuJoCo can name is
named); ``build_model`` compiles it into a ``CreatureModel``. The contact and integrator
settings below are the physics every creature shares.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco

from .creature import GROUND, Creature, CreatureModel, Link

# Ground contact. MuJoCo's default (solref 0.02 s, solimp 0.9..0.95) let Luxo's base sink
# 2.6 cm and the cheetah's feet 3.5 cm on landing, and the soft ground worked as a springboard
# that search learnt to hop on. The time constant is the shortest MuJoCo keeps stable, two
# steps (its refsafe clamp enforces that at any timestep; shorter with refsafe off bounced
# the walker 14 cm off the ground), critically damped; the impedance near 1 makes the contact
# follow that reference almost exactly, so a resting link sinks under 0.2 mm. Two things are
# left, and neither is a contact parameter (solimp, solref in its direct form or noslip did
# not change them; measured in the README, The ground):
# - the step: a link arriving at v m/s travels up to v * timestep into the ground before the
#   contact exists, so each bundled creature's timestep is sized for its impact speeds;
# - the implicit step: it treats an actuator's kd as timestep * kd of extra inertia on its
#   joint, but MuJoCo sizes the contact force for the inertia without it, so on a light link
#   with a stiff servo (the cheetah's foot at 4 ms: 0.024 kg m^2 against 0.08) the contact
#   stops it only a fraction as hard as it asks. Rotor inertia (``Link.armature``) well above
#   timestep * kd closes that gap.
# The elliptic cone with impratio 10 holds a planted foot harder than the pyramidal one
# (cheetah slip 12 % of its distance on the pyramid, 7 % on the cone, at 2-ms steps) and
# costs no more.
CONTACT_TIMECONST_STEPS = 2  # solref time constant, in timesteps: the least refsafe keeps
CONTACT_DAMPRATIO = 1.0
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
CONTACT_CONE = "elliptic"
CONTACT_IMPRATIO = 10.0  # friction-to-normal impedance ratio (elliptic cones only)
CONTACT_NOSLIP_ITERATIONS = 0
CONTACT_MARGIN = 0.0
INTEGRATOR = "implicitfast"


def _fmt(*values: float) -> str:
    """Derived geometry (offsets between points of the spec), to a micrometre."""
    return " ".join(f"{v:.6g}" for v in values)


def _exact(*values: float) -> str:
    """Values copied from the spec, written so that MuJoCo reads back the same doubles."""
    return " ".join(repr(float(v)) for v in values)


def contact_solref(timestep: float) -> tuple[float, float]:
    """Ground contact ``solref`` (time constant s, damping ratio) for a creature's timestep."""
    return (CONTACT_TIMECONST_STEPS * timestep, CONTACT_DAMPRATIO)


def to_mjcf(creature: Creature) -> str:
    """The creature as an MJCF document; every element that MuJoCo can name is named."""
    solref = _exact(*contact_solref(creature.timestep))
    root = ET.Element("mujoco", model=creature.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=_exact(creature.timestep),
        integrator=INTEGRATOR,
        cone=CONTACT_CONE,
        impratio=_exact(CONTACT_IMPRATIO),
        noslip_iterations=str(CONTACT_NOSLIP_ITERATIONS),
    )
    ET.SubElement(root, "size", memory="2M")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1280", offheight="720")
    default = ET.SubElement(root, "default")
    # Links collide with the ground only: planar legs overlap in the plane by design.
    ET.SubElement(
        default,
        "geom",
        type="capsule",
        contype="2",
        conaffinity="0",
        condim="3",
        friction=f"{_exact(creature.friction)} 0.005 0.0001",
        solref=solref,
        solimp=_exact(*CONTACT_SOLIMP),
        margin=_exact(CONTACT_MARGIN),
        rgba="0.8 0.6 0.4 1",
    )
    ET.SubElement(default, "joint", type="hinge", axis="0 1 0", damping="0.01")
    ET.SubElement(default, "site", size="0.005", rgba="1 0 0 0.5")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(
        asset,
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        rgb1="0.2 0.3 0.4",
        rgb2="0.1 0.2 0.3",
        width="512",
        height="512",
    )
    ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="20 20")

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="sun", pos="0 -5 10", dir="0 0.5 -1", directional="true")
    ET.SubElement(
        world,
        "geom",
        name=GROUND,
        type="plane",
        size="200 2 0.1",
        contype="0",
        conaffinity="2",
        material="grid",
        solref=solref,
        solimp=_exact(*CONTACT_SOLIMP),
    )
    ET.SubElement(
        world,
        "camera",
        name="side",
        mode="trackcom",
        pos="0 -6 1",
        xyaxes="1 0 0 0 0.1 1",
    )

    children: dict[str | None, list[Link]] = {}
    for link in creature.links:
        children.setdefault(link.parent, []).append(link)

    def add_body(parent_el: ET.Element, link: Link, parent_head: tuple[float, float]) -> None:
        pos = (link.head[0] - parent_head[0], 0.0, link.head[1] - parent_head[1])
        body = ET.SubElement(parent_el, "body", name=link.name, pos=_fmt(*pos))
        if link.parent is None:
            # The root moves freely in the plane: no joint damping (a drag on the whole body).
            ET.SubElement(body, "joint", name="root_x", type="slide", axis="1 0 0", damping="0")
            ET.SubElement(body, "joint", name="root_z", type="slide", axis="0 0 1", damping="0")
            ET.SubElement(body, "joint", name="root_pitch", type="hinge", axis="0 1 0",
                          damping="0")
        else:
            ET.SubElement(
                body,
                "joint",
                name=link.name,
                range=_exact(*link.joint_range),
                armature=_exact(link.armature),
            )
        dx, dz = link.tail[0] - link.head[0], link.tail[1] - link.head[1]
        ET.SubElement(
            body,
            "geom",
            name=link.name,
            fromto=_fmt(0, 0, 0, dx, 0, dz),
            size=_exact(link.radius),
            mass=_exact(link.mass),
        )
        ET.SubElement(body, "site", name=f"{link.name}_head", pos="0 0 0")
        ET.SubElement(body, "site", name=f"{link.name}_tail", pos=_fmt(dx, 0, dz))
        for child in children.get(link.name, []):
            add_body(body, child, link.head)

    add_body(world, creature.root, (0.0, 0.0))

    actuators = ET.SubElement(root, "actuator")
    for link in creature.actuated:
        ET.SubElement(
            actuators,
            "position",
            name=link.name,
            joint=link.name,
            kp=_exact(link.kp),
            kv=_exact(link.kd),
            ctrlrange=_exact(*link.joint_range),
            forcerange=_exact(-link.torque_limit, link.torque_limit),
        )

    sensors = ET.SubElement(root, "sensor")
    for link in creature.links:
        for end in ("head", "tail"):
            ET.SubElement(
                sensors,
                "framepos",
                name=f"{link.name}_{end}_pos",
                objtype="site",
                objname=f"{link.name}_{end}",
            )
    ET.SubElement(sensors, "subtreecom", name="com", body=creature.root.name)
    for link in creature.actuated:
        ET.SubElement(sensors, "actuatorfrc", name=f"{link.name}_torque", actuator=link.name)

    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def build_model(creature: Creature, timestep: float | None = None) -> CreatureModel:
    model = mujoco.MjModel.from_xml_string(to_mjcf(creature))
    if timestep is not None:
        model.opt.timestep = timestep
    return CreatureModel(creature, model)
