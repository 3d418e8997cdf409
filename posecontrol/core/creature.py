"""Creatures: planar articulated figures of capsule links, pin joints and PD actuators.

A creature is plain data (``Creature``), built into a MuJoCo model (``CreatureModel``) by
``mjcf.build_model``.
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
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import validation as v

ROOT_JOINTS = ("root_x", "root_z", "root_pitch")
GROUND = "ground"
# rad: the root turned this far from its start pitch is a cartwheel or a flip, on any rig.
DEFAULT_FALL_TURN = math.pi / 2
RESTING_CONTACT = 0.005  # m: a capsule this close to the rest pose's lowest point rests on it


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
    # any turn (an objective that asks for one, see problem.fall_rules_for)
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
