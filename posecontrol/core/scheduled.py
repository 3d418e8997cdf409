"""A family value that changes over time: the controller follows it state by state.

Section 4 of the paper: a creature speeds up, or leaps further, when the family's value is
animated. The motion is still one rollout of one open-loop control sequence; what changes is
where each state visit takes its numbers from. Walking the graph from its start, **each visit
takes its pose and its outgoing duration from the controller solved for the value at the
moment the state is entered** — the state's first simulation frame, the first one that
commands its pose. The controller therefore changes between states (and so between cycles),
never in the middle of one.

All controllers of a family share one graph structure, so the walk is well defined: the next
state is the same whichever controller the current visit used; only poses and durations vary.

Values are rounded to ``resolution`` (by default the family's solve tolerance) before solving,
and each distinct rounded value is solved once (``cache`` carries the solutions across calls):
a smooth ramp over a 5-s clip costs a handful of solves, not one per visit. The controller of
a visit therefore reaches its value within the solve tolerance of the *rounded* request, so
within 1.5 tolerances of the requested one; both numbers are reported per visit.

Out of range: a requested value beyond what the family reaches (further than the solve
tolerance, as for ``Family.solve``) is **clipped** to the reachable range and the visit is
flagged ``clipped``; with ``strict=True`` it raises ``FamilyRangeError`` instead. Clipping is
the default because an animator's keyframe slightly past the end of the family should still
give a motion, with the panel saying where it was clipped.

With a constant value the control sequence is exactly the solved controller's own
(``Simulator.controls``): same start times summed in the same order, same poses, same clipping
to joint ranges, hence the same trajectory bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .families import Family, FamilyRangeError, FamilySolution
from .graph import SWITCH_SLACK, segment_at
from .trials import Trials

ValueSource = float | Callable[[float], float] | tuple[Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class Visit:
    """One state visit of the scheduled motion."""

    time: float  # s: the state's first simulation frame (when its pose is first commanded)
    start: float  # s: the state's start on the graph's clock (sum of the durations before it)
    state: str
    requested: float  # the schedule's value at ``time``
    target: float  # the value solved for: rounded to the resolution, clipped to the reach
    reached: float  # what that controller reaches on its own (the family's measure)
    t: float  # its blend amount, 0 nominal .. 1 optimized
    duration: float | None  # s: time spent in the state; None when held to the end
    clipped: bool  # the request was outside what the family reaches
    within_tolerance: bool  # ``reached`` within the solve tolerance of ``target``
    fell: bool  # that controller on its own falls

    def to_dict(self) -> dict:
        return {"time": round(self.time, 6), "start": round(self.start, 6), "state": self.state,
                "requested": round(self.requested, 6), "target": round(self.target, 6),
                "reached": round(self.reached, 6), "t": round(self.t, 6),
                "duration": None if self.duration is None else round(self.duration, 6),
                "clipped": self.clipped, "within_tolerance": self.within_tolerance,
                "fell": self.fell}


@dataclass
class Scheduled:
    visits: list[Visit]
    ctrl: np.ndarray  # (nframe, nu) desired joint angles per simulation step, rad
    trials: Trials  # the one rollout of ``ctrl``, batch of one
    solutions: dict[float, FamilySolution]  # by target value: the controllers used
    solves: int  # family solves this call ran (cache misses)
    resolution: float
    tolerance: float
    unit: str
    wall_s: float = 0.0
    simulations: int = field(default=0)  # trials run by the solves, the rollout included

    def controller_changes(self) -> list[int]:
        """Indices of the visits whose controller differs from the previous visit's."""
        return [i for i in range(1, len(self.visits))
                if self.visits[i].target != self.visits[i - 1].target]

    def summary(self) -> dict:
        reached = [v.reached for v in self.visits]
        requested = [v.requested for v in self.visits]
        return {
            "visits": len(self.visits),
            "controllers": len({v.target for v in self.visits}),
            "changes_at": [round(self.visits[i].time, 6) for i in self.controller_changes()],
            "requested": [round(min(requested), 4), round(max(requested), 4)],
            "reached": [round(min(reached), 4), round(max(reached), 4)],
            "unit": self.unit,
            "clipped": sum(v.clipped for v in self.visits),
            "fell": bool(self.trials.fell[0]),
            "resolution": self.resolution,
            "tolerance": self.tolerance,
            "solves": self.solves,
            "simulations": self.simulations,
            "wall_s": round(self.wall_s, 4),
            "schedule": [v.to_dict() for v in self.visits],
        }


def value_function(value: ValueSource) -> Callable[[float], float]:
    """A number (constant), a function of time (s), or sampled ``(times, values)`` (linear
    between samples, held beyond the ends) as a function of time."""
    if callable(value):
        return lambda t: float(value(t))
    if isinstance(value, (int, float, np.floating, np.integer)):
        constant = float(value)
        return lambda t: constant
    times, values = (np.asarray(a, dtype=float) for a in value)
    if times.ndim != 1 or times.shape != values.shape or not len(times):
        raise ValueError(f"a sampled value needs matching 1-d times and values, got shapes "
                         f"{times.shape} and {values.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("sampled value times must increase")
    if not np.all(np.isfinite(values)):
        raise ValueError("sampled values must be finite")
    return lambda t: float(np.interp(t, times, values))


def keyed(times: Sequence[float], values: Sequence[float], *, interpolation: str = "step"
          ) -> Callable[[float], float]:
    """Keys ``(time s, value)`` as a function of time: ``step`` holds each key's value from
    its time on (the first key's before it); ``linear`` ramps between keys."""
    times, values = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
    if not len(times) or times.shape != values.shape or np.any(np.diff(times) <= 0):
        raise ValueError("keys need increasing times, one value each")
    if interpolation == "linear":
        return value_function((times, values))
    if interpolation != "step":
        raise ValueError(f"interpolation must be 'step' or 'linear', got {interpolation!r}")
    return lambda t: float(values[max(int(np.searchsorted(times, t, side="right")) - 1, 0)])


def parse_keys(text: str) -> tuple[list[float], list[float]]:
    """``"0:0.4,2.5:0.6"`` -> ([0.0, 2.5], [0.4, 0.6]): time (s) : value pairs."""
    times, values = [], []
    for item in text.replace(" ", "").split(","):
        if not item:
            continue
        try:
            at, value = item.split(":")
            times.append(float(at))
            values.append(float(value))
        except ValueError:
            raise ValueError(f"schedule key {item!r} is not TIME:VALUE (e.g. 0:0.4,2.5:0.6)"
                             ) from None
    if not times:
        raise ValueError("an empty schedule: give TIME:VALUE pairs, e.g. 0:0.4,2.5:0.6")
    if any(b <= a for a, b in zip(times, times[1:])):
        raise ValueError(f"schedule times must increase, got {times}")
    return times, values


def schedule(family: Family, value: ValueSource, *, horizon: float | None = None,
             resolution: float | None = None, tolerance: float | None = None,
             strict: bool = False, cache: dict | None = None) -> Scheduled:
    """Simulate ``family`` following ``value`` over ``horizon`` s (default: the nominal's).

    ``resolution``: requests are rounded to multiples of it before solving (default: the
    solve tolerance; 0: no rounding). ``tolerance``: passed to ``Family.solve`` (default the
    family's). ``strict``: raise ``FamilyRangeError`` for an out-of-range request instead of
    clipping it. ``cache``: a dict kept by the caller to reuse solutions across calls; keep one
    per family and tolerance.
    """
    started = time.perf_counter()
    fn = value_function(value)
    tol = family.default_tolerance() if tolerance is None else float(tolerance)
    res = tol if resolution is None else float(resolution)
    if res < 0 or tol <= 0:
        raise ValueError(f"resolution must be >= 0 and tolerance > 0, got {res}, {tol}")
    lo, hi = family.reachable()
    cache = {} if cache is None else cache
    space = family.space
    sim = space.problem.simulator
    horizon = float(family.nominal.horizon if horizon is None else horizon)
    nstep = sim.frame_count(horizon)
    times = np.arange(nstep) * sim.dt  # exactly Simulator.controls' clock
    end = float(times.max()) + 2 * SWITCH_SLACK  # exactly PoseGraph.targets' horizon
    graph0 = family.nominal.graph

    solves = simulations = 0
    visits: list[Visit] = []
    poses: list[tuple[float, ...]] = []
    starts: list[float] = []
    at, name = 0.0, graph0.start
    while at < end:
        frame = min(int(np.searchsorted(times, at, side="left")), nstep - 1)
        requested = fn(float(times[frame]))
        if not np.isfinite(requested):
            raise ValueError(f"the scheduled value at {times[frame]:.4f} s is {requested}")
        clipped = not (lo - tol <= requested <= hi + tol)
        if clipped and strict:
            raise FamilyRangeError(family.name, family.measure, family.unit, requested, (lo, hi))
        target = requested if res == 0 else round(requested / res) * res
        if clipped or res:  # rounding must not step outside the reach either
            target = float(min(max(target, lo), hi))
        key = (target, tol)
        solution = cache.get(key)
        if solution is None:
            solution = family.solve(target, tolerance=tol, strict=False)
            cache[key] = solution
            solves += 1
            simulations += solution.simulations
        graph = solution.controller.graph
        arc = graph.arc_from(name)
        visits.append(Visit(float(times[frame]), at, name, requested, target, solution.value,
                            solution.t, None if arc is None else arc.duration, clipped,
                            solution.within_tolerance, solution.fell))
        poses.append(graph.state(name).pose)
        starts.append(at)
        if arc is None:
            break
        at += arc.duration
        name = arc.target

    # PoseGraph.targets + Simulator.controls, with the poses of the visits.
    which = segment_at(np.array(starts), times)
    ranges = family.nominal.creature.joint_ranges
    ctrl = np.clip(np.array(poses, dtype=float)[which], ranges[:, 0], ranges[:, 1])
    trials = sim.run(ctrl[None])
    simulations += 1
    return Scheduled(visits, ctrl, trials,
                     {k[0]: s for k, s in cache.items() if k[1] == tol and k[0] in
                      {v.target for v in visits}},
                     solves, res, tol, family.unit, time.perf_counter() - started, simulations)
