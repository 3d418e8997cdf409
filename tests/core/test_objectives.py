"""Objectives on hand-made trajectories: known motions give known measures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from testkit import G, arm_swing_problem, rod, trial_from_rest

from posecontrol.core.graph import cyclic, unwind
from posecontrol.core.measurements import cycle_advance, penetration
from posecontrol.core.objectives import (
    DIVERGED_SCORE,
    Objective,
    airborne_time,
    distance,
    getting_up,
    leap_shortfall,
    longest_flight,
    rest_frame,
    speed,
    stop_distance,
    strike_speed,
    unsettled_time,
    uprightness,
)
from posecontrol.core.recipes import Start
from posecontrol.core.synthesis import rest_fields, summarize
from posecontrol.core.trials import Trials

DT = 0.01
NLINKS = 2  # link 0: the base (allowed on the ground), link 1: an arm
ALLOWED = np.array([True, False])


def make_trials(com_x, com_z=None, *, fell=None, fall_frame=None, diverged=None,
                energy=None, base_x=None) -> Trials:
    """Trials whose centre of mass follows ``com_x`` (nbatch, nframe); the base lies flat
    from base_x - 0.1 to base_x + 0.1 on the ground (default: under x = 0)."""
    com_x = np.atleast_2d(np.asarray(com_x, dtype=float))
    nbatch, nframe = com_x.shape
    com_z = np.full_like(com_x, 0.5) if com_z is None else np.broadcast_to(com_z, com_x.shape)
    base_x = np.zeros_like(com_x) if base_x is None else np.broadcast_to(base_x, com_x.shape)
    endpoints = np.zeros((nbatch, nframe, NLINKS, 2, 3))
    endpoints[:, :, 0, 0, 0] = base_x - 0.1
    endpoints[:, :, 0, 1, 0] = base_x + 0.1
    endpoints[:, :, 1, 0, 0] = base_x
    endpoints[:, :, 1, 1, 0] = base_x
    endpoints[:, :, 1, 0, 2] = 0.1
    endpoints[:, :, 1, 1, 2] = 0.9
    fell = np.zeros(nbatch, bool) if fell is None else np.asarray(fell, bool)
    if fall_frame is None:
        fall_frame = np.full(nbatch, nframe)
    qpos = np.zeros((nbatch, nframe, 4))
    qpos[..., 0] = com_x
    return Trials(
        times=np.arange(nframe) * DT,
        qpos=qpos,
        qvel=np.zeros((nbatch, nframe, 4)),
        ctrl=np.zeros((nbatch, nframe, 1)),
        endpoints=endpoints,
        com=np.stack([com_x, np.zeros_like(com_x), com_z], axis=-1),
        torque=np.zeros((nbatch, nframe, 1)),
        touching=np.zeros((nbatch, nframe, NLINKS), bool),
        fell=fell,
        fall_frame=np.asarray(fall_frame),
        diverged=np.zeros(nbatch, bool) if diverged is None else np.asarray(diverged, bool),
        energy=np.zeros(nbatch) if energy is None else np.asarray(energy, float),
    )


def steady(v, nframe=201, x0=0.3):
    return x0 + v * np.arange(nframe) * DT


def test_distance_and_speed_of_a_steady_motion():
    trials = make_trials(np.stack([steady(0.5), steady(-0.2), steady(0.0)]))
    horizon = 200 * DT
    np.testing.assert_allclose(distance(trials), [0.5 * horizon, -0.2 * horizon, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(speed(trials), [0.5, -0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(Objective("distance").score(trials, ALLOWED), distance(trials))
    np.testing.assert_allclose(Objective("speed").score(trials, ALLOWED), [0.5, -0.2, 0.0],
                               atol=1e-12)


def test_distance_counts_net_travel_not_path():
    there_and_back = np.concatenate([steady(1.0, 101), steady(-1.0, 101, x0=1.3)[1:]])
    trials = make_trials(np.stack([there_and_back, steady(0.0, 201)]))
    np.testing.assert_allclose(distance(trials), [0.0, 0.0], atol=1e-12)


def test_stop_measure():
    """The paper's f = x_max + (x_max - x_end)."""
    x_max, x_end = 1.2, 0.9
    out = np.linspace(0.0, x_max, 120)
    back = np.linspace(x_max, x_end, 81)[1:]
    went_back = 0.3 + np.concatenate([out, back])  # starts at 0.3: measured from the start
    no_return = 0.3 + np.linspace(0.0, x_max, 200)
    trials = make_trials(np.stack([went_back, no_return]))
    np.testing.assert_allclose(stop_distance(trials), [x_max + (x_max - x_end), x_max])
    score = Objective("stop").score(trials, ALLOWED)
    np.testing.assert_allclose(score, -stop_distance(trials))
    # Stopping sooner and not sliding back both score higher.
    shorter = make_trials(0.3 + np.linspace(0.0, 0.5, 200))
    assert Objective("stop").score(shorter, ALLOWED)[0] > score.max()


def _stop_then(rest_at: int, *, nframe=301, travel=0.5, creep=0.0) -> np.ndarray:
    """x of a stop: ``travel`` m forward in 1.25-cm steps until frame 40, then ``creep`` m
    more, evenly, until frame ``rest_at``, then still for good."""
    x = np.full(nframe, travel + creep)
    x[:41] = np.linspace(0.0, travel, 41)
    x[40:rest_at + 1] = np.linspace(travel, travel + creep, rest_at - 39)
    return x


def test_a_stop_has_come_to_rest_once_it_stays_within_2_cm_of_where_it_ends():
    quick = _stop_then(40)
    creeping = _stop_then(251, creep=0.1)  # 10 cm more in 2.1 s: within 2 cm from 2.09 s
    rocking = quick.copy()
    rocking[100:151] += 0.03 * np.sin(np.linspace(0.0, np.pi, 51))  # out 3 cm and back
    trials = make_trials(np.stack([quick, creeping, rocking]))
    frames = rest_frame(trials)
    assert frames[0] == 39  # 1.25 cm short of the end; the frame before, 2.5 cm
    assert frames[1] == 209
    assert 125 < frames[2] < 150  # back within 2 cm on the way down from 3 cm
    np.testing.assert_allclose(unsettled_time(trials, np.full(3, 0.5)),
                               [0.0, 1.59, trials.times[frames[2]] - 0.5])
    fell = make_trials(quick, fell=[True], fall_frame=[250])  # lying still, but fallen
    np.testing.assert_allclose(unsettled_time(fell, np.array([0.5])), [3.0 - 0.5])


def test_settle_weight_tells_a_stop_from_a_creep_that_the_stop_measure_cannot():
    quick, creeping = _stop_then(40, travel=0.6), _stop_then(251, travel=0.5, creep=0.1)
    trials = make_trials(np.stack([quick, creeping]))
    # The same x_max and x_end: the paper's measure scores them alike ...
    np.testing.assert_allclose(stop_distance(trials), [0.6, 0.6])
    window = np.array([[0.3, 3.0], [0.3, 3.0]])  # the stop begins at 0.3 s
    settle = Objective("stop", settle_weight=2.0, settle_after=0.4)
    scores = settle.score(trials, ALLOWED, modifiable=window)
    # ... with settle_weight the creep, at rest at 2.09 s, loses 2 per s past 0.3 + 0.4 s.
    np.testing.assert_allclose(scores, [-0.6, -0.6 - 2.0 * (2.09 - 0.7)])
    fallen = make_trials(np.stack([quick, creeping]), fell=[True, True],
                         fall_frame=[250, 120])
    # Every fall costs the whole time left: the order of the falls is the stop measure's.
    lost = (settle.score(fallen, ALLOWED, modifiable=window)
            - Objective("stop").score(fallen, ALLOWED))
    np.testing.assert_allclose(lost, [-2.0 * (3.0 - 0.7)] * 2)
    with pytest.raises(ValueError, match="window"):
        settle.score(trials, ALLOWED)
    assert Objective(**settle.to_dict()) == settle


def test_a_held_chain_says_when_it_came_to_rest_counted_from_the_stop():
    """The summary's figures for a stop: two 0.6-s hop cycles unwound, the second one
    modifiable and its last pose held; a motion at rest (within 2 cm of its end) from 0.99 s
    settled 0.39 s, 0.65 hops, after the stop began at 0.6 s."""
    hop = cyclic(["j"], ["A", "B", "C"], [0.1, 0.2, 0.3])
    stop = unwind(hop, 2, ["A@2", "B@2", "C@2"], then="hold")
    x = np.minimum(np.arange(301) * DT, 1.005)  # 1 m/s until 1.005 s, then still
    trials = make_trials(x)
    assert rest_fields(trials, stop) == {"settled_s": 0.39, "settled_cycles": 0.65}
    fell = make_trials(x, fell=[True], fall_frame=[150])
    assert rest_fields(fell, stop) == {"settled_s": None, "settled_cycles": None}


def test_uprightness_above_and_beside_the_base():
    nframe = 100
    above = make_trials(np.zeros((1, nframe)), 0.5)  # COM right over the base centre
    beside = make_trials(np.full((1, nframe), 0.8), 0.0)  # COM level with it, off to one side
    leaning = make_trials(np.full((1, nframe), -0.4), 0.4)  # 45 degrees, leaning back
    assert uprightness(above, ALLOWED)[0] == pytest.approx(np.full(nframe, np.pi / 2))
    assert uprightness(beside, ALLOWED)[0] == pytest.approx(np.zeros(nframe), abs=1e-12)
    assert uprightness(leaning, ALLOWED)[0] == pytest.approx(np.full(nframe, np.pi / 4))
    obj = Objective("uprightness")
    assert obj.score(above, ALLOWED)[0] == pytest.approx(np.pi / 2)
    assert obj.score(beside, ALLOWED)[0] == pytest.approx(0.0, abs=1e-12)
    assert obj.score(leaning, ALLOWED)[0] == pytest.approx(np.pi / 4)


def test_uprightness_follows_the_base():
    """The angle is taken from the base centre, wherever the base has moved to."""
    nframe = 50
    moved = make_trials(np.full((1, nframe), 3.0), 0.5, base_x=np.full((1, nframe), 3.0))
    assert Objective("uprightness").score(moved, ALLOWED)[0] == pytest.approx(np.pi / 2)


def test_uprightness_is_judged_at_the_end():
    """Getting up counts: lying for most of the trial and upright at the end scores high."""
    nframe = 200
    z = np.where(np.arange(nframe) < 150, 0.0, 0.5)
    x = np.where(np.arange(nframe) < 150, 0.8, 0.0)
    got_up = make_trials(x[None], z[None])
    stayed_down = make_trials(np.full((1, nframe), 0.8), 0.0)
    obj = Objective("uprightness")
    assert obj.score(got_up, ALLOWED)[0] == pytest.approx(np.pi / 2)
    assert obj.score(got_up, ALLOWED)[0] > obj.score(stayed_down, ALLOWED)[0]


FEET = np.array([False, True])  # for getting up: link 0 the torso (root), link 1 the feet


def _getting_up_trials(com_x, root_top, down):
    """make_trials with link 1 flat on the ground as the feet, the root's tail (link 0's end
    1) at ``root_top`` and the fall rules' verdict per frame."""
    trials = make_trials(com_x, 0.5)
    trials.endpoints[:, :, 1, :, 2] = 0.0
    trials.endpoints[:, :, 0, 1, 2] = root_top
    trials.down = np.broadcast_to(down, trials.com.shape[:2]).copy()
    return trials


def test_getting_up_ranks_standing_above_a_bridge_that_uprightness_rates_as_high():
    """A back bridge with its COM over its feet is nearly as upright as standing by the
    paper's measure; getting up rates it by its low shoulders and by the fall rules."""
    nframe = 200
    bridge = _getting_up_trials(np.zeros((1, nframe)), 0.35, True)
    standing = _getting_up_trials(np.zeros((1, nframe)), 1.5, False)
    lying = _getting_up_trials(np.full((1, nframe), 0.8), 0.1, True)
    upright = Objective("uprightness")
    assert upright.score(bridge, FEET)[0] == pytest.approx(
        upright.score(standing, FEET)[0])
    rise = Objective("getting_up")
    np.testing.assert_allclose(rise.score(standing, FEET), [1.5 + 1.5 + 1.0])
    np.testing.assert_allclose(rise.score(bridge, FEET), [0.35 + 0.35 + 0.0])
    assert rise.score(lying, FEET)[0] < rise.score(bridge, FEET)[0]


def test_getting_up_credits_standing_only_at_the_end_and_sooner_up_more():
    nframe = 200
    frames = np.arange(nframe)
    late = _getting_up_trials(np.zeros((1, nframe)), np.where(frames < 150, 0.1, 1.5),
                              frames < 150)
    early = _getting_up_trials(np.zeros((1, nframe)), np.where(frames < 50, 0.1, 1.5),
                               frames < 50)
    fell_again = _getting_up_trials(np.zeros((1, nframe)),
                                    np.where((frames >= 50) & (frames < 170), 1.5, 0.1),
                                    (frames < 50) | (frames >= 170))
    score = np.concatenate([getting_up(t) for t in (early, late, fell_again)])
    assert score[0] > score[1] > score[2]
    np.testing.assert_allclose(score[1], (50 * 1.5 + 150 * 0.1) / nframe + 1.5 + 1.0)


def test_getting_up_needs_the_fall_rules_per_frame():
    with pytest.raises(ValueError, match="Trials.down"):
        Objective("getting_up").score(make_trials(np.zeros((1, 10))), FEET)


def test_fall_penalty_is_smaller_for_a_later_fall():
    nframe = 201
    x = np.zeros((3, nframe))  # no progress at all: only the falls differ
    trials = make_trials(x, fell=[True, True, False], fall_frame=[20, 150, nframe])
    obj = Objective("distance", fall_penalty=1.0)
    early, late, standing = obj.score(trials, ALLOWED)
    assert early < late < standing
    assert standing == 0.0
    # The penalty lies between fall_penalty (fell at the very end) and twice it (at once).
    assert -2.0 <= early < late <= -1.0
    # A bigger penalty hurts more, and 'ignore' does not look at falls at all.
    harsh = Objective("distance", fall_penalty=3.0).score(trials, ALLOWED)
    assert np.all(harsh[:2] < np.array([early, late]))
    np.testing.assert_array_equal(
        Objective("distance", falls="ignore").score(trials, ALLOWED), 0.0)


def test_fallen_trial_is_scored_on_its_progress_until_the_fall():
    """Partial progress: what counts is the motion before the fall, not the tumble after."""
    x = np.stack([steady(1.0), steady(1.0), steady(1.0)])
    x[0, 101:] = x[0, 100] - 0.5  # after the fall at frame 101 it tumbles back ...
    x[1, 101:] = x[1, 100] + 3.0  # ... or is flung forward
    trials = make_trials(x, fell=[True, True, False], fall_frame=[101, 101, 201])
    for penalty in (0.0, 1.0):
        tumbled, flung, standing = Objective("distance", fall_penalty=penalty).score(
            trials, ALLOWED)
        assert tumbled == flung
        # no more than the progress made before the fall (1 m), and less than standing (2 m)
        assert tumbled <= 1.0 + 1e-9
        assert tumbled < standing == pytest.approx(2.0)
    # Going further before the same fall scores higher; so does falling later.
    further = make_trials(np.stack([steady(0.5), steady(1.0)]), fell=[True, True],
                          fall_frame=[100, 100])
    slow, fast = Objective("distance", fall_penalty=0.5).score(further, ALLOWED)
    assert fast > slow
    later = make_trials(np.stack([steady(1.0), steady(1.0)]), fell=[True, True],
                        fall_frame=[50, 150])
    sooner, longer = Objective("distance", fall_penalty=0.5).score(later, ALLOWED)
    assert longer > sooner


def test_energy_is_a_secondary_cost():
    trials = make_trials(np.stack([steady(0.5), steady(0.5)]), energy=[0.0, 2000.0])
    plain = Objective("distance").score(trials, ALLOWED)
    frugal = Objective("distance", energy_weight=0.1).score(trials, ALLOWED)
    assert plain[0] == plain[1]
    assert frugal[0] == plain[0]
    assert frugal[1] == pytest.approx(plain[1] - 0.1 * 2.0)


@pytest.mark.parametrize("kind", ["distance", "speed", "stop", "uprightness"])
def test_diverged_trials_get_the_diverged_score(kind):
    x = np.stack([steady(0.5), steady(0.5)])
    x[1, 50:] = np.nan
    trials = make_trials(x, diverged=[False, True], fell=[False, True], fall_frame=[201, 50])
    score = Objective(kind).score(trials, ALLOWED)
    assert score[1] == DIVERGED_SCORE
    assert np.isfinite(score[0]) and score[0] > DIVERGED_SCORE
    # Even a NaN the simulator did not flag never leaks out as a score.
    sneaky = make_trials(np.where(np.arange(201) > 10, np.nan, 0.0)[None])
    assert Objective(kind).score(sneaky, ALLOWED)[0] == DIVERGED_SCORE


@pytest.mark.parametrize("kind", ["distance", "speed", "stop", "uprightness"])
@pytest.mark.parametrize("falls", ["penalize", "reject", "ignore"])
def test_vectorised_equals_one_trial_at_a_time(kind, falls, rng):
    nbatch, nframe = 7, 120
    x = np.cumsum(rng.normal(0.01, 0.02, size=(nbatch, nframe)), axis=1)
    z = 0.3 + 0.2 * rng.random((nbatch, nframe))
    fell = np.array([False, True, True, False, True, False, True])
    fall_frame = np.where(fell, rng.integers(1, nframe, size=nbatch), nframe)
    diverged = np.array([False, False, False, False, False, True, False])
    trials = make_trials(x, z, fell=fell | diverged, fall_frame=fall_frame,
                         diverged=diverged, energy=rng.uniform(0, 500, nbatch),
                         base_x=x - 0.05)
    obj = Objective(kind, falls=falls, energy_weight=0.2, fall_penalty=0.7)
    batch = obj.score(trials, ALLOWED)
    one_by_one = np.array([obj.score(trials.take(i), ALLOWED)[0] for i in range(nbatch)])
    np.testing.assert_array_equal(batch, one_by_one)
    assert batch.shape == (nbatch,) and np.all(np.isfinite(batch))


def test_bad_objectives_are_refused():
    with pytest.raises(ValueError, match="kind"):
        Objective("height")
    with pytest.raises(ValueError, match="falls"):
        Objective("distance", falls="sometimes")
    with pytest.raises(ValueError):
        Objective("distance", fall_penalty=-1.0)


def test_foot_slide_counts_travel_on_the_ground_only():
    from posecontrol.core.objectives import foot_slide

    # Base 0 slides 0.4 m along the ground; base 1 moves as far but in the air; base 2 stays.
    moves = np.stack([steady(0.2), steady(0.2), steady(0.0)])
    trials = make_trials(moves, base_x=moves)
    trials.touching[0, :, 0] = True
    trials.touching[2, :, 0] = True
    np.testing.assert_allclose(foot_slide(trials, ALLOWED), [0.4, 0.0, 0.0], atol=1e-9)
    sliding = Objective("distance", slide_weight=0.5).score(trials, ALLOWED)
    plain = Objective("distance").score(trials, ALLOWED)
    np.testing.assert_allclose(plain - sliding, [0.2, 0.0, 0.0], atol=1e-9)


def test_cycle_speed_is_the_slowest_cycle_after_the_first():
    from posecontrol.core.objectives import cycle_speed

    # Cycles of 0.5 s (50 frames): a slow start from rest, then 1.0, 0.4 and 1.0 m/s.
    steps = np.concatenate([np.full(50, 0.1), np.full(50, 1.0), np.full(50, 0.4),
                            np.full(50, 1.0)]) * DT
    stumbling = np.concatenate([[0.0], np.cumsum(steps)])
    trials = make_trials(np.stack([stumbling, steady(0.8)]))
    np.testing.assert_allclose(cycle_speed(trials, 0.5), [0.4, 0.8], atol=1e-9)
    obj = Objective("cycle_speed", cycle_s=0.5)
    np.testing.assert_allclose(obj.score(trials, ALLOWED), [0.4, 0.8], atol=1e-9)
    # The mean speed does not see the slow cycle as such.
    assert speed(trials)[0] == pytest.approx(0.625)


def test_cycle_speed_counts_only_cycles_before_a_fall():
    from posecontrol.core.objectives import cycle_speed

    steps = np.concatenate([np.full(50, 0.1), np.full(50, 1.0), np.full(50, 0.4),
                            np.full(50, 1.0)]) * DT
    x = np.concatenate([[0.0], np.cumsum(steps)])
    trials = make_trials(x[None])
    # Fell within the third cycle: only the second (1.0 m/s) was complete.
    assert cycle_speed(trials, 0.5, until=np.array([120]))[0] == pytest.approx(1.0)
    # Fell within the second: no cycle after the first ended, the mean speed stands in.
    assert cycle_speed(trials, 0.5, until=np.array([70]))[0] == pytest.approx(
        speed(trials, np.array([70]))[0])


def test_cycle_speed_needs_its_cycle():
    with pytest.raises(ValueError, match="cycle_s"):
        Objective("cycle_speed")


def test_flight_weight_rewards_the_longest_flight():
    # Two hops at 1 m/s: airborne for 0.2 s, then for 0.4 s; the COM travels 0.2 and 0.4 m
    # from the last frame on the ground to the first one after landing.
    trials = make_trials(steady(1.0, nframe=101, x0=0.0))
    touching = np.ones(101, bool)
    touching[21:40] = False
    touching[51:90] = False
    trials.touching[0, :, 0] = touching
    np.testing.assert_allclose(longest_flight(trials), [0.4])
    plain = Objective("distance").score(trials, ALLOWED)
    leap = Objective("distance", flight_weight=2.0).score(trials, ALLOWED)
    np.testing.assert_allclose(leap - plain, [0.8])
    grounded = make_trials(steady(1.0, nframe=101, x0=0.0))
    grounded.touching[0, :, 0] = True
    np.testing.assert_allclose(longest_flight(grounded), [0.0])


def test_a_leap_counts_only_the_flight_that_takes_off_in_its_window():
    # The same two flights as above: taking off at 0.21 s (0.2 m) and at 0.51 s (0.4 m).
    trials = make_trials(steady(1.0, nframe=101, x0=0.0))
    touching = np.ones(101, bool)
    touching[21:40] = False
    touching[51:90] = False
    trials.touching[0, :, 0] = touching
    first, second = np.array([[0.1, 0.3]]), np.array([[0.45, 0.6]])
    np.testing.assert_allclose(longest_flight(trials, first), [0.2])
    np.testing.assert_allclose(longest_flight(trials, second), [0.4])
    np.testing.assert_allclose(longest_flight(trials, np.array([[0.6, 1.0]])), [0.0])
    leap = Objective("distance", flight_weight=1.0, flight_from="modifiable")
    plain = Objective("distance").score(trials, ALLOWED)
    np.testing.assert_allclose(leap.score(trials, ALLOWED, first) - plain, [0.2])
    with pytest.raises(ValueError, match="window"):
        leap.score(trials, ALLOWED)
    with pytest.raises(ValueError, match="flight_from"):
        Objective("distance", flight_from="somewhere")


def test_a_leap_whose_next_hop_is_modifiable_counts_only_the_flights_of_its_own_states():
    # Two cycles of a 0.5-s hop unwound, A@1 .. C@2 all modifiable, like a leap (the first
    # hop) with its recovery hop (the second) searched too: the modifiable window takes in
    # the recovery's take-off, flight_states only the leap's states.
    chain = unwind(cyclic(("j",), "ABC", [0.1, 0.2, 0.2]), 2,
                   ["A@1", "B@1", "C@1", "A@2", "B@2", "C@2"])
    leap = Objective("distance", flight_weight=1.0, flight_from="states",
                     flight_states=("A@1", "B@1", "C@1"))
    np.testing.assert_allclose(leap.takeoff_windows([chain], 1.0), [[0.0, 0.5]])
    anywhere_modifiable = Objective("distance", flight_weight=1.0, flight_from="modifiable")
    np.testing.assert_allclose(anywhere_modifiable.takeoff_windows([chain], 1.0), [[0.0, 1.0]])
    # The flights of the test above: taking off at 0.21 s (0.2 m) and at 0.51 s (0.4 m).
    trials = make_trials(steady(1.0, nframe=101, x0=0.0))
    touching = np.ones(101, bool)
    touching[21:40] = False
    touching[51:90] = False
    trials.touching[0, :, 0] = touching
    plain = Objective("distance").score(trials, ALLOWED)
    window = leap.takeoff_windows([chain], 1.0)
    np.testing.assert_allclose(leap.score(trials, ALLOWED, window) - plain, [0.2])
    wide = anywhere_modifiable.takeoff_windows([chain], 1.0)
    np.testing.assert_allclose(anywhere_modifiable.score(trials, ALLOWED, wide) - plain, [0.4])
    assert Objective(**leap.to_dict()) == leap  # as a controller file stores it


def hops(advances, airborne_frames, nframe=101):
    """Trials of a hop every 0.25 s (a two-state cycle of 0.1 + 0.15 s): cycle k advances
    ``advances[k]`` m at a steady speed and is airborne for ``airborne_frames[k]`` frames
    from 0.05 s into it."""
    com = np.zeros(nframe)
    touching = np.ones(nframe, bool)
    for k, (advance, airborne) in enumerate(zip(advances, airborne_frames, strict=True)):
        frames = np.arange(25 * k + 1, min(25 * (k + 1), nframe - 1) + 1)
        com[frames] = com[25 * k] + advance * (frames - 25 * k) / 25
        touching[25 * k + 5:25 * k + 5 + airborne] = False
    trials = make_trials(com[None, :])
    trials.touching[0, :, 0] = touching
    return trials


HOP = cyclic(("j",), "AB", [0.1, 0.15])
THIRD_HOP = np.array([[0.5, 0.75]])  # s: the take-off window of the hop to be a leap


def test_leap_weight_takes_nothing_from_a_hop_that_leaps():
    # The third hop advances 0.5 m against the others' 0.2 and flies 0.15 s (0.3 m)
    # against their 0.1 s (0.08 m).
    trials = hops([0.2, 0.2, 0.5, 0.2], [10, 10, 15, 10])
    np.testing.assert_allclose(cycle_advance(trials, HOP)[0], [0.2, 0.2, 0.5, 0.2])
    np.testing.assert_allclose(leap_shortfall(trials, THIRD_HOP, [HOP], 1.5), [0.0])
    # Asked for three times the other hops, it is 0.5 short.
    np.testing.assert_allclose(leap_shortfall(trials, THIRD_HOP, [HOP], 3.0), [0.5])


def test_leap_weight_counts_against_longer_hops_all_round_and_a_tied_flight():
    # Every hop 0.3 m and 0.1 s in the air: more distance than the leap above, but the
    # third hop is no leap: its cycle 1.0 of the others' (0.5 short of 1.5), its flight
    # only as long and as lasting as the others' (0.05 short of 1.05 of them, each).
    trials = hops([0.3, 0.3, 0.3, 0.3], [10, 10, 10, 10])
    np.testing.assert_allclose(leap_shortfall(trials, THIRD_HOP, [HOP], 1.5), [0.6])
    leap = Objective("distance", flight_from="modifiable", leap_weight=2.0)
    plain = Objective("distance").score(trials, ALLOWED)
    np.testing.assert_allclose(leap.score(trials, ALLOWED, THIRD_HOP, cycles=[HOP]) - plain,
                               [-1.2])
    assert leap.needs_graph
    assert set(leap.windows([HOP], 1.0)) == {"takeoff", "cycles"}
    assert Objective(**leap.to_dict()) == leap  # as a controller file stores it
    # No flight takes off in the window at all: the most it can be short.
    grounded = hops([0.3, 0.3, 0.3, 0.3], [0, 0, 0, 0])
    np.testing.assert_allclose(leap_shortfall(grounded, THIRD_HOP, [HOP], 1.5), [3.6])


def test_the_summary_says_how_far_a_leap_objectives_motion_is_from_a_leap():
    # The chain of four hops whose third is searched: a leap there has no shortfall, four
    # even hops are 0.6 short (as above); an objective without the leap term says nothing.
    chain = unwind(HOP, 4, ["A@3", "B@3"])
    leap = Objective("distance", flight_from="modifiable", leap_weight=2.0)
    leapt = summarize(hops([0.2, 0.2, 0.5, 0.2], [10, 10, 15, 10]), leap, ALLOWED, graph=chain)
    assert leapt["leap_shortfall"] == 0.0
    even = summarize(hops([0.3] * 4, [10] * 4), leap, ALLOWED, graph=chain)
    assert even["leap_shortfall"] == pytest.approx(0.6)
    assert "leap_shortfall" not in summarize(hops([0.3] * 4, [10] * 4), Objective("distance"),
                                             ALLOWED, graph=chain)


def test_leap_penalty_ranks_every_standing_leap_above_every_hop_that_is_not_one():
    # Hops that run further score higher on distance, but are no leap; with the penalty as
    # large as the scores differ, the leap outranks them, and a leap that falls does not.
    leaping = hops([0.2, 0.2, 0.5, 0.2], [10, 10, 15, 10])
    longer = hops([0.6, 0.6, 0.6, 0.6], [10, 10, 10, 10])
    trials = make_trials(np.vstack([leaping.com[..., 0], longer.com[..., 0],
                                    leaping.com[..., 0]]), fell=[False, False, True])
    trials.touching[:] = np.concatenate([leaping.touching, longer.touching,
                                         leaping.touching])
    window = np.repeat(THIRD_HOP, 3, axis=0)
    scored = {}
    for penalty in (0.0, 10.0):
        leap = Objective("distance", flight_from="modifiable", leap_weight=2.0,
                         leap_penalty=penalty)
        scored[penalty] = leap.score(trials, ALLOWED, window, cycles=[HOP] * 3)
        assert Objective(**leap.to_dict()) == leap
    assert scored[0.0][1] > scored[0.0][0]  # without it the longer hops win
    assert scored[10.0][0] > scored[10.0][1]
    np.testing.assert_allclose(scored[0.0] - scored[10.0], [0.0, 10.0, 10.0])
    with pytest.raises(ValueError, match="objective.leap_penalty.*leap_weight"):
        Objective("distance", flight_from="modifiable", leap_penalty=1.0)


def test_leap_weight_needs_a_window_to_find_the_leap_in():
    with pytest.raises(ValueError, match="objective.leap_weight.*flight_from"):
        Objective("distance", leap_weight=1.0)
    with pytest.raises(ValueError, match="objective.leap_ratio"):
        Objective("distance", flight_from="modifiable", leap_weight=1.0, leap_ratio=0.5)
    with pytest.raises(ValueError, match="graph"):
        Objective("distance", flight_from="modifiable", leap_weight=1.0).score(
            hops([0.3] * 4, [10] * 4), ALLOWED, THIRD_HOP)


def test_flight_states_go_with_flight_from_states():
    with pytest.raises(ValueError, match="flight_states"):
        Objective("distance", flight_weight=1.0, flight_from="states")
    with pytest.raises(ValueError, match="flight_states"):
        Objective("distance", flight_weight=1.0, flight_states=("A@1",))
    with pytest.raises(ValueError, match="flight_states"):
        Objective("distance", flight_from="states", flight_states="A@1")


def test_strike_weight_takes_off_the_fastest_strike_on_the_ground():
    # The arm comes down at 2 m/s onto the ground at frame 50 (it touches from then on), and
    # the base sits still on it: the fastest strike is the arm's 2 m/s.
    trials = make_trials(steady(1.0, nframe=101, x0=0.0))
    height = np.maximum(0.0, 0.5 - 2.0 * trials.times)  # m, down at 2 m/s until it lands
    trials.endpoints[0, :, 1, 0, 2] = height
    trials.endpoints[0, :, 1, 1, 2] = height + 0.8
    trials.touching[0, :, 0] = True
    trials.touching[0, :, 1] = height < 0.002
    np.testing.assert_allclose(strike_speed(trials), [2.0])
    plain = Objective("distance").score(trials, ALLOWED)
    soft = Objective("distance", strike_weight=0.1).score(trials, ALLOWED)
    np.testing.assert_allclose(plain - soft, [0.2])
    # Only what exceeds strike_limit counts: 0.5 m/s over 1.5 m/s.
    limited = Objective("distance", strike_weight=0.1, strike_limit=1.5).score(trials, ALLOWED)
    np.testing.assert_allclose(plain - limited, [0.05])
    free = Objective("distance", strike_weight=0.1, strike_limit=3.0).score(trials, ALLOWED)
    np.testing.assert_allclose(plain - free, [0.0])


# -- the strike, on a constructed motion with a known answer -------------------------------

def test_strike_speed_is_how_fast_a_link_came_down_onto_the_ground():
    """Dropped from 20 cm the rod strikes at sqrt(2 g h) = 1.98 m/s; at rest it strikes at
    nothing (it settles); and the landing sinks no further than its strike speed times one step."""
    trials, cm = trial_from_rest(rod(), 1.0, lift=0.2)
    assert strike_speed(trials)[0] == pytest.approx(math.sqrt(2 * G * 0.2), rel=0.02)
    assert penetration(trials, cm.radii)[0] <= strike_speed(trials)[0] * cm.model.opt.timestep
    resting, _ = trial_from_rest(rod(), 1.0)
    assert strike_speed(resting)[0] < 0.1  # settling its 0.2 mm into the ground


def test_airborne_time_counts_frames_with_no_foot_down(small_creature):
    creature = small_creature()
    problem = arm_swing_problem(creature, Start())
    trials = problem.simulate(np.zeros(len(problem.space)))  # stands still on its base
    problem.close()
    allowed = np.array([link.ground_contact_allowed for link in creature.links])
    assert airborne_time(trials, allowed)[0] == 0.0  # the base stays on the ground
    trials.touching[0, 10:60] = False  # 50 frames in the air
    dt = trials.times[1]
    assert airborne_time(trials, allowed)[0] == pytest.approx(50 * dt)
    assert airborne_time(trials, allowed, until=np.array([29]))[0] == pytest.approx(20 * dt)
    plain = Objective("distance").score(trials, allowed)
    walk = Objective("distance", airborne_weight=2.0).score(trials, allowed)
    assert walk[0] == pytest.approx(plain[0] - 2.0 * 50 * dt)


def test_a_target_speed_scores_the_miss(small_creature):
    creature = small_creature()
    problem = arm_swing_problem(creature, Start())
    trials = problem.simulate(np.zeros(len(problem.space)))
    problem.close()
    allowed = np.array([link.ground_contact_allowed for link in creature.links])
    moved = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    speed = moved / trials.times[-1]
    aim = Objective("speed", target=0.7)
    assert aim.score(trials, allowed)[0] == pytest.approx(-abs(speed - 0.7))
    assert aim.to_dict()["target"] == 0.7
    assert Objective(**aim.to_dict()) == aim
    with pytest.raises(ValueError, match=r"\[objective.target\] must be a finite number"):
        Objective("speed", target=float("nan"))


def _swing(trials, b, link, start_s, duration_s, peak):
    """Link ``link`` of trial ``b`` lifts off at start_s and lands duration_s later, its
    lower end rising to ``peak`` above where it stands (a sine arch)."""
    frames = np.arange(round(start_s / DT), round((start_s + duration_s) / DT) + 1)
    arch = peak * np.sin(np.pi * (frames - frames[0]) / (frames[-1] - frames[0]))
    trials.endpoints[b, frames, link, :, 2] += arch[:, None]
    trials.touching[b, frames[1:-1], link] = True  # set off below


def test_foot_lift_is_the_lower_foots_median_step_height():
    from posecontrol.core.objectives import foot_lift

    both = np.array([True, True])  # the arm stands in for a second foot
    trials = make_trials(np.stack([steady(0.5), steady(0.5), steady(0.0)]))
    trials.endpoints[:, :, 1, :, 2] = 0.05  # both ends of the "foot" standing at its radius
    for b in range(2):
        for k, peak in enumerate((0.06, 0.10, 0.08)):  # the first foot: median 8 cm
            _swing(trials, b, 0, 0.1 + 0.6 * k, 0.3, peak)
        for k, peak in enumerate((0.03, 0.02, 0.04)):  # the second: median 3 cm
            _swing(trials, b, 1, 0.4 + 0.6 * k, 0.3, peak)
    _swing(trials, 1, 1, 1.9, 0.05, 0.3)  # trial 1: a 5-cs bounce as high as a knee
    off = trials.touching.copy()
    trials.touching[:] = ~off  # on the ground except in the swings
    np.testing.assert_allclose(foot_lift(trials, both), [0.03, 0.03, 0.0], atol=1e-3)
    # The first foot alone; the third trial's foot never left the ground.
    np.testing.assert_allclose(foot_lift(trials, ALLOWED), [0.08, 0.08, 0.0], atol=1e-3)
    # Only swings before ``until``: the first foot's first, then its first two.
    until = np.array([50, 120, 200])
    np.testing.assert_allclose(foot_lift(trials, ALLOWED, until), [0.06, 0.08, 0.0],
                               atol=1e-3)


def test_lift_weight_takes_off_the_shortfall_below_the_target():
    trials = make_trials(np.stack([steady(0.5), steady(0.5)]))
    _swing(trials, 0, 0, 0.5, 0.4, 0.02)  # a 2-cm shuffle
    _swing(trials, 1, 0, 0.5, 0.4, 0.07)  # a 7-cm step
    trials.touching[:] = ~trials.touching
    plain = Objective("distance").score(trials, ALLOWED)
    lifting = Objective("distance", lift_weight=10.0, lift_target=0.05).score(trials, ALLOWED)
    np.testing.assert_allclose(plain - lifting, [0.3, 0.0], atol=1e-3)
    with pytest.raises(ValueError, match="lift_target"):
        Objective("distance", lift_weight=10.0)
    with pytest.raises(ValueError, match="lift_target"):
        Objective("distance", lift_weight=10.0, lift_target=-0.05)
