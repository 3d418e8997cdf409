"""Motion families (value -> blend) and palettes of variations."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import experiments
from posecontrol.core.blend import ControllerSpace
from posecontrol.core.families import FamilyRangeError, spearman
from posecontrol.core.objectives import MEASURES
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.variations import Similarity, explore


@pytest.fixture(scope="module")
def slow_down_synthesis():
    """Figure 7C's family: the fast hop (t = 0) to the stop synthesized from it (t = 1),
    and the synthesis it came from."""
    exp = experiments.load(EXAMPLES / "luxo_slow_down.toml")
    # The recipe's own seed (hop and stop): its 17 blends with the hop going on all stand, so
    # the solver has a family to solve in; so they do on seeds 1-10 (README, "The Luxo
    # figures, per seed").
    syn = run_recipe(exp.recipe, seed=1, threads=2)
    assert syn.summary["blend_check"]["passed"], syn.summary["blend_check"]
    fam, _ = experiments.family(exp, synthesis=syn)
    yield fam, syn
    fam.close()


@pytest.fixture(scope="module")
def slow_down(slow_down_synthesis):
    return slow_down_synthesis[0]


def test_the_slow_down_family_runs_from_the_hop_going_on_to_the_stop(slow_down_synthesis):
    fam, syn = slow_down_synthesis
    times = np.arange(0.0, syn.controller.horizon, 0.01)
    # t = 0 is the hop itself, hopping to the end (not frozen in a pose from mid-hop) ...
    hop = syn.base.controller.graph
    np.testing.assert_allclose(fam.controller_at(0.0).graph.targets(times), hop.targets(times))
    # ... t = 1 is the stop, holding its last pose just as the stop does.
    np.testing.assert_allclose(fam.controller_at(1.0).graph.targets(times),
                               syn.controller.graph.targets(times))
    assert not fam.curve().fell[0], "the hop end of the family falls"


def _remeasure(controller, measure):
    with ControllerSpace(controller) as cs:
        trials = cs.simulate([controller])
    return float(MEASURES[measure][0](trials)[0]), bool(trials.fell[0])


def test_family_ends_are_the_nominal_and_optimized_controllers(slow_down):
    assert slow_down.controller_at(0.0).graph == slow_down.nominal.graph
    assert slow_down.controller_at(1.0).graph == slow_down.optimized.graph
    curve = slow_down.curve()
    assert curve.values[0] != curve.values[-1], "the stop did not change the hop"


def test_solver_reaches_an_in_range_value_within_tolerance(slow_down):
    lo, hi = slow_down.reachable()
    target = lo + 0.4 * (hi - lo)
    sol = slow_down.solve(target)
    assert sol.within_tolerance and not sol.fell
    assert abs(sol.value - target) <= sol.tolerance
    # the reported value is what the returned controller really does
    value, fell = _remeasure(sol.controller, slow_down.measure)
    assert value == pytest.approx(sol.value, abs=1e-9) and not fell
    assert 0.0 <= sol.t <= 1.0


def test_solver_refuses_a_value_outside_the_family(slow_down):
    lo, hi = slow_down.reachable()
    with pytest.raises(FamilyRangeError) as info:
        slow_down.solve(hi + 0.5 * (hi - lo) + 0.1)
    assert info.value.reachable == (lo, hi)
    closest = slow_down.solve(lo - (hi - lo) - 0.1, strict=False)
    assert not closest.within_tolerance


def test_monotonicity_is_measured_over_the_grid(slow_down):
    m = slow_down.curve().monotonicity()
    assert 0.0 <= m["monotone_fraction"] <= 1.0 and -1.0 <= m["spearman"] <= 1.0
    assert m["samples"] == slow_down.grid
    assert spearman([0, 1, 2, 3], [1, 5, 7, 30]) == pytest.approx(1.0)
    assert spearman([0, 1, 2, 3], [3, 2, 2, 1]) < -0.9


def test_sensitivity_and_palette_are_deterministic_by_seed(hop):
    # Default rounds, as the palette below: at its speed maximum a hop may leave none of one
    # round's 12 directions similar (bpy 4.5/Python 3.11's re-synthesized hop on one machine).
    a, b = explore(hop, count=4, seed=7), explore(hop, count=4, seed=7)
    assert len(a.variations) == 4
    assert np.array_equal(a.sensitivity.per_unit, b.sensitivity.per_unit)
    assert all(np.array_equal(x.vector, y.vector) for x, y in zip(a.variations, b.variations))
    c = explore(hop, count=4, seed=8)
    assert not np.array_equal(a.variations[0].vector, c.variations[0].vector)
    assert np.any(a.sensitivity.per_unit > 0)


def test_every_palette_member_meets_the_similarity_criterion(hop):
    sim = Similarity("speed", 0.30)
    palette = explore(hop, count=9, seed=0, similarity=sim)
    assert len(palette.variations) == 9
    lo, hi = sim.band(palette.nominal_value)
    for v in palette.variations:
        value, fell = _remeasure(v.controller, "speed")
        assert lo <= value <= hi and not fell
        assert not np.array_equal(v.vector, palette.nominal_vector)


# -- Section 4 on the walker: slow to fast walks, upright all the way --------------------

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
