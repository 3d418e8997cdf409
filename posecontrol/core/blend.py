"""Interpolation: controllers of one pose-control graph blend by blending their parameters.

Section 4 of the paper: ``P = k P_a + (1 - k) P_b`` for two controllers, and linear
combinations ``P = sum_i w_i P_i`` of several (convex when the weights are non-negative and sum
to one, affine when they only sum to one, as in a designed space ``P_n + sum s_i (P_i - P_n)``).

A controller's *full* vector is every pose angle of every state followed by every arc
duration, fixed or modifiable alike, so that blending two controllers that differ anywhere
blends that difference too. Out-of-range combinations are handled by **clipping** each entry to
its bounds: angles to the creature's joint ranges, durations to
``DURATION_BOUNDS`` times the arc's reference duration (widened to include every input, so an
input is never clipped). A convex combination of in-range controllers is in range by
convexity and is never clipped; extrapolating ones can be, and ``Combination.clipped`` names the
entries that were. Weights that pick one controller (``k = 0`` or ``1``) reproduce it bit for
bit: ``1.0 * x + 0.0 * y == x`` exactly for finite floats.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .controller import Controller
from .graph import DURATION_BOUNDS, PoseGraph
from .problem import Problem
from .synthesis import Synthesis, summarize
from .trials import Trials

WEIGHT_TOLERANCE = 1e-9  # |sum of weights - 1| below this counts as summing to one


class BlendError(ValueError):
    """Controllers that cannot be blended (different graphs, creatures or starts)."""


@dataclass(frozen=True)
class Combination:
    controller: Controller
    vector: np.ndarray  # the full vector after clipping
    weights: np.ndarray
    kind: str  # "convex" | "affine" | "general"
    clipped: tuple[str, ...]  # names of the entries that were clipped to their bounds

    def summary(self) -> dict:
        return {"weights": [float(w) for w in self.weights], "kind": self.kind,
                "clipped": list(self.clipped)}


def combination_kind(weights: np.ndarray) -> str:
    weights = np.asarray(weights, dtype=float)
    sums_to_one = abs(float(weights.sum()) - 1.0) <= WEIGHT_TOLERANCE
    if sums_to_one and np.all(weights >= 0):
        return "convex"
    return "affine" if sums_to_one else "general"


def _structure(graph: PoseGraph) -> tuple:
    return (graph.joints, tuple(s.name for s in graph.states),
            tuple((a.source, a.target) for a in graph.arcs), graph.start)


class ControllerSpace:
    """Controllers sharing the graph structure of ``template`` as full parameter vectors.

    Owns one simulator, so that blending and re-simulating (the design-through-selection
    loop) costs one ``mujoco.rollout`` call and no model building. Close it, or use ``with``.
    """

    def __init__(self, template: Controller, *, threads: int | None = 1):
        self.template = template
        graph, creature = template.graph, template.creature
        nj = len(graph.joints)
        ranges = creature.joint_ranges
        self.names = tuple(
            [f"pose[{s.name}].{j}" for s in graph.states for j in graph.joints]
            + [f"time[{a.source}->{a.target}]" for a in graph.arcs]
        )
        refs = np.array([a.reference for a in graph.arcs], dtype=float)
        durations = np.array([a.duration for a in graph.arcs], dtype=float)
        self.lower = np.concatenate([np.tile(ranges[:, 0], len(graph.states)),
                                     np.minimum(DURATION_BOUNDS[0] * refs, durations)])
        self.upper = np.concatenate([np.tile(ranges[:, 1], len(graph.states)),
                                     np.maximum(DURATION_BOUNDS[1] * refs, durations)])
        self._npose = nj * len(graph.states)
        self.threads = threads
        self._problem: Problem | None = None

    def __len__(self) -> int:
        return len(self.names)

    # -- vectors <-> controllers ------------------------------------------------------------
    def check(self, controller: Controller) -> None:
        t = self.template
        if _structure(controller.graph) != _structure(t.graph):
            raise BlendError(
                f"controller {controller.recipe!r} has another graph than {t.recipe!r}: only "
                "controllers of the same pose-control graph (same states, arcs and joints) blend"
            )
        if controller.creature != t.creature:
            raise BlendError(f"controller {controller.recipe!r} drives another creature "
                             f"({controller.creature.name!r} vs {t.creature.name!r})")
        if controller.start != t.start:
            raise BlendError(f"controller {controller.recipe!r} starts from another pose")

    def vector(self, controller: Controller) -> np.ndarray:
        self.check(controller)
        g = controller.graph
        return np.concatenate([g.poses().ravel(),
                               np.array([a.duration for a in g.arcs], dtype=float)])

    def controller(self, vector: np.ndarray, *, recipe: str | None = None) -> Controller:
        """The template with every pose and duration taken from ``vector`` (unclipped)."""
        vector = np.asarray(vector, dtype=float)
        if vector.shape != (len(self),):
            raise BlendError(f"vector has shape {vector.shape}, the space has {len(self)}")
        t = self.template
        nj = len(t.graph.joints)
        poses = vector[: self._npose].reshape(len(t.graph.states), nj)
        durations = vector[self._npose:]
        if not np.all(durations > 0):
            raise BlendError("durations must stay positive; clip the vector first")
        states = tuple(replace(s, pose=tuple(float(v) for v in p))
                       for s, p in zip(t.graph.states, poses))
        arcs = tuple(replace(a, duration=float(d)) for a, d in zip(t.graph.arcs, durations))
        graph = replace(t.graph, states=states, arcs=arcs)
        return replace(t, graph=graph, recipe=t.recipe if recipe is None else recipe)

    # -- combinations -----------------------------------------------------------------------
    def combine_vectors(self, vectors: np.ndarray, weights: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
        """(sum_i w_i x_i clipped, bool mask of clipped entries) for (n, dim) vectors."""
        vectors = np.atleast_2d(np.asarray(vectors, dtype=float))
        weights = np.asarray(weights, dtype=float).reshape(-1)
        if len(weights) != len(vectors):
            raise BlendError(f"{len(weights)} weights for {len(vectors)} controllers")
        if not np.all(np.isfinite(weights)):
            raise BlendError(f"weights must be finite, got {weights.tolist()}")
        # Accumulate term by term: with one weight 1 and the rest 0 the sum is exact.
        raw = weights[0] * vectors[0]
        for w, x in zip(weights[1:], vectors[1:]):
            raw = raw + w * x
        lower = np.minimum(self.lower, vectors.min(axis=0))
        upper = np.maximum(self.upper, vectors.max(axis=0))
        out = np.clip(raw, lower, upper)
        return out, out != raw

    def combine(self, controllers: Sequence[Controller], weights: Sequence[float], *,
                recipe: str | None = None) -> Combination:
        vectors = np.array([self.vector(c) for c in controllers])
        weights = np.asarray(weights, dtype=float)
        out, clipped = self.combine_vectors(vectors, weights)
        kind = combination_kind(weights)
        nonzero = np.flatnonzero(weights)
        if len(nonzero) == 1 and weights[nonzero[0]] == 1.0:
            # One controller picked: hand it back itself (graph, objective, seed and all).
            return Combination(controllers[int(nonzero[0])], out, weights, kind, ())
        if recipe is None:
            recipe = "blend(" + ", ".join(
                f"{w:g} {c.recipe}" for w, c in zip(weights, controllers)) + ")"
        controller = self.controller(out, recipe=recipe)
        return Combination(controller, out, weights, kind,
                           tuple(n for n, c in zip(self.names, clipped) if c))

    # -- simulation -------------------------------------------------------------------------
    @property
    def problem(self) -> Problem:
        if self._problem is None:
            t = self.template
            self._problem = Problem(t.creature, t.graph, t.objective, t.horizon, t.start,
                                    threads=self.threads)
        return self._problem

    def simulate(self, controllers: Sequence[Controller], horizon: float | None = None
                 ) -> Trials:
        """All of ``controllers`` in one batched rollout, over ``horizon`` (s)."""
        for c in controllers:
            self.check(c)
        sim = self.problem.simulator
        return sim.run_graphs([c.graph for c in controllers], horizon or self.template.horizon)

    @property
    def ground_allowed(self) -> np.ndarray:
        """(nlink,) bool: the links that may touch the ground without it counting as a fall."""
        return self.problem.cm.ground_allowed

    def frame_times(self, horizon: float | None = None) -> np.ndarray:
        """Times (s) of the simulation frames over ``horizon``: the clock trials run on."""
        sim = self.problem.simulator
        return np.arange(sim.frame_count(horizon or self.template.horizon)) * sim.dt

    def close(self) -> None:
        if self._problem is not None:
            self._problem.close()
            self._problem = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def combine(controllers: Sequence[Controller], weights: Sequence[float]) -> Combination:
    """``sum_i w_i P_i`` of controllers of one graph, clipped to bounds (see the module)."""
    if not controllers:
        raise BlendError("combine needs at least one controller")
    return ControllerSpace(controllers[0]).combine(controllers, weights)


def blend(a: Controller, b: Controller, k: float) -> Controller:
    """The paper's ``P = k P_a + (1 - k) P_b``: ``k = 1`` gives ``a``, ``k = 0`` gives ``b``.

    For ``k`` outside [0, 1] (extrapolation) entries are clipped to their bounds; use
    ``combine`` to see which.
    """
    k = float(k)
    return combine([a, b], [k, 1.0 - k]).controller


class DesignSpace:
    """A low-dimensional space designed by the animator (section 4): the nominal at the
    origin, chosen variations as axes, ``P(s) = P_n + sum_i s_i (P_i - P_n)``.

    The paper's example has four axes; the Figure-11 sliders are the same with one axis per
    palette member. ``s = 0`` is the nominal and a unit vector ``e_i`` is axis i, exactly.
    """

    def __init__(self, nominal: Controller, axes: Sequence[Controller], *,
                 threads: int | None = 1):
        self.nominal, self.axes = nominal, tuple(axes)
        self.space = ControllerSpace(nominal, threads=threads)
        for axis in self.axes:
            self.space.check(axis)

    def __len__(self) -> int:
        return len(self.axes)

    def combination(self, sliders: Sequence[float]) -> Combination:
        s = np.asarray(sliders, dtype=float).reshape(-1)
        if len(s) != len(self.axes):
            raise BlendError(f"{len(s)} slider values for {len(self.axes)} axes")
        return self.space.combine([self.nominal, *self.axes], np.concatenate([[1.0 - s.sum()], s]))

    def controller(self, sliders: Sequence[float]) -> Controller:
        return self.combination(sliders).controller

    def simulate(self, sliders: Sequence[float], horizon: float | None = None) -> Trials:
        """Blend and re-simulate: the live-slider loop (one rollout of one trial)."""
        return self.space.simulate([self.controller(sliders)], horizon)

    def kept(self, controller: Controller) -> Synthesis:
        """A blend kept as a result: simulated and summarized like a synthesis of one trial
        (there was no search)."""
        trials = self.space.simulate([controller])
        summary = summarize(trials, controller.objective, self.space.ground_allowed,
                            creature=controller.creature, graph=controller.graph)
        summary.update(trials=1, seed=controller.seed)
        return Synthesis(controller, trials, search=None, summary=summary)

    def close(self) -> None:
        self.space.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
