"""What a summary reports, on constructed motions with a known answer: sink, slip, flights,
size and the advance over each cycle."""

from __future__ import annotations

import dataclasses
import math

import pytest
from testkit import RADIUS, G, rod, trial_from_rest, wheel

from posecontrol.core.creatures import walker
from posecontrol.core.graph import cyclic, linear, unwind
from posecontrol.core.measurements import (
    body_length,
    contact_slip,
    cycle_advance,
    flights,
    penetration,
)


def test_penetration_is_the_deepest_point_below_the_ground():
    trials, cm = trial_from_rest(rod(), 1.0)
    resting = penetration(trials, cm.radii)[0]
    endpoints = trials.endpoints.copy()
    endpoints[0, 100, 0, :, 2] -= 0.01  # the rod pushed 1 cm down in one frame
    pushed = dataclasses.replace(trials, endpoints=endpoints)
    assert penetration(pushed, cm.radii)[0] == pytest.approx(0.01, abs=resting + 1e-4)


def test_a_sliding_rod_slips_as_far_as_friction_lets_it():
    """Pushed at 1 m/s on ground with friction 0.2, the rod slides v^2 / (2 mu g) = 25 cm,
    all of it slip."""
    trials, cm = trial_from_rest(rod(friction=0.2), 1.0, vx=1.0)
    slide = 1.0**2 / (2 * 0.2 * G)
    travel = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    assert travel == pytest.approx(slide, rel=0.05)
    assert contact_slip(trials, cm.radii)[0] == pytest.approx(slide, rel=0.05)


def test_a_rolling_wheel_does_not_slip():
    """Rolling at 1 m/s (spin v / r), the wheel travels about a metre and slips almost nil."""
    trials, cm = trial_from_rest(wheel(), 1.0, vx=1.0, pitch_rate=1.0 / 0.1)
    travel = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    assert travel > 0.9
    assert contact_slip(trials, cm.radii)[0] < 0.02 * travel


def test_a_dropped_rod_flies_once_for_its_fall_time():
    """From 20 cm up at 0.5 m/s: one flight from t = 0 lasting sqrt(2 h / g), 0.5 m/s long."""
    trials, cm = trial_from_rest(rod(), 1.0, vx=0.5, lift=0.2)
    (flight,) = flights(trials)[0]
    fall = math.sqrt(2 * 0.2 / G)
    step = cm.model.opt.timestep
    assert flight["start_s"] == 0.0
    assert flight["duration_s"] == pytest.approx(fall, abs=2 * step)
    assert flight["length_m"] == pytest.approx(0.5 * fall, abs=0.01)


def test_a_rod_on_the_ground_never_flies():
    trials, _ = trial_from_rest(rod(), 1.0)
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
    trials, _ = trial_from_rest(creature, 1.2)
    trials = _moving_at(trials, 0.5)
    loop = cyclic(creature.joint_names, ["A", "B", "C"], 0.3)
    assert cycle_advance(trials, loop)[0] == pytest.approx([0.15] * 4, abs=1e-9)
    chain = unwind(loop, 2, [])
    assert cycle_advance(trials, chain)[0] == pytest.approx([0.15] * 4, abs=1e-9)
    once = linear(creature.joint_names, ["A", "B"], [0.5])
    assert cycle_advance(trials, once)[0] == pytest.approx([0.6], abs=1e-9)
