"""Two-phase search: improvement, determinism by seed, threads, cancellation."""

from __future__ import annotations

import threading
from dataclasses import replace

import numpy as np
import pytest

from posecontrol.core import graph as g
from posecontrol.core import recipes
from posecontrol.core.graph import ParameterSpace
from posecontrol.core.search import Candidate, SearchSettings, better, neighbour_offsets, synthesize
from posecontrol.core.synthesis import run_recipe

HOP = """
[recipe]
name = "test_hop"
creature = "luxo"
horizon = 1.5

[graph]
topology = "cyclic"
states = ["A", "B", "C"]
period = 0.6

[objective]
kind = "distance"
falls = "penalize"
fall_penalty = 0.3

[search]
random_trials = 20
keep = 4
local_trials = 40
method = "anneal"
batch = 4
seed = 3
"""


@pytest.fixture(scope="module")
def hop_recipe(tmp_path_factory):
    path = tmp_path_factory.mktemp("recipes") / "test_hop.toml"
    path.write_text(HOP)
    return recipes.load(path)


def controller_vector(synthesis) -> np.ndarray:
    c = synthesis.controller
    return c.graph.parameter_space(c.creature.joint_ranges).value


# -- a search on a known function --------------------------------------------------------

def bowl_problem():
    space = g.cyclic(("a", "b"), ["A", "B"], [0.2, 0.3]).parameter_space(
        np.array([[-1.0, 1.0], [0.0, 2.0]]))
    target = np.array([0.5, 1.5, -0.5, 0.25, 0.3, 0.2])
    calls = []

    def evaluate(x):
        x = np.atleast_2d(x)
        calls.append(len(x))
        scores = -np.sum(((x - target) / space.span) ** 2, axis=1)
        return scores, np.zeros(len(x), bool)

    return space, evaluate, calls


def cliff_problem():
    """The bowl with a cliff: a trial with a > 0.2 in state A falls, so the optimum (a = 0.5)
    lies past the edge."""
    space, evaluate, _ = bowl_problem()

    def cliff(x):
        scores, _ = evaluate(x)
        return scores, np.atleast_2d(x)[:, 0] > 0.2

    return space, cliff


@pytest.mark.parametrize("method", ["anneal", "greedy", "cma"])
@pytest.mark.parametrize("paper_exact", [False, True])
def test_search_improves_on_the_random_start(method, paper_exact):
    space, evaluate, calls = bowl_problem()
    settings = SearchSettings(random_trials=30, keep=5, local_trials=120, method=method,
                              paper_exact=paper_exact, seed=7)
    result = synthesize(space, evaluate, settings)
    assert result.trials == sum(calls) == 150
    assert result.phase_trials == {"generate": 30, "modify": 120}
    generate_best = result.history[:30, 0].max()
    assert result.start.score == generate_best
    assert result.best.score > generate_best
    assert result.best.score == result.history[:, 0].max()
    np.testing.assert_array_equal(result.history[:, 1], np.maximum.accumulate(result.history[:, 0]))
    assert np.all(result.best.vector >= space.lower) and np.all(result.best.vector <= space.upper)
    if paper_exact and method != "cma":
        assert max(calls[1:]) == 1  # one proposal per modify-and-test step
    assert not result.cancelled


def recorded(evaluate):
    """``evaluate`` wrapped to keep every batch it is asked to score, in order."""
    seen = []

    def recording(x):
        seen.append(np.array(x))
        return evaluate(x)

    return recording, seen


def test_modify_and_test_moves_one_parameter_by_one_step():
    space, evaluate, _ = bowl_problem()
    recording, seen = recorded(evaluate)
    settings = SearchSettings(random_trials=10, keep=3, local_trials=40, method="greedy",
                              paper_exact=True, seed=1)
    result = synthesize(space, recording, settings)
    proposals = np.concatenate(seen)[10:]
    origin = result.start.vector
    first = proposals[0] - origin
    moved = np.flatnonzero(first)
    assert len(moved) == 1
    assert abs(first[moved[0]]) == pytest.approx(space.step[moved[0]])


@pytest.mark.parametrize("method", ["anneal", "cma"])
def test_restarts_climb_from_each_kept_controller(method):
    space, evaluate, _ = bowl_problem()
    recording, seen = recorded(evaluate)
    settings = SearchSettings(random_trials=20, keep=5, local_trials=120, method=method,
                              restarts=3, seed=2)
    result = synthesize(space, recording, settings)
    assert result.phase_trials == {"generate": 20, "modify": 120}
    generated = np.concatenate(seen)[:20]
    kept = generated[np.argsort(-evaluate(generated)[0])[:3]]
    proposals = np.concatenate(seen)[20:]
    # Each climb's first proposals lie next to its own start: the three best generated ones.
    for share, start in zip(range(0, 120, 40), kept):
        nearest = np.linalg.norm((proposals[share] - kept) / space.span, axis=1).argmin()
        np.testing.assert_array_equal(kept[nearest], start)
    assert result.best.score == result.history[:, 0].max()
    again = synthesize(space, evaluate, settings)
    np.testing.assert_array_equal(again.history, result.history)


def test_restarts_from_a_lone_start_climb_again_with_draws_of_their_own():
    # A derived search (a leap, a stop) keeps only its base: each restart climbs from it
    # again, with a CMA-ES seed of its own, rather than retracing the first climb.
    space, evaluate, _ = bowl_problem()
    recording, seen = recorded(evaluate)
    settings = SearchSettings(random_trials=0, local_trials=96, method="cma", restarts=3,
                              seed=2)
    result = synthesize(space, recording, settings, start=space.value)
    assert result.phase_trials == {"generate": 1, "modify": 96}
    climbs = np.concatenate(seen)[1:].reshape(3, 32, -1)
    for climb in climbs:  # each begins about the start
        assert np.abs((climb[:8] - space.value) / space.span).max() < 0.5
    assert not np.allclose(climbs[0], climbs[1]) and not np.allclose(climbs[1], climbs[2])
    one = synthesize(space, evaluate, SearchSettings(random_trials=0, local_trials=32,
                                                     method="cma", seed=2), start=space.value)
    np.testing.assert_array_equal(one.history[1:], result.history[1:33])


def test_a_restart_step_widens_every_climb_after_the_first():
    # A stop searched at 3 % steps from one base may only stand at 8 % from another: the
    # first climb keeps cma_sigma, the later ones start at restart_sigma.
    space, evaluate, _ = bowl_problem()
    recording, seen = recorded(evaluate)
    settings = SearchSettings(random_trials=0, local_trials=64, method="cma", restarts=2,
                              cma_sigma=0.01, restart_sigma=0.3, seed=2)
    synthesize(space, recording, settings, start=space.value)
    climbs = np.concatenate(seen)[1:].reshape(2, 32, -1)
    spread = [np.abs((climb[:8] - space.value) / space.span).max() for climb in climbs]
    assert spread[0] < 0.05 < 0.1 < spread[1]
    plain, narrow = recorded(evaluate)
    synthesize(space, plain, replace(settings, restart_sigma=0.0), start=space.value)
    np.testing.assert_array_equal(np.concatenate(narrow)[1:33], climbs[0])


def test_neighbours_keep_a_search_back_from_the_edge_it_would_otherwise_stand_on():
    # The bowl's optimum lies past a cliff (a > 0.2 in state A falls): a plain search stands
    # at the edge, where a small change to it falls; searched with neighbours, it stands
    # where its neighbours do too, and pays for that room with some score.
    space, cliff = cliff_problem()
    settings = SearchSettings(random_trials=20, keep=4, local_trials=200, method="cma",
                              cma_sigma=0.05, seed=3)
    plain = synthesize(space, cliff, settings, reject_falls=True)
    roomy = replace(settings, neighbours=8, neighbour_noise=0.05)
    guarded = synthesize(space, cliff, roomy, reject_falls=True)
    neighbours = space.clip(guarded.best.vector + neighbour_offsets(space, roomy))
    assert not guarded.best.fell and not np.any(cliff(neighbours)[1])
    assert np.any(cliff(space.clip(plain.best.vector + neighbour_offsets(space, roomy)))[1])
    assert guarded.best.vector[0] < plain.best.vector[0] <= 0.2
    assert guarded.best.score < plain.best.score
    # Each trial ran its neighbours too: nine rollouts a trial, and still trials counted once.
    assert guarded.trials == plain.trials


def test_a_neighbour_penalty_pays_for_room_where_no_trial_has_it_all():
    # Neighbours drawn 30 % of each range away: one moves the first parameter 1.09 up, so
    # every trial above -0.89 has a neighbour over the cliff. Counted as falls, each trial
    # falls, and the search only finds the one with fewest such neighbours, far from the
    # optimum; paid for in score instead, it climbs to the optimum and buys what room it can.
    space, cliff = cliff_problem()
    counting = SearchSettings(random_trials=20, keep=4, local_trials=200, method="cma",
                              cma_sigma=0.05, seed=4, neighbours=8, neighbour_noise=0.3)
    paying = replace(counting, neighbour_penalty=0.02)
    counted = synthesize(space, cliff, counting, reject_falls=True)
    paid = synthesize(space, cliff, paying, reject_falls=True)
    assert counted.best.fell
    assert not paid.best.fell and paid.best.vector[0] <= 0.2
    own = cliff(paid.best.vector)[0][0]
    assert own > cliff(counted.best.vector)[0][0] + 0.1
    neighbours = space.clip(paid.best.vector + neighbour_offsets(space, paying))
    fell = int(np.sum(cliff(neighbours)[1]))
    assert fell > 0 and paid.best.score == pytest.approx(own - 0.02 * fell)


def test_a_result_searched_with_neighbours_says_how_many_of_them_fall(hop_recipe):
    roomy = replace(hop_recipe, search=replace(hop_recipe.search, neighbours=4,
                                               neighbour_noise=0.2, neighbour_penalty=0.1))
    result = run_recipe(roomy, threads=1)
    report = result.summary["neighbours"]
    assert (report["copies"], report["noise"], report["penalty"]) == (4, 0.2, 0.1)
    space = result.controller.graph.parameter_space(hop_recipe.creature.joint_ranges)
    moved = space.clip(controller_vector(result) + neighbour_offsets(space, roomy.search))
    fell = [run_recipe(replace(roomy, graph=result.controller.graph.with_vector(space, x),
                               search=replace(roomy.search, random_trials=1, local_trials=0,
                                              neighbours=0)),
                       threads=1).summary["fell"] for x in moved]
    assert report["fell"] == sum(fell)
    assert "neighbours" not in run_recipe(hop_recipe, threads=1).summary


def test_falls_rank_below_standing():
    space, evaluate, _ = bowl_problem()

    def falls_when_high(x):
        scores, _ = evaluate(x)
        return scores + 10.0 * (x[:, 0] > 0.0), x[:, 0] > 0.0  # high scores, but fallen

    settings = SearchSettings(random_trials=40, keep=5, local_trials=40, seed=2)
    result = synthesize(space, falls_when_high, settings, reject_falls=True)
    assert not result.best.fell
    assert result.best.vector[0] <= 0.0


def test_fewer_falls_rank_first_where_a_trial_counts_them():
    # A blend-checked trial runs its guard blends too: one blend falling is nearer a family
    # that stands than three, whatever the scores.
    x = np.zeros(2)
    stands, one, three = Candidate(x, -5.0, False), Candidate(x, 0.0, True, 1), Candidate(
        x, 9.0, True, 3)
    assert better(stands, one) and better(one, three) and not better(three, one)
    assert Candidate(x, 0.0, True).falls == 1 and Candidate(x, 0.0, False).falls == 0


def test_a_search_where_every_trial_falls_climbs_toward_fewer_falls():
    # Two rules, each a fall: a <= -0.4 in state A and in state B. The bowl's optimum has
    # a = 0.5 in A, so the score leads away from standing; only the count says which way
    # standing lies. Told only that a trial fell, CMA-ES climbs the score.
    space, evaluate, _ = bowl_problem()

    def counted(x):
        scores, _ = evaluate(x)
        return scores, (x[:, 0] > -0.4).astype(int) + (x[:, 2] > -0.4).astype(int)

    def any_fall(x):
        scores, falls = counted(x)
        return scores, falls > 0

    stood = {}
    for name, how in (("counted", counted), ("any", any_fall)):
        stood[name] = [not synthesize(space, how, SearchSettings(
            random_trials=1, keep=1, local_trials=160, method="cma", seed=seed),
            start=space.value, reject_falls=True).best.fell for seed in range(6)]
    assert sum(stood["counted"]) > sum(stood["any"])
    assert sum(stood["counted"]) >= 5
    # count_falls = false: a fall is a fall, as if the count had never been given.
    for seed in range(3):
        settings = SearchSettings(random_trials=1, keep=1, local_trials=160, method="cma",
                                  seed=seed)
        plain = synthesize(space, any_fall, settings, start=space.value, reject_falls=True)
        uncounted = synthesize(space, counted, replace(settings, count_falls=False),
                               start=space.value, reject_falls=True)
        np.testing.assert_array_equal(uncounted.history, plain.history)
    with pytest.raises(ValueError, match="search.count_falls"):
        SearchSettings(count_falls="yes")


def test_same_seed_same_search_and_another_seed_differs():
    space, evaluate, _ = bowl_problem()
    runs = [synthesize(space, evaluate, SearchSettings(random_trials=20, keep=4,
                                                       local_trials=40, seed=s))
            for s in (5, 5, 6)]
    np.testing.assert_array_equal(runs[0].best.vector, runs[1].best.vector)
    np.testing.assert_array_equal(runs[0].history, runs[1].history)
    assert not np.array_equal(runs[0].history, runs[2].history)


# -- cancellation --------------------------------------------------------------------------

@pytest.mark.parametrize("after", [1, 60, 75])
def test_cancel_from_the_progress_callback(after):
    space, evaluate, calls = bowl_problem()
    cancel = threading.Event()
    reports = []

    def progress(p):
        reports.append(p)
        if p.trials >= after:
            cancel.set()

    settings = SearchSettings(random_trials=60, keep=5, local_trials=400, seed=4)
    result = synthesize(space, evaluate, settings, progress=progress, cancel=cancel)
    assert result.cancelled
    assert after <= result.trials < 60 + 400
    # It stops at the next batch boundary, not long after.
    assert result.trials - after < 60
    assert result.trials == sum(calls) == len(result.history)
    # The best so far is returned.
    assert result.best.score == result.history[:, 0].max()
    assert reports[-1].trials == result.trials
    assert reports[-1].best_score == result.best.score
    assert all(a.trials < b.trials for a, b in zip(reports, reports[1:]))


def test_cancel_a_recipe_run_returns_the_best_so_far(hop_recipe):
    cancel = threading.Event()

    def progress(p):
        if p.phase == "modify" and p.trials >= 32:
            cancel.set()

    full = hop_recipe.search.random_trials + hop_recipe.search.local_trials
    result = run_recipe(hop_recipe, threads=1, progress=progress, cancel=cancel)
    assert result.search.cancelled and result.summary["cancelled"]
    assert 32 <= result.search.trials < full
    assert result.summary["trials"] == result.search.trials
    # The stored controller is the best one found before the cancel.
    best = result.search.best
    np.testing.assert_array_equal(controller_vector(result), best.vector)
    assert result.summary["score"] == pytest.approx(best.score)


class CancelAfter:
    """A cancel flag that turns itself on after being polled ``polls`` times."""

    def __init__(self, polls):
        self.polls = polls

    def is_set(self):
        self.polls -= 1
        return self.polls < 0


def test_cancel_while_a_derived_recipes_base_runs(tmp_path):
    (tmp_path / "hop.toml").write_text(HOP)
    (tmp_path / "leap.toml").write_text("""
[recipe]
name = "test_leap"
base = "hop.toml"
validate_gait = false

[graph]
topology = "unwound"
cycles = 2
modifiable = ["B@2", "C@2"]

[search]
random_trials = 0
local_trials = 20
""")
    recipe = recipes.load(tmp_path / "leap.toml")
    result = run_recipe(recipe, threads=1, cancel=CancelAfter(3))  # stops inside the base
    assert result.base.search.cancelled
    assert result.search.cancelled and result.summary["cancelled"]
    assert result.base.search.trials < 60
    # The best so far is the base's best so far, unwound: nothing else was searched.
    base_graph = result.base.controller.graph
    for state in result.controller.graph.states:
        assert state.pose == base_graph.state(state.name.split("@")[0]).pose


# -- determinism of whole recipe runs --------------------------------------------------------

def test_recipe_runs_are_bit_identical_by_seed_and_across_threads(hop_recipe):
    a = run_recipe(hop_recipe, threads=1)
    b = run_recipe(hop_recipe, threads=1)
    c = run_recipe(hop_recipe, threads=2)
    other = run_recipe(hop_recipe, threads=1, seed=hop_recipe.search.seed + 1)
    for run in (b, c):
        np.testing.assert_array_equal(controller_vector(run), controller_vector(a))
        np.testing.assert_array_equal(run.search.history, a.search.history)
        assert run.summary["score"] == a.summary["score"]
        assert run.controller.to_dict() == a.controller.to_dict()
    assert c.summary["threads"] == 2
    assert other.summary["seed"] == hop_recipe.search.seed + 1
    assert not np.array_equal(controller_vector(other), controller_vector(a))
    assert not np.array_equal(other.search.history, a.search.history)


def test_search_improves_a_recipe(hop_recipe):
    result = run_recipe(hop_recipe, threads=2)
    s = result.search
    assert s.phase_trials["generate"] == hop_recipe.search.random_trials
    assert better(s.best, s.start) and s.best.score > s.start.score
    assert result.summary["start_score"] == s.start.score
    # The summary describes the stored controller.
    assert result.summary["score"] == pytest.approx(s.best.score)


@pytest.mark.parametrize("method", ["anneal", "greedy", "cma"])
def test_a_check_gates_what_the_search_returns(method):
    # The bowl's optimum has a = 0.5; the check (say, robustness) only passes a <= 0.4,
    # so the result is the best controller found that passes, not the best score overall.
    space, evaluate, _ = bowl_problem()
    checked = []

    def check(x):
        checked.append(np.array(x))
        return bool(x[0] <= 0.4)

    # One generate trial: the given start (a = 0, which passes) is where the search begins.
    settings = SearchSettings(random_trials=1, keep=1, local_trials=160, method=method, seed=4)
    result = synthesize(space, evaluate, settings, start=space.value, check=check)
    assert result.validated is True
    assert result.best.vector[0] <= 0.4
    assert result.history[:, 0].max() > result.best.score  # better, unchecked ones were seen
    assert len(checked) > 1  # the check ran during the search, not only on the result
    unchecked = synthesize(space, evaluate, settings, start=space.value)
    assert unchecked.validated is None and unchecked.best.vector[0] > 0.4


@pytest.mark.parametrize("method", ["anneal", "cma"])
def test_a_passing_start_is_never_traded_for_a_worse_passing_controller(method):
    # The start sits at the bowl's optimum and passes the check; nearly everything near it
    # fails, and the few that pass score lower: the search must come back with the start.
    space, evaluate, _ = bowl_problem()
    start = np.array([0.5, 1.5, -0.5, 0.25, 0.3, 0.2])

    def check(x):
        return bool(np.array_equal(x, start) or x[0] < 0.45)

    settings = SearchSettings(random_trials=1, keep=1, local_trials=160, method=method, seed=2)
    result = synthesize(space, evaluate, settings, start=start, check=check)
    assert result.validated is True
    np.testing.assert_array_equal(result.best.vector, start)


def test_cma_returns_the_passing_start_when_every_move_is_worse():
    space = ParameterSpace(("a", "b"), np.zeros(2), np.ones(2), np.full(2, 0.05),
                           np.array([0.5, 0.5]))
    start = np.array([0.5, 0.5])

    def evaluate(x):
        return -np.abs(x - start).sum(axis=1), np.zeros(len(x), bool)  # best at the start

    settings = SearchSettings(random_trials=1, keep=1, local_trials=64, method="cma",
                              popsize=8, seed=3)
    result = synthesize(space, evaluate, settings, start=start, check=lambda x: True)
    np.testing.assert_array_equal(result.best.vector, start)
    assert result.validated
