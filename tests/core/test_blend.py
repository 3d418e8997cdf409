"""Interpolation of controllers, designed spaces, and kinematic vs controller blends (Fig. 12)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from posecontrol.core.blend import BlendError, ControllerSpace, DesignSpace, blend, combine
from posecontrol.core.controller import simulate_controller
from posecontrol.core.kinematic import compare, interpolate
from posecontrol.core.variations import explore


@pytest.fixture(scope="module")
def palette(hop):
    return explore(hop, count=4, seed=0, threads=1)


def _shifted(controller, fraction, seed=0):
    """Another controller of the same graph: every entry moved by ``fraction`` of its range."""
    with ControllerSpace(controller) as cs:
        rng = np.random.default_rng(seed)
        x = cs.vector(controller) + fraction * (cs.upper - cs.lower) * rng.uniform(-1, 1, len(cs))
        return cs.controller(np.clip(x, cs.lower, cs.upper), recipe="shifted")


def test_k_one_and_zero_reproduce_the_endpoints_bit_for_bit(hop):
    other = _shifted(hop, 0.1)
    assert blend(hop, other, 1.0).graph == hop.graph
    assert blend(hop, other, 0.0).graph == other.graph
    runs = [simulate_controller(c) for c in (blend(hop, other, 1.0), hop,
                                             blend(hop, other, 0.0), other)]
    assert np.array_equal(runs[0].qpos, runs[1].qpos)
    assert np.array_equal(runs[2].qpos, runs[3].qpos)
    assert not np.array_equal(runs[1].qpos, runs[3].qpos)  # the two ends do differ


def test_convex_blends_stay_in_bounds_unclipped_and_in_between(hop):
    other = _shifted(hop, 0.2, seed=1)
    with ControllerSpace(hop) as cs:
        xa, xb = cs.vector(hop), cs.vector(other)
        for k in (0.25, 0.5, 0.75):
            comb = cs.combine([hop, other], [k, 1 - k])
            assert comb.kind == "convex" and comb.clipped == ()
            x = cs.vector(comb.controller)
            assert np.all(x >= np.minimum(xa, xb) - 1e-12)
            assert np.all(x <= np.maximum(xa, xb) + 1e-12)
            assert np.allclose(x, k * xa + (1 - k) * xb)


def test_extrapolation_is_clipped_to_joint_ranges_and_positive_durations(hop):
    other = _shifted(hop, 0.4, seed=2)
    comb = combine([hop, other], [4.0, -3.0])
    assert comb.kind == "affine" and comb.clipped  # says what was clipped
    ranges = hop.creature.joint_ranges
    poses = comb.controller.graph.poses()
    assert np.all(poses >= ranges[:, 0]) and np.all(poses <= ranges[:, 1])
    assert all(a.duration > 0 for a in comb.controller.graph.arcs)


def test_combinations_of_several_and_mismatched_graphs(hop):
    b, c = _shifted(hop, 0.1, 3), _shifted(hop, 0.1, 4)
    assert combine([hop, b, c], [0, 0, 1]).controller.graph == c.graph
    mixed = combine([hop, b, c], [0.2, 0.3, 0.5])
    with ControllerSpace(hop) as cs:
        expect = 0.2 * cs.vector(hop) + 0.3 * cs.vector(b) + 0.5 * cs.vector(c)
        assert np.allclose(cs.vector(mixed.controller), expect)
    fewer = replace(hop.graph, states=hop.graph.states[:2],
                    arcs=(replace(hop.graph.arcs[0]), replace(hop.graph.arcs[1], target="A")))
    with pytest.raises(BlendError, match="same pose-control graph"):
        blend(hop, replace(hop, graph=fewer), 0.5)


def test_design_space_origin_and_axes_are_exact(hop, palette):
    axes = palette.controllers()[:4]
    with DesignSpace(hop, axes) as ds:
        assert ds.controller([0, 0, 0, 0]).graph == hop.graph
        assert ds.controller([0, 0, 1, 0]).graph == axes[2].graph
        mid = ds.controller([0.5, 0, 0, 0.5])
        cs = ds.space
        assert np.allclose(cs.vector(mid), 0.5 * cs.vector(axes[0]) + 0.5 * cs.vector(axes[3]))
        trials = ds.simulate([0.25, 0.25, 0.0, 0.0], horizon=5.0)
        assert trials.qpos.shape[1] == int(round(5.0 / hop.timestep)) + 1


def test_kinematic_blend_at_k_one_is_motion_a(hop, palette):
    b = palette.controllers()[0]
    with ControllerSpace(hop) as cs:
        runs = cs.simulate([hop, b])
        d = interpolate(cs.problem.cm, runs.take(0), hop.graph, runs.take(1), b.graph, 1.0)
        assert np.allclose(d.qpos, runs.qpos[0], atol=1e-9)
        assert np.allclose(d.endpoints, runs.endpoints[0], atol=1e-6)


def test_kinematic_midpoint_breaks_physics_more_than_the_controller_midpoint(hop, palette):
    """Figure 12 C vs D: the simulated controller blend vs the frame-by-frame blend."""
    b = palette.controllers()[0]
    c = blend(hop, b, 0.5)
    with ControllerSpace(hop) as cs:
        runs = cs.simulate([hop, b, c])
        d = interpolate(cs.problem.cm, runs.take(0), hop.graph, runs.take(1), b.graph, 0.5)
        numbers = compare(cs.problem.cm, runs.take(2), d)
    sim, kin = numbers["controller_blend"], numbers["kinematic_blend"]
    worse = [key for key in ("penetration_max_m", "foot_slide_m", "flight_gravity_error_mps2")
             if kin[key] > sim[key]]
    assert worse, numbers
    # A simulated flight falls at g; a kinematic blend of two flights does not.
    assert sim["flight_frames"] > 0 and sim["flight_gravity_error_mps2"] < 1.0
