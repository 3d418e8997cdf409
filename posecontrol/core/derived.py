"""A derived recipe's graph, built on its base's synthesized cycle: the chain unwound from it
with the run-up's turns in front, the horizon those turns add, and a stop's chain run on
past the horizon for its blend check (Figure 7C)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .graph import GraphError, PoseGraph, cycle_order, cycle_period, unwind, unwinding
from .recipes import Recipe
from .validation import MAX_CYCLES


def rebase(recipe: Recipe, base_graph: PoseGraph, lead: int | None = None) -> PoseGraph:
    """The derived recipe's graph rebuilt on the base recipe's synthesized graph, ``lead``
    copies of its cycle in front (None: the run-up's, ``run_up_cycles``)."""
    if recipe.graph.topology != "unwound":
        return recipe.graph
    cycles, mod, then = unwinding(recipe.graph)
    # The base's synthesized durations become the "original" ones the derived search steps
    # from (5 % of them) and bounds against.
    synthesized = replace(base_graph, arcs=tuple(replace(a, nominal=None) for a in base_graph.arcs))
    if lead is None:
        lead = run_up_cycles(recipe, synthesized)
    if lead:
        mod = [f"{name.split('@')[0]}@{int(name.split('@')[1]) + lead}" for name in mod]
    return unwind(synthesized, cycles + lead, mod, then=then)


def rebased_horizon(recipe: Recipe, base_graph: PoseGraph) -> float:
    """The derived recipe's horizon once ``rebase`` has unwound its run-up: the run-up's
    cycles come before the chain, so the time after the chain stays what the recipe says."""
    lead = run_up_cycles(recipe, base_graph) if recipe.graph.topology == "unwound" else 0
    return recipe.horizon + lead * cycle_period(base_graph) if lead else recipe.horizon


def run_up_cycles(recipe: Recipe, base_graph: PoseGraph) -> int:
    """How many copies of ``base_graph``'s cycle ``rebase`` unwinds in front of the recipe's
    chain so that the base runs ``recipe.run_up`` s before the first modifiable copy.

    Three turns of a 0.23-s cycle before a stop are 0.7 s of a gait still getting under
    way; the recipe's cycle count cannot know the period its base will synthesize."""
    if not recipe.run_up:
        return 0
    cycles, mod, then = unwinding(recipe.graph)
    if not mod:
        return 0
    period = cycle_period(base_graph)
    # When the first modifiable copy begins, at the base's durations.
    before = unwind(base_graph, cycles, mod, then=then).modifiable_span(
        (cycles + 1) * period)[0]
    lead = max(0, int(np.ceil((recipe.run_up - before) / period - 1e-9)))
    if cycles + lead > MAX_CYCLES:
        raise GraphError(f"{recipe.name!r}: a run-up of {recipe.run_up:g} s of a "
                         f"{period:.3g}-s cycle unwinds {cycles + lead} cycles (at most "
                         f"{MAX_CYCLES}); shorten graph.run_up")
    return lead


def held_on(chain: PoseGraph, base: PoseGraph, horizon: float) -> tuple[PoseGraph, PoseGraph]:
    """A chain of ``base``'s cycle that holds its last pose (a stop), unwound on past
    ``horizon``, twice: with the base's values (the base gait running on, as in Figure 7A)
    and with the chain's, whose later copies all hold the chain's last pose (the same
    motion as the chain). The later copies are modifiable in both, so blending the two
    gives motions that hop on less and less; frozen at the base's values the chain itself
    would hold a pose from mid-hop and fall."""
    order = cycle_order(base)
    cycles = sum(1 for s in chain.states if s.name.startswith(order[0] + "@"))
    period = cycle_period(base)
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
