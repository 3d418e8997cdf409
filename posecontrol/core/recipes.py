"""Recipes: one TOML file per experiment, read into plain settings with errors that name the
file, the key and what is wrong.

A recipe names a creature, a graph topology, an objective and search settings. A *derived*
recipe (``base = "luxo_hop.toml"``) starts from the controller its base recipe synthesizes,
unwinds it, and searches only the parameters it marks modifiable. Its ``[base]`` table sets
keys of the base recipe for this recipe's run of it, as a sweep's ``[overrides]`` do
(``"objective.pitch_margin" = 0.25``, or ``[base.objective]`` ``pitch_margin = 0.25``); the
base file itself is unchanged. Its ``[fallback_base]`` table sets more keys of the base, for
a second base to search on where the result from the first fails its checks
(``synthesis.run_recipe``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import graph as graphs
from . import validation as v
from .creature import Creature, CreatureError
from .creatures import BUNDLED, bundled
from .objectives import MEASURES, Objective
from .search import SearchSettings
from .validation import FieldError, InputError

TOPOLOGIES = ("cyclic", "linear", "unwound")
MAX_RECIPE_BYTES = 1_000_000  # a recipe is a short text file; anything larger is not one


class RecipeError(InputError):
    """A recipe that cannot be run: the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Start:
    """How the creature is placed at t = 0 (lying down for the recovery experiments)."""

    pitch: float = 0.0  # rad, root pitch
    joints: dict = field(default_factory=dict)  # rad per actuated joint; others at 0
    # Search scores each controller from ``samples`` starts spread evenly over pitch
    # +- ``pitch_jitter`` (rad), by the worst of them, so that what it finds is no knife-edge
    # that works from one exact start only. 1: the exact start only.
    samples: int = 1
    pitch_jitter: float = 0.0

    def pitches(self) -> np.ndarray:
        """The start pitches search scores from (rad)."""
        if self.samples == 1:
            return np.array([self.pitch])
        return self.pitch + np.linspace(-self.pitch_jitter, self.pitch_jitter, self.samples)

    def __post_init__(self):
        object.__setattr__(self, "pitch", v.number(self.pitch, "start.pitch", low=-v.MAX_PITCH,
                                                   high=v.MAX_PITCH, unit="rad"))
        joints = v.table(self.joints, "start.joints")
        object.__setattr__(self, "joints", {
            name: v.number(angle, f"start.joints.{name}", unit="rad")
            for name, angle in joints.items()})
        object.__setattr__(self, "samples", v.integer(self.samples, "start.samples", low=1,
                                                      high=v.MAX_KEEP))
        object.__setattr__(self, "pitch_jitter", v.number(
            self.pitch_jitter, "start.pitch_jitter", low=0.0, high=v.MAX_PITCH, unit="rad"))
        if self.samples > 1 and self.pitch_jitter == 0:
            raise FieldError("start.pitch_jitter", "start samples > 1 needs a pitch_jitter to "
                                                   "spread them over")

    def joint_vector(self, creature: Creature) -> np.ndarray:
        return np.array([float(self.joints.get(n, 0.0)) for n in creature.joint_names])

    def check(self, creature: Creature) -> None:
        """Every joint named is the creature's and within its range (refused, not clipped)."""
        _poses({"start": self.joints}, creature, "start", "start.joints")


@dataclass(frozen=True)
class Recipe:
    name: str
    path: Path | None
    creature: Creature
    graph: graphs.PoseGraph
    objective: Objective
    search: SearchSettings
    horizon: float  # s of simulated time per trial
    start: Start = Start()
    base: Recipe | None = None
    description: str = ""
    validate_gait: bool = False  # check 2x horizon and half timestep before accepting a result
    # A family's measure (objectives.MEASURES): accept a result only if its blends with
    # the base's controller stay up and that measure is monotone along them.
    blend_check: str = ""
    # How many blends with the base each blend-checked trial also runs, evenly spaced in t
    # (3: t = 1/4, 1/2, 3/4): a trial counts as fallen when one of them falls.
    blend_guard: int = 3
    # The cyclic graph an unwound ``graph`` was made of, where no base recipe is run to make
    # it (an armature's settings): a blend check of a chain that holds its last pose (a
    # stop) blends it with this cycle running on. With a base, the base's result is used.
    unwound_from: graphs.PoseGraph | None = None
    # s of the base's synthesized cycle that run before the unwound chain's first modifiable
    # copy: where that cycle is short, more copies are unwound in front (``derived.rebase``)
    # and the horizon grows by their time, so a stop or a leap begins from the gait under
    # way rather than from its first few steps. 0: the chain as ``cycles`` unwinds it.
    run_up: float = 0.0
    # The same chain with more copies searched, for a second search from the same base when
    # no trial of the first stays up (``[graph] fallback_modifiable``): a stop from a fast
    # hop may need the landing before it too. None: no second search.
    fallback_graph: graphs.PoseGraph | None = None
    # The keys of the base recipe this recipe sets for its run of it (``[base]``), by dotted
    # name: the summary reports them, since the base's own file does not say them.
    base_overrides: Mapping[str, object] = field(default_factory=dict)
    # The base again with ``[fallback_base]``'s keys set on top of ``[base]``'s: where the
    # result from the base fails its checks, this base is synthesized and the recipe searched
    # on it, that result kept if it passes them all (a sturdier hop to leap from). None: no
    # such search.
    fallback_base: Recipe | None = None
    fallback_base_overrides: Mapping[str, object] = field(default_factory=dict)


_RECIPE_KEYS = {"name", "creature", "horizon", "base", "description", "validate_gait",
                "fall_turn", "blend_check", "blend_guard"}
_GRAPH_KEYS = {  # per topology: a key that does not apply is an error, not ignored
    "cyclic": {"topology", "states", "period", "durations", "poses", "fixed_timing", "mirror"},
    "linear": {"topology", "states", "durations", "poses", "fixed", "fixed_timing"},
    "unwound": {"topology", "cycles", "modifiable", "then", "run_up", "fallback_modifiable"},
}


def _section(data: dict, key: str, allowed) -> dict:
    value = v.table(data.get(key, {}), key)
    v.known_keys(value, allowed, key)
    return value


def _poses(raw, creature: Creature, key: str, state_key: str | None = None) -> dict:
    """{state: {joint: rad}} with missing joints at 0, checked against the joint ranges."""
    out = {}
    ranges = dict(zip(creature.joint_names, creature.joint_ranges))
    for state, joints in v.table(raw, key).items():
        where = state_key or f"{key}.{state}"
        if not isinstance(joints, dict):
            raise FieldError(where, "must be a table of joint = angle (rad), "
                                    f"got {type(joints).__name__} {joints!r}")
        unknown = sorted(set(joints) - set(ranges))
        if unknown:
            raise FieldError(where, f"unknown joints {unknown}; {creature.name} has "
                                    f"{list(creature.joint_names)}")
        pose = []
        for name in creature.joint_names:
            angle = v.number(joints.get(name, 0.0), f"{where}.{name}", unit="rad")
            lo, hi = ranges[name]
            if not lo <= angle <= hi:
                raise FieldError(f"{where}.{name}",
                                 f"{angle} rad is outside the joint range {lo}..{hi} of "
                                 f"{creature.name}'s {name}")
            pose.append(angle)
        out[state] = pose
    return out


def _read(path: Path) -> dict:
    return v.read_file(
        path, lambda data: tomllib.loads(data.decode("utf-8")), error=RecipeError,
        kind="recipe", language="TOML", decode_errors=(tomllib.TOMLDecodeError,),
        max_bytes=MAX_RECIPE_BYTES, folder_hint="name a recipe file (.toml) in it",
        size_hint=f"a recipe is a short TOML text file (at most {MAX_RECIPE_BYTES // 1000} kB)")


def load(path: str | Path, *, overrides: Mapping[str, object] | None = None,
         _chain: tuple = ()) -> Recipe:
    """The recipe at ``path``, every field checked; raises ``RecipeError`` naming the key.
    ``overrides`` sets keys before the check, by dotted name (``{"search.popsize": 16}``),
    in this recipe only (a base keeps its own)."""
    path = Path(path)
    if path.resolve() in _chain:
        raise RecipeError(path, "recipe.base", "recipes derive from each other in a loop")
    data = _read(path)
    try:
        for key, value in (overrides or {}).items():
            _override(data, key, value)
        return _build(data, path, _chain)
    except FieldError as exc:
        raise RecipeError(path, exc.key, exc.problem) from None
    except (graphs.GraphError, CreatureError) as exc:
        raise RecipeError(path, "graph", str(exc)) from None


def _override(data: dict, key: str, value) -> None:
    """``data`` with the key at dotted ``key`` set to ``value``, tables made on the way."""
    *tables, name = key.split(".")
    if not tables or not all(tables) or not name:
        raise FieldError(key, "an override names a section and a key, e.g. search.popsize")
    for i, table in enumerate(tables):
        inner = data.setdefault(table, {})
        if not isinstance(inner, dict):
            raise FieldError(".".join(tables[:i + 1]), "is a value, not a table of keys")
        data = inner
    data[name] = value


def _dotted(table: Mapping, prefix: str = ""):
    """A nested table's keys as dotted names (``{"objective": {"a": 1}}``: ``objective.a``)."""
    for key, value in table.items():
        if isinstance(value, Mapping):
            yield from _dotted(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _build(data: dict, path: Path, chain: tuple) -> Recipe:
    v.known_keys(data, {"recipe", "graph", "objective", "search", "start", "base",
                        "fallback_base"},
                 "top level")
    head = _section(data, "recipe", _RECIPE_KEYS)
    base_overrides = dict(_dotted(v.table(data.get("base", {}), "base")))
    fallback_overrides = dict(_dotted(v.table(data.get("fallback_base", {}), "fallback_base")))
    for table, keys in (("base", base_overrides), ("fallback_base", fallback_overrides)):
        if keys and "base" not in head:
            raise FieldError(table, "sets keys of the base recipe: name one with [recipe] base")

    base = fallback_base = None
    if "base" in head:
        name = v.string(head["base"], "recipe.base")
        if not (path.parent / name).is_file():
            raise FieldError("recipe.base", f"no base recipe file {name!r} in {path.parent}")
        base = _load_base(path, name, base_overrides, "base", chain)
        if fallback_overrides:
            fallback_base = _load_base(path, name, {**base_overrides, **fallback_overrides},
                                       "fallback_base", chain)
            # The searched chain is unwound from the base's states: the second base must
            # have the same ones for the recipe to be searched on it.
            states = [[s.name for s in r.graph.states] for r in (base, fallback_base)]
            if states[0] != states[1]:
                raise FieldError("fallback_base", f"changes the states of {name} "
                                 f"({states[0]} to {states[1]}): the chain is unwound from "
                                 f"them")
        creature = base.creature
    else:
        name = v.string(head.get("creature"), "recipe.creature", choices=sorted(BUNDLED))
        creature = bundled(name)

    if "fall_turn" in head:
        creature = replace(creature, fall_turn=_fall_turn(head["fall_turn"]))
    horizon = v.positive(head.get("horizon", base.horizon if base else 5.0), "recipe.horizon",
                         high=v.MAX_HORIZON, unit="s")
    graph_table = _section(data, "graph", set().union(*_GRAPH_KEYS.values()))
    g = _graph(graph_table, creature, base, horizon)
    run_up = v.number(graph_table.get("run_up", 0.0), "graph.run_up", low=0.0,
                      high=v.MAX_HORIZON, unit="s")
    fallback = None
    if "fallback_modifiable" in graph_table:
        wider = v.string_list(graph_table["fallback_modifiable"], "graph.fallback_modifiable",
                              nonempty=True, unique=True)
        try:
            fallback = fallback_chain(g, base.graph, wider)
        except graphs.GraphError as exc:
            raise FieldError("graph.fallback_modifiable", str(exc)) from None

    obj_table = _section(data, "objective", {f.name for f in fields(Objective)})
    inherited = base.objective.to_dict() if base else {}
    if obj_table.get("kind") == "cycle_speed":
        obj_table = {**obj_table, "cycle_s": fixed_period(g)}
    objective = Objective(**{**inherited, **obj_table})
    unknown = sorted(set(objective.flight_states) - {s.name for s in g.states})
    if unknown:
        raise FieldError("objective.flight_states",
                         f"{unknown} are not states of the graph {[s.name for s in g.states]}")

    search_table = _section(data, "search", {f.name for f in fields(SearchSettings)})
    search = SearchSettings(**search_table)

    start_table = _section(data, "start", {"pitch", "joints", "samples", "pitch_jitter"})
    if base is not None and not start_table:
        start = base.start
    else:
        start = Start(start_table.get("pitch", 0.0),
                      v.table(start_table.get("joints", {}), "start.joints"),
                      start_table.get("samples", 1), start_table.get("pitch_jitter", 0.0))
        start.check(creature)

    validate_gait = head.get("validate_gait", g.topology == "cyclic")
    return Recipe(
        name=v.string(head.get("name", path.stem), "recipe.name"),
        path=path,
        creature=creature,
        graph=g,
        objective=objective,
        search=search,
        horizon=horizon,
        start=start,
        base=base,
        description=v.string(head.get("description", ""), "recipe.description"),
        validate_gait=v.boolean(validate_gait, "recipe.validate_gait"),
        blend_check=_blend_check(head, base),
        blend_guard=_blend_guard(head),
        run_up=run_up,
        fallback_graph=fallback,
        base_overrides=base_overrides,
        fallback_base=fallback_base,
        fallback_base_overrides=fallback_overrides,
    )


def _load_base(path: Path, name: str, overrides: dict, table: str, chain: tuple) -> Recipe:
    """The base recipe ``name`` beside ``path`` with the keys ``table`` sets; an error in it
    names the table when those keys caused it."""
    try:
        return load(path.parent / name, overrides=overrides, _chain=chain + (path.resolve(),))
    except RecipeError as exc:
        if not overrides or exc.key == "recipe.base":
            raise
        raise FieldError(table, f"{name}, with the keys this table sets: "
                                f"[{exc.key}] {exc.problem}") from None


def fallback_chain(chain: graphs.PoseGraph, cycle: graphs.PoseGraph,
                   searched: list[str]) -> graphs.PoseGraph:
    """``chain``, unwound from ``cycle``, with the copies ``searched`` modifiable: the graph
    of a second search where no trial of the first stays up. It searches more copies, not
    others, so every copy modifiable in ``chain`` must be among them."""
    cycles, modifiable, then = graphs.unwinding(chain)
    wider = graphs.unwind(cycle, cycles, searched, then=then)
    missing = [name for name in modifiable if name not in searched]
    if missing:
        raise graphs.GraphError(f"searches again with more copies, not others: {missing} are "
                                f"modifiable but not among them")
    return wider


def _blend_check(head: dict, base: Recipe | None) -> str:
    measure = head.get("blend_check", "")
    if measure == "":
        return ""
    measure = v.string(measure, "recipe.blend_check", choices=sorted(MEASURES))
    if base is None:
        raise FieldError("recipe.blend_check",
                         "checks blends with the base's controller: name a [recipe] base")
    return measure


def _blend_guard(head: dict) -> int:
    if "blend_guard" not in head:
        return Recipe.blend_guard
    if not head.get("blend_check"):
        raise FieldError("recipe.blend_guard", "is the number of blends each trial of a "
                         "blend-checked search runs: set blend_check too")
    # At most the 15 inner t that the final check samples (problem.BLEND_SAMPLES).
    return v.integer(head["blend_guard"], "recipe.blend_guard", low=1, high=15)


def _fall_turn(value) -> float | None:
    """``fall_turn``: how far (rad) the root may turn from its start before it has fallen,
    or false for a motion that asks for any turn (a flip)."""
    if value is False:
        return None
    return v.positive(value, "recipe.fall_turn", unit="rad")


def _durations(table: dict, states: list, creature: Creature, horizon: float, cyclic: bool):
    """Arc durations (s), each at least one timestep, and few enough transitions within the
    horizon to schedule (search may shorten each to DURATION_BOUNDS[0] of its length)."""
    dt = creature.timestep
    if cyclic and "durations" in table and "period" in table:
        raise FieldError("graph", "give either period or durations, not both")
    if cyclic and "durations" not in table:
        period = v.positive(table.get("period"), "graph.period", unit="s")
        key, durations = "graph.period", [period / len(states)] * len(states)
    else:
        key = "graph.durations"
        count = len(states) if cyclic else len(states) - 1
        durations = list(v.number_list(table.get("durations", []), key, length=count,
                                       low=0.0, low_open=True, unit="s"))
    shortest = min(durations, default=math.inf)
    if shortest < dt:
        raise FieldError(key, f"a state held {shortest:g} s is shorter than one simulation "
                              f"step ({dt:g} s) of {creature.name}")
    transitions = horizon / (graphs.DURATION_BOUNDS[0] * shortest)
    if durations and transitions > graphs.MAX_SEGMENTS:
        raise FieldError(key, f"{shortest:g} s per state means up to {transitions:.3g} "
                              f"transitions in the {horizon:g} s horizon (at most "
                              f"{graphs.MAX_SEGMENTS}); lengthen it or shorten the horizon")
    return durations


def fixed_period(g: graphs.PoseGraph) -> float:
    """The period (s) of a cycle whose timing search leaves alone: what cycle_speed judges."""
    if g.topology != "cyclic":
        raise FieldError("objective.kind", "cycle_speed needs a cyclic graph")
    if any(arc.modifiable for arc in g.arcs):
        raise FieldError("objective.kind",
                         "cycle_speed judges whole cycles of the graph's period, so the period "
                         "must not change: set [graph] fixed_timing = true")
    return sum(arc.duration for arc in g.arcs)


def _graph(table: dict, creature: Creature, base: Recipe | None,
           horizon: float) -> graphs.PoseGraph:
    g = _graph_of_topology(table, creature, base, horizon)
    if v.boolean(table.get("fixed_timing", False), "graph.fixed_timing"):
        # The timing is a priori information (the paper's section 3): search only the poses.
        g = replace(g, arcs=tuple(replace(arc, modifiable=False) for arc in g.arcs))
    return g


def _graph_of_topology(table: dict, creature: Creature, base: Recipe | None,
                       horizon: float) -> graphs.PoseGraph:
    topology = v.string(table.get("topology"), "graph.topology", choices=TOPOLOGIES)
    if topology == "unwound" and base is None:
        raise FieldError("graph.topology",
                         "an unwound graph needs [recipe] base = the cyclic recipe")
    v.known_keys(table, _GRAPH_KEYS[topology], "graph")
    joints = creature.joint_names
    if topology == "unwound":
        cycles = v.integer(table.get("cycles"), "graph.cycles", low=1, high=v.MAX_CYCLES)
        modifiable = v.string_list(table.get("modifiable", []), "graph.modifiable")
        then = v.string(table.get("then", "cycle"), "graph.then", choices=("cycle", "hold"))
        # The base graph is replaced by the base recipe's synthesized controller at run
        # time; unwinding it here checks the chain and the modifiable names up front.
        return graphs.unwind(base.graph, cycles, modifiable, then=then)
    states = v.string_list(table.get("states"), "graph.states", nonempty=True, unique=True)
    poses = _poses(table.get("poses", {}), creature, "graph.poses")
    unknown = sorted(set(poses) - set(states))
    if unknown:
        raise FieldError("graph.poses", f"poses for states not in the graph: {unknown}")
    mirror = v.table(table.get("mirror", {}), "graph.mirror")
    for name, of in mirror.items():
        v.string(of, f"graph.mirror.{name}")
    durations = _durations(table, states, creature, horizon, topology == "cyclic")
    if topology == "cyclic":
        return graphs.cyclic(joints, states, durations, poses, mirror)
    fixed = v.string_list(table.get("fixed", []), "graph.fixed")
    missing = sorted(set(fixed) - set(poses))
    if missing:
        raise FieldError("graph.fixed", f"fixed states {missing} need a pose in [graph.poses]")
    return graphs.linear(joints, states, durations, poses, fixed=fixed)
