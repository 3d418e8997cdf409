"""Motion families: one abstract value (a speed, a leap size, a stopping distance) -> a controller.

From a nominal controller and an optimized one of the same graph (hop -> leap, fast hop ->
stop, nominal gait -> fast gait) the family is the line of blends
``P(t) = t P_optimized + (1 - t) P_nominal``, t = 0 the nominal, t = 1 the optimized
controller (the paper writes ``k = 1 - t``). Nothing says the measured value is monotone in t
(section 4), so the family is first *sampled* on a grid of t in one batched rollout, the
request is bracketed on that curve and then refined by batched secant + multisection steps.
A request outside the values the sampled controllers reach (standing ones only) is refused with
``FamilyRangeError``, which says what range is reachable.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .blend import ControllerSpace
from .controller import Controller
from .derived import held_on, rebase
from .graph import PoseGraph
from .objectives import MEASURES, Objective, spearman
from .problem import Problem, is_cyclic
from .recipes import Recipe
from .search import SearchSettings, synthesize
from .synthesis import Synthesis
from .trials import Trials
from .variations import STEPS, Similarity, sensitivity

GRID = 17  # t values sampled in the first batched rollout
ROUND = 4  # t values simulated together in each refinement round
ROUNDS = 6  # refinement rounds at most
TOLERANCE = 0.02  # default tolerance, as a fraction of |value(1) - value(0)|


class FamilyRangeError(ValueError):
    """A requested value the family does not reach; ``reachable`` is (low, high)."""

    def __init__(self, family: str, measure: str, unit: str, target: float,
                 reachable: tuple[float, float]):
        self.target, self.reachable = target, reachable
        super().__init__(
            f"family {family!r}: {measure} {target:g} {unit} is outside what it reaches, "
            f"{reachable[0]:.4g}..{reachable[1]:.4g} {unit} (standing blends, t in [0, 1])")


@dataclass(frozen=True)
class FamilyCurve:
    t: np.ndarray  # (n,) blend amounts, 0 nominal .. 1 optimized
    values: np.ndarray  # (n,) measured value
    fell: np.ndarray  # (n,) bool

    def monotonicity(self) -> dict:
        """How monotone the value is along t, over the standing samples.

        ``monotone_fraction``: the share of consecutive steps going the way of the whole
        family (value(1) - value(0)); ``spearman``: rank correlation of t and value.
        """
        ok = ~self.fell
        t, v = self.t[ok], self.values[ok]
        if len(v) < 2:
            return {"monotone_fraction": 0.0, "spearman": 0.0, "standing": int(ok.sum()),
                    "samples": len(self.t)}
        trend = np.sign(v[-1] - v[0]) or 1.0
        steps = np.diff(v) * trend
        return {
            "monotone_fraction": round(float(np.mean(steps >= 0)), 4),
            "spearman": round(float(spearman(t, v)), 4),
            "standing": int(ok.sum()),
            "samples": len(self.t),
        }

    def to_dict(self) -> dict:
        return {"t": self.t.round(6).tolist(), "values": self.values.round(6).tolist(),
                "fell": self.fell.tolist()}


@dataclass
class FamilySolution:
    target: float
    t: float  # blend amount: P = t P_optimized + (1 - t) P_nominal
    value: float  # the value the chosen controller reaches
    fell: bool
    controller: Controller
    trials: Trials  # its simulated motion
    simulations: int  # trials run for this request, the shared curve excluded
    within_tolerance: bool
    tolerance: float

    def summary(self, unit: str) -> dict:
        return {"target": self.target, "t": round(self.t, 6), "k": round(1.0 - self.t, 6),
                "value": round(self.value, 4), "unit": unit, "fell": self.fell,
                "error": round(self.value - self.target, 4), "tolerance": self.tolerance,
                "within_tolerance": self.within_tolerance, "simulations": self.simulations}


@dataclass
class Family:
    """The blends between ``nominal`` (t = 0) and ``optimized`` (t = 1), measured by ``measure``.

    Keeps one simulator and the sampled curve, so repeated requests (a slider, a keyframed
    value) only pay for their refinement rollouts. Call ``close()`` when done.
    """

    name: str
    nominal: Controller
    optimized: Controller
    measure: str = "speed"
    threads: int | None = 1
    grid: int = GRID
    _space: ControllerSpace = field(init=False, repr=False)
    _curve: FamilyCurve | None = field(init=False, default=None, repr=False)

    def __post_init__(self):
        if self.measure not in MEASURES:
            raise ValueError(f"family measure must be one of {sorted(MEASURES)}, "
                             f"got {self.measure!r}")
        self._space = ControllerSpace(self.optimized, threads=self.threads)
        self._ends = np.array([self._space.vector(self.nominal),
                               self._space.vector(self.optimized)])

    @property
    def unit(self) -> str:
        return MEASURES[self.measure][1]

    def close(self) -> None:
        self._space.close()

    @property
    def space(self) -> ControllerSpace:
        """The controller space the blends are simulated in (its simulator included)."""
        return self._space

    def clone(self) -> Family:
        """The same family (ends, sampled curve) with a simulator of its own: simulators are
        not thread-safe, so a worker thread gets a clone instead of sharing a cached family."""
        other = Family(self.name, self.nominal, self.optimized, self.measure,
                       threads=self.threads, grid=self.grid)
        other._curve = self._curve
        return other

    def controller_at(self, t: float) -> Controller:
        """The blend ``t P_optimized + (1 - t) P_nominal`` (t = 0, 1 give the ends exactly)."""
        t = float(t)
        return self._space.combine([self.nominal, self.optimized], [1.0 - t, t],
                                   recipe=f"{self.name}@t={t:.4g}").controller

    def evaluate(self, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray, Trials]:
        """Measured values, falls and motions of the blends at ``ts``, in one rollout."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        trials = self._space.simulate([self.controller_at(t) for t in ts])
        fn = MEASURES[self.measure][0]
        return fn(trials), trials.fell | trials.diverged, trials

    def curve(self) -> FamilyCurve:
        if self._curve is None:
            ts = np.linspace(0.0, 1.0, self.grid)
            values, fell, _ = self.evaluate(ts)
            self._curve = FamilyCurve(ts, values, fell)
        return self._curve

    def reachable(self) -> tuple[float, float]:
        c = self.curve()
        v = c.values[~c.fell]
        if not len(v):
            raise ValueError(f"family {self.name!r}: every sampled blend falls")
        return float(v.min()), float(v.max())

    def default_tolerance(self) -> float:
        c = self.curve()
        return max(TOLERANCE * abs(float(c.values[-1] - c.values[0])), 1e-3)

    def solve(self, target: float, *, tolerance: float | None = None, strict: bool = True
              ) -> FamilySolution:
        """The blend whose motion reaches ``target`` within ``tolerance``.

        The request is bracketed on the sampled curve (the bracket nearest the nominal when
        the curve is not monotone) and refined by rounds of ``ROUND`` simulations at once:
        the secant point plus evenly spaced points in the bracket. Outside the reachable
        range: ``FamilyRangeError`` when ``strict``, else the closest sampled blend, flagged.
        """
        target = float(target)
        tol = self.default_tolerance() if tolerance is None else float(tolerance)
        curve = self.curve()
        lo, hi = self.reachable()
        ts, vs = list(curve.t), list(curve.values)
        fell = list(curve.fell)
        simulations = 0
        if not (lo - tol <= target <= hi + tol):
            if strict:
                raise FamilyRangeError(self.name, self.measure, self.unit, target, (lo, hi))
        else:
            for _ in range(ROUNDS):
                best = _closest(ts, vs, fell, target)
                if abs(vs[best] - target) <= tol:
                    break
                bracket = _bracket(ts, vs, fell, target)
                if bracket is None:
                    break
                (ta, va), (tb, vb) = bracket
                secant = ta + (target - va) * (tb - ta) / (vb - va) if vb != va else 0.5 * (ta + tb)
                probe = np.concatenate([[np.clip(secant, ta, tb)],
                                        np.linspace(ta, tb, ROUND + 1)[1:-1]])
                values, falls, _ = self.evaluate(probe)
                simulations += len(probe)
                ts += list(probe)
                vs += list(values)
                fell += list(falls)
        best = _closest(ts, vs, fell, target)
        t = float(ts[best])
        values, falls, trials = self.evaluate([t])
        simulations += 1
        value = float(values[0])
        return FamilySolution(target, t, value, bool(falls[0]), self.controller_at(t),
                              trials, simulations, abs(value - target) <= tol, tol)

    def summary(self) -> dict:
        c = self.curve()
        lo, hi = self.reachable()
        return {"family": self.name, "measure": self.measure, "unit": self.unit,
                "nominal_value": round(float(c.values[0]), 4),
                "optimized_value": round(float(c.values[-1]), 4),
                "reachable": [round(lo, 4), round(hi, 4)],
                "monotonicity": c.monotonicity(), "curve": c.to_dict()}


def _closest(ts, vs, fell, target) -> int:
    order = np.argsort(ts, kind="stable")
    standing = [i for i in order if not fell[i]] or list(order)
    return min(standing, key=lambda i: (abs(vs[i] - target), ts[i]))


def _bracket(ts, vs, fell, target):
    """The pair of t-adjacent standing samples straddling ``target``, the one nearest t = 0."""
    pts = sorted((t, v) for t, v, f in zip(ts, vs, fell) if not f)
    for (ta, va), (tb, vb) in zip(pts, pts[1:]):
        if min(va, vb) <= target <= max(va, vb) and tb > ta:
            return (ta, va), (tb, vb)
    return None


# -- where the two ends come from ----------------------------------------------------------

def nominal_in_derived_graph(recipe: Recipe, synthesis: Synthesis) -> Controller:
    """The base recipe's controller expressed in the derived recipe's (unwound) graph.

    The derived graph is the base's synthesized graph unwound: its own values are the base
    controller's, so it is the nominal end of the family (the "original" graph of Figure 6D).
    """
    if synthesis.base is None or recipe.base is None:
        raise ValueError(f"recipe {recipe.name!r} has no base recipe: name the nominal and "
                         "optimized controllers instead")
    graph: PoseGraph = rebase(recipe, synthesis.base.controller.graph)
    opt = synthesis.controller
    return replace(opt, graph=graph, recipe=f"{recipe.base.name} (in {recipe.name}'s graph)",
                   seed=synthesis.base.controller.seed)


def derived_ends(recipe: Recipe, synthesis: Synthesis) -> tuple[Controller, Controller]:
    """A derived recipe's family ends: its base's controller (t = 0) and its own (t = 1).

    For a chain that holds its last pose (a stop) both are expressed in the chain unwound on
    past the horizon (``derived.held_on``): the nominal is the base gait running on (the
    paper's Figure 7A, where frozen in the chain it would hold a pose from mid-hop and
    fall), the optimized end holds its last pose in every later copy, as the stop does.
    """
    nominal = _creature_falls(nominal_in_derived_graph(recipe, synthesis))
    stop = _creature_falls(synthesis.controller)
    if is_cyclic(stop.graph):
        return nominal, stop
    running_on, held = held_on(stop.graph, synthesis.base.controller.graph, stop.horizon)
    return replace(nominal, graph=running_on), replace(stop, graph=held)


def _creature_falls(controller: Controller) -> Controller:
    """The controller judged by its creature's own fall rules: an objective's pitch_margin
    is a device of the search that found it, so that what it found keeps room to spare."""
    if not controller.objective.pitch_margin:
        return controller
    return replace(controller, objective=replace(controller.objective, pitch_margin=0.0))


# -- the optimized end of a family ---------------------------------------------------------

def optimize_from(nominal: Controller, objective: Objective, *, seed: int = 0,
                  directions: int = 24, local_trials: int = 100, threads: int | None = 1,
                  name: str | None = None) -> Controller:
    """A better controller under ``objective`` near ``nominal``: the best standing one along
    ``directions`` random normalized rays (one rollout), then modify-and-test from it."""
    problem = Problem(nominal.creature, nominal.graph, objective, nominal.horizon,
                      nominal.start, threads=threads)
    try:
        space, x0 = problem.space, problem.space.value.copy()
        metric = "speed" if objective.kind in ("speed", "distance") else "distance"
        sens, _ = sensitivity(problem, x0, Similarity(metric))
        rng = np.random.default_rng(seed)
        dirs = rng.standard_normal((directions, len(space)))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        rays = space.clip(x0 + STEPS[None, :, None] * (dirs * sens.scale)[:, None, :])
        rays = np.vstack([x0[None], rays.reshape(-1, len(space))])
        scores, fell = problem.evaluate(rays)
        scores = np.where(fell, -np.inf, scores)
        start = rays[int(np.argmax(scores))] if np.isfinite(scores).any() else x0
        best = start
        if local_trials:
            settings = SearchSettings(random_trials=0, keep=1, local_trials=local_trials,
                                      method="anneal", seed=seed)
            result = synthesize(space, problem.evaluate, settings, start=start,
                                reject_falls=objective.falls == "reject")
            best = result.best.vector
        graph = problem.graphs(best)[0]
    finally:
        problem.close()
    return replace(nominal, graph=graph, objective=objective, seed=seed,
                   recipe=name or f"{nominal.recipe}+{objective.kind}")
