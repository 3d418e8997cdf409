"""Scoring from several starts (a recovery that is no knife-edge) and the flight-time term
(a walk keeps a foot on the ground)."""

from __future__ import annotations

import numpy as np
import pytest

from posecontrol.core import graph as g
from posecontrol.core import recipes
from posecontrol.core.objectives import Objective, airborne_time
from posecontrol.core.problem import Problem
from posecontrol.core.recipes import Start


def _problem(creature, start):
    graph = g.linear(creature.joint_names, ["A", "B"], [0.3], {"A": [0.5], "B": [-0.5]})
    return Problem(creature, graph, Objective("uprightness", falls="ignore"), 1.0, start,
                   threads=1)


def test_a_controller_scores_its_worst_start(small_creature, rng):
    creature = small_creature()
    spread = Start(pitch=0.3, samples=3, pitch_jitter=0.2)
    np.testing.assert_allclose(spread.pitches(), [0.1, 0.3, 0.5])
    robust = _problem(creature, spread)
    vectors = robust.space.sample(rng, 4, poses_only=False)
    scores, fell = robust.evaluate(vectors)
    each = []
    for pitch in spread.pitches():
        single = _problem(creature, Start(pitch=float(pitch)))
        each.append(single.evaluate(vectors)[0])
        single.close()
    robust.close()
    np.testing.assert_allclose(scores, np.min(each, axis=0))
    assert not np.allclose(each[0], each[2])  # the starts do differ
    assert fell.shape == (4,)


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


def test_airborne_time_counts_frames_with_no_foot_down(small_creature):
    creature = small_creature()
    problem = _problem(creature, Start())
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
    problem = _problem(creature, Start())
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
