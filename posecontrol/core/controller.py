"""A stored controller: everything needed to re-simulate a result bit for bit.

A ``Controller`` holds the creature, the graph with its final poses and timings, the start,
the objective, the horizon and the timestep; it is saved as strict JSON and read back with
every key checked. ``simulate_controller`` re-simulates one and ``gait_check`` checks its gait.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

from . import validation as v
from .creature import Creature, CreatureError
from .graph import GraphError, PoseGraph
from .objectives import Objective
from .problem import Problem, is_cyclic
from .recipes import Start
from .trials import Trials
from .validation import ControllerError, FieldError

CONTROLLER_FORMAT = "posecontrol.controller/1"
MAX_CONTROLLER_BYTES = 10_000_000  # a controller is a few kB of JSON


@dataclass(frozen=True)
class Controller:
    creature: Creature
    graph: PoseGraph
    horizon: float
    start: Start = Start()
    objective: Objective = Objective()
    recipe: str = ""
    seed: int = 0

    @property
    def timestep(self) -> float:
        return self.creature.timestep

    def to_dict(self) -> dict:
        return {
            "format": CONTROLLER_FORMAT,
            "recipe": self.recipe,
            "seed": self.seed,
            "horizon": self.horizon,
            "timestep": self.timestep,
            "start": {"pitch": self.start.pitch, "joints": dict(self.start.joints)},
            "objective": self.objective.to_dict(),
            "creature": self.creature.to_dict(),
            "graph": self.graph.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict, *, source="controller") -> Controller:
        """The controller stored by ``to_dict``; raises ``ControllerError`` naming ``source``
        (the file) and the key, for any value that is missing, unknown, of the wrong type,
        not finite or outside its range (a pose outside its joint range is refused, not
        clipped)."""
        try:
            return cls._from_dict(data)
        except FieldError as exc:
            raise ControllerError(source, exc.key, exc.problem) from None
        except CreatureError as exc:
            raise ControllerError(source, "creature", str(exc)) from None
        except GraphError as exc:
            raise ControllerError(source, "graph", str(exc)) from None

    @classmethod
    def _from_dict(cls, data) -> Controller:
        data = v.table(data, "file")
        if data.get("format") != CONTROLLER_FORMAT:
            raise FieldError("format", f"not a posecontrol controller (format "
                                       f"{data.get('format')!r}, expected {CONTROLLER_FORMAT!r})")
        v.known_keys(data, {"format", "recipe", "seed", "horizon", "timestep", "start",
                            "objective", "creature", "graph"}, "file")
        stored_creature = v.table(v.required(data, "creature"), "creature")
        stored_graph = v.table(v.required(data, "graph"), "graph")
        try:
            creature = Creature.from_dict(stored_creature)
        except FieldError as exc:
            raise exc.within("creature") from None
        try:
            graph = PoseGraph.from_dict(stored_graph)
        except FieldError as exc:
            raise exc.within("graph") from None
        if graph.joints != creature.joint_names:
            raise FieldError("graph.joints", f"{list(graph.joints)} are not the joints "
                                             f"{list(creature.joint_names)} of the creature")
        for state in graph.states:
            for joint, angle, (lo, hi) in zip(graph.joints, state.pose, creature.joint_ranges):
                if not lo <= angle <= hi:
                    raise FieldError(f"graph.states.{state.name}.pose.{joint}",
                                     f"{angle} rad is outside the joint range {lo}..{hi}")
        if "timestep" in data and v.positive(data["timestep"], "timestep") != creature.timestep:
            raise FieldError("timestep", f"{data['timestep']} differs from the creature's "
                                         f"timestep {creature.timestep}")
        start = v.table(data.get("start", {}), "start")
        v.known_keys(start, {"pitch", "joints"}, "start")
        start = Start(start.get("pitch", 0.0), v.table(start.get("joints", {}), "start.joints"))
        start.check(creature)
        objective = v.table(data.get("objective", {}), "objective")
        v.known_keys(objective, {f.name for f in fields(Objective)}, "objective")
        return cls(
            creature=creature,
            graph=graph,
            horizon=v.positive(v.required(data, "horizon"), "horizon", high=v.MAX_HORIZON,
                               unit="s"),
            start=start,
            objective=Objective(**objective),
            recipe=v.string(data.get("recipe", ""), "recipe"),
            seed=v.integer(data.get("seed", 0), "seed", high=v.MAX_SEED),
        )

    def save(self, path: str | Path) -> None:
        """Strict JSON (no NaN or Infinity, which strict readers reject)."""
        try:
            text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        except ValueError:
            raise ControllerError(path, "file", "the controller holds a non-finite number; "
                                                "nothing was written") from None
        Path(path).write_text(text)

    @classmethod
    def load(cls, path: str | Path) -> Controller:
        """Read a controller.json; raises ``ControllerError`` naming the file and the key."""
        path = Path(path)
        # NaN and Infinity parse here and are refused in from_dict, where the key is known.
        data = v.read_file(
            path, lambda data: json.loads(data.decode("utf-8")), error=ControllerError,
            kind="controller", language="JSON", decode_errors=(json.JSONDecodeError,),
            max_bytes=MAX_CONTROLLER_BYTES, folder_hint="name its controller.json",
            size_hint="a controller is a small JSON file")
        return cls.from_dict(data, source=path)


def gait_check(controller: Controller, *, threads: int | None = None) -> dict | None:
    """The gait check of a controller with a cyclic graph: it must stay up for twice its
    horizon and keep its pace (cover at least ``KEEPS_PACE`` of its first horizon's travel
    again in the second), and at half the timestep stay up and go the same distance (within
    ``HALF_STEP_TOLERANCE``). None for a graph that does not cycle (a one-off motion).

    The result is plain data: ``passed``, ``horizon_s`` (the long run's length),
    ``fell_2x_horizon`` and ``fell_at_s`` (None when it stayed up), ``fell_half_step`` and
    ``fell_half_step_at_s``, ``half_step_distance_change`` (relative), ``pace_ratio`` (the
    second horizon's travel over the first's; None for a motion that travels under
    ``PACE_MIN_TRAVEL`` body lengths, or falls) with ``keeps_pace``, and ``diverged``.
    """
    if not is_cyclic(controller.graph):
        return None
    problem = Problem(controller.creature, controller.graph, controller.objective,
                      controller.horizon, controller.start, threads=threads or 1)
    try:
        return problem.robustness(problem.space.value)
    finally:
        problem.close()


def simulate_controller(controller: Controller, *, horizon: float | None = None,
                        timestep: float | None = None, threads: int = 1) -> Trials:
    # Checked, not ``horizon or ...``: a horizon of 0 is an error, not the default.
    horizon = controller.horizon if horizon is None else v.positive(
        horizon, "horizon", high=v.MAX_HORIZON, unit="s")
    if timestep is not None:
        timestep = v.number(timestep, "timestep", low=v.MIN_TIMESTEP, high=v.MAX_TIMESTEP,
                            unit="s")
    problem = Problem(controller.creature, controller.graph, controller.objective,
                      horizon, controller.start, threads=threads, timestep=timestep)
    try:
        return problem.simulate(problem.space.value, horizon)
    finally:
        problem.close()
