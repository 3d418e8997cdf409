"""What a simulation will cost, estimated before it starts, and refused when it is too much.

A typo in a horizon, a timestep or a trial budget should not hang the machine for a day or
ask for more memory than it has: each rollout and each synthesis is priced in simulated
steps and bytes first, and refused with the estimate and the setting to change.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

STEPS_PER_WALL_S = 250_000  # walker, 2 threads: README's 1,060 simulated s per wall s at 4 ms
MAX_WALL_S = 3_600.0  # s: work estimated to take longer than this is refused
MAX_STEPS = int(STEPS_PER_WALL_S * MAX_WALL_S)  # simulated steps, all trials together
MEMORY_FRACTION = 0.25  # of the machine's physical memory, for one rollout call's arrays
CHECK_ROWS = 4  # steps per trial step in a gait check: 2x horizon, plus 1x at half timestep


class CostError(ValueError):
    """Work past the limits; the message gives the estimate and the setting to change."""

    def __init__(self, message: str, *, steps: int, memory: int):
        self.steps, self.memory = steps, memory
        super().__init__(message)


@dataclass(frozen=True)
class Cost:
    steps: int  # simulated steps, all trials together
    memory: int  # bytes, peak of one rollout call's arrays

    @property
    def wall_s(self) -> float:
        """Estimated wall time (s) at the measured throughput."""
        return self.steps / STEPS_PER_WALL_S


def machine_memory() -> int:
    """Bytes of physical memory (a conservative 4 GiB where the platform will not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return 4 * 2**30


def memory_limit() -> int:
    return int(MEMORY_FRACTION * machine_memory())


def step_bytes(cm) -> int:
    """Bytes per trial per step of one rollout and its analysis (``Simulator.run``): the
    controls, rollout's state and sensor outputs, the frame copy and the fall/energy
    temporaries."""
    model = cm.model
    nlinks = len(cm.creature.links)
    floats = 2 * model.nu + 2 * cm.nstate + model.nsensordata + model.nv + 2 * nlinks
    return 8 * floats + 4 * nlinks  # and a few bool arrays per link


def rollout_cost(cm, nbatch: int, nstep: int) -> Cost:
    return Cost(steps=nbatch * nstep, memory=nbatch * nstep * step_bytes(cm))


def size(n: float) -> str:
    """Bytes for people: 17.9 GiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError


def duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def check(cost: Cost, what: str, change: str) -> Cost:
    """``cost`` if it is within the limits; else ``CostError`` saying ``what`` it is, the
    estimate, the limit and what to ``change``."""
    limit = memory_limit()
    if cost.memory > limit:
        raise CostError(f"{what} needs about {size(cost.memory)} of memory at once (the limit "
                        f"is {size(limit)}, {MEMORY_FRACTION:.0%} of this machine's); {change}",
                        steps=cost.steps, memory=cost.memory)
    if cost.steps > MAX_STEPS:
        raise CostError(f"{what} simulates about {cost.steps:.3g} steps, about "
                        f"{duration(cost.wall_s)} at ~{STEPS_PER_WALL_S:,} steps per second "
                        f"(the limit is {duration(MAX_WALL_S)}); {change}",
                        steps=cost.steps, memory=cost.memory)
    return cost


ROLLOUT_CHANGE = ("shorten the horizon (--horizon, [recipe] horizon) or lengthen the timestep "
                  "(--timestep)")
SEARCH_CHANGE = ("lower the trial budget (--trials, [search] random_trials and local_trials) "
                 "or shorten the horizon ([recipe] horizon)")


def check_rollout(cm, nbatch: int, nstep: int, dt: float) -> Cost:
    what = (f"simulating {nbatch} trial{'s' if nbatch != 1 else ''} of {nstep:,} steps "
            f"({(nstep - 1) * dt:g} s at a {dt:g} s timestep)")
    return check(rollout_cost(cm, nbatch, nstep), what, ROLLOUT_CHANGE)


def synthesis_cost(cm, settings, nstep: int, *, chunk: int, checked: bool) -> Cost:
    """Steps of a whole search (every trial, the gait checks if ``checked``, the final
    re-simulation) and the peak memory of its largest rollout call and its records."""
    trials = settings.random_trials + settings.local_trials + 1
    per_step = settings.proposals_per_step
    steps = trials * nstep
    if checked:
        # At most one check per modify-and-test step (per generation for CMA-ES) and a few
        # of the archive at the end; each is two trials of twice the horizon's steps.
        checks = math.ceil(settings.local_trials / per_step) + 6
        steps += checks * CHECK_ROWS * nstep
    batch = max(chunk, per_step, 2 * per_step)  # a generate chunk, a step, a CMA generation
    # Search keeps its buffers for the batch shape it last ran, while the next one runs.
    memory = 2 * rollout_cost(cm, batch, nstep).memory + 24 * trials
    return Cost(steps=steps, memory=memory)


def check_synthesis(cm, settings, horizon: float, dt: float, *, chunk: int,
                    checked: bool, name: str = "") -> Cost:
    nstep = round(horizon / dt) + 1
    trials = settings.random_trials + settings.local_trials
    what = (f"synthesizing {name or 'this recipe'} ({trials:,} trials of {horizon:g} s"
            f"{', gait checked' if checked else ''})")
    return check(synthesis_cost(cm, settings, nstep, chunk=chunk, checked=checked), what,
                 SEARCH_CHANGE)
