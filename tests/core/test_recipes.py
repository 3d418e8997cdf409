"""Recipes: every bundled recipe loads and its search improves on the random start; bad
recipes are refused with the file and the key named."""

from __future__ import annotations

import functools
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from testkit import DERIVED_HEAD, EXAMPLES, GOOD_RECIPE

from posecontrol.core import recipes
from posecontrol.core.problem import Problem
from posecontrol.core.recipes import RecipeError
from posecontrol.core.search import better
from posecontrol.core.synthesis import _search_counting_falls, failed_checks, run_recipe

EXAMPLE_FILES = sorted(EXAMPLES.glob("*.toml"))


def _kind(path: Path) -> str:
    """'synthesis' for a recipe file, 'parameterized' for one that builds on recipes (another
    issue's files, in the same folder), 'derived' for a synthesis recipe with a base."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return "unreadable"
    if "parameterized" in data:
        return "parameterized"
    return "derived" if "base" in data.get("recipe", {}) else "synthesis"


KINDS = {p: _kind(p) for p in EXAMPLE_FILES}
RECIPES = [p for p, k in KINDS.items() if k in ("synthesis", "derived", "unreadable")]
DERIVED = [p for p, k in KINDS.items() if k == "derived"]
PARAMETERIZED = [p for p, k in KINDS.items() if k == "parameterized"]
PAPER_RECIPES = ("walker_walk", "cheetah_bound", "luxo_hop", "luxo_leap", "luxo_stop",
                 "luxo_recover_front", "luxo_recover_back", "walker_recover")
TRIALS = 60  # per recipe (a derived recipe's base runs at its own budget)
DERIVED_TRIALS = 120


def test_the_papers_experiments_are_bundled():
    assert {p.stem for p in RECIPES} >= set(PAPER_RECIPES)


@pytest.mark.parametrize("path", PARAMETERIZED, ids=[p.stem for p in PARAMETERIZED])
def test_parameterized_example_names_a_recipe_that_loads(path):
    """Files of the parameterization layer are tested there; here: what they build on loads."""
    table = tomllib.loads(path.read_text())["parameterized"]
    named = [v for k, v in table.items() if isinstance(v, str) and v.endswith(".toml")]
    named += [v for k, v in table.items() if isinstance(v, list)
              for v in v if isinstance(v, str) and v.endswith(".toml")]
    assert named, f"{path.name}: [parameterized] names no recipe"
    for name in named:
        assert recipes.load(path.parent / name).name


@pytest.mark.parametrize("path", RECIPES, ids=[p.stem for p in RECIPES])
def test_recipe_loads(path):
    recipe = recipes.load(path)
    assert recipe.name == path.stem
    assert recipe.horizon > 0
    space = recipe.graph.parameter_space(recipe.creature.joint_ranges)
    assert len(space) > 0
    assert recipe.graph.joints == recipe.creature.joint_names
    # Every pose the recipe gives lies within the joint ranges.
    ranges = recipe.creature.joint_ranges
    poses = recipe.graph.poses()
    assert np.all(poses >= ranges[:, 0]) and np.all(poses <= ranges[:, 1])
    if recipe.graph.topology == "unwound":
        assert recipe.base is not None
        assert any(s.modifiable for s in recipe.graph.states)
        assert any(not s.modifiable for s in recipe.graph.states)


# Recipes whose search needs far more than TRIALS to leave its start: run at full budget by
# make bench and make results instead.
LONG_SEARCHES = {
    "walker_walk_from_timing": "five CMA-ES climbs from random poses: thousands of trials",
}
IMPROVING = [pytest.param(p, marks=pytest.mark.skip(reason=LONG_SEARCHES[p.stem]))
             if p.stem in LONG_SEARCHES else p for p in RECIPES]


@functools.cache
def synthesized_base(path: Path):
    """A derived recipe's base, synthesized once for the tests that run the recipe (a base
    runs at its own budget, 900 trials for luxo_leap's hop)."""
    return run_recipe(recipes.load(path).base, threads=2)


@pytest.mark.parametrize("path", IMPROVING, ids=[p.stem for p in RECIPES])
def test_search_improves_on_the_random_start(path):
    recipe = recipes.load(path)
    # A derived recipe starts at its base's optimum, where every single step is worse:
    # annealing needs a few more steps to climb out of it than a random start does.
    budget = DERIVED_TRIALS if recipe.base is not None else TRIALS
    if recipe.search.method == "cma":
        # CMA-ES moves as a population (16 for the cheetah): a handful of generations does
        # not get past a sketch that is already a good gait; 25 generations do.
        budget = max(budget, 25 * 2 * recipe.search.batch)
    if recipe.blend_check:
        # A blend-checked search counts a trial as fallen when one of its blends with the
        # base falls, and on the fragile Luxo hop the first one whose blends all stand comes
        # after about 400 trials: this one gets the recipe's own budget.
        budget = None
    result = run_recipe(recipe, trials=budget, threads=2,
                        _base=synthesized_base(path) if recipe.base is not None else None)
    if budget is None:
        budget = recipe.search.random_trials + recipe.search.local_trials + (
            recipe.search.random_trials == 0)
    s = result.search
    # --trials is the whole budget, both phases, the starting controller included.
    assert s.trials == s.phase_trials["generate"] + s.phase_trials["modify"]
    assert s.trials == budget
    assert s.phase_trials["modify"] > 0
    if recipe.blend_check:
        # Its start, the base itself, never passes (its blends are all the same motion, so
        # the measure is not monotone in them): the search should end on one that passes,
        # and where it does not, the result must say so.
        check = result.summary["blend_check"]
        if not check["passed"]:
            assert any("blend check" in w for w in result.summary["warnings"])
            # Issue 7: on the Luxo hop some of the 17 blends of the leap and of the stop
            # fall on most seeds (README, "The Luxo figures, per seed").
            pytest.xfail(f"{recipe.name}: {check['blends_fell']} of 17 blends fall, "
                         f"rho {check['spearman']}")
        assert s.validated
        return
    # The search ends better than it started: standing where the start fell, or scoring more.
    assert better(s.best, s.start), (s.best, s.start)
    assert not (s.best.fell and not s.start.fell)
    if s.best.fell == s.start.fell:
        assert s.best.score > s.start.score
    assert result.summary["recipe"] == recipe.name
    assert np.isfinite(result.summary["score"])


@pytest.mark.parametrize("path", DERIVED, ids=[p.stem for p in DERIVED])
def test_derived_recipe_changes_only_its_modifiable_part(path):
    recipe = recipes.load(path)
    assert recipe.base is not None
    result = run_recipe(recipe, trials=20, threads=2, _base=synthesized_base(path))
    base_graph = result.base.controller.graph
    graph = result.controller.graph
    assert graph.topology == "unwound"
    for state in graph.states:
        original = base_graph.state(state.name.split("@")[0])
        if not state.modifiable:
            assert state.pose == original.pose, state.name
    for arc in graph.arcs:
        if not arc.modifiable:
            original = base_graph.arc_from(arc.source.split("@")[0])
            assert arc.duration == original.duration, (arc.source, arc.target)
    # It starts from the base's own synthesized controller (unwound), as in the paper.
    if recipe.search.random_trials == 0:
        space = graph.parameter_space(recipe.creature.joint_ranges)
        joints = list(graph.joints)
        for name, value in zip(space.names, result.search.start.vector):
            pose = re.fullmatch(r"pose\[(\w+)@\d+\]\.(\w+)", name)
            if pose:
                copy_of, joint = pose.groups()
                assert value == base_graph.state(copy_of).pose[joints.index(joint)], name


# -- bad recipes ---------------------------------------------------------------------------

GOOD = GOOD_RECIPE


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_good_recipe_loads(tmp_path):
    recipe = recipes.load(write(tmp_path, GOOD))
    assert recipe.graph.state("A").pose[0] == 0.3


def test_fixed_timing_searches_poses_only_and_gives_cycle_speed_its_period(tmp_path):
    text = GOOD.replace('period = 0.6', 'period = 0.6\nfixed_timing = true').replace(
        'kind = "distance"', 'kind = "cycle_speed"')
    recipe = recipes.load(write(tmp_path, text))
    names = recipe.graph.parameter_space(recipe.creature.joint_ranges).names
    assert names and not any(n.startswith("time[") for n in names)
    assert recipe.objective.cycle_s == pytest.approx(0.6)
    free = recipes.load(write(tmp_path, GOOD, "free.toml"))
    assert any(n.startswith("time[") for n in
               free.graph.parameter_space(free.creature.joint_ranges).names)


@pytest.mark.parametrize(
    "old, new, key",
    [
        ('horizon = 1.0', 'horizon = 1.0\nspeed = 3', "recipe"),
        ('period = 0.6', 'period = 0.6\nloops = 2', "graph"),
        ('kind = "distance"', 'kind = "distance"\nbonus = 1', "objective"),
        ('local_trials = 4', 'local_trials = 4\nworkers = 2', "search"),
        ('[recipe]', '[extras]\nx = 1\n\n[recipe]', "top level"),
        ('topology = "cyclic"', 'topology = "spiral"', "graph.topology"),
        ('lower_arm = 0.3', 'lower_arm = 2.0', "graph.poses.A.lower_arm"),
        ('lower_arm = 0.3', 'elbow = 0.3', "graph.poses.A"),
        ('period = 0.6', 'period = 0', "graph.period"),
        ('period = 0.6', 'durations = [0.2, 0.0, 0.2]', "graph.durations[1]"),
        ('period = 0.6', 'durations = [0.2, -0.1, 0.2]', "graph.durations[1]"),
        ('horizon = 1.0', 'horizon = -1.0', "recipe.horizon"),
        ('creature = "luxo"', 'creature = "dragon"', "recipe.creature"),
        ('topology = "cyclic"', 'topology = "unwound"', "graph.topology"),
        ('kind = "distance"', 'kind = "height"', "objective.kind"),
        ('local_trials = 4', 'local_trials = -4', "search.local_trials"),
        ('horizon = 1.0', 'horizon = 1.0\nbase = "no_such_recipe.toml"', "recipe.base"),
        ('local_trials = 4', 'local_trials = "many"', "search.local_trials"),
        ('local_trials = 4', 'local_trials = 4.5', "search.local_trials"),
        ('local_trials = 4', 'local_trials = 4\npaper_exact = 1', "search.paper_exact"),
        ('period = 0.6', 'period = 0.6\nfixed_timing = 1', "graph.fixed_timing"),
        ('kind = "distance"', 'kind = "cycle_speed"', "objective.kind"),
        ('local_trials = 4', 'local_trials = 4\nrestarts = 0', "search.restarts"),
        ('local_trials = 4', 'local_trials = 4\nrestart_sigma = -0.1', "search.restart_sigma"),
        ('local_trials = 4', 'local_trials = 4\nneighbours = -1', "search.neighbours"),
        ('local_trials = 4', 'local_trials = 4\nneighbour_noise = 0.0', "search.neighbour_noise"),
        ('local_trials = 4', 'local_trials = 4\nneighbour_penalty = -0.3',
         "search.neighbour_penalty"),
        ('horizon = 1.0', 'horizon = 1.0\nblend_check = "leap"', "recipe.blend_check"),
        ('kind = "distance"', 'kind = "distance"\nflight_weight = -1.0', "objective.flight_weight"),
        ('kind = "distance"', 'kind = "distance"\nflight_weight = 1.0\nflight_from = "states"\n'
                              'flight_states = ["A@3"]', "objective.flight_states"),
    ],
    ids=["unknown-recipe-key", "unknown-graph-key", "unknown-objective-key",
         "unknown-search-key", "unknown-table", "bad-topology", "pose-out-of-range",
         "unknown-joint", "zero-period", "zero-duration", "negative-duration",
         "negative-horizon", "unknown-creature", "unwound-without-base", "bad-objective",
         "negative-trials", "missing-base", "trials-not-a-number", "trials-not-an-integer",
         "flag-not-a-bool", "fixed-timing-not-a-bool", "cycle-speed-with-a-searched-period",
         "no-restarts", "negative-restart-step", "negative-neighbours",
         "zero-neighbour-noise", "negative-neighbour-penalty", "blend-check-without-base",
         "negative-flight-weight", "flight-states-not-in-the-graph"],
)
def test_bad_recipe_names_file_and_key(tmp_path, old, new, key):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(RecipeError) as info:
        recipes.load(path)
    message = str(info.value)
    assert str(path) in message
    assert f"[{key}]" in message
    assert info.value.key == key


def test_bad_toml_and_missing_file(tmp_path):
    with pytest.raises(RecipeError, match="bad.toml") as info:
        recipes.load(write(tmp_path, GOOD.replace("period = 0.6", "period = ")))
    assert "TOML" in str(info.value)
    with pytest.raises(RecipeError, match="nothing.toml"):
        recipes.load(tmp_path / "nothing.toml")


def test_derived_recipe_errors_name_the_derived_file(tmp_path):
    base = write(tmp_path, GOOD, "base.toml")
    derived = DERIVED_HEAD + 'modifiable = ["B@2", "Q@1"]\n'
    path = write(tmp_path, derived, "derived.toml")
    with pytest.raises(RecipeError) as info:
        recipes.load(path)
    assert str(path) in str(info.value) and "Q@1" in str(info.value)
    assert base.exists()
    loop = write(tmp_path, derived.replace('base = "base.toml"', 'base = "derived.toml"'),
                 "derived.toml")
    with pytest.raises(RecipeError, match="loop"):
        recipes.load(loop)
    fine = write(tmp_path, derived.replace(', "Q@1"', ""), "derived.toml")
    recipe = recipes.load(fine)
    assert recipe.base.name == "ok"
    assert [s.name for s in recipe.graph.states if s.modifiable] == ["B@2"]
    assert recipe.graph.start == "A@1"


def test_a_derived_recipes_base_table_sets_keys_of_its_base_for_its_run_only(tmp_path):
    base = write(tmp_path, GOOD, "base.toml")
    derived = DERIVED_HEAD + """modifiable = ["B@2"]

[search]
random_trials = 0
local_trials = 4

[base]
"search.random_trials" = 6

[base.objective]
pitch_margin = 0.1
"""
    recipe = recipes.load(write(tmp_path, derived, "derived.toml"))
    assert recipe.base_overrides == {"search.random_trials": 6, "objective.pitch_margin": 0.1}
    assert (recipe.base.search.random_trials, recipe.base.objective.pitch_margin) == (6, 0.1)
    # the base's file, loaded alone, is as it was; the derived search's own keys are its own
    alone = recipes.load(base)
    assert (alone.search.random_trials, alone.objective.pitch_margin) == (4, 0.0)
    assert recipe.search.random_trials == 0
    # the base that runs is the one with the keys set, and the summary says which were
    result = run_recipe(recipe, seed=3, threads=1)
    assert result.summary["base_overrides"] == recipe.base_overrides
    assert result.base.summary["trials_generate"] == 6
    overridden = run_recipe(recipes.load(base, overrides=recipe.base_overrides), seed=3,
                            threads=1)
    assert result.base.controller.graph.to_dict() == overridden.controller.graph.to_dict()
    on_its_own = run_recipe(alone, seed=3, threads=1).summary
    assert on_its_own["trials_generate"] == 4 and "base_overrides" not in on_its_own

    with pytest.raises(RecipeError, match=r"derived.toml: \[base\] base.toml, with the keys "
                                          r"this table sets: \[objective\] unknown keys "
                                          r"\['pitch_margn'\]"):
        recipes.load(write(tmp_path, derived.replace("pitch_margin", "pitch_margn"),
                           "derived.toml"))
    with pytest.raises(RecipeError, match=r"\[base\] sets keys of the base recipe: name one"):
        recipes.load(write(tmp_path, GOOD + '[base]\n"search.random_trials" = 6\n', "own.toml"))


# The base as its sketch alone (one trial: the given graph), its pose A tipping the lamp over
# (the root tilts past the limit) or standing it up (both measured on GOOD, 2026-12-25).
SKETCH_ONLY = '"search.random_trials" = 1\n"search.local_trials" = 0\n'
TIPS_OVER = '"graph.poses.A.lower_arm" = 1.3\n"graph.poses.A.upper_arm" = 2.6\n'
STANDS = '"graph.poses.A.lower_arm" = 1.3\n"graph.poses.A.upper_arm" = -2.6\n'


def _fallback_derived(tmp_path: Path, fallback: str) -> Path:
    write(tmp_path, GOOD, "base.toml")
    return write(tmp_path, DERIVED_HEAD + f"""modifiable = ["B@2"]
[search]
random_trials = 0
local_trials = 4
[base]
{SKETCH_ONLY}{TIPS_OVER}
[fallback_base]
{fallback}""", "derived.toml")


def test_a_result_that_fails_is_searched_again_on_the_fallback_base_and_kept_if_it_passes(
        tmp_path):
    recipe = recipes.load(_fallback_derived(tmp_path, STANDS))
    assert recipe.fallback_base_overrides == {"graph.poses.A.lower_arm": 1.3,
                                              "graph.poses.A.upper_arm": -2.6}
    result = run_recipe(recipe, threads=1)
    assert failed_checks(result.summary) == []
    report = result.summary["fallback_base"]
    assert report["kept"] == "fallback_search"
    assert "falls" in report["first_search"]["failed"] and report["fallback_search"]["failed"] == []
    # The motion stands on the second base, and says so: the base it holds, the keys it ran
    # with, a warning naming them.
    assert result.base.controller.graph.state("A").pose[1] == pytest.approx(-2.6)
    assert result.summary["base_overrides"] == {**recipe.base_overrides,
                                                **recipe.fallback_base_overrides}
    assert any("searched on a second ok" in w and "graph.poses.A.upper_arm = -2.6" in w
               for w in result.summary["warnings"])


def test_the_first_result_is_kept_when_the_fallback_base_fails_too_or_it_passes(tmp_path):
    recipe = recipes.load(_fallback_derived(tmp_path, '"search.local_trials" = 1\n'))
    result = run_recipe(recipe, threads=1)
    report = result.summary["fallback_base"]
    assert report["kept"] == "first_search" and "falls" in report["fallback_search"]["failed"]
    assert result.base.controller.graph.state("A").pose[1] == pytest.approx(2.6)
    assert any("so the first is kept" in w for w in result.summary["warnings"])
    # A result that passes is not searched again.
    passing = recipes.load(write(tmp_path, _fallback_derived(tmp_path, TIPS_OVER).read_text()
                                 .replace(TIPS_OVER, STANDS, 1), "derived.toml"))
    assert "fallback_base" not in run_recipe(passing, threads=1).summary


def test_a_family_sweeps_reseeding_reaches_the_fallback_base(tmp_path):
    from posecontrol.core.experiments import reseeded

    recipe = reseeded(recipes.load(_fallback_derived(tmp_path, STANDS)), 7)
    assert recipe.search.seed == recipe.base.search.seed == recipe.fallback_base.search.seed == 7


def test_a_fallback_base_needs_a_base_and_keeps_its_states(tmp_path):
    with pytest.raises(RecipeError, match=r"\[fallback_base\] sets keys of the base recipe"):
        recipes.load(write(tmp_path, GOOD + '[fallback_base]\n"search.random_trials" = 6\n',
                           "own.toml"))
    with pytest.raises(RecipeError, match=r"\[fallback_base\] base.toml, with the keys this "
                                          r"table sets: \[search\] unknown keys"):
        recipes.load(_fallback_derived(tmp_path, '"search.random_trals" = 6\n'))
    with pytest.raises(RecipeError, match=r"\[fallback_base\] changes the states of base.toml"):
        recipes.load(_fallback_derived(tmp_path, 'graph.states = ["A", "B"]\n'))


def test_a_derived_recipes_seed_reseeds_its_base_and_its_blends_are_checked(tmp_path):
    write(tmp_path, GOOD.replace("random_trials = 4", "random_trials = 6"), "base.toml")
    path = write(tmp_path, """
[recipe]
name = "derived"
base = "base.toml"
horizon = 1.2
blend_check = "distance"

[graph]
topology = "unwound"
cycles = 2
modifiable = ["A@2", "B@2"]

[search]
random_trials = 0
local_trials = 8
""", "derived.toml")
    recipe = recipes.load(path)
    assert recipe.blend_check == "distance"
    runs = {seed: run_recipe(recipe, seed=seed, threads=1) for seed in (2, 3)}
    for seed, result in runs.items():
        assert result.base.summary["seed"] == seed
        assert result.summary["seed"] == result.summary["base_seed"] == seed
        check = result.summary["blend_check"]
        assert check["measure"] == "distance" and isinstance(check["passed"], bool)
    assert (runs[2].base.controller.graph.to_dict()
            != runs[3].base.controller.graph.to_dict())
    # The check is the family's own: the same 17 blends, the same falls and rho.
    from posecontrol.core.families import Family, derived_ends
    from posecontrol.core.objectives import spearman

    for result in runs.values():
        family = Family("derived", *derived_ends(recipe, result), "distance", threads=1)
        try:
            curve = family.curve()
            check = result.summary["blend_check"]
            assert check["blends_fell"] == int(curve.fell.sum())
            assert check["spearman"] == pytest.approx(spearman(curve.t, curve.values), abs=1e-3)
        finally:
            family.close()
    with pytest.raises(RecipeError, match="recipe.blend_check"):
        recipes.load(write(tmp_path, path.read_text().replace('"distance"', '"height"'),
                           "derived.toml"))


def test_the_blend_check_simulates_the_blends_with_the_base(tmp_path):
    from posecontrol.core.problem import BLEND_SAMPLES

    recipe = recipes.load(write(tmp_path, GOOD))
    problem = Problem(recipe.creature, recipe.graph, recipe.objective, 1.0, threads=1)
    try:
        origin = problem.space.value
        far = problem.space.upper.copy()  # every joint at its limit: it falls
        assert problem.evaluate(far[None])[1][0]
        check = problem.blend_check(far, origin, "distance")
        assert check["blends_fell"] >= 1 and not check["passed"]
        assert problem.checks_run == BLEND_SAMPLES
        # The guarded evaluation counts a controller as fallen when a blend with the base
        # falls, and scores it as the plain evaluation does; it counts the falls, its own and
        # its blends' at t = 1/4, 1/2, 3/4.
        near = origin + 0.02 * problem.space.span
        scores, fell = problem.evaluate(np.array([near, far]))
        guarded_scores, guarded_fell = problem.evaluate_guarded(np.array([near, far]), origin)
        np.testing.assert_array_equal(scores, guarded_scores)
        assert guarded_fell[1]
        for x, own, counted in zip((near, far), fell, guarded_fell, strict=True):
            blends = origin + np.array([[0.25], [0.5], [0.75]]) * (x - origin)
            assert counted == int(own) + problem.evaluate(blends)[1].sum()
        # The guard's blends are the t it is given: blended from the falling controller, the
        # rest pose (which stands) falls with a blend close to that one, not with one close
        # to itself.
        rest = np.where([n.startswith("pose") for n in problem.space.names], 0.0, origin)
        assert not problem.evaluate(rest[None])[1][0]
        assert problem.evaluate_guarded(rest[None], far, guard=(0.02,))[1][0]
        assert not problem.evaluate_guarded(rest[None], far, guard=(0.999,))[1][0]
    finally:
        problem.close()


def test_a_blend_checked_recipe_sets_how_many_blends_guard_each_trial(tmp_path):
    base = write(tmp_path, GOOD, "base.toml")
    derived = f"""
[recipe]
base = "{base.name}"
blend_check = "distance"
{{guard}}
[graph]
topology = "unwound"
cycles = 2
modifiable = ["B@2"]
"""
    assert recipes.load(write(tmp_path, derived.format(guard=""), "d.toml")).blend_guard == 3
    seven = recipes.load(write(tmp_path, derived.format(guard="blend_guard = 7"), "d.toml"))
    assert seven.blend_guard == 7
    for bad in ("blend_guard = 0", "blend_guard = 16", "blend_guard = 2.5"):
        with pytest.raises(RecipeError, match="recipe.blend_guard"):
            recipes.load(write(tmp_path, derived.format(guard=bad), "d.toml"))
    unchecked = derived.replace('blend_check = "distance"', "").format(guard="blend_guard = 7")
    with pytest.raises(RecipeError, match="blend_check"):
        recipes.load(write(tmp_path, unchecked, "d.toml"))


def test_a_stops_blend_check_runs_on_the_cycle_it_was_unwound_from(tmp_path):
    # An armature holds the unwound chain and its cycle, not a base recipe: given the cycle,
    # the same search with the same check runs as the derived recipe did with its base.
    from dataclasses import replace

    from posecontrol.core.derived import rebase
    from posecontrol.core.graph import GraphError

    write(tmp_path, GOOD, "base.toml")
    path = write(tmp_path, """
[recipe]
name = "stop"
base = "base.toml"
horizon = 1.2
blend_check = "stop_distance"

[graph]
topology = "unwound"
cycles = 2
modifiable = ["A@2", "B@2"]
then = "hold"

[search]
random_trials = 0
local_trials = 8
""", "stop.toml")
    recipe = recipes.load(path)
    derived = run_recipe(recipe, threads=1)
    cycle = derived.base.controller.graph
    alone = replace(recipe, base=None, graph=rebase(recipe, cycle), unwound_from=cycle)
    again = run_recipe(alone, threads=1).summary
    assert again["blend_check"] == derived.summary["blend_check"]
    assert again["score"] == pytest.approx(derived.summary["score"])
    with pytest.raises(GraphError, match="'stop': the blend check of a chain that holds its "
                                         "last pose .* there is none"):
        run_recipe(replace(alone, unwound_from=None), threads=1)


STOP_WITH_RUN_UP = """
[recipe]
name = "stop"
base = "base.toml"
horizon = 1.0

[graph]
topology = "unwound"
cycles = 2
modifiable = ["A@2", "B@2", "C@2"]
then = "hold"
{run_up}

[objective]
kind = "stop"

[search]
random_trials = 0
local_trials = 4
"""


def test_a_run_up_unwinds_the_base_long_enough_before_the_modifiable_cycle(tmp_path):
    # A stop unwound a fixed number of cycles stops a gait that is still getting under way
    # when its base's cycle comes out short; the run-up sets the base's time before it.
    write(tmp_path, GOOD.replace("period = 0.6", "period = 0.6\nfixed_timing = true"),
          "base.toml")
    plain = run_recipe(recipes.load(write(tmp_path, STOP_WITH_RUN_UP.format(run_up=""),
                                          "stop.toml")), threads=1)
    assert plain.summary["modifiable_begins_s"] == pytest.approx(0.6)
    assert plain.summary["run_up_cycles"] == 0
    assert plain.summary["sim_s"] == pytest.approx(1.0, abs=0.01)

    recipe = recipes.load(write(tmp_path, STOP_WITH_RUN_UP.format(run_up="run_up = 2.0"),
                                "stop.toml"))
    assert recipe.run_up == 2.0
    ran = run_recipe(recipe, threads=1)
    # One cycle of 0.6 s ran before A@2; 2 s needs three more, so the stop is the fifth cycle,
    # and the horizon grows by their 1.8 s to leave the stop its own 0.4 s after the chain.
    assert ran.summary["run_up_cycles"] == 3
    assert ran.summary["modifiable_begins_s"] == pytest.approx(2.4)
    assert ran.summary["sim_s"] == pytest.approx(2.8, abs=0.01)
    assert "modifiable_begins_s" not in ran.base.summary  # a cycle has no searched copies
    graph = ran.controller.graph
    assert sorted(s.name for s in graph.states if s.modifiable) == ["A@5", "B@5", "C@5"]
    base = ran.base.controller.graph
    before = np.linspace(0.0, 2.39, 200)
    np.testing.assert_allclose(graph.targets(before), base.targets(before))

    for bad in ("run_up = -1.0", 'run_up = "long"'):
        with pytest.raises(RecipeError, match=r"\[graph.run_up\]"):
            recipes.load(write(tmp_path, STOP_WITH_RUN_UP.format(run_up=bad), "stop.toml"))
    with pytest.raises(RecipeError, match=r"\[graph\].*run_up"):
        recipes.load(write(tmp_path, GOOD.replace("period = 0.6", "period = 0.6\nrun_up = 1.0"),
                           "cyclic.toml"))


LEANING_BASE = GOOD.replace(
    "[graph.poses.A]\nlower_arm = 0.3", "[graph.poses.C]\nlower_arm = -1.0").replace(
    "period = 0.6", "period = 0.6\nfixed_timing = true").replace(
    "random_trials = 4\nlocal_trials = 4", "random_trials = 0\nlocal_trials = 0")
STOP_WITH_FALLBACK = """
[recipe]
name = "stop"
base = "base.toml"
horizon = 1.4

[graph]
topology = "unwound"
cycles = 2
modifiable = {modifiable}
fallback_modifiable = {fallback}
then = "hold"

[objective]
kind = "stop"
falls = "reject"

[search]
random_trials = 0
local_trials = 40
"""


def test_a_chain_where_no_trial_stands_is_searched_again_with_its_fallback_copies(tmp_path):
    # The base swings its arm back in its last state and out of it again; held in that pose
    # after the second cycle with nothing searched, it topples onto its head.
    write(tmp_path, LEANING_BASE, "base.toml")
    text = STOP_WITH_FALLBACK.format(modifiable="[]", fallback='["A@2", "B@2", "C@2"]')
    recipe = recipes.load(write(tmp_path, text, "stop.toml"))
    assert [st.name for st in recipe.fallback_graph.states if st.modifiable] == [
        "A@2", "B@2", "C@2"]
    phases = []
    ran = run_recipe(recipe, threads=1, progress=lambda p: phases.append(p.phase))
    s = ran.summary
    # a progress bar that starts again from zero says why
    restart = next(i for i, ph in enumerate(phases) if "searching again" in ph)
    assert restart > 0
    assert all(ph.endswith("(searching again: none stood)") for ph in phases[restart:])
    first = s["fallback"]["first_search"]
    assert first["modifiable"] == [] and first["fell_at_s"] < 1.4
    assert first["fall_cause"] == "head touched the ground (only base may)"
    assert s["fallback"]["modifiable"] == ["A@2", "B@2", "C@2"]
    # the second search stands, on the wider chain, and says nothing of the first's fall
    assert not s["fell"] and not any("falls at" in w for w in s["warnings"])
    assert sorted(st.name for st in ran.controller.graph.states if st.modifiable) == [
        "A@2", "B@2", "C@2"]
    assert s["trials"] == 41

    # With a run-up it is the same chain with more copies searched: the run-up counts to the
    # first search's copies (none searched: no turn in front), not to the second's C@1,
    # which begins at 0.4 s, before the 0.5 s, and would put a turn in front of it.
    text = STOP_WITH_FALLBACK.format(modifiable="[]", fallback='["C@1", "A@2", "B@2", "C@2"]')
    leaning = run_recipe(recipes.load(write(tmp_path, text.replace(
        'then = "hold"', 'then = "hold"\nrun_up = 0.5'), "stop.toml")), threads=1).summary
    assert leaning["fallback"]["first_search"]["fell_at_s"] < 1.4
    assert leaning["run_up_cycles"] == 0
    assert leaning["modifiable_begins_s"] == pytest.approx(0.4)
    # A run-up of one turn (A@2 begins at 0.6 s, 1 s needs one more cycle) renames both
    # searches' copies the way their controllers name them, not as the recipe wrote them.
    text = STOP_WITH_FALLBACK.format(modifiable='["A@2"]', fallback='["A@2", "B@2", "C@2"]')
    late = run_recipe(recipes.load(write(tmp_path, text.replace(
        'then = "hold"', 'then = "hold"\nrun_up = 1.0'), "stop.toml")), threads=1).summary
    assert late["run_up_cycles"] == 1
    assert late["fallback"]["first_search"]["modifiable"] == ["A@3"]
    assert late["fallback"]["modifiable"] == ["A@3", "B@3", "C@3"]

    # A first search that stands is the result: no second search.
    standing = run_recipe(recipes.load(write(tmp_path, STOP_WITH_FALLBACK.format(
        modifiable='["A@2", "B@2", "C@2"]', fallback='["C@1", "A@2", "B@2", "C@2"]'),
        "stop.toml")), threads=1)
    assert not standing.summary["fell"] and "fallback" not in standing.summary

    for fallback, problem in (('["A@2"]', r"more copies, not others: \['B@2', 'C@2'\]"),
                              ('["A@2", "B@2", "C@2", "D@2"]', "not states of the chain"),
                              ("[]", "must not be empty")):
        with pytest.raises(RecipeError, match=r"\[graph.fallback_modifiable\].*" + problem):
            recipes.load(write(tmp_path, STOP_WITH_FALLBACK.format(
                modifiable='["A@2", "B@2", "C@2"]', fallback=fallback), "stop.toml"))
    with pytest.raises(RecipeError, match=r"\[graph\].*fallback_modifiable"):
        recipes.load(write(tmp_path, GOOD.replace(
            "period = 0.6", 'period = 0.6\nfallback_modifiable = ["A"]'), "cyclic.toml"))


def test_a_best_that_falls_says_no_trial_stood(tmp_path):
    # Falls are rejected, so when even the best falls the search found nothing standing: the
    # summary says so in words, not only in its "fell" field.
    text = GOOD.replace("[recipe]\n", "[recipe]\nfall_turn = 0.001\n", 1).replace(
        'kind = "distance"', 'kind = "distance"\nfalls = "reject"')
    summary = run_recipe(recipes.load(write(tmp_path, text)), threads=1).summary
    assert summary["fell"]
    # and which rule it broke: the root's turn, whose limit the recipe set to a thousandth
    assert summary["fall_cause"] == "the root turned more than 0.057° from its start"
    assert any(re.fullmatch(r"the best controller falls at \d\.\d\d s: the root turned more "
                            r"than 0\.057° from its start; no controller the search tried "
                            r"stays up for the 1 s horizon", w)
               for w in summary["warnings"]), summary["warnings"]
    # The rest pose stands, and competes with the random controllers as the start.
    still = GOOD.replace("lower_arm = 0.3", "lower_arm = 0.0").replace(
        'kind = "distance"', 'kind = "distance"\nfalls = "reject"')
    standing = run_recipe(recipes.load(write(tmp_path, still)), threads=1).summary
    assert not standing["fell"] and "fall_cause" not in standing
    assert not any("falls at" in w for w in standing["warnings"])


def test_a_recipe_can_allow_any_turn_or_set_its_own(tmp_path):
    text = (EXAMPLES / "luxo_hop.toml").read_text()
    for setting, expected in (("false", None), ("2.5", 2.5)):
        path = tmp_path / f"hop_{setting}.toml"
        path.write_text(text.replace("[recipe]\n", f"[recipe]\nfall_turn = {setting}\n", 1))
        assert recipes.load(path).creature.fall_turn == expected
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("[recipe]\n", "[recipe]\nfall_turn = -1\n", 1))
    with pytest.raises(RecipeError, match="recipe.fall_turn"):
        recipes.load(path)


# -- [graph] mirror and fixed_timing -----------------------------------------------------

def _mirrored_recipe(tmp_path, graph_lines: str):
    path = tmp_path / "r.toml"
    path.write_text(
        '[recipe]\ncreature = "walker"\n[graph]\ntopology = "cyclic"\n'
        'states = ["A", "B", "C", "D"]\ndurations = [0.2, 0.23, 0.2, 0.23]\n' + graph_lines)
    return path


def test_recipe_mirror_and_fixed_timing(tmp_path):
    r = recipes.load(_mirrored_recipe(tmp_path,
                                      'mirror = { C = "A", D = "B" }\nfixed_timing = true\n'))
    space = r.graph.parameter_space(r.creature.joint_ranges)
    assert len(space) == 12 and not any(n.startswith("time[") for n in space.names)
    r = recipes.load(_mirrored_recipe(tmp_path, 'mirror = { C = "A", D = "B" }\n'))
    assert len(r.graph.parameter_space(r.creature.joint_ranges)) == 14


@pytest.mark.parametrize("lines, message", [
    ('mirror = ["C", "A"]\n', r"\[graph.mirror\] must be a table"),
    ('mirror = { C = "X" }\n', "'X', which is not a state"),
    ('fixed_timing = "yes"\n', r"\[graph.fixed_timing\] must be true or false"),
])
def test_recipe_refuses_bad_mirror_or_timing(tmp_path, lines, message):
    with pytest.raises(recipes.RecipeError, match=message):
        recipes.load(_mirrored_recipe(tmp_path, lines))


def test_the_from_timing_recipe_gives_no_poses(repo):
    r = recipes.load(repo / "examples" / "walker_walk_from_timing.toml")
    assert not np.any(r.graph.poses())  # all at rest: search starts from the timing alone
    assert [s.mirror_of for s in r.graph.states] == [None, None, "A", "B"]


# -- [start]: a spread of starts ---------------------------------------------------------

def test_the_recovery_spreads_its_starts_and_its_search_starts_from_no_sketch(repo):
    r = recipes.load(repo / "examples" / "walker_recover.toml")
    np.testing.assert_allclose(r.start.pitches(), [-1.67, -1.62, -1.57, -1.52, -1.47])
    search = recipes.load(repo / "examples" / "walker_recover_search.toml")
    assert not any(np.any(s.pose) for s in search.graph.states if s.modifiable)  # no sketch
    assert search.start.pitch == r.start.pitch and search.graph.states[-1] == r.graph.states[-1]


@pytest.mark.parametrize("table, message", [
    ("samples = 0", r"\[start.samples\] must be an integer between 1"),
    ("samples = 3", "needs a pitch_jitter"),
    ("pitch_jitter = -0.1", r"\[start.pitch_jitter\] must be in \[0"),
])
def test_bad_start_spread_is_refused(tmp_path, table, message):
    path = tmp_path / "r.toml"
    path.write_text(f'[recipe]\ncreature = "luxo"\n[start]\n{table}\n'
                    '[graph]\ntopology = "cyclic"\nstates = ["A", "B"]\nperiod = 0.5\n')
    with pytest.raises(recipes.RecipeError, match=message):
        recipes.load(path)


def test_the_walker_recovery_starts_lying_on_its_back():
    recipe = recipes.load(EXAMPLES / "walker_recover.toml")
    assert recipe.start.pitch == pytest.approx(-1.57)
    assert recipe.graph.topology == "linear" and len(recipe.graph.states) == 4
    assert [s.modifiable for s in recipe.graph.states] == [True, True, True, False]


LEAP_FROM_BASE = """
[recipe]
name = "leap"
base = "base.toml"
horizon = 1.8

[graph]
topology = "unwound"
cycles = 3
modifiable = ["A@2", "B@2", "C@2"]
then = "cycle"

[objective]
kind = "distance"
flight_from = "modifiable"
leap_weight = 1.0
leap_ratio = 50.0

[search]
random_trials = 0
local_trials = 4
"""


def test_a_leap_search_that_ends_on_no_leap_says_so(tmp_path):
    # Four trials from the base hop cannot make its searched hop fifty times the others: the
    # summary says how far it is from that leap, in its warnings too, not only in a number.
    write(tmp_path, GOOD, "base.toml")
    summary = run_recipe(recipes.load(write(tmp_path, LEAP_FROM_BASE, "leap.toml")),
                         threads=1).summary
    assert summary["leap_shortfall"] > 0
    assert any(w.startswith(f"the best controller is no leap (shortfall "
                            f"{summary['leap_shortfall']:g})") for w in summary["warnings"])


# Falls not counted, and where a search fails its checks, searched again counting them.
COUNTING_AGAIN = 'count_falls = false\ncount_falls_fallback = true\n'


def test_a_search_that_fails_its_checks_is_searched_again_counting_falls(tmp_path):
    # No four trials make a hop fifty times the others: the first search is no leap, and
    # neither is the second, so the first is kept and the summary says both were tried.
    write(tmp_path, GOOD, "base.toml")
    phases = []
    ran = run_recipe(recipes.load(write(tmp_path, LEAP_FROM_BASE + COUNTING_AGAIN, "leap.toml")),
                     threads=1, progress=lambda p: phases.append(p.phase))
    s = ran.summary
    again = next(i for i, ph in enumerate(phases) if "searching again" in ph)
    assert again > 0
    assert all(ph.endswith("(searching again: falls counted)") for ph in phases[again:])
    fallback = s["count_falls_fallback"]
    failed = fallback["first_search"]["failed"]
    assert "is no leap" in failed and "is no leap" in fallback["counted_search"]["failed"]
    assert fallback["kept"] == "first_search"
    assert fallback["first_search"]["score"] == s["score"]
    assert (f"searched again with falls counted, since the best controller "
            f"{' and '.join(failed)}: that one {' and '.join(fallback['counted_search']['failed'])}"
            f" too, so the first is kept") in s["warnings"]
    # It searches again only where falls were not counted the first time.
    with pytest.raises(RecipeError, match=r"\[search.count_falls_fallback\].*count_falls = "
                                          r"false"):
        recipes.load(write(tmp_path, LEAP_FROM_BASE + "count_falls_fallback = true\n",
                           "leap.toml"))


def test_a_result_that_passes_after_the_search_again_is_kept(tmp_path):
    # A small gait that stands, passing its gait check the first time: no second search.
    still = GOOD.replace("lower_arm = 0.3", "lower_arm = 0.0").replace(
        'kind = "distance"', 'kind = "distance"\nfalls = "reject"')
    recipe = recipes.load(write(tmp_path, still + COUNTING_AGAIN, "still.toml"))
    first = run_recipe(recipe, threads=1)
    assert failed_checks(first.summary) == [] and first.summary["gait_check"]["passed"]
    assert "count_falls_fallback" not in first.summary
    # Told that it fell, the search with falls counted passes and is kept, the first one's
    # failure recorded.
    kept = _search_counting_falls(recipe, first, ["falls"], 0.0, threads=1)
    assert kept is not first and failed_checks(kept.summary) == []
    assert kept.summary["count_falls_fallback"]["kept"] == "counted_search"
    assert kept.summary["count_falls_fallback"]["first_search"]["failed"] == ["falls"]
    assert not any("searched again" in w for w in kept.summary["warnings"])


def test_what_a_result_fails_of_its_checks():
    passing = {"fell": False, "diverged": False, "gait_check": {"passed": True},
               "blend_check": {"passed": True}, "leap_shortfall": 0.0}
    assert failed_checks(passing) == []
    assert failed_checks({**passing, "gait_check": None, "blend_check": None}) == []
    assert failed_checks({**passing, "fell": True, "gait_check": {"passed": False},
                          "blend_check": {"passed": False}, "leap_shortfall": 0.2}) == [
        "falls", "fails the gait check", "fails the blend check", "is no leap"]
    assert failed_checks({**passing, "diverged": True}) == ["falls"]
