"""From a recipe to a stored controller: bind the pieces, search, check, summarise.

A ``Controller`` is everything needed to re-simulate a result bit for bit: the creature,
the graph with its final poses and timings, the start, the horizon and the timestep.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from . import cost
from . import validation as v
from .backends import backend_simulator
from .creature import Creature, CreatureError, CreatureModel
from .graph import GraphError, ParameterSpace, PoseGraph, cycle_order, unwind
from .mjcf import build_model
from .objectives import (
    MEASURES,
    Objective,
    body_length,
    contact_slip,
    cycle_advance,
    distance,
    flights,
    penetration,
    spearman,
    strike_speed,
)
from .recipes import Recipe, Start
from .search import EVAL_CHUNK, Progress, SearchResult, SearchSettings, synthesize
from .trials import Simulator, Trials, diagnose_divergence
from .validation import ControllerError, FieldError

CONTROLLER_FORMAT = "posecontrol.controller/1"
HALF_STEP_TOLERANCE = 0.10  # relative distance change allowed when the timestep is halved
BLEND_SAMPLES = 17  # blends t = 0, 1/16, ..., 1 with the base: the t a family samples
BLEND_MONOTONE = 0.9  # |Spearman rho| of the measure along those blends the check asks for
BLEND_GUARD = (0.25, 0.5, 0.75)  # blends with the base each blend-checked trial also runs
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


TURNING_KINDS = ("uprightness", "getting_up")  # objectives that ask the root to turn: get up


def fall_rules_for(creature: Creature, objective: Objective) -> Creature:
    """The creature with the fall rules its objective leaves on: getting up from lying down
    turns the root a quarter turn or more, so an uprightness objective turns the turn rule
    off (lying there, and falling again once up, are still falls). An objective's
    ``pitch_margin`` moves the tilt rule that much closer to upright."""
    if objective.kind in TURNING_KINDS and creature.fall_turn is not None:
        creature = replace(creature, fall_turn=None)
    if objective.pitch_margin and creature.fall_pitch is not None:
        creature = replace(creature, fall_pitch=max(creature.fall_pitch - objective.pitch_margin,
                                                    0.0))
    return creature


def is_cyclic(graph: PoseGraph) -> bool:
    """Whether the graph's schedule, from its start state, comes round to a state again:
    a gait (or a chain into one), which must keep going past any horizon."""
    seen, name = set(), graph.start
    while name is not None and name not in seen:
        seen.add(name)
        arc = graph.arc_from(name)
        name = arc.target if arc is not None else None
    return name is not None


class Problem:
    """A creature, a graph to vary, an objective and a horizon, as ``evaluate(vectors)``."""

    def __init__(self, creature: Creature, graph: PoseGraph, objective: Objective,
                 horizon: float, start: Start = Start(), *, threads: int | None = None,  # noqa: B008
                 timestep: float | None = None, backend: str = "mujoco"):
        creature = fall_rules_for(creature, objective)
        self.creature, self.graph, self.objective = creature, graph, objective
        self.horizon, self.start = horizon, start
        self.cm = build_model(creature, timestep)
        self.space: ParameterSpace = graph.parameter_space(creature.joint_ranges)
        init = self.cm.initial_state(start.joint_vector(creature), start.pitch)
        # The reference: final trajectories, gait and blend checks. The search's trials run
        # on ``backend`` (``evaluate``), which may be MuJoCo Warp.
        self.simulator = Simulator(self.cm, threads=threads, initial_state=init)
        self.trial_simulator = self.simulator
        if backend != "mujoco":
            try:
                self.trial_simulator = backend_simulator(backend, self.cm, threads=threads,
                                                         initial_state=init)
            except BaseException:
                self.simulator.close()
                raise
        # (samples, nstate): the starts each controller is scored from (the first: the exact
        # start only, unless the recipe spreads them to score robustly).
        self._starts = np.array([self.cm.initial_state(start.joint_vector(creature), p)
                                 for p in start.pitches()]) if start.samples > 1 else None
        self._fine = None
        self._checked: dict[bytes, dict] = {}  # the search's checks, reused for the summary
        self.checks_run = 0
        self.checks_s = 0.0

    def close(self) -> None:
        self.simulator.close()
        if self.trial_simulator is not self.simulator:
            self.trial_simulator.close()

    def graphs(self, vectors: np.ndarray) -> list[PoseGraph]:
        return [self.graph.with_vector(self.space, x) for x in np.atleast_2d(vectors)]

    def simulate(self, vectors: np.ndarray, horizon: float | None = None) -> Trials:
        return self.simulator.run_graphs(self.graphs(vectors),
                                         self.horizon if horizon is None else horizon)

    def scores(self, trials: Trials, graphs: list[PoseGraph] | None = None) -> np.ndarray:
        """The objective's scores of ``trials``, run from ``graphs`` (default: the graph as
        given), whose modifiable spans are where a leap's flight must take off."""
        takeoff = None
        if self.objective.flight_from == "modifiable":
            graphs = graphs or [self.graph] * len(trials)
            takeoff = np.array([g.modifiable_span(self.horizon) for g in graphs])
        return self.objective.score(trials, self.cm.ground_allowed, takeoff)

    def evaluate(self, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        graphs = self.graphs(vectors)
        ctrl = self.simulator.controls(graphs, self.horizon)
        if self._starts is not None:
            return self._evaluate_from_starts(ctrl, graphs)
        trials = self.trial_simulator.run(ctrl, scratch=True)
        fell = trials.fell if self.objective.counts_falls else trials.diverged
        return self.scores(trials, graphs), fell

    def _evaluate_from_starts(self, ctrl: np.ndarray, graphs: list[PoseGraph]
                              ) -> tuple[np.ndarray, np.ndarray]:
        """Each controller from every start: its worst score; it fell if it fell from any."""
        samples, count = len(self._starts), len(ctrl)
        trials = self.trial_simulator.run(np.repeat(ctrl, samples, axis=0),
                                          np.tile(self._starts, (count, 1)), scratch=True)
        fell = trials.fell if self.objective.counts_falls else trials.diverged
        repeated = [g for g in graphs for _ in range(samples)]
        scores = self.scores(trials, repeated).reshape(count, samples).min(axis=1)
        return scores, fell.reshape(count, samples).any(axis=1)

    def evaluate_guarded(self, vectors: np.ndarray, origin: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """``evaluate``, with a controller counted as fallen when one of its ``BLEND_GUARD``
        blends with ``origin`` falls: a family is only usable if its in-between motions stay
        up, and a search that never sees them wanders where only its own result stands."""
        vectors = np.atleast_2d(vectors)
        ts = np.array(BLEND_GUARD)
        blends = origin[None, None, :] + ts[None, :, None] * (vectors - origin)[:, None, :]
        scores, fell = self.evaluate(np.vstack([vectors, blends.reshape(-1, vectors.shape[1])]))
        n = len(vectors)
        blend_fell = fell[n:].reshape(n, len(ts)).any(axis=1)
        return scores[:n], fell[:n] | blend_fell

    def robustness(self, vector: np.ndarray) -> dict:
        """Gait checks in one rollout call: upright for twice the horizon, and at half the
        timestep still upright with a distance within ``HALF_STEP_TOLERANCE``."""
        key = np.asarray(vector, dtype=float).tobytes()
        if key not in self._checked:
            started = time.perf_counter()
            self._checked[key] = self._robustness(vector)
            self.checks_s += time.perf_counter() - started
        return self._checked[key]

    def _robustness(self, vector: np.ndarray) -> dict:
        if self._fine is None:
            self._fine = build_model(self.creature, self.cm.model.opt.timestep / 2)
        graph = self.graphs(vector)
        dt = self.simulator.dt
        ctrl = np.concatenate([
            self.simulator.controls(graph, 2.0 * self.horizon),
            self.simulator.controls(graph, self.horizon, dt=dt / 2),
        ])
        long, fine = self.simulator.run_variants([self.cm.model, self._fine.model], ctrl)
        self.checks_run += 2
        at_horizon = np.array([int(round(self.horizon / dt))])
        base_distance = float(distance(long, at_horizon)[0])
        half_distance = float(distance(fine)[0])
        change = abs(half_distance - base_distance) / max(abs(base_distance), 1e-6)
        diverged = bool(long.diverged[0] or fine.diverged[0])
        divergence = (diagnose_divergence(long, self.cm) if long.diverged[0] else
                      diagnose_divergence(fine, self._fine))
        return {
            "horizon_s": round(2.0 * self.horizon, 6),
            "fell_2x_horizon": bool(long.fell[0]),
            "fell_at_s": _fall_time(long),
            "fell_half_step": bool(fine.fell[0]),
            "fell_half_step_at_s": _fall_time(fine),
            "half_step_distance_change": None if diverged else round(change, 4),
            "diverged": diverged,
            **({"divergence": divergence} if diverged else {}),
            "passed": bool(not long.fell[0] and not fine.fell[0] and not diverged
                           and change <= HALF_STEP_TOLERANCE),
        }

    def blend_check(self, vector: np.ndarray, origin: np.ndarray, measure: str) -> dict:
        """The family check of a derived recipe: every blend ``origin + t (vector - origin)``
        sampled at ``BLEND_SAMPLES`` t in [0, 1] stays up, and ``measure`` is monotone in t
        (|Spearman rho| at least ``BLEND_MONOTONE``), in one rollout call."""
        key = (b"blend", measure, np.asarray(vector, dtype=float).tobytes())
        if key in self._checked:
            return self._checked[key]
        started = time.perf_counter()
        ts = np.linspace(0.0, 1.0, BLEND_SAMPLES)
        vectors = origin[None, :] + ts[:, None] * (vector - origin)[None, :]
        trials = self.simulate(vectors)
        values = MEASURES[measure][0](trials)
        fell = trials.fell | trials.diverged
        rho = spearman(ts, values)
        self.checks_run += len(ts)
        self._checked[key] = {
            "blends_fell": int(fell.sum()),
            "spearman": round(rho, 4),
            "passed": bool(not fell.any() and abs(rho) >= BLEND_MONOTONE),
        }
        self.checks_s += time.perf_counter() - started
        return self._checked[key]


def _fall_time(trials: Trials) -> float | None:
    """Seconds into the trial at which it fell, None if it stayed up."""
    if not trials.fell[0]:
        return None
    return round(float(trials.times[trials.fall_frame[0]]), 4)


def gait_check(controller: Controller, *, threads: int | None = None) -> dict | None:
    """The gait check of a controller with a cyclic graph: it must stay up for twice its
    horizon, and at half the timestep stay up and go the same distance (within
    ``HALF_STEP_TOLERANCE``). None for a graph that does not cycle (a one-off motion).

    The result is plain data: ``passed``, ``horizon_s`` (the long run's length),
    ``fell_2x_horizon`` and ``fell_at_s`` (None when it stayed up), ``fell_half_step`` and
    ``fell_half_step_at_s``, ``half_step_distance_change`` (relative) and ``diverged``.
    """
    if not is_cyclic(controller.graph):
        return None
    problem = Problem(controller.creature, controller.graph, controller.objective,
                      controller.horizon, controller.start, threads=threads or 1)
    try:
        return problem.robustness(problem.space.value)
    finally:
        problem.close()


def gait_check_text(check: dict | None) -> str:
    """One line for a person: "stays up for 2× horizon ✓" or "falls at 7.3 s"."""
    if check is None:
        return "no gait check (the graph does not cycle)"
    if check["passed"]:
        return "stays up for 2× horizon ✓"
    if check["diverged"]:
        cause = check["divergence"]
        return f"diverges at {cause['at_s']} s: {cause['what']}"
    if check["fell_2x_horizon"]:
        return f"falls at {check['fell_at_s']:.1f} s"
    if check["fell_half_step"]:
        return f"falls at {check['fell_half_step_at_s']:.1f} s at half the timestep"
    return (f"distance changes {100 * check['half_step_distance_change']:.0f} % at half the "
            f"timestep")


def divergence_fields(trials: Trials, creature_model: CreatureModel, index: int = 0) -> dict:
    """Summary fields for trial ``index``: ``{"diverged": False}``, or for a diverged one
    the diagnosis and the measures nulled, since a blown-up simulation measured nothing."""
    diagnosis = diagnose_divergence(trials, creature_model, index)
    if diagnosis is None:
        return {"diverged": False}
    return {"diverged": True, "divergence": diagnosis, "score": None, "distance_m": None,
            "speed_mps": None, "energy_j": None}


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


def summarize(trials: Trials, objective: Objective, allowed: np.ndarray, *,
              creature: Creature | None = None, graph: PoseGraph | None = None) -> dict:
    """The first trial's outcome; with the creature and graph, also how it met the ground
    (see ``penetration``, ``contact_slip``, ``body_length``, ``cycle_advance``, ``flights``)."""
    d = float(distance(trials)[0])
    horizon = float(trials.times[-1])
    takeoff = None
    if objective.flight_weight and objective.flight_from == "modifiable":
        if graph is None:
            raise ValueError("a flight_from = 'modifiable' objective is scored with its graph")
        takeoff = np.array([graph.modifiable_span(horizon)])
    contact = {}
    if creature is not None and graph is not None:
        radii = np.array([link.radius for link in creature.links])
        contact = {
            "penetration_max_m": round(float(penetration(trials, radii)[0]), 4),
            "slip_m": round(float(contact_slip(trials, radii)[0]), 4),
            "strike_speed_mps": round(float(strike_speed(trials)[0]), 3),
            "body_length_m": round(body_length(creature), 4),
            "cycle_advance_m": [round(v, 4) for v in cycle_advance(trials, graph)[0]],
            "flights": flights(trials)[0],
        }
    return {
        "score": float(objective.score(trials, allowed, takeoff)[0]),
        "distance_m": round(d, 4),
        "speed_mps": round(d / horizon, 4) if horizon else 0.0,
        "fell": bool(trials.fell[0]),
        "diverged": bool(trials.diverged[0]),
        "energy_j": round(float(trials.energy[0]), 2),
        "sim_s": horizon,
        **contact,
    }


@dataclass
class Synthesis:
    controller: Controller
    trials: Trials  # the chosen controller's trajectory over the horizon
    search: SearchResult
    summary: dict
    base: Synthesis | None = None


def run_recipe(recipe: Recipe, *, seed: int | None = None, trials: int | None = None,
               threads: int | None = None, progress: Callable[[Progress], None] | None = None,
               cancel=None, backend: str = "mujoco") -> Synthesis:
    """Synthesize the recipe's controller; a derived recipe first synthesizes its base.

    ``backend`` runs the search's trials ("mujoco", or "warp": MuJoCo Warp); whatever ran
    them, the chosen controller is simulated and checked on C MuJoCo, and that is the
    result (``summary["backend_check"]`` compares the two scores)."""
    started = time.perf_counter()
    settings = recipe.search if seed is None else replace(recipe.search, seed=seed)
    if trials is not None:
        settings = scale_budget(settings, trials)

    base_result, graph = None, recipe.graph
    if recipe.base is not None:
        # A seed given for a derived recipe reseeds its base too: the derived motion is only
        # as seed-independent as the base it is built on, and must be checkable as such.
        base_result = run_recipe(recipe.base, seed=seed, threads=threads, progress=progress,
                                 cancel=cancel, backend=backend)
        graph = rebase(recipe, base_result.controller.graph)
    problem = Problem(recipe.creature, graph, recipe.objective, recipe.horizon, recipe.start,
                      threads=threads, backend=backend)
    family, to_family = problem, np.atleast_2d
    try:
        cost.check_synthesis(problem.cm, settings, recipe.horizon, problem.simulator.dt,
                             chunk=EVAL_CHUNK, checked=recipe.validate_gait, name=recipe.name)
        # The graph as given (the base's controller, or the recipe's poses, by default the
        # rest pose) competes with the random controllers: a creature that can stand has
        # a safe place for modify-and-test to climb from when every random start falls.
        start_vector = problem.space.value
        # The family a blend check tests: blends with the start in this graph, or for a
        # chain that holds its last pose (a stop), in that chain unwound on past the horizon,
        # from the base running on (see ``held_on``).
        if recipe.blend_check and base_result is not None and not is_cyclic(graph):
            base_graph = base_result.controller.graph
            running_on, _ = held_on(graph, base_graph, recipe.horizon)
            family = Problem(recipe.creature, running_on, recipe.objective,
                                 recipe.horizon, recipe.start, threads=threads)
            ranges = problem.creature.joint_ranges

            def to_family(x):
                held = [held_on(g, base_graph, recipe.horizon)[1] for g in problem.graphs(x)]
                return np.array([g.parameter_space(ranges).value for g in held]).reshape(
                    np.shape(np.atleast_2d(x))[0], -1)
        family_origin = family.space.value
        checks_of = []
        if recipe.validate_gait:
            checks_of.append(lambda x: problem.robustness(x))
        if recipe.blend_check:
            checks_of.append(lambda x: family.blend_check(to_family(x)[0], family_origin,
                                                          recipe.blend_check))
        check = (lambda x: all(c(x)["passed"] for c in checks_of)) if checks_of else None
        base_cancelled = base_result is not None and base_result.search.cancelled
        if base_cancelled:
            # Cancelled while the base ran: the best so far is the base's controller, unwound;
            # score just that one instead of failing on a search with nothing evaluated.
            settings = replace(settings, random_trials=0, local_trials=0)
        evaluate = problem.evaluate
        if recipe.blend_check:
            evaluate = lambda x: family.evaluate_guarded(to_family(x), family_origin)  # noqa: E731
        result = synthesize(problem.space, evaluate, settings, start=start_vector,
                            reject_falls=recipe.objective.falls == "reject", check=check,
                            progress=progress, cancel=None if base_cancelled else cancel)
        result.cancelled = result.cancelled or base_cancelled
        chosen = result.best
        blends = (family.blend_check(to_family(chosen.vector)[0], family_origin,
                                     recipe.blend_check) if recipe.blend_check else None)
        # Every gait is checked, gated in search or not, so that a result never hides that
        # it topples a moment after the horizon.
        checks = problem.robustness(chosen.vector) if is_cyclic(graph) else None
        final = problem.simulate(chosen.vector)
        chosen_graph = problem.graphs(chosen.vector)[0]
        summary = summarize(final, recipe.objective, problem.cm.ground_allowed,
                            creature=recipe.creature, graph=chosen_graph)
        summary.update(divergence_fields(final, problem.cm))
        controller = Controller(recipe.creature, chosen_graph,
                                recipe.horizon, recipe.start, recipe.objective, recipe.name,
                                settings.seed)
        warnings = []
        if summary["diverged"]:
            warnings.append(f"the simulation diverged at {summary['divergence']['at_s']} s: "
                            f"{summary['divergence']['what']}")
        if checks is not None and not checks["passed"]:
            warnings.append(f"the best controller fails the gait check: "
                            f"{gait_check_text(checks)}")
        backend_check = _backend_check(problem, chosen, summary["score"], final)
        if backend_check is not None and backend_check["reference_fell"] != chosen.fell:
            warnings.append(
                f"the best controller {'stayed up' if not chosen.fell else 'fell'} on "
                f"{backend_check['backend']} but {'falls' if not chosen.fell else 'stays up'} "
                f"on the C MuJoCo reference, which is the result")
        if backend_check is not None and backend_check["device"] == "cpu":
            warnings.append("the search ran on MuJoCo Warp's CPU device (no CUDA GPU here), "
                            "far slower than the mujoco backend: it pays only on a GPU")
        if blends is not None and not blends["passed"]:
            warnings.append(f"the best controller fails the blend check: {blends['blends_fell']}"
                            f" of its blends with the base fall, {recipe.blend_check} against "
                            f"the blend has Spearman rho {blends['spearman']}")
        summary = {
            "recipe": recipe.name,
            "creature": recipe.creature.name,
            **summary,
            "fall_rules": problem.creature.fall_rules,
            "gait_check": checks,
            "warnings": warnings,
            "trials": result.trials,
            "trials_generate": result.phase_trials.get("generate", 0),
            "trials_modify": result.phase_trials.get("modify", 0),
            "method": "paper" if settings.paper_exact else settings.method,
            "start_score": result.start.score if result.start else None,
            "cancelled": result.cancelled,
            "seed": settings.seed,
            **({"base_seed": base_result.summary["seed"]} if base_result is not None else {}),
            "check_trials": problem.checks_run,
            "check_s": round(problem.checks_s, 3),
            "threads": problem.simulator.threads,
            "backend": problem.trial_simulator.backend,
            **({"backend_check": backend_check} if backend_check is not None else {}),
            "timestep": float(problem.cm.model.opt.timestep),
            **({"blend_check": {"measure": recipe.blend_check, **blends}}
               if blends is not None else {}),
            "wall_s": round(time.perf_counter() - started, 3),
        }
        return Synthesis(controller, final, result, summary, base_result)
    finally:
        problem.close()
        if family is not problem:
            family.close()


def _backend_check(problem: Problem, chosen, reference: float | None,
                   final: Trials) -> dict | None:
    """How the search's backend scored the chosen controller against the C MuJoCo
    reference that re-simulated it (float32 trials part from float64 ones over time);
    None when the search ran on the reference itself."""
    sim = problem.trial_simulator
    if sim is problem.simulator:
        return None
    # "fell" as the search counted it: a fall, or for objectives that only penalize falls,
    # a blow-up.
    fell = final.fell if problem.objective.counts_falls else final.diverged
    return {
        "backend": sim.backend,
        "device": getattr(sim, "device_name", None),
        "rechecked_on": "mujoco",
        "note": f"the search ran on {sim.backend}; the trajectory, score and checks of the "
                f"best controller are C MuJoCo's",
        "search_score": float(chosen.score),
        "reference_score": reference,
        "score_difference": (None if reference is None or not np.isfinite(chosen.score)
                             else round(float(reference) - float(chosen.score), 6)),
        "search_fell": bool(chosen.fell),
        "reference_fell": bool(fell[0]),
    }


def rebase(recipe: Recipe, base_graph: PoseGraph) -> PoseGraph:
    """The derived recipe's graph rebuilt on the base recipe's synthesized graph."""
    if recipe.graph.topology != "unwound":
        return recipe.graph
    mod = [s.name for s in recipe.graph.states if s.modifiable]
    cycles = sum(1 for s in recipe.graph.states if s.name.startswith(base_graph.start + "@"))
    then = "cycle" if any(s.name == base_graph.start for s in recipe.graph.states) else "hold"
    # The base's synthesized durations become the "original" ones the derived search steps
    # from (5 % of them) and bounds against.
    synthesized = replace(base_graph, arcs=tuple(replace(a, nominal=None) for a in base_graph.arcs))
    return unwind(synthesized, cycles, mod, then=then)


def held_on(chain: PoseGraph, base: PoseGraph, horizon: float) -> tuple[PoseGraph, PoseGraph]:
    """A chain of ``base``'s cycle that holds its last pose (a stop), unwound on past
    ``horizon``, twice: with the base's values (the base gait running on, as in Figure 7A)
    and with the chain's, whose later copies all hold the chain's last pose (the same
    motion as the chain). The later copies are modifiable in both, so blending the two
    gives motions that hop on less and less; frozen at the base's values the chain itself
    would hold a pose from mid-hop and fall."""
    order = cycle_order(base)
    cycles = sum(1 for s in chain.states if s.name.startswith(order[0] + "@"))
    period = sum(base.arc_from(name).duration for name in order)
    total = max(cycles, int(np.ceil(horizon / period)) + 1)
    extra = [f"{name}@{k}" for k in range(cycles + 1, total + 1) for name in order]
    plain = replace(base, arcs=tuple(replace(a, nominal=None) for a in base.arcs))
    running_on = unwind(plain, total, [s.name for s in chain.states if s.modifiable] + extra,
                        then="hold")
    held = chain.states[-1].pose
    states = tuple(replace(s, pose=held) if s.name in extra else
                   replace(s, pose=chain.state(s.name).pose) for s in running_on.states)
    own = {(a.source, a.target): a for a in chain.arcs}
    arcs = tuple(replace(a, duration=own[a.source, a.target].duration,
                         nominal=own[a.source, a.target].nominal)
                 if (a.source, a.target) in own else a for a in running_on.arcs)
    return running_on, replace(running_on, states=states, arcs=arcs)


def scale_budget(settings: SearchSettings, trials: int) -> SearchSettings:
    """Spread a total trial budget over the two phases in the recipe's proportions."""
    total = settings.random_trials + settings.local_trials
    if trials < 1 or total == 0:
        raise ValueError(f"--trials must be a positive number, got {trials}")
    # Synthesis always tests the given graph first, as one of the generate-phase trials.
    random = max(1, round(trials * settings.random_trials / total))
    keep = min(settings.keep, random)
    return replace(settings, random_trials=random, local_trials=trials - random, keep=keep)
