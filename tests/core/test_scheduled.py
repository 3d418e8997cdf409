"""A family value animated over time: the controller follows it state by state (section 4).

A Luxo speed family at a tiny budget: a 1.2-s annealed hop, timing free (40 trials), to a
faster one found from it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import recipes
from posecontrol.core.controller import simulate_controller
from posecontrol.core.families import Family, FamilyRangeError, optimize_from
from posecontrol.core.objectives import Objective
from posecontrol.core.scheduled import keyed, parse_keys, schedule
from posecontrol.core.synthesis import run_recipe


@pytest.fixture(scope="module")
def family():
    recipe = replace(recipes.load(EXAMPLES / "luxo_hop_anneal.toml"), horizon=1.2)
    nominal = run_recipe(recipe, trials=40, threads=1).controller
    fast = optimize_from(nominal, Objective(kind="speed", falls="reject"), directions=6,
                         local_trials=6, threads=1)
    fam = Family("luxo speed", nominal, fast, "speed", threads=1)
    lo, hi = fam.reachable()
    assert hi - lo > 0.05, "the family should span a range of speeds"
    yield fam
    fam.close()


def _plain_ctrl(fam, controller, horizon=None):
    sim = fam.space.problem.simulator
    return sim.controls([controller.graph], horizon or controller.horizon)[0]


def _two_values(fam):
    lo, hi = fam.reachable()
    return lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo)


def test_constant_value_is_the_plain_controller_bit_for_bit(family):
    v, _ = _two_values(family)
    plain = family.solve(v)
    run = schedule(family, v, resolution=0)
    assert run.solves == 1 and len({x.target for x in run.visits}) == 1
    assert np.array_equal(run.ctrl, _plain_ctrl(family, plain.controller))
    # the trajectory is the controller's own, simulated by an independent simulator
    alone = simulate_controller(plain.controller)
    assert np.array_equal(run.trials.qpos, alone.qpos)
    # the visits are the graph's own schedule
    starts, states = plain.controller.graph.segments(plain.controller.horizon + 1e-9)
    assert [x.state for x in run.visits] == states
    assert [x.start for x in run.visits] == list(starts)
    assert all(x.reached == plain.value and x.requested == v for x in run.visits)

    # rounded to the resolution: still one controller, the one solved for the rounded value
    rounded = schedule(family, v)
    target = rounded.visits[0].target
    assert abs(target - v) <= 0.5 * rounded.resolution + 1e-12
    assert np.array_equal(rounded.ctrl, _plain_ctrl(family, family.solve(target).controller))


def test_a_step_switches_poses_at_the_first_state_entered_after_it(family):
    slow, fast = _two_values(family)
    a, b = family.solve(slow).controller, family.solve(fast).controller
    ga, gb = a.graph, b.graph
    assert [s.duration for s in ga.arcs] != [s.duration for s in gb.arcs]
    # step inside a state: midway through the third visit of the slow controller
    starts, _ = ga.segments(a.horizon)
    change = 0.5 * (starts[2] + starts[3])
    run = schedule(family, keyed([0.0, change], [slow, fast]), resolution=0)
    after = next(i for i, x in enumerate(run.visits) if x.time >= change)
    assert after == 3 and run.controller_changes() == [3]
    before = run.visits[:after]
    assert all(x.requested == slow and x.t == family.solve(slow).t for x in before)
    assert all(x.requested == fast and x.t == family.solve(fast).t for x in run.visits[after:])
    # the state in progress at the step finishes with the slow controller's duration
    entered = run.visits[after]
    assert entered.start == starts[3]
    assert before[-1].duration == ga.arc_from(before[-1].state).duration

    clock = np.arange(run.ctrl.shape[0]) * a.timestep
    frame = int(np.searchsorted(clock, entered.start, side="left"))  # first frame at/after
    assert entered.time == pytest.approx(frame * a.timestep)
    slow_ctrl = _plain_ctrl(family, a)
    assert np.array_equal(run.ctrl[:frame], slow_ctrl[:frame])  # not before
    ranges = a.creature.joint_ranges
    new_pose = np.clip(gb.state(entered.state).pose, ranges[:, 0], ranges[:, 1])
    assert np.array_equal(run.ctrl[frame], new_pose)  # exactly there
    assert not np.array_equal(run.ctrl[frame], slow_ctrl[frame])
    # the motion is the slow one up to that frame, and another one after it
    slow_run = simulate_controller(a)
    assert np.array_equal(run.trials.qpos[0, : frame + 1], slow_run.qpos[0, : frame + 1])
    assert not np.allclose(run.trials.qpos[0, -1], slow_run.qpos[0, -1])


def test_out_of_range_values_are_clipped_and_flagged_or_refused_when_strict(family):
    lo, hi = family.reachable()
    mid = 0.5 * (lo + hi)
    too_fast = hi + 0.5 * (hi - lo) + 0.1
    keys = keyed([0.0, 0.5], [mid, too_fast])
    run = schedule(family, keys)
    inside = [x for x in run.visits if x.time < 0.5]
    outside = [x for x in run.visits if x.time >= 0.5]
    assert inside and outside
    assert not any(x.clipped for x in inside)
    assert all(x.clipped and x.target == hi for x in outside)
    assert all(lo <= x.reached <= hi for x in run.visits)
    assert run.summary()["clipped"] == len(outside)
    with pytest.raises(FamilyRangeError, match="outside what it reaches"):
        schedule(family, keys, strict=True)


def test_a_ramp_solves_each_rounded_value_once_and_reuses_a_cache(family):
    lo, hi = family.reachable()
    ramp = ([0.0, 1.2], [lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)])
    cache: dict = {}
    run = schedule(family, ramp, cache=cache)
    targets = [x.target for x in run.visits]
    assert run.solves == len(set(targets)) > 1
    assert targets == sorted(targets)  # the requests rise, so do the rounded targets
    for x in run.visits:
        assert x.requested == pytest.approx(np.interp(x.time, *ramp), abs=1e-12)
        if x.within_tolerance:
            assert abs(x.reached - x.requested) <= 1.5 * run.tolerance + 1e-12
    again = schedule(family, ramp, cache=cache)
    assert again.solves == 0 and np.array_equal(again.ctrl, run.ctrl)
    assert np.array_equal(again.trials.qpos, run.trials.qpos)


def test_keys_parse_and_interpolate():
    assert parse_keys("0:0.4, 2.5:0.6") == ([0.0, 2.5], [0.4, 0.6])
    step, ramp = keyed([0.0, 2.5], [0.4, 0.6]), keyed([0.0, 2.5], [0.4, 0.6],
                                                      interpolation="linear")
    assert [step(t) for t in (0.0, 2.49, 2.5, 9.0)] == [0.4, 0.4, 0.6, 0.6]
    assert ramp(1.25) == pytest.approx(0.5) and ramp(-1) == 0.4 and ramp(9) == 0.6
    for bad in ("", "0.4", "1:0.4,0:0.6", "a:b"):
        with pytest.raises(ValueError):
            parse_keys(bad)
