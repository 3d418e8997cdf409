"""Two-phase synthesis: generate-and-test, then modify-and-test (section 3 of the paper).

The search sees only a bounded parameter vector and an ``evaluate`` function that scores a
batch of vectors (and says which fell), so any controller representation and any simulator
can sit behind it. Work is proposed in batches so both cores stay busy; ``batch=1``
(``paper_exact``) follows the paper one trial at a time. Randomness comes only from the
seed, so the same inputs give a bit-identical result.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import validation as v
from .graph import ParameterSpace

METHODS = ("anneal", "greedy", "cma")
EVAL_CHUNK = 50  # random controllers per rollout call: progress and cancel granularity
# A start climbed from again gets a CMA-ES seed of its own, this far from the run's, or it
# would retrace its first climb.
REPEAT_SEED_STRIDE = 7919
# Each neighbour multiplies a trial's cost by one more rollout.
MAX_NEIGHBOURS = 64
NEIGHBOUR_STREAM = 1  # the neighbours' draws: the search's own seed, stream 1


@dataclass(frozen=True)
class SearchSettings:
    random_trials: int = 100
    keep: int = 10
    local_trials: int = 400
    method: str = "anneal"
    batch: int = 4  # proposals evaluated together per modify-and-test step
    paper_exact: bool = False  # one proposal at a time, as in the paper
    temperature: float | None = None  # initial annealing temperature (score units); None: auto
    cooling: float = 1.0e-3  # final temperature as a fraction of the initial one
    seed: int = 0
    random_spread: float = 1.0  # random poses span this fraction of each joint range about rest
    cma_sigma: float = 0.1  # CMA-ES initial step, as a fraction of each parameter's range
    # The initial step of every climb after the first (0: cma_sigma). A stop or a leap lies a
    # few % from its base, but from some bases only a bolder step finds one that stands.
    restart_sigma: float = 0.0
    popsize: int = 0  # CMA-ES population; 0: twice the batch (at least 4)
    # Modify-and-test climbs from this many of the kept controllers, best first, each with an
    # equal share of local_trials; the best result of all the climbs is returned. 1: only
    # from the best generated controller. More than are kept: the kept are climbed from again.
    restarts: int = 1
    # Among trials that fall, fewer falls (a blend-checked trial's own and its guard blends')
    # rank first. False: a fall is a fall, however many.
    count_falls: bool = True
    # With count_falls off: where the result fails its checks (it falls, fails the gait or
    # blend check, or is no leap), search again from the same start with falls counted, and
    # keep that result if it passes them all (``run_recipe``; synthesize ignores it).
    count_falls_fallback: bool = False
    # Each trial also runs this many neighbours of it, every parameter moved by a normal draw
    # of ``neighbour_noise`` times its range (the same draws for every trial of a search),
    # and each neighbour that falls counts as one more fall of the trial, as a guard blend's
    # does. A gait whose neighbours stand has room for the leap, blend or variation that
    # moves its parameters; Luxo's searched hops had 25-60 of 64 such neighbours falling at
    # 1 % (tools/perturbed_falls.py, 2026-12-24). Falls rank before scores, so where every
    # trial has a neighbour falling, one that barely moves can win: luxo_hop's seed 7 with 8
    # neighbours hopped 0.16 m in 8 s, against 11.33 m searched alone. 0: none, at no cost.
    neighbours: int = 0
    neighbour_noise: float = 0.01
    # Score units a trial loses for each of its neighbours that falls, which then counts as
    # no fall: the room is paid for rather than ranked first, so that a trial that barely
    # moves does not win for having more of it. 0: each counts as a fall, as above.
    neighbour_penalty: float = 0.0

    def __post_init__(self):
        # Keys as a recipe spells them, so the recipe reader can name the file and the key.
        checked = {
            "random_trials": v.integer(self.random_trials, "search.random_trials",
                                       high=v.MAX_TRIALS),
            "local_trials": v.integer(self.local_trials, "search.local_trials",
                                      high=v.MAX_TRIALS),
            "keep": v.integer(self.keep, "search.keep", low=1, high=v.MAX_KEEP),
            "method": v.string(self.method, "search.method", choices=METHODS),
            "batch": v.integer(self.batch, "search.batch", low=1, high=v.MAX_BATCH),
            "paper_exact": v.boolean(self.paper_exact, "search.paper_exact"),
            # Annealing divides by the temperature, and cooling is raised to fractional
            # powers: zero or negative values crash or go complex mid-search.
            "temperature": None if self.temperature is None else v.positive(
                self.temperature, "search.temperature", high=1.0e9, unit="score units"),
            "cooling": v.number(self.cooling, "search.cooling", low=0.0, low_open=True,
                                high=1.0),
            "seed": v.integer(self.seed, "search.seed", high=v.MAX_SEED),
            "random_spread": v.number(self.random_spread, "search.random_spread", low=0.0,
                                      low_open=True, high=1.0),
            "popsize": v.integer(self.popsize, "search.popsize", high=v.MAX_BATCH),
            "cma_sigma": v.number(self.cma_sigma, "search.cma_sigma", low=0.0, low_open=True,
                                  high=1.0),
            "restarts": v.integer(self.restarts, "search.restarts", low=1, high=v.MAX_KEEP),
            "restart_sigma": v.number(self.restart_sigma, "search.restart_sigma", low=0.0,
                                      high=1.0),
            "count_falls": v.boolean(self.count_falls, "search.count_falls"),
            "count_falls_fallback": v.boolean(self.count_falls_fallback,
                                              "search.count_falls_fallback"),
            "neighbours": v.integer(self.neighbours, "search.neighbours", high=MAX_NEIGHBOURS),
            "neighbour_noise": v.number(self.neighbour_noise, "search.neighbour_noise",
                                        low=0.0, low_open=True, high=0.5),
            "neighbour_penalty": v.number(self.neighbour_penalty, "search.neighbour_penalty",
                                          low=0.0),
        }
        if checked["count_falls_fallback"] and checked["count_falls"]:
            raise v.FieldError("search.count_falls_fallback",
                               "searches again with falls counted where a search without "
                               "them fails its checks: set count_falls = false")
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @property
    def proposals_per_step(self) -> int:
        return 1 if self.paper_exact else self.batch


@dataclass(frozen=True)
class Progress:
    phase: str  # "generate" | "modify"
    trials: int
    total: int
    best_score: float


@dataclass
class Candidate:
    vector: np.ndarray
    score: float
    fell: bool
    # How many of the motions its trial ran fell (its own and, blend-checked, its guard
    # blends'): among trials that fall, fewer falls rank first. Not given: 1 if it fell.
    falls: int | None = None

    def __post_init__(self):
        if self.falls is None:
            self.falls = int(self.fell)


@dataclass
class SearchResult:
    best: Candidate
    archive: list[Candidate]  # the best distinct candidates seen, best first
    history: np.ndarray  # (trials, 2): score of each trial, best score so far
    trials: int
    cancelled: bool = False
    start: Candidate | None = None  # where modify-and-test began
    phase_trials: dict = field(default_factory=dict)
    validated: bool | None = None  # whether ``best`` passed the check (None: no check)


# Scores a batch: (scores, fell), fell either whether each trial fell or how many of the
# motions it ran fell (0: it stands).
Evaluate = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Check = Callable[[np.ndarray], bool]


class _Bookkeeper:
    def __init__(self, total, progress, cancel, archive_size):
        self.total, self.progress, self.cancel = total, progress, cancel
        self.scores = array("d")  # 8 bytes a trial, however long the search
        self.best: Candidate | None = None
        self.archive: list[Candidate] = []
        self.archive_size = archive_size
        self.best_valid: Candidate | None = None

    def validated(self, cand: Candidate) -> None:
        if self.best_valid is None or better(cand, self.best_valid):
            self.best_valid = cand

    def cancelled(self) -> bool:
        return self.cancel is not None and self.cancel.is_set()

    def record(self, phase, vectors, scores, fell):
        for x, s, f in zip(vectors, scores, fell):
            cand = Candidate(np.array(x, dtype=float), float(s), bool(f), int(f))
            self.scores.append(cand.score)
            if self.best is None or better(cand, self.best):
                self.best = cand
            self._archive(cand)
        if self.progress is not None:
            self.progress(Progress(phase, len(self.scores), self.total, self.best.score))

    def _archive(self, cand):
        if any(np.array_equal(c.vector, cand.vector) for c in self.archive):
            return
        self.archive.append(cand)
        self.archive.sort(key=rank_key)
        del self.archive[self.archive_size:]

    def history(self) -> np.ndarray:
        scores = np.frombuffer(self.scores, dtype=float).copy()
        return np.stack([scores, np.maximum.accumulate(scores)], axis=1) if scores.size else (
            np.zeros((0, 2)))


def rank_key(c: Candidate):
    return (c.falls, -c.score)


def better(a: Candidate, b: Candidate) -> bool:
    """Standing beats fallen, fewer falls beat more; otherwise the higher score wins."""
    return rank_key(a) < rank_key(b)


def synthesize(space: ParameterSpace, evaluate: Evaluate, settings: SearchSettings, *,
               start: np.ndarray | None = None, reject_falls: bool = False,
               check: Check | None = None,
               progress: Callable[[Progress], None] | None = None, cancel=None,
               archive_size: int = 10) -> SearchResult:
    """Generate-and-test from random controllers (plus ``start``), then modify-and-test.

    ``check`` (optional) is a stricter test than the score, such as robustness of a gait:
    once the local search holds a controller that passes it, it only moves to controllers
    that pass it too, and the best one that passed is returned.
    ``cancel`` is anything with ``is_set()`` (a ``threading.Event``); it is checked between
    batches, and the best controller so far is returned either way.
    """
    rng = np.random.default_rng(settings.seed)
    if settings.neighbours:
        evaluate = _with_neighbours(evaluate, space, settings)
    if not settings.count_falls:
        evaluate = _any_fall(evaluate)
    # The start takes the place of one random controller (or is the only one tested).
    random_count = max(0, settings.random_trials - (start is not None))
    total = random_count + settings.local_trials + (start is not None)
    book = _Bookkeeper(total, progress, cancel, archive_size)

    # Phase 1: generate-and-test, drawn and evaluated one chunk at a time so that a large
    # budget never sits in memory at once (the draws are the same as drawn all together),
    # keeping only the best ``keep`` (a stable sort, so ties keep the order they came in).
    kept: list[Candidate] = []
    first = [space.clip(np.asarray(start, dtype=float))[None, :]] if start is not None else []
    remaining = random_count
    while first or remaining:
        if book.cancelled():
            break
        count = min(EVAL_CHUNK - len(first), remaining)
        chunk = np.vstack([*first, space.sample(rng, count, spread=settings.random_spread)])
        first, remaining = [], remaining - count
        scores, fell = evaluate(chunk)
        book.record("generate", chunk, scores, fell)
        kept += [Candidate(x.copy(), float(s), bool(f), int(f))
                 for x, s, f in zip(chunk, scores, fell)]
        kept = sorted(kept, key=rank_key)[: settings.keep]
    phase_trials = {"generate": len(book.scores)}
    if book.best is None:
        raise ValueError("search was cancelled before any controller was evaluated")
    origin = kept[0]

    # Phase 2: modify-and-test, from each of the first ``restarts`` kept controllers in turn.
    # One climb from the best random controller ends wherever that start's basin does; the
    # kept ones are the paper's pool of starts, so climbing from several is what makes the
    # result stop depending on which random controller happened to score best.
    if settings.local_trials and len(space) and not book.cancelled():
        local = {"anneal": _anneal, "greedy": _anneal, "cma": _cma}[settings.method]
        # Fewer kept than restarts (a derived search starts from its base alone): climb
        # from them again in turn, each climb with its own draws.
        starts = [kept[i % len(kept)] for i in range(settings.restarts)]
        shares = np.diff(np.linspace(0, settings.local_trials, len(starts) + 1).round()).astype(int)
        for i, (begin, share) in enumerate(zip(starts, shares)):
            if book.cancelled() or share < 1:
                break
            before = book.best_valid or book.best
            climb = replace(settings, local_trials=int(share),
                            seed=settings.seed + REPEAT_SEED_STRIDE * (i // len(kept)),
                            cma_sigma=settings.restart_sigma if i and settings.restart_sigma
                            else settings.cma_sigma)
            local(space, evaluate, climb, rng, begin, kept, book, reject_falls, check)
            if (book.best_valid or book.best) is not before:
                origin = begin  # the climb that found the result
    phase_trials["modify"] = len(book.scores) - phase_trials["generate"]
    validated = None
    if check is not None:
        if book.best_valid is None:
            for cand in [c for c in book.archive if not c.fell][:5]:
                if check(cand.vector):
                    book.validated(cand)
                    break
        validated = book.best_valid is not None
    best = book.best_valid or book.best
    return SearchResult(best=best, archive=book.archive, history=book.history(),
                        trials=len(book.scores), cancelled=book.cancelled(), start=origin,
                        phase_trials=phase_trials, validated=validated)


def neighbour_offsets(space: ParameterSpace, settings: SearchSettings) -> np.ndarray:
    """The moves from a trial to each of its neighbours: drawn once a search, from a stream
    of their own, so that trials are compared on the same neighbours and the search's own
    draws are those it makes without them."""
    rng = np.random.default_rng((settings.seed, NEIGHBOUR_STREAM))
    return rng.normal(0.0, settings.neighbour_noise,
                      (settings.neighbours, len(space))) * space.span


def _with_neighbours(evaluate: Evaluate, space: ParameterSpace,
                     settings: SearchSettings) -> Evaluate:
    offsets = neighbour_offsets(space, settings)

    def guarded(vectors):
        vectors = np.atleast_2d(vectors)
        count = len(vectors)
        moved = space.clip(vectors[:, None, :] + offsets[None, :, :])
        scores, falls = evaluate(np.vstack([vectors, moved.reshape(-1, vectors.shape[1])]))
        falls = np.asarray(falls).astype(int)
        neighbours_fell = (falls[count:].reshape(count, len(offsets)) > 0).sum(axis=1)
        scores = np.asarray(scores)[:count]
        if settings.neighbour_penalty:
            return scores - settings.neighbour_penalty * neighbours_fell, falls[:count]
        return scores, falls[:count] + neighbours_fell
    return guarded


def _any_fall(evaluate: Evaluate) -> Evaluate:
    def whether_fell(vectors):
        scores, fell = evaluate(vectors)
        return scores, np.asarray(fell) > 0
    return whether_fell


def perturb(space: ParameterSpace, x: np.ndarray, rng: np.random.Generator, count: int):
    """``count`` neighbours of x, each moving one random parameter by one step up or down."""
    proposals = np.repeat(x[None, :], count, axis=0)
    which = rng.integers(len(space), size=count)
    sign = rng.choice((-1.0, 1.0), size=count)
    proposals[np.arange(count), which] += sign * space.step[which]
    return space.clip(proposals)


def _temperature(settings: SearchSettings, kept: list[Candidate]) -> float:
    if settings.temperature is not None:
        return settings.temperature
    scores = np.array([c.score for c in kept])
    spread = float(np.std(scores)) if len(scores) > 1 else 0.0
    return max(0.05 * spread, 0.01 * abs(float(scores[0])), 1e-3)


def _anneal(space, evaluate, settings, rng, origin, kept, book, reject_falls, check):
    """Greedy descent or simulated annealing; each step tests a batch of neighbours."""
    per_step = settings.proposals_per_step
    steps = math.ceil(settings.local_trials / per_step)
    t0 = _temperature(settings, kept)
    current, current_valid = origin, False
    if check is not None and not origin.fell and check(origin.vector):
        current_valid = True
        book.validated(origin)
    done = 0
    for step in range(steps):
        if book.cancelled():
            return
        count = min(per_step, settings.local_trials - done)
        proposals = perturb(space, current.vector, rng, count)
        scores, fell = evaluate(proposals)
        done += count
        book.record("modify", proposals, scores, fell)
        order = sorted(range(count), key=lambda i: (int(fell[i]), -float(scores[i])))
        pick = Candidate(proposals[order[0]], float(scores[order[0]]), bool(fell[order[0]]),
                         int(fell[order[0]]))
        draw = rng.random()  # drawn every step so the stream does not depend on outcomes
        if reject_falls and pick.fell and not current.fell:
            continue
        if better(pick, current) or pick.score >= current.score and pick.falls == current.falls:
            accept = True
        elif settings.method == "anneal":
            temperature = t0 * settings.cooling ** (step / max(1, steps - 1))
            accept = draw < math.exp((pick.score - current.score) / temperature)
        else:
            accept = False
        if check is not None and (accept or not current_valid) and not pick.fell:
            # Once the search holds a controller that passes, it moves only to others that
            # pass too, so it climbs within the robust region instead of leaving it; until
            # then a passing controller beats a failing one, as standing beats fallen.
            passed = check(pick.vector)
            if current_valid and not passed:
                continue
            accept = accept or passed
            current_valid = passed
            if passed:
                book.validated(pick)
        elif check is not None and accept and current_valid:
            continue  # a fall never passes
        if accept:
            current = pick


def _cma(space, evaluate, settings, rng, origin, kept, book, reject_falls, check):
    """CMA-ES (pycma) in the unit box, started at the best generated controller."""
    import cma

    span = np.where(space.span > 0, space.span, 1.0)
    to_unit = lambda x: (x - space.lower) / span  # noqa: E731
    from_unit = lambda u: space.clip(space.lower + u * span)  # noqa: E731
    popsize = settings.popsize or max(4, settings.proposals_per_step * 2)
    es = cma.CMAEvolutionStrategy(
        to_unit(origin.vector), settings.cma_sigma,
        {"bounds": [0.0, 1.0], "popsize": popsize, "seed": int(settings.seed) + 1,
         "verbose": -9, "maxfevals": settings.local_trials},
    )
    if check is not None and not origin.fell and check(origin.vector):
        # As in annealing: a start that passes is kept, so the search never returns a
        # passing controller worse than the one it started from (the first generation's best
        # that passes, even one that walks backwards, would otherwise outrank it).
        book.validated(origin)
    done = 0
    while done < settings.local_trials and not book.cancelled():
        count = min(popsize, settings.local_trials - done)
        units = es.ask(number=popsize)
        vectors = np.array([from_unit(np.asarray(u)) for u in units[:count]])
        scores, fell = evaluate(vectors)
        done += count
        book.record("modify", vectors, scores, fell)
        if check is not None:
            # The generation's best is checked when it would be the best that passed so far.
            i = min(range(count), key=lambda j: (int(fell[j]), -float(scores[j])))
            cand = Candidate(vectors[i], float(scores[i]), bool(fell[i]), int(fell[i]))
            if not cand.fell and (book.best_valid is None or better(cand, book.best_valid)) \
                    and check(cand.vector):
                book.validated(cand)
        if count < popsize:
            break
        # Rejected falls rank below every trial that stands, and more falls lower still.
        penalty = 1.0e3 * np.asarray(fell, dtype=float) * reject_falls
        es.tell(units, list(-(np.asarray(scores) - penalty)))
