"""Synthesis from a recipe: Figure 9 (the walker, lying on its back, gets up and stays standing
on its feet, the same by seed), every result's gait check and its contact with the ground."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import recipes
from posecontrol.core.controller import gait_check, simulate_controller
from posecontrol.core.graph import linear
from posecontrol.core.mjcf import build_model
from posecontrol.core.objectives import base_centre, uprightness
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.trials import Simulator

RECIPE = EXAMPLES / "walker_recover.toml"


def _standing(trials, cm):
    """What a user sees at the end: uprightness, torso pitch, hips and COM over the feet."""
    up = uprightness(trials, cm.ground_allowed)[0]
    feet = trials.endpoints[0, -1][[i for i, a in enumerate(cm.ground_allowed) if a]]
    foot_x = feet[..., 0]
    com = trials.com[0, -1]
    return {
        "up": float(up[-max(1, len(up) // 10):].mean()),
        "pitch": float(trials.qpos[0, -1, 2]),
        "hip_z": float(trials.endpoints[0, -1, cm.root_index, 0, 2]),
        "com_over_feet": bool(foot_x.min() <= com[0] <= foot_x.max()),
        "feet_down": bool(np.all(feet[..., 2] < 0.15)),
        "com_above_base": float(com[2] - base_centre(trials, cm.ground_allowed)[0, -1, 2]),
    }


@pytest.fixture(scope="module")
def synthesis():
    return run_recipe(recipes.load(RECIPE), trials=60, threads=2)


def test_the_fixed_final_pose_stands_by_itself():
    """Held from an upright start, even tipped 0.2 rad either way, the final pose stands."""
    recipe = recipes.load(RECIPE)
    cm = build_model(recipe.creature)

    final = recipe.graph.states[-1].pose
    hold = linear(recipe.creature.joint_names, ["D"], [], {"D": final})
    for tilt in (-0.2, 0.0, 0.2):
        init = cm.initial_state(np.array(final), tilt)
        with Simulator(cm, threads=1, initial_state=init) as sim:
            trials = sim.run_graphs([hold], 5.0)
        s = _standing(trials, cm)
        assert s["up"] > 1.3 and abs(s["pitch"]) < 0.3, (tilt, s)


def test_synthesized_recovery_ends_standing_on_its_feet(synthesis):
    cm = build_model(synthesis.controller.creature)
    assert synthesis.summary["score"] > 1.2
    s = _standing(synthesis.trials, cm)
    assert s["up"] > 1.2, s
    assert abs(s["pitch"]) < 0.35, s  # torso up
    assert s["hip_z"] > 0.7, s  # on its feet, not kneeling or sitting
    assert s["com_over_feet"] and s["feet_down"], s
    assert s["com_above_base"] > 0.7, s


def test_it_stays_up_for_twice_the_horizon_and_at_half_the_timestep(synthesis):
    c = synthesis.controller
    cm = build_model(c.creature)
    for horizon, timestep in ((2 * c.horizon, None), (c.horizon, c.timestep / 2)):
        s = _standing(simulate_controller(c, horizon=horizon, timestep=timestep), cm)
        assert s["up"] > 1.2 and abs(s["pitch"]) < 0.35 and s["hip_z"] > 0.7, (horizon, s)


def test_same_seed_same_recovery():
    recipe = recipes.load(RECIPE)
    a = run_recipe(recipe, trials=20, threads=2)
    b = run_recipe(recipe, trials=20, threads=2)
    assert np.array_equal(a.search.best.vector, b.search.best.vector)
    assert a.summary["score"] == b.summary["score"]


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


def test_a_result_that_sinks_into_the_ground_says_so_and_which_timestep_would_not():
    """Luxo searched at 4-ms steps (its own are 1.5 ms) lands hard enough to sink visibly;
    the result warns with a timestep, and searched again at that timestep it stays within
    5 mm and no longer warns. A drawn rig's default step (4 ms) is this case."""
    recipe = recipes.load(EXAMPLES / "luxo_hop.toml")
    coarse = replace(recipe, creature=replace(recipe.creature, timestep=0.004))
    sinking = run_recipe(coarse, trials=200, threads=1).summary
    assert sinking["penetration_max_m"] > 0.005
    suggested = sinking["suggested_timestep_s"]
    assert 0.001 < suggested < 0.004
    (warning,) = [w for w in sinking["warnings"] if "sink" in w]
    assert f"{sinking['penetration_max_m'] * 1000:.1f} mm" in warning
    assert f"{suggested * 1000:g} ms" in warning
    finer = replace(recipe, creature=replace(recipe.creature, timestep=suggested))
    followed = run_recipe(finer, trials=200, threads=1).summary
    assert not followed["fell"] and followed["distance_m"] > 1.0
    assert followed["penetration_max_m"] <= 0.005
    assert "suggested_timestep_s" not in followed
    assert not any("sink" in w for w in followed["warnings"])


@pytest.mark.parametrize("name", ["luxo_hop", "cheetah_bound", "walker_walk"])
def test_a_bundled_result_stays_on_top_of_the_ground(name):
    """A small-budget result of each creature: no link goes 5 mm into the ground, and the
    summary says so with all the contact fields."""
    result = run_recipe(recipes.load(EXAMPLES / f"{name}.toml"), trials=40, threads=2)
    s = result.summary
    assert s["penetration_max_m"] < 0.005
    assert s["slip_m"] >= 0.0 and s["body_length_m"] > 0.0
    assert s["foot_lift_m"] >= 0.0
    assert len(s["cycle_advance_m"]) >= 1
    assert all(f["duration_s"] > 0 for f in s["flights"])


def test_the_summary_says_how_high_the_feet_lift():
    """Standing still (the timing recipe's rest pose, unsearched) lifts no foot; the walk
    sketch as drawn steps with several centimetres of clearance under each foot."""
    def lift(name):
        return run_recipe(recipes.load(EXAMPLES / f"{name}.toml"), trials=1,
                          threads=2).summary["foot_lift_m"]

    assert lift("walker_walk_from_timing") == 0.0
    assert 0.04 < lift("walker_walk") < 0.2
