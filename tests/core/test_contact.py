"""Ground contact a user can trust: links stay on top of the ground, and the contact measures
in each summary (penetration, slip, body length, advance per cycle, flights) read what a
constructed motion with a known answer does."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from posecontrol.core import recipes
from posecontrol.core.creature import Creature, Link
from posecontrol.core.creatures import BUNDLED, bundled, walker
from posecontrol.core.graph import cyclic, linear, unwind
from posecontrol.core.mjcf import build_model
from posecontrol.core.objectives import (
    body_length,
    contact_slip,
    cycle_advance,
    flights,
    penetration,
    strike_speed,
)
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.trials import Simulator

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
G = 9.81
RADIUS = 0.03


def rod(friction: float = 1.0) -> Creature:
    """A straight 0.6-m rod lying on the ground, one capsule; a creature needs an actuated
    link, so a light one sits inside it, clear of the ground."""
    return Creature("rod", (
        Link("rod", None, (0.0, RADIUS), (0.6, RADIUS), RADIUS, 4.0),
        Link("core", "rod", (0.3, RADIUS), (0.31, RADIUS), 0.01, 0.01,
             joint_range=(-0.5, 0.5), kp=10.0, kd=0.1, torque_limit=5.0),
    ), friction=friction)


def wheel() -> Creature:
    """A 10-cm disc: in the x/z plane, a capsule a millimetre long is a circle."""
    return Creature("wheel", (
        Link("rim", None, (0.0, 0.1), (0.001, 0.1), 0.1, 1.0),
        Link("hub", "rim", (0.0, 0.1), (0.001, 0.1), 0.01, 0.01,
             joint_range=(-0.5, 0.5), kp=10.0, kd=0.1, torque_limit=5.0),
    ))


def simulate(creature: Creature, seconds: float, *, vx: float = 0.0, pitch_rate: float = 0.0,
             lift: float = 0.0):
    """One trial of the creature from rest on the ground, given a push and a lift."""
    cm = build_model(creature)
    init = cm.initial_state()
    qpos, qvel = init[cm.qpos_slice], init[cm.qvel_slice]
    qpos[1] += lift
    qvel[0], qvel[2] = vx, pitch_rate
    init[cm.qpos_slice], init[cm.qvel_slice] = qpos, qvel
    with Simulator(cm, threads=1, initial_state=init) as sim:
        nstep = sim.frame_count(seconds)
        trials = sim.run(np.zeros((1, nstep, cm.model.nu)))
    return trials, cm


def test_a_resting_rod_does_not_sink():
    trials, cm = simulate(rod(), 1.0)
    assert penetration(trials, cm.radii)[0] < 0.0005


def test_penetration_is_the_deepest_point_below_the_ground():
    trials, cm = simulate(rod(), 1.0)
    resting = penetration(trials, cm.radii)[0]
    endpoints = trials.endpoints.copy()
    endpoints[0, 100, 0, :, 2] -= 0.01  # the rod pushed 1 cm down in one frame
    pushed = dataclasses.replace(trials, endpoints=endpoints)
    assert penetration(pushed, cm.radii)[0] == pytest.approx(0.01, abs=resting + 1e-4)


def test_a_landing_sinks_no_further_than_one_step_of_its_fall():
    """Dropped from 20 cm, the rod lands at 2 m/s; the contact stops it within about the
    8 mm it falls in one 4-ms step (the default contact let it sink about 2 cm)."""
    trials, cm = simulate(rod(), 1.0, lift=0.2)
    landing_speed = math.sqrt(2 * G * 0.2)
    assert penetration(trials, cm.radii)[0] < landing_speed * cm.model.opt.timestep


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_a_bundled_creature_dropped_on_the_ground_lands_on_top_of_it(name):
    """Dropped relaxed (every servo holding the rest pose) from 15 to 25 cm, landing at 1.7
    to 2.2 m/s at six different phases of its step, no link goes 5 mm into the ground. At
    the earlier 4-ms steps the deepest landing sank 7 mm (Luxo, walker) and 12 mm (the
    cheetah, whose light feet soaked the contact up, see mjcf.py)."""
    cm = build_model(bundled(name))
    starts = np.repeat(cm.initial_state()[None], 6, axis=0)
    starts[:, cm.qpos_slice.start + 1] += np.linspace(0.15, 0.25, 6)  # root z
    with Simulator(cm, threads=1) as sim:
        trials = sim.run(np.zeros((6, sim.frame_count(0.6), cm.model.nu)), starts)
    assert not trials.diverged.any()
    assert penetration(trials, cm.radii).max() < 0.005


def test_strike_speed_is_how_fast_a_link_came_down_onto_the_ground():
    """Dropped from 20 cm the rod strikes at sqrt(2 g h) = 1.98 m/s; at rest it strikes at
    nothing (it settles); and the landing sinks no further than its strike speed times one step."""
    trials, cm = simulate(rod(), 1.0, lift=0.2)
    assert strike_speed(trials)[0] == pytest.approx(math.sqrt(2 * G * 0.2), rel=0.02)
    assert penetration(trials, cm.radii)[0] <= strike_speed(trials)[0] * cm.model.opt.timestep
    resting, _ = simulate(rod(), 1.0)
    assert strike_speed(resting)[0] < 0.1  # settling its 0.2 mm into the ground


def test_a_sliding_rod_slips_as_far_as_friction_lets_it():
    """Pushed at 1 m/s on ground with friction 0.2, the rod slides v^2 / (2 mu g) = 25 cm,
    all of it slip."""
    trials, cm = simulate(rod(friction=0.2), 1.0, vx=1.0)
    slide = 1.0**2 / (2 * 0.2 * G)
    travel = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    assert travel == pytest.approx(slide, rel=0.05)
    assert contact_slip(trials, cm.radii)[0] == pytest.approx(slide, rel=0.05)


def test_a_rolling_wheel_does_not_slip():
    """Rolling at 1 m/s (spin v / r), the wheel travels about a metre and slips almost nil."""
    trials, cm = simulate(wheel(), 1.0, vx=1.0, pitch_rate=1.0 / 0.1)
    travel = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    assert travel > 0.9
    assert contact_slip(trials, cm.radii)[0] < 0.02 * travel


def test_a_dropped_rod_flies_once_for_its_fall_time():
    """From 20 cm up at 0.5 m/s: one flight from t = 0 lasting sqrt(2 h / g), 0.5 m/s long."""
    trials, cm = simulate(rod(), 1.0, vx=0.5, lift=0.2)
    (flight,) = flights(trials)[0]
    fall = math.sqrt(2 * 0.2 / G)
    step = cm.model.opt.timestep
    assert flight["start_s"] == 0.0
    assert flight["duration_s"] == pytest.approx(fall, abs=2 * step)
    assert flight["length_m"] == pytest.approx(0.5 * fall, abs=0.01)


def test_a_rod_on_the_ground_never_flies():
    trials, _ = simulate(rod(), 1.0)
    assert flights(trials)[0] == []


def test_body_length_is_the_rest_pose_extent_with_radii():
    assert body_length(rod()) == pytest.approx(0.6 + 2 * RADIUS)
    # The walker is widest at its feet: heel at -0.06 m, toe at 0.20 m, 5-cm radius.
    assert body_length(walker()) == pytest.approx(0.26 + 2 * 0.05)


def _moving_at(trials, speed):
    com = trials.com.copy()
    com[..., 0] = speed * trials.times
    return dataclasses.replace(trials, com=com)


def test_cycle_advance_is_the_travel_over_each_cycle():
    """At 0.5 m/s, each 0.3-s cycle advances 0.15 m: four whole cycles in 1.2 s, for the
    cyclic graph and for its unwound chain alike; a chain with no cycle has one entry."""
    creature = walker()
    trials, _ = simulate(creature, 1.2)
    trials = _moving_at(trials, 0.5)
    loop = cyclic(creature.joint_names, ["A", "B", "C"], 0.3)
    assert cycle_advance(trials, loop)[0] == pytest.approx([0.15] * 4, abs=1e-9)
    chain = unwind(loop, 2, [])
    assert cycle_advance(trials, chain)[0] == pytest.approx([0.15] * 4, abs=1e-9)
    once = linear(creature.joint_names, ["A", "B"], [0.5])
    assert cycle_advance(trials, once)[0] == pytest.approx([0.6], abs=1e-9)


@pytest.mark.parametrize("name", ["luxo_hop", "cheetah_bound", "walker_walk"])
def test_a_bundled_result_stays_on_top_of_the_ground(name):
    """A small-budget result of each creature: no link goes 5 mm into the ground, and the
    summary says so with all the contact fields."""
    result = run_recipe(recipes.load(EXAMPLES / f"{name}.toml"), trials=40, threads=2)
    s = result.summary
    assert s["penetration_max_m"] < 0.005
    assert s["slip_m"] >= 0.0 and s["body_length_m"] > 0.0
    assert len(s["cycle_advance_m"]) >= 1
    assert all(f["duration_s"] > 0 for f in s["flights"])
