"""Variations: gaits that differ from a nominal one but stay *similar* (section 4, Figure 10).

1. Sensitivity: each searchable parameter is moved one modify-and-test step down and up (all
   ``2 n`` trials in one rollout); the larger one-sided change of the similarity metric (speed
   by default) per unit of the parameter is its sensitivity.
2. Normalization: a unit along axis i is the change of parameter i that is predicted (to first
   order) to move the metric by the whole tolerance (30 % of the nominal's value), capped at the
   parameter's range. Directions drawn in this normalized space are not dominated by the few
   parameters the motion is most sensitive to.
3. Exploration: random directions, each drawn with its opposite, are stepped out ``STEPS``
   distances (every direction's steps in one rollout) until the similarity criterion fails:
   speed within +-tolerance of the nominal's and, by default, not falling. Bisection between
   the last similar and the first dissimilar step (all directions in one rollout per halving)
   then lands at the edge, and the controller there is the direction's variation: at the
   band's edge, or where a step further falls. Directions whose first step already fails are
   dropped. Each direction leans toward the metric's gradient (``LEAN``), its opposite away
   from it, so that faster variations are found as well as slower ones.
4. A gait's variation must also pass the gait check (up for twice the horizon, and at half
   the timestep): one that does not is pulled back along its direction to where it passes.
5. The palette: rounds of directions are drawn, from the same seeded generator, until enough
   passing variations differ visibly from the nominal (``DISTINCT``), a third of them faster
   and a third slower, or ``rounds`` are spent; the palette then takes faster and slower
   ones, spread over the speeds found, ordered slow to fast, and members that fail the gait
   check only where too few pass.

Why the first version's variations were all within 5 % of the nominal: it kept the step
*before* the first failing one (0.05 when step 0.07 failed, with no bisection), and on these
gaits the first failure is nearly always a fall: a nominal synthesized for distance or speed
sits on a cliff, falls a few percent of a range away, and the optimized metric is flat to
first order there (the central difference cancelled, so the normalization overshot into the
falls).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .controller import Controller
from .objectives import MEASURES
from .problem import Problem, is_cyclic

PALETTE_SIZE = 9  # the paper's Figure 11: a 3 x 3 grid
SIMILARITY = 0.30  # the paper: within +-30 % of the nominal speed
STEPS = np.geomspace(0.05, 4.0, 14)  # normalized distances tried along each direction
DIRECTIONS_PER_ROUND = 12
ROUNDS = 8  # at most; exploring stops once the palette is ready (_palette_ready)
BISECTIONS = 5  # halvings of the log gap between the last similar and first dissimilar step:
#                 the edge to within 1 % of the reach (the steps are 39 % apart)
LEAN = 0.5  # cosine of each direction with the metric's gradient (its opposite: -LEAN)
DISTINCT = 0.10  # relative change of the metric an animator tells apart at a glance
SENSITIVITY_FLOOR = 1e-6  # metric units per parameter unit; below this a parameter is inert


class VariationError(ValueError):
    """Variations cannot be generated (a nominal that falls, no similar direction found)."""


@dataclass(frozen=True)
class Similarity:
    metric: str = "speed"  # a key of objectives.MEASURES
    tolerance: float = SIMILARITY  # relative to the nominal's value
    upright: bool = True  # a variation must not fall either

    def __post_init__(self):
        if self.metric not in MEASURES:
            raise ValueError(f"similarity metric must be one of {sorted(MEASURES)}, "
                             f"got {self.metric!r}")
        if not self.tolerance > 0:
            raise ValueError(f"similarity tolerance must be positive, got {self.tolerance}")

    def band(self, nominal: float) -> tuple[float, float]:
        half = self.tolerance * abs(nominal)
        return nominal - half, nominal + half

    def accepts(self, values: np.ndarray, fell: np.ndarray, nominal: float) -> np.ndarray:
        lo, hi = self.band(nominal)
        ok = (values >= lo) & (values <= hi) & np.isfinite(values)
        return ok & ~fell if self.upright else ok

    def to_dict(self) -> dict:
        return {"metric": self.metric, "tolerance": self.tolerance, "upright": self.upright}


@dataclass(frozen=True)
class Sensitivity:
    names: tuple[str, ...]
    per_unit: np.ndarray  # |d metric / d parameter|, metric units per parameter unit
    scale: np.ndarray  # parameter units per normalized unit
    nominal_value: float
    gradient: np.ndarray | None = None  # signed d metric / d parameter (central difference)

    def to_dict(self) -> dict:
        return {n: {"per_unit": round(float(p), 6), "scale": round(float(s), 6)}
                for n, p, s in zip(self.names, self.per_unit, self.scale)}


@dataclass
class Variation:
    controller: Controller
    vector: np.ndarray  # the searchable parameters (Problem.space)
    direction: np.ndarray  # unit vector in the normalized space
    reach: float  # normalized distance stepped out
    value: float  # the similarity metric (m/s for speed)
    fell: bool
    edge: str = ""  # what ended the exploration: "band", "fell", "gait" (fails the gait
    #                 check further out), "range" (never failed)
    failed_at: float = np.inf  # the nearest normalized distance found dissimilar
    gait_check: dict | None = None  # problem.Problem.robustness; None for one-off motions

    def summary(self, nominal: np.ndarray, space) -> dict:
        change = (self.vector - nominal) / space.span
        top = np.argsort(-np.abs(change))[:3]
        return {"recipe": self.controller.recipe, "value": round(self.value, 4),
                "fell": self.fell, "reach": round(self.reach, 4), "edge": self.edge,
                "failed_at": round(self.failed_at, 4) if np.isfinite(self.failed_at) else None,
                "gait_check": self.gait_check,
                "largest_changes": {space.names[i]: round(float(change[i]), 4) for i in top}}


@dataclass
class Palette:
    nominal: Controller
    nominal_vector: np.ndarray
    nominal_value: float
    variations: list[Variation]
    sensitivity: Sensitivity
    similarity: Similarity
    seed: int
    simulations: int
    directions_tried: int
    names: tuple[str, ...] = field(default=())
    explored: tuple[float, ...] = ()  # the metric at every direction's edge that was kept
    #                                   (pulled back to pass the gait check), chosen or not

    def controllers(self) -> list[Controller]:
        return [v.controller for v in self.variations]

    def distinct(self) -> int:
        """Members whose metric differs from the nominal's by ``DISTINCT`` or more."""
        v0 = self.nominal_value
        return sum(abs(v.value - v0) >= DISTINCT * abs(v0) for v in self.variations)

    def warnings(self) -> list[str]:
        """What an animator should know before picking from the palette."""
        if not self.variations or self.distinct() >= max(1, len(self.variations) // 3):
            return []
        # A nominal searched to a sharp maximum falls a step off it in every direction, so
        # every edge is a fall a few % away: nine members an animator cannot tell apart.
        v0 = self.nominal_value
        widest = max(abs(v.value - v0) for v in self.variations) / max(abs(v0), 1e-12)
        falling = sum(v.edge in ("fell", "gait") for v in self.variations)
        return [f"only {self.distinct()} of the {len(self.variations)} variations differ from "
                f"the nominal's {self.similarity.metric} by {DISTINCT:.0%} or more (the widest "
                f"by {widest:.1%}; {falling} end where a step further falls or fails the gait "
                f"check): they look alike. Another seed of its search, or a search that keeps "
                f"a margin (objective pitch_margin), gives a nominal with room to vary"]

    def summary(self, space=None) -> dict:
        lo, hi = self.similarity.band(self.nominal_value)
        out = {
            "nominal": self.nominal.recipe,
            "metric": self.similarity.metric,
            "unit": MEASURES[self.similarity.metric][1],
            "nominal_value": round(self.nominal_value, 4),
            "band": [round(lo, 4), round(hi, 4)],
            "similarity": self.similarity.to_dict(),
            "seed": self.seed,
            "variations": len(self.variations),
            "values": [round(v.value, 4) for v in self.variations],
            "all_similar": bool(all(lo <= v.value <= hi and not v.fell
                                    for v in self.variations)),
            "directions_tried": self.directions_tried,
            "gait_check_passed": sum(passes(v) for v in self.variations),
            "distinct": self.distinct(),
            "warnings": self.warnings(),
            "explored": {"directions": len(self.explored),
                         "slowest": round(min(self.explored, default=np.nan), 4),
                         "fastest": round(max(self.explored, default=np.nan), 4)},
            "simulations": self.simulations,
        }
        if space is not None:
            out["members"] = [v.summary(self.nominal_vector, space) for v in self.variations]
        return out

    def save(self, out: str | Path, space=None) -> dict:
        """nominal.json, variation_1.json .. variation_N.json and palette.json in ``out``."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        self.nominal.save(out / "nominal.json")
        files = []
        for i, v in enumerate(self.variations, 1):
            v.controller.save(out / f"variation_{i}.json")
            files.append(f"variation_{i}.json")
        summary = {**self.summary(space), "controllers": files,
                   "sensitivity": self.sensitivity.to_dict()}
        (out / "palette.json").write_text(json.dumps(summary, indent=1))
        return summary


def measure(problem: Problem, vectors: np.ndarray, metric: str):
    trials = problem.simulate(np.atleast_2d(vectors))
    return MEASURES[metric][0](trials), trials.fell | trials.diverged


def sensitivity(problem: Problem, nominal: np.ndarray, similarity: Similarity = Similarity(),
                *, one_sided: bool = False) -> tuple[Sensitivity, int]:
    """Per-axis sensitivity of the metric around ``nominal`` and the normalizing scales.

    By default the central difference per unit of the parameter. ``one_sided`` takes the
    larger one-sided change instead, as exploration does: a central difference cancels at a
    nominal that was optimized for the metric (a walk searched for distance, a hop for
    speed), where both neighbours are slower; such an axis looked inert, its normalized unit
    spanned the whole range, and the first steps along it already fell.

    Returns the sensitivity and the number of trials simulated (2 n + 1, one rollout).
    """
    space = problem.space
    n = len(space)
    probes = np.repeat(nominal[None, :], 2 * n + 1, axis=0)
    idx = np.arange(n)
    probes[1 + idx, idx] -= space.step
    probes[1 + n + idx, idx] += space.step
    probes = space.clip(probes)
    values, _ = measure(problem, probes, similarity.metric)
    v0 = float(values[0])
    change = np.abs(values[1:] - v0).reshape(2, n)
    moved = np.abs(probes[np.r_[1 + idx, 1 + n + idx], np.r_[idx, idx]]
                   - nominal[np.r_[idx, idx]]).reshape(2, n)  # 0 where a range ends
    per_side = np.where(moved > 0, change / np.where(moved > 0, moved, 1.0), 0.0)
    across = probes[1 + n + idx, idx] - probes[1 + idx, idx]
    gradient = (values[1 + n:] - values[1:1 + n]) / np.where(across > 0, across, np.inf)
    per_unit = per_side.max(axis=0) if one_sided else np.abs(gradient)
    band = similarity.tolerance * max(abs(v0), 1e-6)
    scale = np.minimum(band / np.maximum(per_unit, SENSITIVITY_FLOOR), space.span)
    return Sensitivity(space.names, per_unit, scale, v0, gradient), len(probes)


def _edges(problem: Problem, x0: np.ndarray, rays_dir: np.ndarray, steps: np.ndarray,
           similarity: Similarity, v0: float, bisections: int):
    """Step out along each of ``rays_dir`` (ndir, dim; parameter units per normalized unit)
    until the criterion first fails, then bisect between the last similar and the first
    dissimilar distance. Returns, per direction, the reach (0 where even the first step
    fails), the vector, value and fall there (a similar trial falls only where the criterion
    lets it), the nearest distance found dissimilar (inf where none was), why the
    exploration ended, and the trials simulated.
    """
    space = problem.space
    ndir = len(rays_dir)
    rays = space.clip(x0 + steps[None, :, None] * rays_dir[:, None, :])
    values, fell = measure(problem, rays.reshape(-1, len(space)), similarity.metric)
    simulations = values.size
    ok = similarity.accepts(values, fell, v0).reshape(ndir, len(steps))
    values, fell = values.reshape(ok.shape), fell.reshape(ok.shape)
    first_fail = np.where(ok.all(axis=1), len(steps), np.argmin(ok, axis=1))
    reach = np.zeros(ndir)
    vector = np.repeat(x0[None], ndir, axis=0)
    value = np.full(ndir, v0)
    fallen = np.zeros(ndir, dtype=bool)
    why = np.array(["first step"] * ndir, dtype=object)
    lo, hi = np.zeros(ndir), np.full(ndir, np.inf)
    for d in range(ndir):
        j = first_fail[d]
        if j == 0:
            hi[d] = steps[0]
            continue
        reach[d], vector[d], value[d] = steps[j - 1], rays[d, j - 1], values[d, j - 1]
        fallen[d] = fell[d, j - 1]
        if j == len(steps):
            why[d] = "range"  # similar all the way out: the parameter ranges end it
            continue
        lo[d], hi[d] = steps[j - 1], steps[j]
        why[d] = "fell" if similarity.upright and fell[d, j] else "band"
    live = np.flatnonzero((reach > 0) & np.isfinite(hi))
    for _ in range(bisections if len(live) else 0):
        mid = np.sqrt(lo[live] * hi[live])  # the steps are geometric: bisect in log distance
        probes = space.clip(x0 + mid[:, None] * rays_dir[live])
        v, f = measure(problem, probes, similarity.metric)
        simulations += len(probes)
        similar = similarity.accepts(v, f, v0)
        for k, d in enumerate(live):
            if similar[k]:
                lo[d] = reach[d] = mid[k]
                vector[d], value[d], fallen[d] = probes[k], v[k], f[k]
            else:
                hi[d] = mid[k]
                why[d] = "fell" if similarity.upright and f[k] else "band"
    return reach, vector, value, fallen, hi, why, simulations


def _leaning(draws: np.ndarray, sens: Sensitivity, lean: float) -> np.ndarray:
    """Unit directions in the normalized space, each at cosine ``lean`` to the direction that
    changes the metric fastest (to first order), the rest of it the draw's own: its opposite
    then leans as much the other way. Drawn at random alone, in a space of a dozen or more
    parameters, nearly every direction is orthogonal to that one, and around a gait that
    sits near its fastest all of them end slower: a palette of nine slower variations."""
    dirs = draws / np.linalg.norm(draws, axis=1, keepdims=True)
    if sens.gradient is None or lean <= 0:
        return dirs
    along = np.nan_to_num(sens.gradient * sens.scale)  # metric change per normalized unit
    size = np.linalg.norm(along)
    if size < SENSITIVITY_FLOOR:
        return dirs
    along /= size
    across = dirs - (dirs @ along)[:, None] * along[None, :]
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-12)
    return lean * along[None, :] + np.sqrt(1.0 - lean**2) * across


def _robust_edges(problem: Problem, x0: np.ndarray, rays_dir: np.ndarray, steps: np.ndarray,
                  similarity: Similarity, v0: float, bisections: int, reach, vector, value,
                  fallen, failed_at, why) -> tuple[list, int]:
    """Pull each direction's variation of a gait back to where it still passes the gait check.

    At the edge of a fall many members stand for the horizon only, or only at this timestep:
    an animator cannot use them. So the criterion a gait's variation must meet includes the
    gait check, and a member that fails it is moved back along its direction, to the last
    step that passes, then bisected (in log distance, as ``_edges`` does) to the edge. Updates
    the arrays in place (a direction that passes nowhere gets reach 0 and is dropped) and
    returns each direction's gait check (None where dropped), the edges that were given up,
    as ``(direction, vector, value, fell, why, failed_at, reach, check)`` (a palette falls
    back on them, marked, only where too few members pass), and the trials simulated.
    """
    space = problem.space
    checks: list = [None] * len(rays_dir)
    given_up = []
    simulations = 0

    def usable(distance: float, d: int):
        nonlocal simulations
        x = space.clip(x0 + distance * rays_dir[d])
        v, f = measure(problem, x, similarity.metric)
        check = problem.robustness(x)
        simulations += 3
        return bool(similarity.accepts(v, f, v0)[0] and check["passed"]), x, v[0], f[0], check

    for d in np.flatnonzero(reach > 0):
        check = problem.robustness(vector[d])
        simulations += 2
        if check["passed"]:
            checks[d] = check
            continue
        given_up.append((d, vector[d].copy(), float(value[d]), bool(fallen[d]), str(why[d]),
                         float(failed_at[d]), float(reach[d]), check))
        lo, hi, found = 0.0, float(reach[d]), None
        for s in steps[steps < reach[d]][::-1]:
            ok, *state = usable(float(s), d)
            if ok:
                lo, found = float(s), state
                break
            hi = float(s)
        if found is None:
            reach[d] = 0.0  # the smallest step already fails it: dropped like a first step
            continue
        for _ in range(bisections):
            mid = float(np.sqrt(lo * hi))
            ok, *state = usable(mid, d)
            if ok:
                lo, found = mid, state
            else:
                hi = mid
        reach[d] = lo
        vector[d], value[d], fallen[d], checks[d] = found
        failed_at[d], why[d] = hi, "gait"
    return checks, given_up, simulations


def passes(v: Variation) -> bool:
    """Whether a member passes its gait check (a one-off motion's has none to fail)."""
    return v.gait_check is None or bool(v.gait_check["passed"])


def _choose(pool: list[Variation], count: int, v0: float) -> list[Variation]:
    """``count`` members, ordered slow to fast as an animator reads a palette: those that pass
    the gait check first, and among them those an animator tells apart from the nominal
    (``DISTINCT``), faster and slower ones shared as evenly as were found, each side spread
    over the speeds it reached (most directions end at the band's edge: the most different
    alone would be nine near-equal speeds), then the others by how much they differ; only
    where too few pass, members that fail it (at the edge of a fall many stand for the
    horizon only, or only at this timestep; the contact sheet flags them), in the same order.
    """
    chosen: list[Variation] = []
    for usable in (True, False):
        members = [v for v in pool if passes(v) == usable]
        distinct = [v for v in members if abs(v.value - v0) >= DISTINCT * abs(v0)]
        chosen += _spread(distinct, count - len(chosen), v0)
        rest = sorted((v for v in members if not any(v is c for c in chosen)),
                      key=lambda v: -abs(v.value - v0))
        chosen += rest[:count - len(chosen)]
    return sorted(chosen, key=lambda v: v.value)


def _spread(members: list[Variation], count: int, v0: float) -> list[Variation]:
    """Up to ``count`` of ``members``, faster and slower ones shared as evenly as they come,
    each side picked evenly over its sorted speeds (its extreme included)."""
    slower = sorted((v for v in members if v.value < v0), key=lambda v: v.value)
    faster = sorted((v for v in members if v.value > v0), key=lambda v: -v.value)
    n_fast = min(len(faster), count // 2)
    n_slow = min(len(slower), count - n_fast)
    n_fast = min(len(faster), count - n_slow)

    def spread(side, k):
        return [side[i] for i in np.unique(np.round(np.linspace(0, len(side) - 1, k)))
                .astype(int)] if k > 0 else []

    return spread(slower, n_slow) + spread(faster, n_fast)


def _palette_ready(pool: list[Variation], count: int, v0: float) -> bool:
    """Enough members that pass and differ, a third of the palette on each side."""
    distinct = [v for v in pool if passes(v) and abs(v.value - v0) >= DISTINCT * abs(v0)]
    side = max(1, count // 3)
    return (len(distinct) >= count and sum(v.value > v0 for v in distinct) >= side
            and sum(v.value < v0 for v in distinct) >= side)


def explore(nominal: Controller, *, count: int = PALETTE_SIZE, seed: int = 0,
            similarity: Similarity = Similarity(), threads: int | None = 1,
            steps: np.ndarray = STEPS, directions_per_round: int = DIRECTIONS_PER_ROUND,
            rounds: int = ROUNDS, bisections: int = BISECTIONS, lean: float = LEAN,
            cancel=None, progress=None) -> Palette:
    """A palette of ``count`` similar variations of ``nominal``, deterministic by ``seed``.

    ``progress(found, count, simulations)``, if given, is called after each round.
    """
    problem = Problem(nominal.creature, nominal.graph, nominal.objective, nominal.horizon,
                      nominal.start, threads=threads)
    try:
        space = problem.space
        x0 = space.value.copy()
        values0, fell0 = measure(problem, x0, similarity.metric)
        v0 = float(values0[0])
        if similarity.upright and fell0[0]:
            raise VariationError(
                f"the nominal controller {nominal.recipe!r} falls within its {nominal.horizon} s "
                "horizon: variations similar to it cannot also stand (set upright=False to "
                "compare speeds only)")
        sens, simulations = sensitivity(problem, x0, similarity, one_sided=True)
        simulations += 1
        rng = np.random.default_rng(seed)
        steps = np.asarray(steps, dtype=float)
        pool: list[Variation] = []
        explored: list[float] = []  # each direction's own edge (after the gait check's pull)
        tried = 0
        cyclic = is_cyclic(nominal.graph)
        for _ in range(rounds):
            if _palette_ready(pool, count, v0) or (cancel is not None and cancel.is_set()):
                break
            half = -(-directions_per_round // 2)
            dirs = _leaning(rng.standard_normal((half, len(space))), sens, lean)
            # Each direction with its opposite: where one side slows the motion the other
            # usually speeds it up, so a palette around an optimized nominal is not all slower.
            dirs = np.vstack([dirs, -dirs])[:directions_per_round]
            tried += len(dirs)
            reach, vectors, values, fell, failed_at, why, sims = _edges(
                problem, x0, dirs * sens.scale, steps, similarity, v0, bisections)
            simulations += sims
            checks, given_up = [None] * len(dirs), []
            if cyclic and similarity.upright:
                checks, given_up, sims = _robust_edges(
                    problem, x0, dirs * sens.scale, steps, similarity, v0, bisections, reach,
                    vectors, values, fell, failed_at, why)
                simulations += sims
            for d in np.flatnonzero(reach > 0):  # not even the first step similar: dropped
                graph = problem.graphs(vectors[d])[0]
                check = checks[d]
                if cyclic and check is None:
                    check = problem.robustness(vectors[d])
                    simulations += 2
                pool.append(Variation(replace(nominal, graph=graph, seed=seed), vectors[d],
                                      dirs[d], float(reach[d]), float(values[d]),
                                      bool(fell[d]), str(why[d]), float(failed_at[d]), check))
            explored += [float(values[d]) for d in np.flatnonzero(reach > 0)]
            for d, vector, value, fallen, edge, beyond, reached, check in given_up:
                pool.append(Variation(replace(nominal, graph=problem.graphs(vector)[0],
                                              seed=seed), vector, dirs[d], reached, value,
                                      fallen, edge, beyond, check))
            if progress is not None:
                progress(min(len(pool), count), count, simulations)
        if not pool:
            raise VariationError(f"no direction out of {tried} stays similar to "
                                 f"{nominal.recipe!r} even at the smallest step")
        found = _choose(pool, count, v0)
        for i, v in enumerate(found, 1):
            v.controller = replace(v.controller, recipe=f"{nominal.recipe} variation {i}")
        return Palette(nominal, x0, v0, found, sens, similarity, seed, simulations, tried,
                       space.names, tuple(explored))
    finally:
        problem.close()


def search_space(nominal: Controller):
    """The searchable parameter space of ``nominal`` (for summaries), without a simulator."""
    return nominal.graph.parameter_space(nominal.creature.joint_ranges)
