"""Objectives: what makes one motion better than another. Higher scores are better.

Each measure works on a whole batch of ``Trials`` at once and returns one finite number per
trial. A trial that fell is scored on its progress up to the fall, weighted by the fraction
of the trial it stayed up, minus a penalty that shrinks the longer it stayed up, so that
search still sees partial progress when (as with the paper's random starts) nearly every
early trial falls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import validation as v
from .measurements import cycle_frames, flights
from .trials import Trials

KINDS = ("distance", "speed", "stop", "uprightness", "getting_up", "cycle_speed")
FALL_RULES = ("penalize", "reject", "ignore")
# Which flights ``flight_weight`` rewards: any, only those taking off while one of the graph's
# modifiable states is active (the one hop of an unwound chain that may become a leap), or
# while one of ``flight_states`` is (the leap's hop, where the hop after it is modifiable too).
FLIGHT_FROM = ("anywhere", "modifiable", "states")
DIVERGED_SCORE = -1.0e3  # below anything a real trial scores; finite so statistics stay sane
SETTLE_FRACTION = 0.1  # uprightness is judged over this last part of the trial
# m: a centre of mass that stays this close (horizontally) to where it ends has come to rest;
# a Luxo standing in its held pose sways by a few mm, a hop moves it 20-50 cm
REST_RADIUS = 0.02


def _frame_values(series: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """series[b, frames[b]] for a (nbatch, nframe) array."""
    return np.take_along_axis(series, frames[:, None], axis=1)[:, 0]


def progress_frame(trials: Trials) -> np.ndarray:
    """The last frame that counts: the one before the fall, or the last one."""
    nframe = trials.qpos.shape[1]
    return np.clip(trials.fall_frame - 1, 0, nframe - 1)


def distance(trials: Trials, until: np.ndarray | None = None) -> np.ndarray:
    """Forward travel of the centre of mass (m), up to frame ``until`` (default: the end)."""
    x = trials.com[..., 0]
    end = np.full(len(trials), x.shape[1] - 1) if until is None else until
    return _frame_values(x, end) - x[:, 0]


def speed(trials: Trials, until: np.ndarray | None = None) -> np.ndarray:
    """Mean forward speed (m/s) of the centre of mass up to frame ``until``."""
    end = np.full(len(trials), trials.qpos.shape[1] - 1) if until is None else until
    elapsed = np.maximum(trials.times[end], trials.times[1])
    return distance(trials, end) / elapsed


def cycle_speed(trials: Trials, cycle_s: float, until: np.ndarray | None = None) -> np.ndarray:
    """Speed (m/s) of the centre of mass over its slowest whole cycle of ``cycle_s`` seconds,
    the first cycle (the start from rest) left out; up to frame ``until``.

    A gait scored by its slowest cycle cannot trade a few stumbles for a few long leaps:
    every bound must be long. Where fewer than two cycles end before ``until``, the mean
    speed up to there stands in.
    """
    nframe = trials.qpos.shape[1]
    end = np.full(len(trials), nframe - 1) if until is None else until
    dt = float(trials.times[1])
    per = max(1, round(cycle_s / dt))
    marks = np.arange(per, nframe, per)  # frames where the second and later cycles start
    x = trials.com[..., 0]
    if marks.size < 2:
        return speed(trials, end)
    advance = np.diff(x[:, marks], axis=1) / (per * dt)  # (nbatch, cycles after the first)
    complete = marks[1:][None, :] <= end[:, None]
    slowest = np.where(complete, advance, np.inf).min(axis=1)
    return np.where(complete.any(axis=1), slowest, speed(trials, end))


def stop_distance(trials: Trials, until: np.ndarray | None = None) -> np.ndarray:
    """The paper's stop measure f = x_max + (x_max - x_end), in m; smaller stops sooner."""
    x = trials.com[..., 0] - trials.com[:, :1, 0]
    end = np.full(len(trials), x.shape[1] - 1) if until is None else until
    frames = np.arange(x.shape[1])
    x_max = np.where(frames[None, :] <= end[:, None], x, -np.inf).max(axis=1)
    return x_max + (x_max - _frame_values(x, end))


def rest_frame(trials: Trials, radius: float = REST_RADIUS) -> np.ndarray:
    """(nbatch,) the first frame from which the centre of mass stays within ``radius`` m
    (horizontally) of where it is at the last frame: where a motion that holds its last pose
    has come to rest. 0 for one that never moved that far from there."""
    x = trials.com[..., 0]
    away = np.abs(x - x[:, -1:]) > radius
    nframe = x.shape[1]
    last_away = nframe - 1 - np.argmax(away[:, ::-1], axis=1)
    return np.where(away.any(axis=1), last_away + 1, 0)


def unsettled_time(trials: Trials, start_s: np.ndarray) -> np.ndarray:
    """(nbatch,) s: how long after ``start_s`` (per trial, s) the centre of mass comes to rest
    (``rest_frame``), 0 for one at rest by then; a trial that fell never came to rest, and
    counts the whole time from ``start_s`` to its last frame."""
    rest = trials.times[rest_frame(trials)]
    rest = np.where(trials.fell, trials.times[-1], rest)
    return np.maximum(0.0, rest - np.asarray(start_s))


def foot_slide(trials: Trials, allowed: np.ndarray, until: np.ndarray | None = None):
    """Horizontal travel (m) of the links allowed on the ground while they touch it, summed
    over those links: zero for feet that are planted, the whole distance for a shuffle."""
    mid_x = trials.endpoints[..., 0][:, :, allowed].mean(axis=-1)  # (nbatch, nframe, nfeet)
    on_ground = trials.touching[:, :, allowed]
    planted = on_ground[:, 1:] & on_ground[:, :-1]
    travel = np.where(planted, np.abs(np.diff(mid_x, axis=1)), 0.0)
    if until is not None:
        frames = np.arange(travel.shape[1])
        travel = np.where((frames[None, :] < until[:, None])[..., None], travel, 0.0)
    return travel.sum(axis=(1, 2))


def airborne_time(trials: Trials, allowed: np.ndarray, until: np.ndarray | None = None):
    """Time (s) with none of the links allowed on the ground touching it: zero for a walk,
    which always has a foot down; a run or a hop spends part of each stride in the air."""
    airborne = ~trials.touching[:, :, allowed].any(axis=-1)  # (nbatch, nframe)
    if until is not None:
        frames = np.arange(airborne.shape[1])
        airborne &= frames[None, :] <= until[:, None]
    return airborne.sum(axis=1) * float(trials.times[1] - trials.times[0])


MIN_SWING_S = 0.1  # s off the ground for a foot's lift to count as a step, not a bounce


def foot_lift(trials: Trials, allowed: np.ndarray, until: np.ndarray | None = None,
              min_swing_s: float = MIN_SWING_S) -> np.ndarray:
    """(nbatch,) m: how high the feet (the links allowed on the ground) lift in a step, for
    the foot that lifts less: per foot, the median over its swings (each spell of at least
    ``min_swing_s`` off the ground, up to frame ``until``) of the highest its lower end rose
    above the lowest that end came in the trial, which on firm ground is where it stands.

    0 for a foot that never leaves the ground (a skate, a one-footed hop); a shuffle's
    1-2 cm, a walk's 5 cm or more. The median, not the peak: one high kick is not a gait.
    """
    z = trials.endpoints[..., 2][:, :, allowed].min(axis=-1)  # (nbatch, nframe, nfeet)
    off = ~trials.touching[:, :, allowed]
    nbatch, nframe, nfeet = z.shape
    if until is not None:
        off &= (np.arange(nframe)[None, :] <= until[:, None])[..., None]
    rise = z - z.min(axis=1, keepdims=True)
    shortest = max(1, round(min_swing_s / float(trials.times[1] - trials.times[0])))
    padded = np.zeros((nbatch, nframe + 2, nfeet), dtype=np.int8)
    padded[:, 1:-1] = off
    edges = np.diff(padded, axis=1)  # +1 at a lift-off, -1 one past the touch-down
    out = np.zeros(nbatch)
    for b in range(nbatch):
        per_foot = []
        for f in range(nfeet):
            ups, downs = np.flatnonzero(edges[b, :, f] == 1), np.flatnonzero(edges[b, :, f] == -1)
            peaks = [rise[b, i:j, f].max() for i, j in zip(ups, downs, strict=True)
                     if j - i >= shortest]
            per_foot.append(float(np.median(peaks)) if peaks else 0.0)
        out[b] = min(per_foot, default=0.0)
    return out


def strike_speed(trials: Trials, until: np.ndarray | None = None) -> np.ndarray:
    """The fastest (m/s) any link came down in a step that ended with it on the ground.

    A link arriving at v m/s travels up to v * timestep into the ground before the contact
    exists (mjcf.py), so this bounds the visible sinking at any step's phase, where the
    deepest penetration depends on where in its step a link happened to cross z = 0."""
    z = trials.endpoints[..., 2].min(axis=-1)  # (nbatch, nframe, nlinks): lower end centre
    descent = (z[:, :-1] - z[:, 1:]) / float(trials.times[1] - trials.times[0])
    landing = trials.touching[:, 1:]
    if until is not None:
        frames = np.arange(landing.shape[1])
        landing = landing & (frames[None, :] < until[:, None])[..., None]
    return np.where(landing, np.maximum(descent, 0.0), 0.0).max(axis=(1, 2))


def base_centre(trials: Trials, allowed: np.ndarray) -> np.ndarray:
    """(nbatch, nframe, 3): mean of the end points of the links allowed on the ground."""
    return trials.endpoints[:, :, allowed].mean(axis=(2, 3))


def uprightness(trials: Trials, allowed: np.ndarray) -> np.ndarray:
    """(nbatch, nframe) angle (rad) from horizontal of the line from base centre to COM."""
    base = base_centre(trials, allowed)
    dx = trials.com[..., 0] - base[..., 0]
    dz = trials.com[..., 2] - base[..., 2]
    return np.arctan2(dz, np.abs(dx))


def rise(trials: Trials) -> np.ndarray:
    """(nbatch, nframe) m: the height of the root link's tail, the walker's shoulders."""
    return trials.endpoints[:, :, 0, 1, 2]  # link 0: a creature lists parents first


def getting_up(trials: Trials) -> np.ndarray:
    """(nbatch,) how far a creature that starts lying gets up and stays up: the root's tail
    height (m) averaged over the trial, plus the same over its last ``SETTLE_FRACTION``, plus
    the fraction of that last part in which its fall rules say it is up.

    The paper's uprightness (the COM over the feet) also rewards poses that are not standing:
    on the firm ground the walker's search ended in a back bridge, torso tipped past
    horizontal with the COM over its feet (1.37 of a standing 1.57). Shoulder height has no
    such bridge or headstand to offer and rewards sitting, kneeling and crouching on the way
    up in order; averaged over the trial it also credits a lunge that comes up for a moment,
    which search can then extend. Only standing by the fall rules (torso within
    ``fall_pitch``, hips above ``fall_height``, only feet on the ground) earns the last term.
    """
    if trials.down is None:
        raise ValueError("getting_up needs the trials' fall rules per frame (Trials.down)")
    height = rise(trials)
    settle = max(1, int(SETTLE_FRACTION * height.shape[1]))
    standing = 1.0 - trials.down[:, -settle:].mean(axis=1)
    return height.mean(axis=1) + height[:, -settle:].mean(axis=1) + standing


@dataclass(frozen=True)
class Objective:
    kind: str = "distance"
    energy_weight: float = 0.0  # score units per kJ of actuator work
    slide_weight: float = 0.0  # score units per m of feet sliding on the ground
    airborne_weight: float = 0.0  # score units per s with no foot on the ground (a walk: none)
    # A value to reach instead of a maximum (a walk at 0.7 m/s): the score is then minus the
    # measure's distance from it, in the measure's units.
    target: float | None = None
    falls: str = "penalize"  # penalize | reject (local search never accepts a fall) | ignore
    fall_penalty: float = 1.0  # score units for falling at once; less the longer it stood
    cycle_s: float = 0.0  # s, the gait's period: the cycle that cycle_speed judges
    flight_weight: float = 0.0  # score units per m of the longest flight (a leap's size)
    flight_from: str = "anywhere"  # FLIGHT_FROM: which flights flight_weight counts
    flight_states: tuple[str, ...] = ()  # flight_from = "states": the states it counts in
    # rad: the search counts a trial as fallen this much before the creature's fall_pitch,
    # so that a gait does not ride the tilt limit where any change of it topples
    pitch_margin: float = 0.0
    # score units per m/s by which the fastest strike on the ground exceeds strike_limit
    strike_weight: float = 0.0
    strike_limit: float = 0.0  # m/s
    # score units per m by which foot_lift falls short of lift_target (m): a walk's feet
    # clear the ground, a shuffle's skim it
    lift_weight: float = 0.0
    lift_target: float = 0.0
    # score units per s by which the centre of mass comes to rest (within REST_RADIUS of where
    # it ends) later than settle_after s after the first modifiable state begins: a stop is
    # done within that time, where x_max + (x_max - x_end) alone cannot tell a stop from a
    # slow creep of a few cm that ends in the same place
    settle_weight: float = 0.0
    settle_after: float = 0.0  # s
    # score units per unit by which the counted flight's hop falls short of a leap (see
    # ``leap_shortfall``): its cycle's advance short of leap_ratio × the median of the other
    # cycles', its flight short of outlasting and outflying every other flight. distance plus
    # flight_weight alone lets a search lengthen every hop a little, or stretch the leap's
    # flight while another hop stays in the air as long.
    leap_weight: float = 0.0
    leap_ratio: float = 1.5
    # score units taken once from every trial that is not yet a leap (its shortfall above 0)
    # or that falls: the leap's targets as a gate. With the shortfall alone, a climb whose
    # hops run further outscores one that leaps (Luxo seeds 1 and 4, 2026-12-24); as large
    # as the score's range, any leap that stands outranks every trial that is not one.
    leap_penalty: float = 0.0

    def __post_init__(self):
        v.string(self.kind, "objective.kind", choices=KINDS)
        v.string(self.falls, "objective.falls", choices=FALL_RULES)
        v.string(self.flight_from, "objective.flight_from", choices=FLIGHT_FROM)
        states = self.flight_states
        if isinstance(states, str) or not all(isinstance(n, str) for n in states):
            raise v.FieldError("objective.flight_states", "must be a list of state names")
        object.__setattr__(self, "flight_states", tuple(states))
        if (self.flight_from == "states") != bool(self.flight_states):
            raise v.FieldError("objective.flight_states",
                               "names the states a counted flight takes off in: give it with "
                               "flight_from = 'states', and only then")
        for name in ("energy_weight", "slide_weight", "fall_penalty", "airborne_weight",
                     "flight_weight", "strike_weight", "lift_weight", "settle_weight",
                     "leap_weight", "leap_penalty"):
            # A weight of inf or nan makes every score non-finite: every trial would tie at
            # DIVERGED_SCORE and the search would learn nothing.
            value = v.number(getattr(self, name), f"objective.{name}", low=0.0,
                             high=v.MAX_WEIGHT, unit="score units")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "pitch_margin", v.number(
            self.pitch_margin, "objective.pitch_margin", low=0.0, high=v.MAX_PITCH, unit="rad"))
        limit = v.number(self.strike_limit, "objective.strike_limit", low=0.0,
                         high=v.MAX_WEIGHT, unit="m/s")
        object.__setattr__(self, "strike_limit", limit)
        object.__setattr__(self, "lift_target", v.number(
            self.lift_target, "objective.lift_target", low=0.0, high=v.MAX_WEIGHT, unit="m"))
        object.__setattr__(self, "settle_after", v.number(
            self.settle_after, "objective.settle_after", low=0.0, high=v.MAX_HORIZON, unit="s"))
        object.__setattr__(self, "leap_ratio", v.number(
            self.leap_ratio, "objective.leap_ratio", low=1.0, high=v.MAX_WEIGHT))
        if self.leap_penalty and not self.leap_weight:
            raise v.FieldError("objective.leap_penalty",
                               "is taken from a trial short of the leap that leap_weight "
                               "measures: set leap_weight")
        if self.leap_weight and self.flight_from == "anywhere":
            raise v.FieldError("objective.leap_weight",
                               "judges the flight that takes off in the leap's states: set "
                               "flight_from ('modifiable' or 'states')")
        if self.lift_weight and not self.lift_target:
            raise v.FieldError("objective.lift_weight",
                               "penalizes a foot lift short of lift_target: set lift_target (m)")
        if self.kind == "cycle_speed":
            # The slowest cycle needs its length; a recipe takes it from the fixed period.
            value = v.positive(self.cycle_s, "objective.cycle_s", high=v.MAX_HORIZON, unit="s")
            object.__setattr__(self, "cycle_s", value)
        if self.target is not None:
            object.__setattr__(self, "target", v.number(self.target, "objective.target"))

    @property
    def counts_falls(self) -> bool:
        return self.falls != "ignore"

    @property
    def needs_takeoff(self) -> bool:
        """Whether ``score`` needs each trial's take-off window: a flight weight or a leap
        term that counts only the flights taking off in certain states."""
        return bool((self.flight_weight or self.leap_weight) and self.flight_from != "anywhere")

    @property
    def needs_graph(self) -> bool:
        """Whether ``score`` needs each trial's graph: to know in which states a rewarded
        flight took off, or when the modifiable states begin (``settle_weight``)."""
        return self.needs_takeoff or bool(self.settle_weight)

    def windows(self, graphs, horizon: float) -> dict:
        """``score``'s keyword arguments from each trial's graph: the take-off windows
        (``takeoff_windows``) and the modifiable states' spans, where the objective uses them."""
        out = {}
        if self.needs_takeoff:
            out["takeoff"] = self.takeoff_windows(graphs, horizon)
        if self.leap_weight:
            out["cycles"] = list(graphs)
        if self.settle_weight:
            out["modifiable"] = np.array([g.modifiable_span(horizon)
                                          for g in graphs]).reshape(-1, 2)
        return out

    def measure(self, trials: Trials, allowed: np.ndarray, until: np.ndarray | None = None):
        """The raw measure per trial: m, m/s (speed, cycle_speed), -m (stop) or rad
        (uprightness), m + fraction (getting_up); with a ``target``, minus its distance from
        the target."""
        value = self._raw(trials, allowed, until)
        return value if self.target is None else -np.abs(value - self.target)

    def _raw(self, trials: Trials, allowed: np.ndarray, until: np.ndarray | None = None):
        if self.kind == "distance":
            return distance(trials, until)
        if self.kind == "speed":
            return speed(trials, until)
        if self.kind == "stop":
            return -stop_distance(trials, until)
        if self.kind == "cycle_speed":
            return cycle_speed(trials, self.cycle_s, until)
        if self.kind == "getting_up":
            return getting_up(trials)
        angle = uprightness(trials, allowed)
        nframe = angle.shape[1]
        end = np.full(len(trials), nframe - 1) if until is None else until
        settle = max(1, int(SETTLE_FRACTION * nframe))
        frames = np.arange(nframe)
        window = (frames[None, :] <= end[:, None]) & (frames[None, :] > end[:, None] - settle)
        return np.where(window, angle, 0.0).sum(axis=1) / window.sum(axis=1)

    def takeoff_windows(self, graphs, horizon: float) -> np.ndarray | None:
        """(len(graphs), 2) s: per graph, the window in which a flight must take off to count
        for ``flight_weight``; None where any flight counts."""
        if self.flight_from == "anywhere":
            return None
        if self.flight_from == "modifiable":
            return np.array([g.modifiable_span(horizon) for g in graphs]).reshape(-1, 2)
        return np.array([state_span(g, self.flight_states, horizon)
                         for g in graphs]).reshape(-1, 2)

    def score(self, trials: Trials, allowed: np.ndarray, takeoff: np.ndarray | None = None,
              modifiable: np.ndarray | None = None, cycles=None) -> np.ndarray:
        """Scores per trial; ``takeoff`` (nbatch, 2) s: the window in which a flight must
        take off to count for ``flight_weight`` (``takeoff_windows``) when ``flight_from``
        is not "anywhere"; ``modifiable`` (nbatch, 2) s: the window of modifiable states
        (``PoseGraph.modifiable_span``), from whose start ``settle_after`` counts; ``cycles``:
        each trial's graph, whose cycles ``leap_weight`` compares."""
        if self.needs_takeoff and takeoff is None:
            raise ValueError(f"objective.flight_from = {self.flight_from!r} needs each trial's "
                             "window of take-off states")
        if self.settle_weight and modifiable is None:
            raise ValueError("objective.settle_weight needs each trial's window of modifiable "
                             "states")
        if self.leap_weight and cycles is None:
            raise ValueError("objective.leap_weight needs each trial's graph")
        until = progress_frame(trials) if self.counts_falls else None
        value = self.measure(trials, allowed, until)
        if self.counts_falls:
            survived = until / max(1, trials.qpos.shape[1] - 1)
            # Progress before a fall counts in proportion to the time stood, so that a lunge
            # that falls early never outranks staying up longer.
            fallen = value - np.abs(value) * (1.0 - survived) - self.fall_penalty * (2.0 - survived)
            value = np.where(trials.fell, fallen, value)
        value = value - self.energy_weight * trials.energy / 1000.0
        if self.slide_weight:
            value = value - self.slide_weight * foot_slide(trials, allowed, until)
        if self.airborne_weight:
            value = value - self.airborne_weight * airborne_time(trials, allowed, until)
        if self.flight_weight:
            window = takeoff if self.flight_from != "anywhere" else None
            value = value + self.flight_weight * longest_flight(trials, window)
        if self.strike_weight:
            excess = np.maximum(0.0, strike_speed(trials, until) - self.strike_limit)
            value = value - self.strike_weight * excess
        if self.lift_weight:
            short = np.maximum(0.0, self.lift_target - foot_lift(trials, allowed, until))
            value = value - self.lift_weight * short
        if self.settle_weight:
            # Every fall costs the same here (it never comes to rest), so that falls keep
            # the order the rest of the score gives them: which stood longest.
            late = unsettled_time(trials, modifiable[:, 0] + self.settle_after)
            value = value - self.settle_weight * late
        if self.leap_weight:
            short = leap_shortfall(trials, takeoff, cycles, self.leap_ratio)
            # A fall is never the leap: a tumble's flight and advance can pass for one, and
            # rewarded, it drags the search to where every trial tumbles (Luxo seed 4).
            missed = (short > 0) | trials.fell
            value = value - self.leap_weight * short - self.leap_penalty * missed
        value = np.where(trials.diverged | ~np.isfinite(value), DIVERGED_SCORE, value)
        return value

    def to_dict(self) -> dict:
        return {"kind": self.kind, "energy_weight": self.energy_weight, "falls": self.falls,
                "fall_penalty": self.fall_penalty, "slide_weight": self.slide_weight,
                **({"cycle_s": self.cycle_s} if self.cycle_s else {}),
                **({"airborne_weight": self.airborne_weight} if self.airborne_weight else {}),
                **({"target": self.target} if self.target is not None else {}),
                **({"flight_weight": self.flight_weight} if self.flight_weight else {}),
                **({"flight_from": self.flight_from} if self.flight_from != "anywhere" else {}),
                **({"flight_states": list(self.flight_states)} if self.flight_states else {}),
                **({"pitch_margin": self.pitch_margin} if self.pitch_margin else {}),
                **({"strike_weight": self.strike_weight} if self.strike_weight else {}),
                **({"strike_limit": self.strike_limit} if self.strike_limit else {}),
                **({"lift_weight": self.lift_weight, "lift_target": self.lift_target}
                   if self.lift_weight else {}),
                **({"settle_weight": self.settle_weight, "settle_after": self.settle_after}
                   if self.settle_weight else {}),
                **({"leap_weight": self.leap_weight, "leap_ratio": self.leap_ratio}
                   if self.leap_weight else {}),
                **({"leap_penalty": self.leap_penalty} if self.leap_penalty else {})}


def state_span(graph, names, horizon: float) -> tuple[float, float]:
    """(start, end) s: from the schedule's first entry into one of the states ``names`` until
    it leaves the last one of them it visits before ``horizon``; (0, 0) when it visits none."""
    starts, visited = graph.segments(horizon)
    ends = np.append(starts[1:], horizon)
    hits = [i for i, name in enumerate(visited) if name in set(names)]
    if not hits:
        return 0.0, 0.0
    return float(starts[hits[0]]), float(ends[hits[-1]])


# -- measures: what families are solved for and variations compared by ----------------------

def longest_flight(trials: Trials, takeoff: np.ndarray | None = None) -> np.ndarray:
    """(nbatch,) m: the longest forward travel of the COM while no link touches the ground,
    from the last frame on the ground before take-off to the first one after landing; with
    ``takeoff`` (nbatch, 2) s, only flights whose first airborne frame lies in that window."""
    airborne = ~trials.touching.any(axis=-1)  # (nbatch, nframe)
    x, times = trials.com[..., 0], trials.times
    out = np.zeros(len(trials))
    for b in range(len(trials)):
        edges = np.diff(np.concatenate([[0], airborne[b].astype(np.int8), [0]]))
        takeoffs, landings = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        for up, down in zip(takeoffs, landings):
            if takeoff is not None and not takeoff[b, 0] <= times[up] < takeoff[b, 1]:
                continue
            before, after = max(up - 1, 0), min(down, x.shape[1] - 1)
            out[b] = max(out[b], float(x[b, after] - x[b, before]))
    return out


MEASURES: dict[str, tuple[Callable[[Trials], np.ndarray], str]] = {
    "speed": (speed, "m/s"),  # mean forward COM speed over the horizon
    "distance": (distance, "m"),  # forward COM travel over the horizon
    "stop_distance": (stop_distance, "m"),  # the paper's x_max + (x_max - x_end)
    "leap": (longest_flight, "m"),  # the longest flight
}


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for value in np.unique(x):  # ties share their mean rank
        same = x == value
        ranks[same] = ranks[same].mean()
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation: how monotone ``b`` is in ``a`` (1 or -1: exactly)."""
    ra, rb = _ranks(np.asarray(a, float)), _ranks(np.asarray(b, float))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denom = np.sqrt((ra**2).sum() * (rb**2).sum())
    return float((ra * rb).sum() / denom) if denom > 0 else 0.0


# How far past every other flight the leap's must reach, in length and in duration, before
# leap_shortfall stops counting: a tie to the millisecond is not a leap anyone can see.
LEAP_MARGIN = 0.05


def leap_shortfall(trials: Trials, takeoff: np.ndarray, graphs, ratio: float) -> np.ndarray:
    """(nbatch,) how far each trial is from a leap, 0 once it is one. The leap is the longest
    flight taking off in ``takeoff`` (nbatch, 2) s, and its cycle the one (of the graph's, see
    ``cycle_advance``) it takes off in. The sum of: ``ratio`` less that cycle's advance over
    the median of the other cycles'; and for its length and its duration each, the fraction
    by which it falls short of (1 + LEAP_MARGIN) × the longest other flight's. With no such
    flight, the most it can be: ``ratio`` + 2 (+ LEAP_MARGIN each)."""
    out = np.full(len(trials), ratio + 2.0 * (1.0 + LEAP_MARGIN))
    x = trials.com[..., 0]
    for b, (trial_flights, graph) in enumerate(zip(flights(trials), graphs, strict=True)):
        counted = [f for f in trial_flights if takeoff[b, 0] <= f["start_s"] < takeoff[b, 1]]
        if not counted:
            continue
        leap = max(counted, key=lambda f: f["length_m"])
        others = [f for f in trial_flights if f is not leap]
        short = 0.0
        for key in ("length_m", "duration_s"):
            longest = max((f[key] for f in others), default=0.0)
            if longest > 0:
                short += max(0.0, (1.0 + LEAP_MARGIN) - leap[key] / longest)
        frames = cycle_frames(graph, trials.times)
        frames = frames[frames < x.shape[1]]
        if len(frames) >= 3:
            advance = np.diff(x[b, frames])
            takeoff_frame = int(np.searchsorted(trials.times, leap["start_s"]))
            cycle = min(max(int(np.searchsorted(frames, takeoff_frame, side="right")) - 1, 0),
                        len(advance) - 1)
            median = float(np.median(np.delete(advance, cycle)))
            if median > 0:
                short += max(0.0, ratio - float(advance[cycle]) / median)
        out[b] = short
    return out
