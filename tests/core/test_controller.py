"""Stored controllers: old ones load with today's fall rules, and the gait check says when and
how a gait falls or blows up."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from testkit import absurd_head, rod, trial_from_rest, wheel

from posecontrol.core import graph as graphs
from posecontrol.core.controller import Controller, gait_check
from posecontrol.core.creature import DEFAULT_FALL_TURN, Creature
from posecontrol.core.creatures import luxo
from posecontrol.core.problem import (
    KEEPS_PACE,
    Problem,
    blend_check_text,
    gait_check_text,
    is_cyclic,
)


def test_fall_rules_round_trip_and_old_controllers_without_them_load():
    lamp = replace(luxo(), fall_turn=2.0)
    assert Creature.from_dict(json.loads(json.dumps(lamp.to_dict()))) == lamp
    off = replace(lamp, fall_turn=None)
    assert Creature.from_dict(json.loads(json.dumps(off.to_dict()))).fall_turn is None

    graph = graphs.cyclic(lamp.joint_names, ["A", "B"], 0.3, {})
    old = Controller(luxo(), graph, 1.0).to_dict()
    del old["creature"]["fall_turn"]  # written before the rule existed
    loaded = Controller.from_dict(old)
    assert loaded.creature.fall_turn == DEFAULT_FALL_TURN  # old results get the safe default
    assert loaded.creature.fall_pitch == luxo().fall_pitch


def leaning_lamp_controller(horizon: float) -> Controller:
    """Luxo holding a pose that overbalances it: it topples a while after the start."""
    lamp = luxo()
    graph = graphs.cyclic(lamp.joint_names, ["A", "B"], 0.5,
                          {"A": [1.3, 1.0, 0.0], "B": [1.3, 1.0, 0.0]})
    return Controller(lamp, graph, horizon)


def test_the_gait_check_says_when_a_gait_falls_after_the_horizon():
    probe = leaning_lamp_controller(3.0)
    problem = Problem(probe.creature, probe.graph, probe.objective, probe.horizon, threads=1)
    try:
        long = problem.simulate(problem.space.value)
    finally:
        problem.close()
    assert long.fell[0]
    fell_at = float(long.times[long.fall_frame[0]])
    horizon = 0.75 * fell_at  # it stays up for the horizon, not for twice it
    controller = leaning_lamp_controller(horizon)
    problem = Problem(controller.creature, controller.graph, controller.objective, horizon,
                      threads=1)
    try:
        assert not problem.simulate(problem.space.value).fell[0]
    finally:
        problem.close()
    check = gait_check(controller)
    assert check["fell_2x_horizon"] and not check["passed"]
    assert check["fell_at_s"] == pytest.approx(fell_at, abs=1e-9)
    assert horizon < check["fell_at_s"] < check["horizon_s"] == pytest.approx(2 * horizon)
    # and which rule it broke, in words: the head came down where only the base may touch
    names = [link.name for link in controller.creature.links]
    assert long.touching[0, long.fall_frame[0], names.index("head")]
    assert check["fall_cause"] == "head touched the ground (only base may)"
    assert gait_check_text(check) == f"falls at {fell_at:.1f} s: {check['fall_cause']}"


def test_the_gait_check_passes_a_standing_gait_and_skips_a_one_off_motion():
    lamp = luxo()
    standing = Controller(lamp, graphs.cyclic(lamp.joint_names, ["A", "B"], 0.4, {}), 1.0)
    check = gait_check(standing)
    assert check["passed"] and check["fell_at_s"] is None
    assert gait_check_text(check) == "stays up for 2× horizon ✓"
    one_off = Controller(lamp, graphs.linear(lamp.joint_names, ["A", "B"], [0.4], {}), 1.0)
    assert not is_cyclic(one_off.graph) and gait_check(one_off) is None
    unwound = graphs.unwind(standing.graph, 2, [], then="cycle")
    assert is_cyclic(unwound) and not is_cyclic(graphs.unwind(standing.graph, 2, [],
                                                              then="hold"))


def test_the_gait_check_passes_a_hop_that_keeps_its_pace(hop):
    check = gait_check(hop)
    assert check["passed"] and check["keeps_pace"]
    # a steady hop covers about as much in the second horizon as in the first
    assert 0.8 < check["pace_ratio"] < 1.25


def pace_of(creature, push: float, horizon: float) -> float | None:
    """The pace the gait check reads off a creature pushed forward from rest, rolling or
    sliding on its root link (which may touch the ground and turn)."""
    root = replace(creature.links[0], ground_contact_allowed=True)
    creature = replace(creature, links=(root, *creature.links[1:]), fall_turn=None)
    graph = graphs.cyclic(creature.joint_names, ["A", "B"], 0.4, {})
    problem = Problem(creature, graph, Controller(creature, graph, horizon).objective, horizon,
                      threads=1)
    try:
        long, _ = trial_from_rest(creature, 2 * horizon, vx=push)
        at_horizon = int(round(horizon / problem.simulator.dt))
        return problem._pace(long, at_horizon)
    finally:
        problem.close()


def test_the_pace_is_the_second_horizons_travel_over_the_first():
    # A rod pushed at 3 m/s slides about v^2 / (2 mu g) = 0.46 m and stops within the first
    # second: nothing is left for the second.
    assert pace_of(rod(), 3.0, 1.0) == pytest.approx(0.0, abs=0.01)
    # A wheel rolls on at the speed it was given: the same travel in each horizon.
    assert pace_of(wheel(), 1.0, 1.0) == pytest.approx(1.0, abs=0.05)
    # Under a quarter of its body length over the horizon, it has no pace to keep.
    assert pace_of(rod(), 0.5, 1.0) is None


def test_the_gait_check_says_when_a_gait_stays_up_but_stops_or_turns_back():
    check = {"passed": False, "diverged": False, "fell_2x_horizon": False,
             "fell_half_step": False, "half_step_distance_change": 0.01,
             "pace_ratio": 0.2, "keeps_pace": False}
    assert 0.2 < KEEPS_PACE == 0.5  # the example slows to below what the check asks
    assert gait_check_text(check) == ("stays up, but slows to 20 % of its pace past the "
                                      "horizon (needs 50 %)")
    assert gait_check_text({**check, "pace_ratio": -0.36}) == (
        "stays up, but travels backwards past the horizon")


def test_a_gait_check_that_diverges_says_where_and_fails():
    creature = absurd_head(luxo())
    controller = Controller(creature, graphs.cyclic(creature.joint_names, ["A", "B"], 0.4, {}),
                            1.0)
    check = gait_check(controller)
    assert check["diverged"] and not check["passed"]
    assert check["half_step_distance_change"] is None
    assert check["divergence"]["joint"] == "head"
    assert gait_check_text(check).startswith("diverges at ") and "head" in gait_check_text(check)
    json.dumps(check, allow_nan=False)


def test_the_blend_check_in_one_line():
    passed = {"measure": "stop_distance", "blends_fell": 0, "spearman": -1.0, "passed": True}
    assert blend_check_text(passed) == "17 blends stand, stop distance monotone (rho -1.00) ✓"
    falling = {"measure": "leap", "blends_fell": 5, "spearman": 0.73, "passed": False}
    assert blend_check_text(falling) == ("5 of 17 blends fall, leap not monotone (rho 0.73, "
                                         "needs 0.9)")
    standing = {**falling, "blends_fell": 0, "spearman": 0.95, "passed": True}
    assert blend_check_text({**standing, "blends_fell": 2, "passed": False}) == (
        "2 of 17 blends fall, leap monotone (rho 0.95)")
