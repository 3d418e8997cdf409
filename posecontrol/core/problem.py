"""A synthesis problem: a creature, a graph to vary, an objective and a horizon, scored
as ``Problem.evaluate(vectors)`` by forward simulation, and the checks a result must pass:
the gait check (upright for twice the horizon and keeping its pace, the same at half the
timestep) and the blend check of a derived recipe's family.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .backends import backend_simulator
from .creature import Creature
from .graph import ParameterSpace, PoseGraph
from .measurements import body_length
from .mjcf import build_model
from .objectives import MEASURES, Objective, distance, spearman
from .recipes import Start
from .trials import Simulator, Trials, diagnose_divergence, fall_cause

HALF_STEP_TOLERANCE = 0.10  # relative distance change allowed when the timestep is halved
# The share of its first horizon's travel a gait must cover again in the second: a gait that
# stays up but comes to a halt or turns back past the horizon (a Luxo leap searched with
# falls counted hopped backwards from 4.2 s on, 2026-12-24) is not the gait it looked like.
KEEPS_PACE = 0.5
# Below this travel over the horizon, in body lengths, a motion has no pace to keep: it
# stands or sways in place.
PACE_MIN_TRAVEL = 0.25
BLEND_SAMPLES = 17  # blends t = 0, 1/16, ..., 1 with the base: the t a family samples
BLEND_MONOTONE = 0.9  # |Spearman rho| of the measure along those blends the check asks for
BLEND_GUARD = (0.25, 0.5, 0.75)  # blends with the base each blend-checked trial also runs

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
        windows = (self.objective.windows(graphs or [self.graph] * len(trials), self.horizon)
                   if self.objective.needs_graph else {})
        return self.objective.score(trials, self.cm.ground_allowed, **windows)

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

    def evaluate_guarded(self, vectors: np.ndarray, origin: np.ndarray,
                         guard=BLEND_GUARD) -> tuple[np.ndarray, np.ndarray]:
        """``evaluate``, with a controller counted as fallen when one of its blends with
        ``origin`` at the t in ``guard`` falls: a family is only usable if its in-between
        motions stay up, and a search that never sees them wanders where only its own result
        stands. The second array counts the falls, the controller's own and its blends'
        (0: all stand), so that the search ranks fewer falls first (``search.Evaluate``)."""
        vectors = np.atleast_2d(vectors)
        ts = np.asarray(guard, dtype=float)
        blends = origin[None, None, :] + ts[None, :, None] * (vectors - origin)[:, None, :]
        scores, fell = self.evaluate(np.vstack([vectors, blends.reshape(-1, vectors.shape[1])]))
        n = len(vectors)
        blend_falls = fell[n:].reshape(n, len(ts)).sum(axis=1)
        return scores[:n], fell[:n].astype(int) + blend_falls

    def robustness(self, vector: np.ndarray) -> dict:
        """Gait checks in one rollout call: upright for twice the horizon and covering at
        least ``KEEPS_PACE`` of its first horizon's travel again in the second, and at half
        the timestep still upright with a distance within ``HALF_STEP_TOLERANCE``."""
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
        stays_up = bool(not long.fell[0] and not fine.fell[0] and not diverged
                        and change <= HALF_STEP_TOLERANCE)
        pace = None if diverged else self._pace(long, at_horizon[0])
        keeps_pace = pace is None or pace >= KEEPS_PACE
        divergence = (diagnose_divergence(long, self.cm) if long.diverged[0] else
                      diagnose_divergence(fine, self._fine))
        # The first fall's cause: the long run's, else the fine one's (same rules).
        cause = fall_cause(self.cm.creature, long) or fall_cause(self.cm.creature, fine)
        return {
            "horizon_s": round(2.0 * self.horizon, 6),
            "fell_2x_horizon": bool(long.fell[0]),
            "fell_at_s": _fall_time(long),
            "fell_half_step": bool(fine.fell[0]),
            "fell_half_step_at_s": _fall_time(fine),
            "half_step_distance_change": None if diverged else round(change, 4),
            "pace_ratio": None if pace is None else round(pace, 3),
            "keeps_pace": keeps_pace,
            "diverged": diverged,
            **({"divergence": divergence} if diverged else {}),
            **({"fall_cause": cause} if cause else {}),
            "stays_up": stays_up,
            "passed": stays_up and keeps_pace,
        }

    def _pace(self, long: Trials, at_horizon: int) -> float | None:
        """The long run's travel over its second horizon over its first; None for a motion
        that travels less than ``PACE_MIN_TRAVEL`` body lengths in its first, or that fell
        (a fall is reported as one)."""
        if long.fell[0]:
            return None
        first = float(distance(long, np.array([at_horizon]))[0])
        if first < PACE_MIN_TRAVEL * body_length(self.creature):
            return None
        return (float(distance(long)[0]) - first) / first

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


def blend_check_text(check: dict) -> str:
    """One line for a person: "17 blends stand, leap monotone (rho 1.00) ✓" or what fails."""
    measure = check["measure"].replace("_", " ")
    fell, rho = check["blends_fell"], check["spearman"]
    stand = (f"{BLEND_SAMPLES} blends stand" if not fell
             else f"{fell} of {BLEND_SAMPLES} blends fall")
    monotone = abs(rho) >= BLEND_MONOTONE
    along = (f"{measure} monotone (rho {rho:.2f})" if monotone
             else f"{measure} not monotone (rho {rho:.2f}, needs {BLEND_MONOTONE:g})")
    return f"{stand}, {along}" + (" ✓" if check["passed"] else "")


def gait_check_text(check: dict | None) -> str:
    """One line for a person: "stays up for 2× horizon ✓", "falls at 7.3 s: the root
    tilted more than 69°" or "stays up, but slows to 30 % of its pace past the horizon"."""
    if check is None:
        return "no gait check (the graph does not cycle)"
    if check["passed"]:
        return "stays up for 2× horizon ✓"
    if check["diverged"]:
        cause = check["divergence"]
        return f"diverges at {cause['at_s']} s: {cause['what']}"
    why = f": {check['fall_cause']}" if check.get("fall_cause") else ""
    if check["fell_2x_horizon"]:
        return f"falls at {check['fell_at_s']:.1f} s{why}"
    if check["fell_half_step"]:
        return f"falls at {check['fell_half_step_at_s']:.1f} s at half the timestep{why}"
    if check["half_step_distance_change"] > HALF_STEP_TOLERANCE:
        return (f"distance changes {100 * check['half_step_distance_change']:.0f} % at half "
                f"the timestep")
    pace = check["pace_ratio"]
    if pace < 0:
        return "stays up, but travels backwards past the horizon"
    return (f"stays up, but slows to {100 * pace:.0f} % of its pace past the horizon "
            f"(needs {100 * KEEPS_PACE:.0f} %)")
