"""The synthesis problem: the fall rules its objective leaves on, falls from a start lying
down, scoring from several starts."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import EXAMPLES, arm_swing_problem

from posecontrol.core import graph as graphs
from posecontrol.core import recipes
from posecontrol.core.controller import Controller
from posecontrol.core.creature import DEFAULT_FALL_TURN
from posecontrol.core.creatures import luxo
from posecontrol.core.objectives import Objective
from posecontrol.core.problem import Problem, fall_rules_for
from posecontrol.core.recipes import Start


def test_an_uprightness_objective_asks_for_turning_and_other_objectives_do_not():
    lamp = luxo()
    assert fall_rules_for(lamp, Objective(kind="uprightness")).fall_turn is None
    for kind in ("distance", "speed", "stop"):
        assert fall_rules_for(lamp, Objective(kind=kind)).fall_turn == DEFAULT_FALL_TURN


def test_getting_up_from_lying_down_is_not_a_fall():
    recipe = recipes.load(EXAMPLES / "walker_recover.toml")
    problem = Problem(recipe.creature, recipe.graph, recipe.objective, recipe.horizon,
                      recipe.start, threads=1)
    try:
        # The recipe's keyframe sketch gets up: it starts lying (down by every rule), turns
        # a quarter turn, crouches low over a folded leg on the way and stands.
        got_up = problem.simulate(problem.space.value)
        pitch = got_up.root[0, :, 2]
        assert abs(pitch[0]) > 1.5 and abs(pitch[-1]) < 0.3
        assert not got_up.fell[0]
    finally:
        problem.close()


def test_staying_down_from_a_start_lying_down_is_a_fall_from_the_start():
    recipe = recipes.load(EXAMPLES / "walker_recover.toml")
    # The rest pose held from the lying start never gets up: fallen from the start.
    rest = graphs.linear(recipe.creature.joint_names, ["A"], [], {})
    lying = Problem(recipe.creature, rest, recipe.objective, recipe.horizon, recipe.start,
                    threads=1)
    try:
        stays = lying.simulate(lying.space.value)
    finally:
        lying.close()
    assert stays.fell[0] and stays.fall_frame[0] == 0


def test_a_pitch_margin_makes_the_search_call_a_fall_before_the_tilt_limit():
    lamp = luxo()
    strict = fall_rules_for(lamp, Objective("distance", pitch_margin=0.15))
    assert strict.fall_pitch == pytest.approx(lamp.fall_pitch - 0.15)
    assert fall_rules_for(lamp, Objective("distance")).fall_pitch == lamp.fall_pitch
    # A lamp leaning 0.9 rad (past the margin, short of the limit) stands only without it.
    graph = graphs.cyclic(lamp.joint_names, ["A"], 0.5, {"A": [0.0, 0.0, 0.0]})
    ctrl = Controller(lamp, graph, 0.04, Start(pitch=-0.9))
    for margin, falls in ((0.0, False), (0.15, True)):
        problem = Problem(lamp, graph, Objective("distance", pitch_margin=margin), 0.04,
                          ctrl.start, threads=1)
        try:
            assert bool(problem.simulate(problem.space.value).fell[0]) is falls
        finally:
            problem.close()
    with pytest.raises(ValueError, match="pitch_margin"):
        Objective("distance", pitch_margin=-0.1)


def test_a_start_lying_down_keeps_its_start():
    # The rule is measured from the start pitch: lying still on the back is not a turn.
    lamp = luxo()
    problem = Problem(lamp, graphs.linear(lamp.joint_names, ["A"], [], {}), Objective(),
                      1.0, Start(pitch=-1.57), threads=1)
    try:
        trials = problem.simulate(problem.space.value)
    finally:
        problem.close()
    turned = np.abs(trials.root[0, :, 2] - trials.root[0, 0, 2])
    assert turned.max() < DEFAULT_FALL_TURN
    assert trials.fell[0] and trials.fall_frame[0] == 0  # still down: it never got up


# -- scored from several starts ----------------------------------------------------------

def test_a_controller_scores_its_worst_start(small_creature, rng):
    creature = small_creature()
    spread = Start(pitch=0.3, samples=3, pitch_jitter=0.2)
    np.testing.assert_allclose(spread.pitches(), [0.1, 0.3, 0.5])
    robust = arm_swing_problem(creature, spread)
    vectors = robust.space.sample(rng, 4, poses_only=False)
    scores, fell = robust.evaluate(vectors)
    each = []
    for pitch in spread.pitches():
        single = arm_swing_problem(creature, Start(pitch=float(pitch)))
        each.append(single.evaluate(vectors)[0])
        single.close()
    robust.close()
    np.testing.assert_allclose(scores, np.min(each, axis=0))
    assert not np.allclose(each[0], each[2])  # the starts do differ
    assert fell.shape == (4,)
