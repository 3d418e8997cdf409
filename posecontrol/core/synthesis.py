"""From a recipe to a stored controller: bind the pieces, search, check, summarise.

``run_recipe`` builds the recipe's ``Problem`` (a derived recipe's on its base's result),
searches it, checks the best controller and returns it as a ``Controller`` with its
trajectory and a summary of plain data.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from . import cost
from .controller import Controller
from .creature import Creature, CreatureModel
from .derived import held_on, rebase, rebased_horizon, run_up_cycles
from .graph import GraphError, PoseGraph
from .measurements import body_length, contact_slip, cycle_advance, flights, penetration
from .objectives import (
    Objective,
    distance,
    foot_lift,
    leap_shortfall,
    rest_frame,
    strike_speed,
)
from .problem import Problem, fall_rules_for, gait_check_text, is_cyclic
from .recipes import Recipe
from .search import (
    EVAL_CHUNK,
    Progress,
    SearchResult,
    SearchSettings,
    neighbour_offsets,
    synthesize,
)
from .trials import Trials, diagnose_divergence, fall_cause

# The depth at which a contact is seen to sink into the floor (issue 7's bar for the bundled
# creatures, which their timesteps are sized to meet).
VISIBLE_SINK_M = 0.005
# A link arriving at v m/s goes up to v * timestep into the ground before the contact exists
# (mjcf.py), and the contact's time constant is two steps, so the sink shrinks with the step
# about in proportion. Measured: two drawn rigs' synthesized gaits, resimulated, sank 7.8, 5.5,
# 3.7 and 2.1 mm at 4, 2.5, 2 and 1 ms (a kangaroo) and 15.5, 5.9 and 4.6 mm at 4, 2 and 1 ms
# (a two-legged hopper); Luxo's hop searched at 6 ms sank 12.3 mm and at the 1.9 ms suggested
# 3.0 mm, the cheetah's bound 17.4 mm at 6 ms and 4.6 mm at 1.3 ms. The step suggested keeps
# this much room below the proportion.
SINK_STEP_ROOM = 0.8


def divergence_fields(trials: Trials, creature_model: CreatureModel, index: int = 0) -> dict:
    """Summary fields for trial ``index``: ``{"diverged": False}``, or for a diverged one
    the diagnosis and the measures nulled, since a blown-up simulation measured nothing."""
    diagnosis = diagnose_divergence(trials, creature_model, index)
    if diagnosis is None:
        return {"diverged": False}
    return {"diverged": True, "divergence": diagnosis, "score": None, "distance_m": None,
            "speed_mps": None, "energy_j": None}


def timestep_for_sink(summary: dict, timestep: float) -> float | None:
    """For a result whose contacts sink visibly into the ground, the creature's timestep (s)
    that should keep them within ``VISIBLE_SINK_M``; None if they do already, or if it fell
    or diverged: a body crashing down sinks too, and the step is not what to mend there."""
    sink = summary.get("penetration_max_m")
    if summary.get("diverged") or summary.get("fell") or sink is None or sink <= VISIBLE_SINK_M:
        return None
    step = timestep * SINK_STEP_ROOM * VISIBLE_SINK_M / sink
    return max(1.0e-4, float(np.floor(step * 1.0e4)) / 1.0e4)  # rounded down, to 0.1 ms


def sink_warning(summary: dict, timestep: float, suggested: float) -> str:
    return (f"contacts sink up to {summary['penetration_max_m'] * 1000:.1f} mm into the "
            f"ground, striking it at up to {summary['strike_speed_mps']:.1f} m/s over "
            f"{timestep * 1000:g}-ms steps: a timestep of {suggested * 1000:g} ms or less "
            f"should keep them within {VISIBLE_SINK_M * 1000:g} mm")


def summarize(trials: Trials, objective: Objective, allowed: np.ndarray, *,
              creature: Creature | None = None, graph: PoseGraph | None = None) -> dict:
    """The first trial's outcome; with the creature and graph, also how it met the ground
    (see ``penetration``, ``contact_slip``, ``body_length``, ``cycle_advance``, ``flights``)
    and, where it fell, which fall rule it broke (``fall_cause``)."""
    d = float(distance(trials)[0])
    horizon = float(trials.times[-1])
    windows = {}
    if objective.needs_graph:
        if graph is None:
            raise ValueError("an objective with flight_from or settle_weight is scored with "
                             "its graph")
        windows = objective.windows([graph], horizon)
    contact = {}
    if creature is not None and graph is not None:
        radii = np.array([link.radius for link in creature.links])
        contact = {
            "penetration_max_m": round(float(penetration(trials, radii)[0]), 4),
            "slip_m": round(float(contact_slip(trials, radii)[0]), 4),
            "strike_speed_mps": round(float(strike_speed(trials)[0]), 3),
            "foot_lift_m": round(float(foot_lift(trials, creature.ground_allowed)[0]), 4),
            "body_length_m": round(body_length(creature), 4),
            "cycle_advance_m": [round(v, 4) for v in cycle_advance(trials, graph)[0]],
            "flights": flights(trials)[0],
        }
        # Judged by the rules the trials were: those the objective leaves on.
        cause = fall_cause(fall_rules_for(creature, objective), trials)
        if cause:
            contact["fall_cause"] = cause
    if graph is not None and not is_cyclic(graph):
        contact.update(rest_fields(trials, graph))
    if objective.leap_weight and graph is not None:
        # How far the motion is from the leap its objective asks for (0: it is one).
        contact["leap_shortfall"] = round(float(leap_shortfall(
            trials, windows["takeoff"], [graph], objective.leap_ratio)[0]), 4)
    return {
        "score": float(objective.score(trials, allowed, **windows)[0]),
        "distance_m": round(d, 4),
        "speed_mps": round(d / horizon, 4) if horizon else 0.0,
        "fell": bool(trials.fell[0]),
        "diverged": bool(trials.diverged[0]),
        "energy_j": round(float(trials.energy[0]), 2),
        "sim_s": horizon,
        **contact,
    }


def rest_fields(trials: Trials, graph: PoseGraph) -> dict:
    """For a chain that holds its last pose (a stop, a get-up), when the first trial came to
    rest (``rest_frame``): ``settled_s`` from its first modifiable state's start (the stop
    beginning), and for a chain of a cycle's copies ``settled_cycles``, the same in that
    cycle's periods (the hops of a hop); None for a trial that fell."""
    horizon = float(trials.times[-1])
    begins = graph.modifiable_span(horizon)[0]
    settled = None if trials.fell[0] else float(trials.times[rest_frame(trials)[0]]) - begins
    out = {"settled_s": None if settled is None else round(settled, 4)}
    if graph.topology == "unwound":
        starts, visited = graph.segments(horizon)
        home = graph.start.split("@")[0]
        entries = [t for t, name in zip(starts, visited, strict=True)
                   if name.split("@")[0] == home]
        if len(entries) >= 2:
            period = entries[1] - entries[0]  # the first cycle, in a stop still the base's
            out["settled_cycles"] = None if settled is None else round(float(settled / period), 3)
    return out


@dataclass
class Synthesis:
    controller: Controller
    trials: Trials  # the chosen controller's trajectory over the horizon
    search: SearchResult
    summary: dict
    base: Synthesis | None = None


def run_recipe(recipe: Recipe, *, seed: int | None = None, trials: int | None = None,
               threads: int | None = None, progress: Callable[[Progress], None] | None = None,
               cancel=None, backend: str = "mujoco",
               _base: Synthesis | None = None) -> Synthesis:
    """Synthesize the recipe's controller; a derived recipe first synthesizes its base
    (``_base``: its result already synthesized).

    ``backend`` runs the search's trials ("mujoco", or "warp": MuJoCo Warp); whatever ran
    them, the chosen controller is simulated and checked on C MuJoCo, and that is the
    result (``summary["backend_check"]`` compares the two scores). Where no trial stays up
    and the recipe has a ``fallback_graph``, that graph is searched from the same base, and
    the summary's ``fallback`` says what the first search reached. Where the result fails its
    checks and the recipe has a ``fallback_base``, the recipe is searched again on that base
    (the summary's ``fallback_base`` says what each search failed and which was kept)."""
    given = recipe
    started = time.perf_counter()
    if recipe.fallback_base is not None and _base is None:
        run = dict(seed=seed, trials=trials, threads=threads, cancel=cancel, backend=backend)
        first = run_recipe(replace(recipe, fallback_base=None), progress=progress, **run)
        return _search_on_fallback_base(recipe, first, started, progress=progress, **run)
    settings = recipe.search if seed is None else replace(recipe.search, seed=seed)
    if trials is not None:
        settings = scale_budget(settings, trials)

    base_result, graph, lead = None, recipe.graph, 0
    if recipe.base is not None:
        # A seed given for a derived recipe reseeds its base too: the derived motion is only
        # as seed-independent as the base it is built on, and must be checkable as such.
        base_result = _base or run_recipe(recipe.base, seed=seed, threads=threads,
                                          progress=progress, cancel=cancel, backend=backend)
        graph = rebase(recipe, base_result.controller.graph)
        lead = run_up_cycles(recipe, base_result.controller.graph)
        recipe = replace(recipe, horizon=rebased_horizon(recipe, base_result.controller.graph))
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
        if recipe.blend_check and not is_cyclic(graph):
            base_graph = (base_result.controller.graph if base_result is not None
                          else recipe.unwound_from)
            if base_graph is None:
                raise GraphError(f"{recipe.name!r}: the blend check of a chain that holds its "
                                 "last pose blends it with the cycle it was unwound from, and "
                                 "there is none: unwind a cyclic graph, or name a base recipe")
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
            # The search is gated on staying up only; whether the gait keeps its pace past
            # the horizon is checked and reported on the result (not tried as a gate: every
            # bundled search would take another path, each to be measured again).
            checks_of.append(lambda x: {"passed": problem.robustness(x)["stays_up"]})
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
            guard = np.arange(1, recipe.blend_guard + 1) / (recipe.blend_guard + 1)
            evaluate = lambda x: family.evaluate_guarded(  # noqa: E731
                to_family(x), family_origin, guard)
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
        neighbours = (_neighbours_fell(problem, chosen.vector, settings)
                      if settings.neighbours else None)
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
        if final.fell[0] and not final.diverged[0] and recipe.objective.falls == "reject":
            # Falls are rejected, so a best that falls means none of the search's trials stood.
            why = f": {summary['fall_cause']}" if "fall_cause" in summary else ""
            warnings.append(f"the best controller falls at "
                            f"{float(final.times[final.fall_frame[0]]):.2f} s{why}; no "
                            f"controller the search tried stays up for the {recipe.horizon:g} s "
                            f"horizon")
        timestep = recipe.creature.timestep
        if (suggested := timestep_for_sink(summary, timestep)) is not None:
            summary["suggested_timestep_s"] = suggested
            warnings.append(sink_warning(summary, timestep, suggested))
        if checks is not None and not checks["passed"]:
            warnings.append(f"the best controller fails the gait check: "
                            f"{gait_check_text(checks)}")
        if summary.get("leap_shortfall", 0.0) > 0:
            warnings.append(
                f"the best controller is no leap (shortfall {summary['leap_shortfall']:g}): "
                f"a leap's cycle advances {recipe.objective.leap_ratio:g}x the median of the "
                f"others and its flight outlasts and outreaches every other by 5 %")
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
            # The base's own distance over its own horizon: what a derived motion grew from.
            **({"base_seed": base_result.summary["seed"],
                "base_distance_m": base_result.summary["distance_m"],
                "run_up_cycles": lead}
               if base_result is not None else {}),
            # The base's keys this recipe set ([base]): its file does not say them.
            **({"base_overrides": dict(recipe.base_overrides)} if recipe.base_overrides
               else {}),
            # When the searched copies of an unwound chain begin: where a stop or a leap
            # should be seen, after the run-up.
            **({"modifiable_begins_s": round(chosen_graph.modifiable_span(recipe.horizon)[0], 4)}
               if chosen_graph.topology == "unwound" else {}),
            "check_trials": problem.checks_run,
            "check_s": round(problem.checks_s, 3),
            "threads": problem.simulator.threads,
            "backend": problem.trial_simulator.backend,
            **({"backend_check": backend_check} if backend_check is not None else {}),
            "timestep": float(problem.cm.model.opt.timestep),
            **({"blend_check": {"measure": recipe.blend_check, **blends}}
               if blends is not None else {}),
            **({"neighbours": neighbours} if neighbours is not None else {}),
            "wall_s": round(time.perf_counter() - started, 3),
        }
        outcome = Synthesis(controller, final, result, summary, base_result)
    finally:
        problem.close()
        if family is not problem:
            family.close()
    if (settings.count_falls_fallback and not result.cancelled
            and (failed := failed_checks(summary))):
        return _search_counting_falls(given, outcome, failed, started, seed=seed, trials=trials,
                                      threads=threads, progress=progress, cancel=cancel,
                                      backend=backend)
    if not (given.fallback_graph is not None and summary["fell"] and not summary["diverged"]
            and recipe.objective.falls == "reject" and not result.cancelled):
        return outcome
    # Falls are rejected, so a best that falls means no trial stood: search the wider chain.
    # It is the same chain with more copies searched, so the run-up is the first's (counted
    # from its own first searched copy, an earlier one would start the chain a turn later).
    wide = replace(given, graph=given.fallback_graph, fallback_graph=None)
    if base_result is not None:
        wide = replace(wide, graph=rebase(wide, base_result.controller.graph, lead),
                       horizon=recipe.horizon, run_up=0.0)
    # Its progress counts from its own first trial again: the phase says why.
    again = None if progress is None else (
        lambda p: progress(replace(p, phase=f"{p.phase} (searching again: none stood)")))
    wider = run_recipe(wide, seed=seed, trials=trials, threads=threads, progress=again,
                       cancel=cancel, backend=backend, _base=base_result)
    if base_result is not None:
        wider.summary["run_up_cycles"] = lead
    # The copies by the names the searched chains give them (after the run-up's turns), as
    # the controllers do.
    first = {"modifiable": [s.name for s in graph.states if s.modifiable],
             "score": summary["score"],
             "fell_at_s": round(float(final.times[final.fall_frame[0]]), 3),
             "fall_cause": summary.get("fall_cause"), "trials": summary["trials"]}
    wider.summary.update(
        fallback={"first_search": first,
                  "modifiable": [s.name for s in wider.controller.graph.states
                                 if s.modifiable]},
        wall_s=round(time.perf_counter() - started, 3))
    return wider


def failed_checks(summary: dict) -> list[str]:
    """What a result fails of what it was asked (empty: it passes all): it falls, fails its
    gait or blend check, or falls short of a leap."""
    check, blends = summary.get("gait_check"), summary.get("blend_check")
    return [why for why, failed in (
        ("falls", summary["fell"] or summary["diverged"]),
        ("fails the gait check", check is not None and not check["passed"]),
        ("fails the blend check", blends is not None and not blends["passed"]),
        ("is no leap", summary.get("leap_shortfall", 0.0) > 0),
    ) if failed]


def _search_counting_falls(recipe: Recipe, first: Synthesis, failed: list[str], started: float,
                           *, progress=None, **run) -> Synthesis:
    """``count_falls_fallback``: the recipe searched again from the same base with falls
    counted, that result kept if it passes every check, else the first one."""
    again = None if progress is None else (
        lambda p: progress(replace(p, phase=f"{p.phase} (searching again: falls counted)")))
    counted_recipe = replace(recipe, search=replace(recipe.search, count_falls=True,
                                                    count_falls_fallback=False))
    counted = run_recipe(counted_recipe, progress=again, _base=first.base, **run)
    still = failed_checks(counted.summary)
    kept = first if still else counted
    kept.summary["count_falls_fallback"] = {
        "first_search": {"failed": failed, "score": first.summary["score"],
                         "trials": first.summary["trials"]},
        "counted_search": {"failed": still, "score": counted.summary["score"],
                           "trials": counted.summary["trials"]},
        "kept": "first_search" if still else "counted_search"}
    if still:
        kept.summary["warnings"].append(
            f"searched again with falls counted, since the best controller "
            f"{' and '.join(failed)}: that one {' and '.join(still)} too, so the first is kept")
    kept.summary["wall_s"] = round(time.perf_counter() - started, 3)
    return kept


def _search_on_fallback_base(recipe: Recipe, first: Synthesis, started: float, *,
                             progress=None, **run) -> Synthesis:
    """``[fallback_base]``: where ``first`` fails its checks, the base synthesized again with
    the table's keys and the recipe searched on it, that result kept if it passes every
    check, else the first one."""
    failed = failed_checks(first.summary)
    if not failed or first.summary["cancelled"]:
        return first
    keys = {**recipe.base_overrides, **recipe.fallback_base_overrides}
    again = None if progress is None else (
        lambda p: progress(replace(p, phase=f"{p.phase} (searching again on a second base)")))
    second = run_recipe(replace(recipe, base=recipe.fallback_base, base_overrides=keys,
                                fallback_base=None), progress=again, **run)
    still = failed_checks(second.summary)
    kept = first if still else second
    kept.summary["fallback_base"] = {
        "base_overrides": keys,
        "first_search": {"failed": failed, "score": first.summary["score"],
                         "base_distance_m": first.summary["base_distance_m"]},
        "fallback_search": {"failed": still, "score": second.summary["score"],
                            "base_distance_m": second.summary["base_distance_m"]},
        "kept": "first_search" if still else "fallback_search"}
    keys_set = ", ".join(f"{k} = {v!r}" for k, v in recipe.fallback_base_overrides.items())
    if still:
        kept.summary["warnings"].append(
            f"searched again on {recipe.base.name} with {keys_set}, since the best controller "
            f"{' and '.join(failed)}: that one {' and '.join(still)} too, so the first is kept")
    else:
        # Not a failure, but the motion no longer stands on the base the user may have
        # looked at: said where every result's warnings are read.
        kept.summary["warnings"].append(
            f"searched on a second {recipe.base.name} ({keys_set}), since the one from "
            f"its own settings {' and '.join(failed)}: the motion stands on the second")
    kept.summary["wall_s"] = round(time.perf_counter() - started, 3)
    return kept


def _neighbours_fell(problem: Problem, vector: np.ndarray, settings: SearchSettings) -> dict:
    """How many of the result's neighbours (the copies each trial of its search ran) fall,
    by the fall rules its search used (a pitch margin included), on the reference simulator:
    the room the search found around it. Counted whatever the objective does with falls; a
    search whose falls are only penalized ranked its neighbours by blow-ups alone."""
    moved = problem.space.clip(vector + neighbour_offsets(problem.space, settings))
    return {"copies": settings.neighbours, "noise": settings.neighbour_noise,
            "penalty": settings.neighbour_penalty,
            "fell": int(np.sum(problem.simulate(moved).fell))}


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


def scale_budget(settings: SearchSettings, trials: int) -> SearchSettings:
    """Spread a total trial budget over the two phases in the recipe's proportions."""
    total = settings.random_trials + settings.local_trials
    if trials < 1 or total == 0:
        raise ValueError(f"--trials must be a positive number, got {trials}")
    # Synthesis always tests the given graph first, as one of the generate-phase trials.
    random = max(1, round(trials * settings.random_trials / total))
    keep = min(settings.keep, random)
    return replace(settings, random_trials=random, local_trials=trials - random, keep=keep)
