"""Section 4 on the walker: a family from a slow walk to a fast one, upright all the way,
that lands on any speed in its range."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from posecontrol.core import experiments

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def walker_family():
    exp = experiments.load(EXAMPLES / "walker_speed_family.toml")
    fam, _ = experiments.family(exp, threads=2)
    yield fam
    fam.close()


def test_the_fastest_walk_is_half_as_fast_again_as_the_slowest(walker_family):
    low, high = walker_family.reachable()
    assert high >= 1.5 * low, (low, high)
    assert low > 0.3  # the slow end still walks


def test_every_sampled_blend_stays_up(walker_family):
    curve = walker_family.curve()
    assert not curve.fell.any(), curve.to_dict()


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.5, 0.7, 0.9])
def test_a_requested_speed_is_reached_within_5_percent(walker_family, fraction):
    low, high = walker_family.reachable()
    target = low + fraction * (high - low)
    solution = walker_family.solve(target, tolerance=0.05 * target)
    assert not solution.fell
    assert abs(solution.value - target) <= 0.05 * target, (target, solution)
    assert np.isfinite(solution.t) and 0.0 <= solution.t <= 1.0
