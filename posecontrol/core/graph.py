"""Pose-control graphs: states hold desired poses, arcs are timed transitions.

With timed transitions only, a graph is deterministic when every state has at most one
outgoing arc; a state without one is held to the end (the last pose of a linear chain).
That covers every topology of the paper: cyclic gaits, linear one-off motions, cycles
*unwound* into a chain and back, and composed graphs (a chain leading into a cycle).

A graph's searchable parameters (the angles of its modifiable states, the durations of its
modifiable arcs) flatten into one named, bounded vector (``ParameterSpace``) and back
(``PoseGraph.with_vector``): that vector is what search perturbs and what blends mix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from . import validation as v

SIDES = (("_l", "_r"), ("_L", "_R"), (".l", ".r"), (".L", ".R"))  # Blender's and ours

POSE_STEP = 0.05  # of the joint range: the paper's modify-and-test delta for angles
DURATION_STEP = 0.05  # of the original duration: the paper's delta for transition times
DURATION_BOUNDS = (0.25, 2.5)  # of the original duration, for search and blends
MAX_SEGMENTS = 100_000  # transitions scheduled within one horizon; more is a typo, not a gait
# A transition that falls within this of a simulation step happens on that step. Blender stores
# durations in single precision: a recipe's period / 3 reads back 3e-9 s late, and without the
# slack the switch slipped by a whole step and the Add menu's Luxo hopped 0.25 m, not 1.8 m.
SWITCH_SLACK = 1e-6  # s, far below any timestep


def segment_at(starts: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the segment (from ``PoseGraph.segments``) in force at each time."""
    which = np.searchsorted(np.asarray(starts), np.asarray(times) + SWITCH_SLACK, side="right")
    return np.clip(which - 1, 0, len(starts) - 1)


class GraphError(ValueError):
    """A malformed pose-control graph; the message names the state or arc."""


@dataclass(frozen=True)
class State:
    name: str
    pose: tuple[float, ...]  # rad, one per actuated joint, in the graph's joint order
    modifiable: bool = True
    # The state whose pose this one takes with left and right swapped, and whose time it
    # takes too (the arc out of it lasts as long as the arc out of that state): a
    # symmetric gait searches half the poses and timings. Not searched itself.
    mirror_of: str | None = None


@dataclass(frozen=True)
class Arc:
    source: str
    target: str
    duration: float  # s, time spent in ``source`` before moving on to ``target``
    modifiable: bool = True
    nominal: float | None = None  # s, the duration search steps and bounds refer to

    @property
    def reference(self) -> float:
        return self.nominal if self.nominal is not None else self.duration


@dataclass(frozen=True)
class PoseGraph:
    joints: tuple[str, ...]
    states: tuple[State, ...]
    arcs: tuple[Arc, ...]
    start: str
    topology: str = "digraph"  # cyclic | linear | unwound | digraph; descriptive only

    def __post_init__(self):
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(
            self,
            "states",
            tuple(replace(s, pose=tuple(float(v) for v in s.pose)) for s in self.states),
        )
        object.__setattr__(self, "arcs", tuple(self.arcs))
        self._validate()
        if any(s.mirror_of for s in self.states):
            self._derive_mirrors()

    def _validate(self) -> None:
        names = [s.name for s in self.states]
        if not names:
            raise GraphError("a pose-control graph needs at least one state")
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise GraphError(f"state names must be unique; repeated: {dupes}")
        for state in self.states:
            if len(state.pose) != len(self.joints):
                raise GraphError(
                    f"state {state.name!r} has {len(state.pose)} angles, "
                    f"the graph has {len(self.joints)} joints {list(self.joints)}"
                )
            if not np.all(np.isfinite(state.pose)):
                raise GraphError(f"state {state.name!r} has a non-finite angle")
        if self.start not in names:
            raise GraphError(f"start state {self.start!r} is not a state of the graph")
        sources = set()
        for arc in self.arcs:
            for end in (arc.source, arc.target):
                if end not in names:
                    raise GraphError(f"arc {arc.source}->{arc.target}: no state {end!r}")
            if arc.source in sources:
                raise GraphError(
                    f"state {arc.source!r} has several timed arcs out; with timed transitions "
                    "each state may lead to one next state only"
                )
            sources.add(arc.source)
            if not (np.isfinite(arc.duration) and arc.duration > 0):
                raise GraphError(
                    f"arc {arc.source}->{arc.target}: duration must be positive, "
                    f"got {arc.duration}"
                )

        for state in self.states:
            if state.mirror_of is None:
                continue
            if state.mirror_of not in names:
                raise GraphError(f"state {state.name!r} mirrors {state.mirror_of!r}, "
                                 "which is not a state of the graph")
            if self.state(state.mirror_of).mirror_of is not None:
                raise GraphError(f"state {state.name!r} mirrors {state.mirror_of!r}, which "
                                 "is itself a mirror; mirror an original state")
            if (self.arc_from(state.name) is None) != (self.arc_from(state.mirror_of) is None):
                raise GraphError(f"state {state.name!r} mirrors {state.mirror_of!r}, but only "
                                 "one of them has a timed arc out")
        if any(s.mirror_of for s in self.states):
            mirror_permutation(self.joints)  # raises when no joint has a left/right partner

    def _derive_mirrors(self) -> None:
        swap = mirror_permutation(self.joints)
        by_name = {s.name: s for s in self.states}
        states = tuple(
            replace(s, pose=tuple(float(v) for v in np.asarray(by_name[s.mirror_of].pose)[swap]),
                    modifiable=False)
            if s.mirror_of else s
            for s in self.states
        )
        arcs = []
        for arc in self.arcs:
            source = by_name[arc.source]
            if source.mirror_of:
                twin = self.arc_from(source.mirror_of)
                arc = replace(arc, duration=twin.duration, modifiable=False, nominal=twin.nominal)
            arcs.append(arc)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "arcs", tuple(arcs))

    # -- lookups ---------------------------------------------------------------------------
    def state(self, name: str) -> State:
        for state in self.states:
            if state.name == name:
                return state
        raise KeyError(f"no state {name!r}")

    def arc_from(self, name: str) -> Arc | None:
        return next((a for a in self.arcs if a.source == name), None)

    def poses(self) -> np.ndarray:
        return np.array([s.pose for s in self.states], dtype=float).reshape(
            len(self.states), len(self.joints)
        )

    # -- the schedule q_d(t) ---------------------------------------------------------------
    def segments(self, horizon: float) -> tuple[np.ndarray, list[str]]:
        """Start times and states visited from t = 0 until ``horizon``."""
        starts, visited, t, name = [], [], 0.0, self.start
        while t < horizon:
            if len(starts) >= MAX_SEGMENTS:
                raise GraphError(f"more than {MAX_SEGMENTS} transitions within {horizon:g} s: "
                                 "the durations are too short for the horizon")
            starts.append(t)
            visited.append(name)
            arc = self.arc_from(name)
            if arc is None:
                break
            t += arc.duration
            name = arc.target
        return np.array(starts), visited

    def modifiable_span(self, horizon: float) -> tuple[float, float]:
        """(start, end) s: from the first entry into a modifiable state until the schedule
        leaves the last one it visits before ``horizon``; (0, 0) when it visits none."""
        starts, visited = self.segments(horizon)
        ends = np.append(starts[1:], horizon)
        mod = {s.name for s in self.states if s.modifiable}
        hits = [i for i, name in enumerate(visited) if name in mod]
        if not hits:
            return 0.0, 0.0
        return float(starts[hits[0]]), float(ends[hits[-1]])

    def targets(self, times: np.ndarray) -> np.ndarray:
        """Desired pose at each time (s): piecewise constant, switching at each transition."""
        times = np.asarray(times, dtype=float)
        horizon = float(times.max()) + 2 * SWITCH_SLACK if times.size else 0.0
        starts, visited = self.segments(horizon)
        index = {s.name: i for i, s in enumerate(self.states)}
        poses = self.poses()[[index[n] for n in visited]]
        return poses[segment_at(starts, times)]

    # -- flattening ------------------------------------------------------------------------
    def parameter_space(self, joint_ranges: np.ndarray) -> ParameterSpace:
        joint_ranges = np.asarray(joint_ranges, dtype=float).reshape(len(self.joints), 2)
        names, lower, upper, step, value = [], [], [], [], []
        for state in self.states:
            if not state.modifiable:
                continue
            for joint, angle, (lo, hi) in zip(self.joints, state.pose, joint_ranges):
                names.append(f"pose[{state.name}].{joint}")
                lower.append(lo)
                upper.append(hi)
                step.append(POSE_STEP * (hi - lo))
                value.append(float(np.clip(angle, lo, hi)))
        for arc in self.arcs:
            if not arc.modifiable:
                continue
            ref = arc.reference
            names.append(f"time[{arc.source}->{arc.target}]")
            lower.append(DURATION_BOUNDS[0] * ref)
            upper.append(DURATION_BOUNDS[1] * ref)
            step.append(DURATION_STEP * ref)
            value.append(arc.duration)
        return ParameterSpace(tuple(names), np.array(lower), np.array(upper), np.array(step),
                              np.array(value))

    def with_vector(self, space: ParameterSpace, vector: np.ndarray) -> PoseGraph:
        """The same graph with its modifiable parameters set from ``vector`` (clipped)."""
        vector = np.asarray(vector, dtype=float)
        if vector.shape != (len(space),):
            raise GraphError(f"vector has shape {vector.shape}, the space has {len(space)}")
        vector = space.clip(vector)
        values = dict(zip(space.names, vector))
        states = []
        for state in self.states:
            if state.modifiable:
                pose = tuple(values[f"pose[{state.name}].{j}"] for j in self.joints)
                state = replace(state, pose=pose)
            states.append(state)
        arcs = []
        for arc in self.arcs:
            if arc.modifiable:
                arc = replace(
                    arc,
                    duration=values[f"time[{arc.source}->{arc.target}]"],
                    nominal=arc.reference,
                )
            arcs.append(arc)
        return replace(self, states=tuple(states), arcs=tuple(arcs))

    # -- storage ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "topology": self.topology,
            "joints": list(self.joints),
            "start": self.start,
            "states": [
                {"name": s.name, "pose": list(s.pose), "modifiable": s.modifiable,
                 **({"mirror_of": s.mirror_of} if s.mirror_of else {})}
                for s in self.states
            ],
            "arcs": [
                {
                    "source": a.source,
                    "target": a.target,
                    "duration": a.duration,
                    "modifiable": a.modifiable,
                    **({"nominal": a.nominal} if a.nominal is not None else {}),
                }
                for a in self.arcs
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping) -> PoseGraph:
        """The graph stored by ``to_dict``; raises ``FieldError`` naming the key (a stored
        value that is the wrong type, not finite, or unknown) or ``GraphError``."""
        data = v.table(data, "file")
        v.known_keys(data, {"topology", "joints", "start", "states", "arcs"}, "graph")
        joints = v.string_list(v.required(data, "joints"), "joints", unique=True)
        states = []
        for i, s in enumerate(_records(v.required(data, "states"), "states")):
            v.known_keys(s, {"name", "pose", "modifiable", "mirror_of"}, f"states[{i}]")
            name = v.string(v.required(s, "name", f"states[{i}]"), f"states[{i}].name")
            where = f"states.{name}"
            pose = v.number_list(v.required(s, "pose", where), f"{where}.pose",
                                 length=len(joints), unit="rad")
            mirror_of = s.get("mirror_of")
            states.append(State(name, pose, v.boolean(s.get("modifiable", True),
                                                      f"{where}.modifiable"),
                                None if mirror_of is None else v.string(
                                    mirror_of, f"{where}.mirror_of")))
        arcs = []
        for i, a in enumerate(_records(v.required(data, "arcs"), "arcs")):
            v.known_keys(a, {"source", "target", "duration", "modifiable", "nominal"},
                         f"arcs[{i}]")
            source = v.string(v.required(a, "source", f"arcs[{i}]"), f"arcs[{i}].source")
            target = v.string(v.required(a, "target", f"arcs[{i}]"), f"arcs[{i}].target")
            where = f"arcs.{source}->{target}"
            arcs.append(Arc(source, target,
                            v.positive(v.required(a, "duration", where), f"{where}.duration",
                                       unit="s"),
                            v.boolean(a.get("modifiable", True), f"{where}.modifiable"),
                            v.optional_number(a.get("nominal"), f"{where}.nominal", low=0.0,
                                              low_open=True, unit="s")))
        return cls(
            joints=tuple(joints),
            states=tuple(states),
            arcs=tuple(arcs),
            start=v.string(v.required(data, "start"), "start"),
            topology=v.string(data.get("topology", "digraph"), "topology"),
        )


def _records(value, key: str) -> list[dict]:
    if not isinstance(value, (list, tuple)):
        raise v.FieldError(key, f"must be a list, got {type(value).__name__}")
    return [v.table(item, f"{key}[{i}]") for i, item in enumerate(value)]


@dataclass(frozen=True)
class ParameterSpace:
    """Names, bounds and modify-and-test steps of a graph's searchable parameters."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    step: np.ndarray
    value: np.ndarray = field(repr=False)  # the graph's own values, within bounds

    def __len__(self) -> int:
        return len(self.names)

    @property
    def span(self) -> np.ndarray:
        return self.upper - self.lower

    def clip(self, vector: np.ndarray) -> np.ndarray:
        return np.clip(vector, self.lower, self.upper)

    def sample(self, rng: np.random.Generator, count: int, *, poses_only: bool = True,
               spread: float = 1.0) -> np.ndarray:
        """Random controllers: angles uniform in their ranges, or in the fraction ``spread``
        of each range around the rest pose (0); durations kept as given."""
        centre = np.clip(0.0, self.lower, self.upper)
        lower = centre + spread * (self.lower - centre)
        upper = centre + spread * (self.upper - centre)
        draws = rng.uniform(lower, upper, size=(count, len(self)))
        if poses_only:
            is_time = np.array([n.startswith("time[") for n in self.names], dtype=bool)
            draws[:, is_time] = self.value[is_time]
        return draws


# -- topologies ---------------------------------------------------------------------------

def mirror_permutation(joints: Sequence[str]) -> np.ndarray:
    """Index of each joint's left/right partner (``thigh_l`` <-> ``thigh_r``, ``Shin.L`` <->
    ``Shin.R``); a joint without a side is its own partner."""
    index = {name: i for i, name in enumerate(joints)}
    swap = np.arange(len(joints))
    for i, name in enumerate(joints):
        for left, right in SIDES:
            for a, b in ((left, right), (right, left)):
                if name.endswith(a) and name[: -len(a)] + b in index:
                    swap[i] = index[name[: -len(a)] + b]
    if np.array_equal(swap, np.arange(len(joints))):
        raise GraphError(
            f"a mirrored state needs left/right joints (names ending in _l/_r or .L/.R); "
            f"the graph has {list(joints)}")
    return swap


def _mirrors(states: Sequence[str], mirror: Mapping[str, str] | None,
             poses: Mapping | None) -> dict:
    mirror = dict(mirror or {})
    for name in mirror:
        if name not in states:
            raise GraphError(f"mirror: {name!r} is not a state of the graph {list(states)}")
        if poses is not None and name in poses:
            raise GraphError(f"state {name!r} mirrors {mirror[name]!r}: give it no pose "
                             "of its own")
    return mirror


def _pose_of(name: str, poses: Mapping[str, Sequence[float]] | None, joints) -> tuple:
    if poses is not None and name in poses:
        return tuple(poses[name])
    return (0.0,) * len(joints)


def cyclic(joints: Sequence[str], states: Sequence[str], durations: Sequence[float] | float,
           poses: Mapping[str, Sequence[float]] | None = None,
           mirror: Mapping[str, str] | None = None) -> PoseGraph:
    """A cycle s0 -> s1 -> ... -> s0; ``durations`` per arc, or a period split evenly.

    ``mirror`` maps a state to the one it mirrors ({"C": "A", "D": "B"}: C and D are A and
    B with the legs swapped, held as long as A and B); those states are not searched."""
    states = list(states)
    mirror = _mirrors(states, mirror, poses)
    if isinstance(durations, (int, float)):
        durations = [float(durations) / len(states)] * len(states)
    if len(durations) != len(states):
        raise GraphError(f"a cycle of {len(states)} states needs {len(states)} durations")
    return PoseGraph(
        joints=tuple(joints),
        states=tuple(State(n, _pose_of(n, poses, joints), mirror_of=mirror.get(n))
                     for n in states),
        arcs=tuple(
            Arc(states[i], states[(i + 1) % len(states)], float(d))
            for i, d in enumerate(durations)
        ),
        start=states[0],
        topology="cyclic",
    )


def linear(joints: Sequence[str], states: Sequence[str], durations: Sequence[float],
           poses: Mapping[str, Sequence[float]] | None = None,
           fixed: Sequence[str] = ()) -> PoseGraph:
    """A chain s0 -> ... -> s_n held in its last pose; ``fixed`` states are not searched."""
    states = list(states)
    if len(durations) != len(states) - 1:
        raise GraphError(
            f"a chain of {len(states)} states needs {len(states) - 1} durations "
            "(the last pose is held)"
        )
    return PoseGraph(
        joints=tuple(joints),
        states=tuple(
            State(n, _pose_of(n, poses, joints), modifiable=n not in fixed) for n in states
        ),
        arcs=tuple(Arc(a, b, float(d)) for a, b, d in zip(states, states[1:], durations)),
        start=states[0],
        topology="linear",
    )


def cycle_order(graph: PoseGraph) -> list[str]:
    order, name = [], graph.start
    while name not in order:
        order.append(name)
        arc = graph.arc_from(name)
        if arc is None:
            raise GraphError(f"state {name!r} ends the graph: only a cycle can be unwound")
        name = arc.target
    if name != graph.start:
        raise GraphError("only a graph that is one cycle through its start can be unwound")
    return order


def cycle_period(graph: PoseGraph) -> float:
    """Seconds once around a graph that is one cycle through its start."""
    return sum(graph.arc_from(name).duration for name in cycle_order(graph))


def unwind(graph: PoseGraph, cycles: int, modifiable: Sequence[str], *,
           then: str = "cycle") -> PoseGraph:
    """Unroll ``cycles`` turns of a cyclic graph into a chain of copies (Figure 5).

    Copies are named ``STATE@k`` for turn k = 1..cycles. After the chain the motion goes
    back into the original cycle (``then="cycle"``) or holds the chain's last pose
    (``then="hold"``). Only the copies named in ``modifiable`` are searched, with the
    durations of the arcs between two of them; everything else keeps the cycle's values.
    """
    if cycles < 1:
        raise GraphError("unwind needs at least one cycle")
    if then not in ("cycle", "hold"):
        raise GraphError(f"unwind: then must be 'cycle' or 'hold', got {then!r}")
    order = cycle_order(graph)
    chain = [f"{name}@{k}" for k in range(1, cycles + 1) for name in order]
    unknown = sorted(set(modifiable) - set(chain))
    if unknown:
        raise GraphError(f"unwind: {unknown} are not states of the chain {chain}")
    mod = set(modifiable)
    states = [
        State(copy, graph.state(copy.split("@")[0]).pose, modifiable=copy in mod)
        for copy in chain
    ]
    arcs = []
    for a, b in zip(chain, chain[1:]):
        d = graph.arc_from(a.split("@")[0]).duration
        arcs.append(Arc(a, b, d, modifiable=a in mod and b in mod))
    if then == "cycle":
        last = chain[-1].split("@")[0]
        arcs.append(Arc(chain[-1], graph.start, graph.arc_from(last).duration, modifiable=False))
        states += [replace(s, modifiable=False) for s in graph.states]
        arcs += [replace(a, modifiable=False) for a in graph.arcs]
    return PoseGraph(graph.joints, tuple(states), tuple(arcs), chain[0], topology="unwound")


def unwinding(graph: PoseGraph) -> tuple[int, list[str], str]:
    """The ``cycles``, ``modifiable`` and ``then`` that ``unwind`` made ``graph`` with."""
    if graph.topology != "unwound":
        raise GraphError(f"a {graph.topology} graph was not unwound")
    start = graph.start.split("@")[0]
    cycles = sum(1 for s in graph.states if s.name.startswith(start + "@"))
    modifiable = [s.name for s in graph.states if s.modifiable]
    return cycles, modifiable, "cycle" if any(s.name == start for s in graph.states) else "hold"
