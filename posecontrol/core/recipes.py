"""Recipes: one TOML file per experiment, read into plain settings with errors that name the
file, the key and what is wrong.

A recipe names a creature, a graph topology, an objective and search settings. A *derived*
recipe (``base = "luxo_hop.toml"``) starts from the controller its base recipe synthesizes,
unwinds it, and searches only the parameters it marks modifiable.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from . import graph as graphs
from .creature import Creature
from .creatures import BUNDLED, bundled
from .objectives import Objective
from .search import SearchSettings

TOPOLOGIES = ("cyclic", "linear", "unwound")


class RecipeError(ValueError):
    """A recipe that cannot be run: the message names the file, the key and the problem."""

    def __init__(self, path, key: str, problem: str):
        self.path, self.key, self.problem = path, key, problem
        super().__init__(f"{path}: [{key}] {problem}")


@dataclass(frozen=True)
class Start:
    """How the creature is placed at t = 0 (lying down for the recovery experiments)."""

    pitch: float = 0.0  # rad, root pitch
    joints: dict = field(default_factory=dict)  # rad per actuated joint; others at 0

    def joint_vector(self, creature: Creature) -> np.ndarray:
        return np.array([float(self.joints.get(n, 0.0)) for n in creature.joint_names])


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


_GRAPH_KEYS = {"topology", "states", "period", "durations", "poses", "fixed", "cycles",
               "modifiable", "then"}


def _table(data: dict, key: str, path) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise RecipeError(path, key, f"must be a table, got {type(value).__name__}")
    return value


def _check_keys(table: dict, allowed, section: str, path) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise RecipeError(path, section, f"unknown keys {unknown}; allowed: {sorted(allowed)}")


def _check_type(value, default, key, path) -> None:
    """``value`` must be of the kind of ``default`` (a number where a number is expected)."""
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, kind = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float) or default is None:
        ok, kind = isinstance(value, (int, float)) and not isinstance(value, bool), "a number"
    else:
        ok, kind = isinstance(value, type(default)), f"a {type(default).__name__}"
    if not ok:
        raise RecipeError(path, key, f"must be {kind}, got {value!r}")


def _positive(value, key, path) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
        raise RecipeError(path, key, f"must be a positive number, got {value!r}")
    return float(value)


def _poses(raw: dict, creature: Creature, key: str, path) -> dict:
    """{state: {joint: rad}} with missing joints at 0, checked against the joint ranges."""
    out = {}
    ranges = dict(zip(creature.joint_names, creature.joint_ranges))
    for state, joints in raw.items():
        if not isinstance(joints, dict):
            raise RecipeError(path, f"{key}.{state}", "must be a table of joint = angle (rad)")
        unknown = sorted(set(joints) - set(ranges))
        if unknown:
            raise RecipeError(path, f"{key}.{state}",
                              f"unknown joints {unknown}; {creature.name} has "
                              f"{list(creature.joint_names)}")
        pose = []
        for name in creature.joint_names:
            angle = float(joints.get(name, 0.0))
            lo, hi = ranges[name]
            if not lo <= angle <= hi:
                raise RecipeError(path, f"{key}.{state}.{name}",
                                  f"{angle} rad is outside the joint range {lo}..{hi}")
            pose.append(angle)
        out[state] = pose
    return out


def load(path: str | Path, *, _chain: tuple = ()) -> Recipe:
    path = Path(path)
    if path.resolve() in _chain:
        raise RecipeError(path, "recipe.base", "recipes derive from each other in a loop")
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise RecipeError(path, "file", "no such recipe file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RecipeError(path, "file", f"not valid TOML: {exc}") from None
    _check_keys(data, {"recipe", "graph", "objective", "search", "start"}, "top level", path)
    head = _table(data, "recipe", path)
    _check_keys(head, {"name", "creature", "horizon", "base", "description", "validate_gait",
                       "fall_turn"}, "recipe", path)

    base = None
    if "base" in head:
        if not isinstance(head["base"], str) or not (path.parent / head["base"]).is_file():
            raise RecipeError(path, "recipe.base",
                              f"no base recipe file {head['base']!r} in {path.parent}")
        base = load(path.parent / head["base"], _chain=_chain + (path.resolve(),))
        creature = base.creature
    else:
        name = head.get("creature")
        if name not in BUNDLED:
            raise RecipeError(path, "recipe.creature",
                              f"must be one of {sorted(BUNDLED)}, got {name!r}")
        creature = bundled(name)

    if "fall_turn" in head:
        creature = replace(creature, fall_turn=_fall_turn(head["fall_turn"], path))
    horizon = _positive(head.get("horizon", base.horizon if base else 5.0), "recipe.horizon",
                        path)
    g = _graph(_table(data, "graph", path), creature, base, path)

    obj_table = _table(data, "objective", path)
    inherited = base.objective.to_dict() if base else {}
    try:
        objective = Objective(**{**inherited, **obj_table})
    except TypeError as exc:
        raise RecipeError(path, "objective", str(exc)) from None
    except ValueError as exc:
        raise RecipeError(path, "objective", str(exc)) from None

    search_table = _table(data, "search", path)
    allowed = {f.name for f in fields(SearchSettings)}
    _check_keys(search_table, allowed, "search", path)
    for f in fields(SearchSettings):
        if f.name in search_table:
            _check_type(search_table[f.name], f.default, f"search.{f.name}", path)
    try:
        search = SearchSettings(**search_table)
    except ValueError as exc:
        raise RecipeError(path, "search", str(exc)) from None

    start_table = _table(data, "start", path)
    _check_keys(start_table, {"pitch", "joints"}, "start", path)
    start_joints = _poses({"start": start_table.get("joints", {})}, creature, "start", path)
    start = Start(float(start_table.get("pitch", 0.0)),
                  dict(zip(creature.joint_names, start_joints["start"])))
    if base is not None and not start_table:
        start = base.start

    return Recipe(
        name=head.get("name", path.stem),
        path=path,
        creature=creature,
        graph=g,
        objective=objective,
        search=search,
        horizon=horizon,
        start=start,
        base=base,
        description=head.get("description", ""),
        validate_gait=bool(head.get("validate_gait", g.topology == "cyclic")),
    )


def _fall_turn(value, path) -> float | None:
    """``fall_turn``: how far (rad) the root may turn from its start before it has fallen,
    or false for a motion that asks for any turn (a flip)."""
    if value is False:
        return None
    return _positive(value, "recipe.fall_turn", path)


def _graph(table: dict, creature: Creature, base: Recipe | None, path) -> graphs.PoseGraph:
    _check_keys(table, _GRAPH_KEYS, "graph", path)
    topology = table.get("topology")
    if topology not in TOPOLOGIES:
        raise RecipeError(path, "graph.topology", f"must be one of {TOPOLOGIES}, got {topology!r}")
    joints = creature.joint_names
    try:
        if topology == "unwound":
            if base is None:
                raise RecipeError(path, "graph.topology",
                                  "an unwound graph needs [recipe] base = the cyclic recipe")
            cycles = table.get("cycles")
            if not isinstance(cycles, int) or cycles < 1:
                raise RecipeError(path, "graph.cycles",
                                  f"must be a positive integer, got {cycles!r}")
            # The base graph is replaced by the base recipe's synthesized controller at run
            # time; unwinding it here checks the chain and the modifiable names up front.
            return graphs.unwind(base.graph, cycles, list(table.get("modifiable", [])),
                                 then=table.get("then", "cycle"))
        states = table.get("states")
        if not (isinstance(states, list) and states
                and all(isinstance(s, str) for s in states)):
            raise RecipeError(path, "graph.states", "must be a non-empty list of state names")
        poses = _poses(table.get("poses", {}), creature, "graph.poses", path)
        unknown = sorted(set(poses) - set(states))
        if unknown:
            raise RecipeError(path, "graph.poses", f"poses for states not in the graph: {unknown}")
        if topology == "cyclic":
            if "durations" in table:
                durations = [_positive(d, "graph.durations", path) for d in table["durations"]]
            else:
                durations = _positive(table.get("period"), "graph.period", path)
            return graphs.cyclic(joints, states, durations, poses)
        durations = [_positive(d, "graph.durations", path) for d in table.get("durations", [])]
        fixed = table.get("fixed", [])
        missing = sorted(set(fixed) - set(poses))
        if missing:
            raise RecipeError(path, "graph.fixed",
                              f"fixed states {missing} need a pose in [graph.poses]")
        return graphs.linear(joints, states, durations, poses, fixed=fixed)
    except graphs.GraphError as exc:
        raise RecipeError(path, "graph", str(exc)) from None
