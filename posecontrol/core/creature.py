"""Creatures: planar articulated figures of capsule links, pin joints and PD actuators.

A creature is plain data (``Creature``), built into a MuJoCo model by ``build_model``.
Every link is a capsule from its ``head`` (where its joint sits) to its ``tail``, given in
world x/z at the rest pose, which is the pose with every joint at zero. The root link moves
freely in the x/z plane (``root_x``, ``root_z``, ``root_pitch``); every other link hangs on
a hinge about +y at its head, driven by a position actuator whose ``kv`` makes it the paper's
PD law ``T = kp (q_d - q) - kd q_dot``, clipped to the torque limit.

Sign convention (MuJoCo's right-hand rule about +y): a positive angle turns +x towards -z and
-z towards -x, so a leg hanging down swings *backwards* for a positive hip angle.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import validation as v

ROOT_JOINTS = ("root_x", "root_z", "root_pitch")
GROUND = "ground"
# rad: the root turned this far from its start pitch is a cartwheel or a flip, on any rig.
DEFAULT_FALL_TURN = math.pi / 2
RESTING_CONTACT = 0.005  # m: a capsule this close to the rest pose's lowest point rests on it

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


class CreatureError(ValueError):
    """A creature spec that cannot be built; the message names the link and the problem."""


@dataclass(frozen=True)
class Link:
    name: str
    parent: str | None
    head: tuple[float, float]  # m, world x/z at rest; the joint axis passes through it
    tail: tuple[float, float]  # m
    radius: float  # m, capsule radius
    mass: float  # kg
    joint_range: tuple[float, float] = (-1.0, 1.0)  # rad, ignored for the root
    kp: float = 0.0  # N m / rad
    kd: float = 0.0  # N m s / rad
    torque_limit: float = 0.0  # N m
    ground_contact_allowed: bool = False  # feet / base: touching the ground is not a fall
    armature: float = 0.0  # kg m^2, rotor inertia; steadies stiff PD on light links

    @property
    def length(self) -> float:
        return math.dist(self.head, self.tail)


@dataclass(frozen=True)
class Creature:
    name: str
    links: tuple[Link, ...]
    timestep: float = 0.004  # s; see make bench for the half-timestep check
    friction: float = 1.0
    fall_pitch: float | None = None  # rad: the root tilted further than this has fallen
    fall_height: float | None = None  # m: the root's head lower than this has fallen
    # rad: the root turned further than this from its start pitch has fallen; None allows
    # any turn (an objective that asks for one, see synthesis.fall_rules_for)
    fall_turn: float | None = DEFAULT_FALL_TURN
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "links", tuple(self.links))
        validate(self)

    @property
    def root(self) -> Link:
        return next(link for link in self.links if link.parent is None)

    @property
    def actuated(self) -> tuple[Link, ...]:
        return tuple(link for link in self.links if link.parent is not None)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(link.name for link in self.actuated)

    @property
    def joint_ranges(self) -> np.ndarray:
        return np.array([link.joint_range for link in self.actuated], dtype=float)

    @property
    def ground_allowed(self) -> np.ndarray:
        """(nlinks,) bool: the links (feet, a base) whose touching the ground is no fall."""
        return np.array([link.ground_contact_allowed for link in self.links])

    @property
    def total_mass(self) -> float:
        return sum(link.mass for link in self.links)

    @property
    def fall_rules(self) -> dict:
        """The rules that make a trial a fall, by name (None: the rule is off)."""
        return {"fall_pitch": self.fall_pitch, "fall_height": self.fall_height,
                "fall_turn": self.fall_turn,
                "ground_contact_allowed": [link.name for link in self.links
                                           if link.ground_contact_allowed]}

    def link(self, name: str) -> Link:
        for candidate in self.links:
            if candidate.name == name:
                return candidate
        raise KeyError(f"creature {self.name!r} has no link {name!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Creature:
        """The creature stored by ``to_dict``; raises ``FieldError`` naming the key (a field
        that is unknown, missing or of the wrong type) or ``CreatureError``."""
        data = v.table(data, "file")
        v.known_keys(data, {f.name for f in dataclasses.fields(cls)}, "creature")
        link_fields = {f.name: f for f in dataclasses.fields(Link)}
        links = []
        for i, raw in enumerate(_list(v.required(data, "links"), "links")):
            raw = v.table(raw, f"links[{i}]")
            name = raw.get("name")
            where = f"links.{name}" if isinstance(name, str) else f"links[{i}]"
            v.known_keys(raw, link_fields, where)
            for key in ("name", "parent", "head", "tail", "radius", "mass"):
                if key not in raw:
                    raise v.FieldError(f"{where}.{key}", "missing")
            for key, value in raw.items():
                raw[key] = _link_value(key, value, f"{where}.{key}", link_fields[key].default)
            links.append(Link(**raw))
        fields = {k: value for k, value in data.items() if k != "links"}
        for key in ("timestep", "friction"):
            if key in fields:
                fields[key] = v.positive(fields[key], key)
        for key in ("fall_pitch", "fall_height"):
            if key in fields:
                fields[key] = v.optional_number(fields[key], key)
        for key in ("name", "description"):
            if key in fields:
                fields[key] = v.string(fields[key], key)
        return cls(links=tuple(links), **fields)


def _list(value, key: str) -> list:
    if not isinstance(value, (list, tuple)):
        raise v.FieldError(key, f"must be a list, got {type(value).__name__}")
    return list(value)


def _link_value(key: str, value, where: str, default):
    """One stored link field in its plain type: names are strings, points pairs of numbers,
    flags booleans and every other number finite."""
    if key == "name":
        return v.string(value, where)
    if key == "parent":
        return None if value is None else v.string(value, where)
    if key in ("head", "tail", "joint_range"):
        return v.number_list(value, where, length=2)
    if isinstance(default, bool):
        return v.boolean(value, where)
    if isinstance(default, (int, float)) or key in ("radius", "mass"):
        return v.number(value, where)
    return value  # a field this reader does not know the type of: the dataclass checks it


def validate(creature: Creature) -> None:
    names = [link.name for link in creature.links]
    if not names:
        raise CreatureError(f"creature {creature.name!r} has no links")
    seen = set()
    for name in names:
        if not name.isidentifier():
            raise CreatureError(f"link {name!r}: names must be identifiers (letters, digits, _)")
        if name in seen:
            raise CreatureError(f"link {name!r} appears twice")
        if name in ROOT_JOINTS or name == GROUND:
            raise CreatureError(f"link {name!r}: the name is reserved")
        seen.add(name)
    roots = [link.name for link in creature.links if link.parent is None]
    if len(roots) != 1:
        raise CreatureError(
            f"creature {creature.name!r} needs exactly one root link (without a parent), "
            f"found {len(roots)}: {roots}"
        )
    for link in creature.links:
        for key in ("radius", "mass", "kp", "kd", "torque_limit", "armature"):
            if not math.isfinite(getattr(link, key)):
                raise CreatureError(f"link {link.name!r}: {key} must be finite, "
                                    f"got {getattr(link, key)}")
        if not all(math.isfinite(c) for c in (*link.head, *link.tail, *link.joint_range)):
            raise CreatureError(f"link {link.name!r}: head, tail and joint range must be finite")
        if link.parent is not None and link.parent not in seen:
            raise CreatureError(f"link {link.name!r}: parent {link.parent!r} does not exist")
        if link.length < 1e-6:
            raise CreatureError(f"link {link.name!r} has zero length (head == tail)")
        if link.radius <= 0 or link.mass <= 0:
            raise CreatureError(f"link {link.name!r} needs a positive radius and mass")
        if link.parent is not None:
            lo, hi = link.joint_range
            if not lo < hi:
                raise CreatureError(f"link {link.name!r}: joint range {lo}..{hi} is empty")
            if lo > 0 or hi < 0:
                raise CreatureError(
                    f"link {link.name!r}: joint range {lo}..{hi} must include the rest pose (0)"
                )
            if link.kp <= 0 or link.kd < 0 or link.torque_limit <= 0:
                raise CreatureError(
                    f"link {link.name!r} needs kp > 0, kd >= 0 and torque_limit > 0"
                )
    # A cycle in the parent relation would leave some link unreachable from the root.
    reachable, frontier = {roots[0]}, [roots[0]]
    while frontier:
        parent = frontier.pop()
        for link in creature.links:
            if link.parent == parent and link.name not in reachable:
                reachable.add(link.name)
                frontier.append(link.name)
    if reachable != seen:
        raise CreatureError(f"links {sorted(seen - reachable)} are not connected to the root")
    for rule in ("fall_pitch", "fall_height", "fall_turn"):
        value = getattr(creature, rule)
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CreatureError(f"creature {creature.name!r}: {rule} must be a number or "
                                f"None (off), got {value!r}")
        if not (math.isfinite(value) and value > 0):
            raise CreatureError(f"creature {creature.name!r}: {rule} must be positive, "
                                f"got {value!r} (None turns the rule off)")


def resting_contacts(creature: Creature, tolerance: float = RESTING_CONTACT) -> tuple[str, ...]:
    """The links that touch the ground at the rest pose (every joint at zero, the lowest
    point on the ground): the ones a rig without marks may leave on the ground."""
    lows = {link.name: min(link.head[1], link.tail[1]) - link.radius for link in creature.links}
    lowest = min(lows.values())
    return tuple(name for name, low in lows.items() if low - lowest < tolerance)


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


@dataclass
class CreatureModel:
    """A creature built into MuJoCo, with the index arithmetic done once."""

    creature: Creature
    model: mujoco.MjModel
    nstate: int = field(init=False)
    qpos_slice: slice = field(init=False)
    qvel_slice: slice = field(init=False)
    joint_qpos: np.ndarray = field(init=False)  # qpos index of each actuated joint
    endpoint_sensor: np.ndarray = field(init=False)  # (nlinks, 2 ends, 3 xyz) sensordata index
    com_sensor: np.ndarray = field(init=False)
    torque_sensor: np.ndarray = field(init=False)
    endpoint_block: slice = field(init=False)  # the same, as slices of sensordata
    com_block: slice = field(init=False)
    torque_block: slice = field(init=False)
    radii: np.ndarray = field(init=False)  # (nlinks,) m, capsule radii
    ground_allowed: np.ndarray = field(init=False)  # (nlinks,) see Creature.ground_allowed

    def __post_init__(self):
        m = self.model
        self.nstate = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        # FULLPHYSICS is laid out by signature bit: time, qpos, qvel, ...
        self.qpos_slice = slice(1, 1 + m.nq)
        self.qvel_slice = slice(1 + m.nq, 1 + m.nq + m.nv)
        self.joint_qpos = np.array(
            [m.jnt_qposadr[m.joint(name).id] for name in self.creature.joint_names], dtype=int
        )
        ends = []
        for link in self.creature.links:
            ends.append(
                [
                    m.sensor_adr[m.sensor(f"{link.name}_{end}_pos").id] + np.arange(3)
                    for end in ("head", "tail")
                ]
            )
        self.endpoint_sensor = np.array(ends, dtype=int)
        self.com_sensor = m.sensor_adr[m.sensor("com").id] + np.arange(3)
        self.torque_sensor = np.array(
            [m.sensor_adr[m.sensor(f"{name}_torque").id] for name in self.creature.joint_names]
        )
        self.endpoint_block = _as_block(self.endpoint_sensor.ravel())
        self.com_block = _as_block(self.com_sensor)
        self.torque_block = _as_block(self.torque_sensor)
        # Read on every batch of trials: computed once here.
        self.radii = np.array([link.radius for link in self.creature.links])
        self.ground_allowed = self.creature.ground_allowed

    @property
    def root_index(self) -> int:
        return [link.parent for link in self.creature.links].index(None)


    def initial_state(
        self, joints: np.ndarray | None = None, pitch: float = 0.0, x: float = 0.0
    ) -> np.ndarray:
        """A FULLPHYSICS state at rest, its lowest point resting on the ground."""
        m = self.model
        data = mujoco.MjData(m)
        if joints is not None:
            data.qpos[self.joint_qpos] = joints
        data.qpos[m.jnt_qposadr[m.joint("root_pitch").id]] = pitch
        mujoco.mj_kinematics(m, data)
        mujoco.mj_sensorPos(m, data)
        ends = data.sensordata[self.endpoint_sensor][..., 2]  # (nlinks, 2)
        lowest = np.min(ends - self.radii[:, None])
        data.qpos[m.jnt_qposadr[m.joint("root_z").id]] -= lowest
        data.qpos[m.jnt_qposadr[m.joint("root_x").id]] = x
        mujoco.mj_forward(m, data)
        state = np.empty(self.nstate)
        mujoco.mj_getState(m, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return state


def _as_block(index: np.ndarray) -> slice:
    """A run of consecutive sensordata indices as a slice (views instead of copies)."""
    start = int(index[0])
    if not np.array_equal(index, np.arange(start, start + index.size)):
        raise AssertionError("sensors are not laid out consecutively")
    return slice(start, start + index.size)


def build_model(creature: Creature, timestep: float | None = None) -> CreatureModel:
    model = mujoco.MjModel.from_xml_string(to_mjcf(creature))
    if timestep is not None:
        model.opt.timestep = timestep
    return CreatureModel(creature, model)
