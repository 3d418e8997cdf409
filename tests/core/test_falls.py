"""Fall rules a search cannot game on any rig, the gait check's time of fall, and naming
the cause of a diverged simulation."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import graph as graphs
from posecontrol.core import recipes
from posecontrol.core.controller import Controller, gait_check
from posecontrol.core.creature import (
    DEFAULT_FALL_TURN,
    Creature,
    CreatureError,
    Link,
    resting_contacts,
)
from posecontrol.core.creatures import luxo
from posecontrol.core.mjcf import build_model
from posecontrol.core.objectives import Objective
from posecontrol.core.problem import Problem, fall_rules_for, gait_check_text, is_cyclic
from posecontrol.core.recipes import RecipeError, Start
from posecontrol.core.synthesis import divergence_fields, run_recipe
from posecontrol.core.trials import Simulator, diagnose_divergence, fallen_frames, first_fall


def inchworm(**rules) -> Creature:
    """A hand-drawn rig like the issue's: four segments lying flat, every one on the ground
    at rest (so a rig marks every one as allowed to touch), no fall rules of its own."""
    gains = {"joint_range": (-1.5, 1.5), "kp": 20.0, "kd": 0.5, "torque_limit": 10.0,
             "armature": 0.002}
    xs = [0.0, 0.15, 0.30, 0.45, 0.60]
    links = [Link("seg0", None, (xs[0], 0.03), (xs[1], 0.03), 0.03, 0.3,
                  ground_contact_allowed=True)]
    for i in range(1, 4):
        links.append(Link(f"seg{i}", f"seg{i - 1}", (xs[i], 0.03), (xs[i + 1], 0.03), 0.03,
                          0.3, ground_contact_allowed=True, **gains))
    return Creature("inchworm", tuple(links), **rules)


def tossed(cm, spin: float, height: float = 1.5):
    """A start state in the air, the root spinning at ``spin`` rad/s: a somersault."""
    state = cm.initial_state()
    m = cm.model
    state[cm.qpos_slice][m.jnt_qposadr[m.joint("root_z").id]] += height
    state[cm.qvel_slice][m.jnt_dofadr[m.joint("root_pitch").id]] = spin
    return state


def run_still(creature: Creature, seconds: float, state=None):
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        ctrl = np.zeros((1, sim.frame_count(seconds), cm.model.nu))
        return cm, sim.run(ctrl, state)


# -- the root turning ------------------------------------------------------------------------

def test_a_rig_where_every_link_may_touch_still_falls_when_it_cartwheels():
    worm = inchworm()
    assert resting_contacts(worm) == ("seg0", "seg1", "seg2", "seg3")
    assert worm.fall_turn == DEFAULT_FALL_TURN and worm.fall_pitch is None
    cm = build_model(worm)
    _, trials = run_still(worm, 1.0, tossed(cm, spin=8.0))
    turned = np.abs(trials.root[0, :, 2] - trials.root[0, 0, 2])
    assert turned.max() > math.pi  # it went over
    assert trials.fell[0]
    fall = trials.fall_frame[0]
    # The fall is the moment it turned past a quarter turn, not later when it landed.
    assert turned[fall] > DEFAULT_FALL_TURN >= turned[fall - 1]


def test_tilt_is_an_orientation_and_the_turn_counts_every_revolution():
    pitch = np.linspace(0.0, 2 * math.pi, 101)[None, :]  # one full flip, upright at the end
    no_contact = np.zeros((1, 101, 4), dtype=bool)
    height = np.ones((1, 101))
    tilt_only = replace(luxo(), fall_turn=None)  # fall_pitch 1 rad
    down = fallen_frames(tilt_only, pitch, no_contact, height)[0]
    assert down[50] and not down[0] and not down[-1]  # upside down mid-flip, upright after
    down = fallen_frames(luxo(), pitch, no_contact, height)[0]
    assert down[-1]  # the turn rule: a flip is a fall even though it lands upright
    assert down[np.argmax(pitch[0] > DEFAULT_FALL_TURN):].all()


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


def test_a_get_up_must_hold_inside_the_trial():
    """Up for the whole hold is a get-up; up only in the last moments of the horizon is not
    (search flung the walker upright at the very end when the hold could run past it)."""
    down = np.ones((3, 20), dtype=bool)
    down[0, 12:] = False  # up for the last 8 frames, a full hold of 5
    down[1, 17:] = False  # up for the last 3 frames only
    down[2, 5:12] = False  # up for 7 frames, then down again
    fell, fall_frame = first_fall(down, hold_frames=5)
    assert fell.tolist() == [False, True, True]
    assert fall_frame.tolist() == [20, 0, 12]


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


# -- links on the ground ---------------------------------------------------------------------

def reaching_arm(allowed: bool) -> Creature:
    """A base on the ground and an arm that can bend down far enough to touch it."""
    return Creature("reacher", (
        Link("base", None, (-0.25, 0.03), (0.25, 0.03), 0.03, 3.0,
             ground_contact_allowed=True),
        Link("arm", "base", (0.0, 0.06), (0.0, 0.36), 0.02, 0.2, joint_range=(-2.2, 2.2),
             kp=30.0, kd=0.6, torque_limit=10.0, armature=0.002,
             ground_contact_allowed=allowed),
    ))


@pytest.mark.parametrize("allowed", [False, True])
def test_a_link_that_does_not_rest_on_the_ground_touching_it_is_a_fall(allowed):
    creature = reaching_arm(allowed)
    assert resting_contacts(creature) == ("base",)
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        ctrl = np.full((1, sim.frame_count(1.5), 1), 2.2)  # swing the arm down to the ground
        trials = sim.run(ctrl)
    arm_touched = trials.touching[0, :, 1]
    assert arm_touched.any()
    assert trials.fell[0] != allowed
    if not allowed:
        assert trials.fall_frame[0] == np.argmax(arm_touched)


# -- the rules as data -----------------------------------------------------------------------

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


@pytest.mark.parametrize("rule, value", [("fall_turn", -1.0), ("fall_turn", 0.0),
                                         ("fall_pitch", float("nan")), ("fall_height", "low"),
                                         ("fall_turn", True)])
def test_a_bad_fall_rule_is_refused_by_name(rule, value):
    with pytest.raises(CreatureError, match=rule):
        replace(luxo(), **{rule: value})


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


# -- the gait check --------------------------------------------------------------------------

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
    assert gait_check_text(check) == f"falls at {fell_at:.1f} s"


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


def test_run_recipe_checks_every_gait_and_says_so_when_the_best_fails(tmp_path):
    # Without the search's gate (validate_gait = false) the check still runs on the result.
    text = (EXAMPLES / "luxo_hop.toml").read_text()
    path = tmp_path / "hop.toml"
    path.write_text(text.replace("[recipe]\n", "[recipe]\nvalidate_gait = false\n", 1))
    recipe = recipes.load(path)
    assert not recipe.validate_gait
    result = run_recipe(recipe, trials=12, threads=1)
    summary = result.summary
    assert summary["gait_check"] == gait_check(result.controller)
    failed = [w for w in summary["warnings"] if "gait check" in w]
    assert bool(failed) == (not summary["gait_check"]["passed"])
    json.dumps(summary, allow_nan=False)
    linear = run_recipe(recipes.load(EXAMPLES / "luxo_recover_front.toml"), trials=4,
                        threads=1)
    assert linear.summary["gait_check"] is None


# -- divergence ------------------------------------------------------------------------------

def absurd_head(lamp: Creature) -> Creature:
    """Luxo with a head actuator far too stiff for its inertia at this timestep."""
    links = tuple(replace(link, kp=1e9, torque_limit=1e9, kd=0.0, armature=0.0)
                  if link.name == "head" else link for link in lamp.links)
    return replace(lamp, links=links)


def test_a_diverged_simulation_names_the_joint_that_blew_up():
    creature = absurd_head(luxo())
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        # Holding still is enough: the spring overshoots the head's sag under gravity.
        trials = sim.run(np.zeros((1, sim.frame_count(1.0), cm.model.nu)))
    assert trials.diverged[0]
    diagnosis = diagnose_divergence(trials, cm)
    assert diagnosis["joint"] == "head" and diagnosis["stiffest_actuator"] == "head"
    assert diagnosis["at_s"] < 0.1
    assert "head" in diagnosis["what"]
    fields = divergence_fields(trials, cm)
    assert fields["diverged"] and fields["distance_m"] is None and fields["score"] is None
    json.dumps(fields, allow_nan=False)


def test_a_nan_desired_angle_is_named_by_its_actuator_and_time():
    cm = build_model(luxo())
    with Simulator(cm, threads=1) as sim:
        ctrl = np.zeros((1, sim.frame_count(1.0), cm.model.nu))
        ctrl[0, 100:, 1] = np.nan
        trials = sim.run(ctrl)
    assert trials.diverged[0] and trials.fell[0]
    diagnosis = diagnose_divergence(trials, cm)
    assert diagnosis["kind"] == "ctrl" and diagnosis["joint"] == "upper_arm"
    assert diagnosis["at_s"] == pytest.approx(100 * cm.model.opt.timestep)
    assert "upper_arm" in diagnosis["what"]


def test_a_calm_lamp_is_not_diverged():
    cm, trials = run_still(luxo(), 1.0)
    assert not trials.diverged[0] and diagnose_divergence(trials, cm) is None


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
