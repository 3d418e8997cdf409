"""Pose-control graphs: flattening, bounds, schedules for every topology, mirrored states,
validation."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import graph as g
from posecontrol.core.graph import Arc, GraphError, PoseGraph, State

JOINTS = ("hip", "knee")
RANGES = np.array([[-1.0, 0.5], [0.0, 2.0]])
POSES = {"A": (0.1, 0.2), "B": (-0.3, 1.0), "C": (0.4, 1.9)}
DURATIONS = (0.1, 0.2, 0.3)


def hop() -> PoseGraph:
    return g.cyclic(JOINTS, ["A", "B", "C"], list(DURATIONS), POSES)


# -- flattening --------------------------------------------------------------------------

def test_parameter_names_bounds_and_steps():
    graph = hop()
    space = graph.parameter_space(RANGES)
    assert space.names == (
        "pose[A].hip", "pose[A].knee", "pose[B].hip", "pose[B].knee",
        "pose[C].hip", "pose[C].knee",
        "time[A->B]", "time[B->C]", "time[C->A]",
    )
    assert len(space) == 9
    np.testing.assert_array_equal(space.lower[:6], np.tile(RANGES[:, 0], 3))
    np.testing.assert_array_equal(space.upper[:6], np.tile(RANGES[:, 1], 3))
    # The paper's modify-and-test deltas: 5 % of the joint range, 5 % of the duration.
    np.testing.assert_allclose(space.step[:6], 0.05 * np.tile(RANGES[:, 1] - RANGES[:, 0], 3))
    np.testing.assert_allclose(space.step[6:], 0.05 * np.array(DURATIONS))
    # Durations are bounded around their nominal value, strictly positive.
    assert np.all(space.lower[6:] > 0)
    assert np.all(space.lower[6:] < np.array(DURATIONS))
    assert np.all(space.upper[6:] > np.array(DURATIONS))
    np.testing.assert_array_equal(space.value, [*POSES["A"], *POSES["B"], *POSES["C"],
                                                *DURATIONS])


def test_flatten_unflatten_round_trip(rng):
    graph = hop()
    space = graph.parameter_space(RANGES)
    for _ in range(5):
        x = rng.uniform(space.lower, space.upper)
        other = graph.with_vector(space, x)
        np.testing.assert_array_equal(other.parameter_space(RANGES).value, x)
        assert other.state("B").pose == (x[2], x[3])
        assert other.arc_from("C").duration == x[8]
        # Through storage too.
        again = PoseGraph.from_dict(other.to_dict())
        assert again == other
        np.testing.assert_array_equal(again.parameter_space(RANGES).value, x)


def test_with_vector_clips_to_bounds():
    graph = hop()
    space = graph.parameter_space(RANGES)
    x = space.value.copy()
    x[0] = 10.0   # hip of A far above its range
    x[3] = -10.0  # knee of B far below
    x[6] = 1e3    # an absurd duration
    x[7] = -1.0   # a negative duration
    clipped = graph.with_vector(space, x)
    assert clipped.state("A").pose[0] == RANGES[0, 1]
    assert clipped.state("B").pose[1] == RANGES[1, 0]
    assert clipped.arc_from("A").duration == space.upper[6]
    assert clipped.arc_from("B").duration == space.lower[7]
    assert clipped.arc_from("B").duration > 0


def test_steps_and_bounds_refer_to_the_original_duration():
    graph = hop()
    space = graph.parameter_space(RANGES)
    x = space.value.copy()
    x[6:] = space.upper[6:]  # stretch every duration
    stretched = graph.with_vector(space, x)
    again = stretched.parameter_space(RANGES)
    np.testing.assert_array_equal(again.step, space.step)
    np.testing.assert_array_equal(again.lower, space.lower)
    np.testing.assert_array_equal(again.upper, space.upper)
    # ... and stay so after a second round trip and storage.
    twice = PoseGraph.from_dict(stretched.with_vector(again, again.value).to_dict())
    np.testing.assert_array_equal(twice.parameter_space(RANGES).step, space.step)


def test_sample_is_within_bounds_and_keeps_durations(rng):
    space = hop().parameter_space(RANGES)
    draws = space.sample(rng, 200)
    assert draws.shape == (200, len(space))
    assert np.all(draws >= space.lower) and np.all(draws <= space.upper)
    np.testing.assert_array_equal(draws[:, 6:], np.tile(DURATIONS, (200, 1)))
    assert np.all(draws[:, :6].std(axis=0) > 0)


# -- schedules ---------------------------------------------------------------------------

def pose(name):
    return np.array(POSES[name])


def test_cyclic_schedule():
    graph = hop()
    # mid-points of the segments of two and a bit cycles (period 0.6 s)
    times = np.array([0.05, 0.2, 0.45, 0.65, 0.8, 1.0, 1.25])
    expected = [pose(n) for n in "ABCABCA"]
    np.testing.assert_array_equal(graph.targets(times), expected)


def test_cyclic_period_split_evenly():
    graph = g.cyclic(JOINTS, ["A", "B", "C", "D"], 1.2)
    assert [a.duration for a in graph.arcs] == pytest.approx([0.3] * 4)
    assert [(a.source, a.target) for a in graph.arcs] == [
        ("A", "B"), ("B", "C"), ("C", "D"), ("D", "A")]


def test_linear_schedule_holds_final_pose():
    graph = g.linear(JOINTS, ["A", "B", "C"], [0.1, 0.2], POSES)
    times = np.array([0.0, 0.05, 0.15, 0.35, 1.0, 50.0])
    expected = [pose(n) for n in "AABCCC"]
    np.testing.assert_array_equal(graph.targets(times), expected)
    assert graph.arc_from("C") is None


def test_linear_fixed_states_are_not_searched():
    graph = g.linear(JOINTS, ["A", "B", "C"], [0.1, 0.2], POSES, fixed=["C"])
    space = graph.parameter_space(RANGES)
    assert not any(n.startswith("pose[C]") for n in space.names)
    x = space.lower.copy()
    moved = graph.with_vector(space, x)
    assert moved.state("C").pose == POSES["C"]
    assert moved.state("A").pose == tuple(RANGES[:, 0])


def test_composed_digraph_chain_into_cycle():
    graph = PoseGraph(
        JOINTS,
        (State("S", (0.0, 0.0)), State("A", POSES["A"]), State("B", POSES["B"])),
        (Arc("S", "A", 0.5), Arc("A", "B", 0.1), Arc("B", "A", 0.2)),
        start="S",
    )
    times = np.array([0.25, 0.55, 0.7, 0.85, 1.0])
    expected = [np.zeros(2), pose("A"), pose("B"), pose("A"), pose("B")]
    np.testing.assert_array_equal(graph.targets(times), expected)


def figure5(then="cycle"):
    """Figure 5: two cycles of the hop unwound, four copies around the leap modifiable."""
    return g.unwind(hop(), 2, ["B@1", "C@1", "A@2", "B@2"], then=then)


def test_the_modifiable_span_of_an_unwound_hop_is_the_time_its_copies_run():
    # B@1 is entered after A@1 and the chain leaves B@2 for C@2: the span covers the four
    # modifiable copies, whatever durations they are given.
    graph = figure5()
    a, b, c = DURATIONS
    assert graph.modifiable_span(10.0) == pytest.approx((a, a + b + c + a + b))
    cut = a + b  # a horizon ending inside the span ends it there
    assert graph.modifiable_span(cut)[1] == pytest.approx(cut)
    assert g.unwind(hop(), 2, []).modifiable_span(10.0) == (0.0, 0.0)


def test_unwound_structure():
    graph = figure5()
    chain = ["A@1", "B@1", "C@1", "A@2", "B@2", "C@2"]
    assert graph.topology == "unwound"
    assert graph.start == "A@1"
    assert [s.name for s in graph.states] == chain + ["A", "B", "C"]
    for copy in chain:
        assert graph.state(copy).pose == POSES[copy.split("@")[0]]
    assert [n for n in chain if graph.state(n).modifiable] == ["B@1", "C@1", "A@2", "B@2"]
    # The original cycle is not searched.
    assert not any(graph.state(n).modifiable for n in "ABC")
    # Chain arcs in order, then back into the cycle.
    assert [graph.arc_from(n).target for n in chain] == chain[1:] + ["A"]
    modifiable_arcs = [(a.source, a.target) for a in graph.arcs if a.modifiable]
    assert modifiable_arcs == [("B@1", "C@1"), ("C@1", "A@2"), ("A@2", "B@2")]
    space = graph.parameter_space(RANGES)
    assert {n.split("]")[0] + "]" for n in space.names} == {
        "pose[B@1]", "pose[C@1]", "pose[A@2]", "pose[B@2]",
        "time[B@1->C@1]", "time[C@1->A@2]", "time[A@2->B@2]"}


def test_unwound_schedule_matches_the_cycle_until_modified():
    cycle, unwound = hop(), figure5()
    times = np.arange(0.0, 3.0, 0.0173)
    np.testing.assert_array_equal(unwound.targets(times), cycle.targets(times))


def test_unwound_modification_changes_only_its_copy():
    cycle, unwound = hop(), figure5()
    space = unwound.parameter_space(RANGES)
    x = space.value.copy()
    i = space.names.index("pose[A@2].hip")
    x[i] = -0.9
    leap = unwound.with_vector(space, x)
    times = np.arange(0.0, 3.0, 0.0173)
    before, after = cycle.targets(times), leap.targets(times)
    differs = np.any(before != after, axis=1)
    # A@2 is the 4th segment of the chain: from 0.6 s to 0.7 s.
    boundary = (np.abs(times - 0.6) < 1e-6) | (np.abs(times - 0.7) < 1e-6)
    inside = (times > 0.6) & (times < 0.7)
    assert inside.any()
    np.testing.assert_array_equal(differs[~boundary], inside[~boundary])
    np.testing.assert_array_equal(after[inside][:, 0], -0.9)
    np.testing.assert_array_equal(after[inside][:, 1], before[inside][:, 1])


def test_unwound_then_cycle_and_then_hold():
    times = np.array([1.15, 1.25, 1.65, 2.5, 10.0])
    # After the chain (1.2 s) the cycle resumes ...
    cyc = figure5("cycle").targets(times)
    np.testing.assert_array_equal(cyc, hop().targets(times))
    # ... or the last copy (C@2) is held.
    held = figure5("hold")
    assert [s.name for s in held.states] == ["A@1", "B@1", "C@1", "A@2", "B@2", "C@2"]
    assert held.arc_from("C@2") is None
    np.testing.assert_array_equal(held.targets(times), np.tile(pose("C"), (len(times), 1)))


@pytest.mark.parametrize("then", ["cycle", "hold"])
def test_an_unwound_graph_says_how_it_was_unwound(then):
    # What a scene stores to unwind the cycle again (Blender's Unwind Cycles and Then).
    mod = ["C@2", "A@3", "B@3"]
    assert g.unwinding(g.unwind(hop(), 3, mod, then=then)) == (3, mod, then)
    with pytest.raises(GraphError, match="cyclic graph was not unwound"):
        g.unwinding(hop())


def test_unwind_errors():
    with pytest.raises(GraphError, match="D@1"):
        g.unwind(hop(), 2, ["D@1"])
    with pytest.raises(GraphError, match="cycle"):
        g.unwind(hop(), 0, [])
    with pytest.raises(GraphError, match="then"):
        g.unwind(hop(), 1, [], then="bounce")
    chain = g.linear(JOINTS, ["A", "B"], [0.1], POSES)
    with pytest.raises(GraphError, match="'B'"):
        g.unwind(chain, 1, [])


# -- validation ----------------------------------------------------------------------------

def two_states(arcs, states=None, start="A"):
    states = states or (State("A", (0.0, 0.0)), State("B", (0.0, 0.0)))
    return PoseGraph(JOINTS, states, arcs, start=start)


def test_duplicate_state_names():
    with pytest.raises(GraphError, match="'A'"):
        two_states((), states=(State("A", (0, 0)), State("A", (0, 0))))


def test_arc_to_missing_state():
    with pytest.raises(GraphError, match="'Z'"):
        two_states((Arc("A", "Z", 0.1),))
    with pytest.raises(GraphError, match="'Y'"):
        two_states((Arc("Y", "A", 0.1),))


def test_two_arcs_out_of_a_state():
    with pytest.raises(GraphError, match="'A'"):
        two_states((Arc("A", "B", 0.1), Arc("A", "A", 0.1)))


@pytest.mark.parametrize("duration", [0.0, -0.2, float("nan")])
def test_non_positive_duration(duration):
    with pytest.raises(GraphError, match="A->B") as info:
        two_states((Arc("A", "B", duration),))
    assert "duration" in str(info.value)


def test_wrong_pose_length_and_start():
    with pytest.raises(GraphError, match="'B'"):
        two_states((), states=(State("A", (0, 0)), State("B", (0, 0, 0))))
    with pytest.raises(GraphError, match="'Q'"):
        two_states((), start="Q")
    with pytest.raises(GraphError):
        g.cyclic(JOINTS, ["A", "B"], [0.1, 0.2, 0.3])
    with pytest.raises(GraphError):
        g.linear(JOINTS, ["A", "B"], [0.1, 0.2])


def test_a_held_chain_runs_on_from_the_base_and_holds_from_its_own_values():
    from posecontrol.core.derived import held_on

    base = hop()
    chain = g.unwind(base, 2, ["A@2", "B@2", "C@2"], then="hold")
    stop = chain.with_vector(chain.parameter_space(RANGES),
                             chain.parameter_space(RANGES).value * 0.5)
    horizon = 3.0
    running_on, held = held_on(stop, base, horizon)
    times = np.arange(0.0, horizon, 0.01)
    # the base's values, unwound on past the horizon: the cyclic hop itself
    np.testing.assert_allclose(running_on.targets(times), base.targets(times))
    # the chain's values, its last pose held in every later copy: the chain itself
    np.testing.assert_allclose(held.targets(times), stop.targets(times))
    # and the two share one parameter space, so they blend
    assert running_on.parameter_space(RANGES).names == held.parameter_space(RANGES).names


def test_durations_read_back_in_single_precision_switch_on_the_same_steps():
    """Blender stores durations as float32: period / 3 comes back 3e-9 s late, and the graph
    must still switch on the step the recipe's float64 duration switches on."""
    from dataclasses import replace

    from posecontrol.core.recipes import load

    recipe = load(EXAMPLES / "luxo_hop.toml")
    graph = replace(recipe.graph, states=tuple(  # the recipe's poses are left to the search
        replace(state, pose=(0.1 * i,) * len(state.pose))
        for i, state in enumerate(recipe.graph.states)))
    single = replace(graph, arcs=tuple(replace(a, duration=float(np.float32(a.duration)))
                                       for a in graph.arcs))
    dt = recipe.creature.timestep
    times = np.arange(int(round(recipe.horizon / dt)) + 1) * dt
    assert [a.duration for a in single.arcs] != [a.duration for a in graph.arcs]
    np.testing.assert_array_equal(single.targets(times), graph.targets(times))


# -- mirrored states (symmetric gaits) ---------------------------------------------------

WALK_JOINTS = ("waist", "thigh_l", "shin_l", "thigh_r", "shin_r")
WALK_RANGES = np.array([[-1.0, 1.0], [-1.6, 0.6], [0.0, 2.4], [-1.6, 0.6], [0.0, 2.4]])
WALK_A = (0.1, -0.5, 0.9, 0.2, 0.3)
WALK_B = (0.0, 0.1, 0.2, -0.4, 0.7)


def walk(**poses) -> PoseGraph:
    return g.cyclic(WALK_JOINTS, ["A", "B", "C", "D"], [0.2, 0.3, 0.2, 0.3],
                    {"A": WALK_A, "B": WALK_B, **poses}, mirror={"C": "A", "D": "B"})


def test_mirrored_states_swap_the_legs_and_keep_the_rest():
    graph = walk()
    poses = dict(zip([s.name for s in graph.states], graph.poses()))
    np.testing.assert_array_equal(poses["C"], (0.1, 0.2, 0.3, -0.5, 0.9))
    np.testing.assert_array_equal(poses["D"], (0.0, -0.4, 0.7, 0.1, 0.2))


def test_search_sees_only_the_originals_and_moves_the_mirrors_with_them():
    graph = walk()
    space = graph.parameter_space(WALK_RANGES)
    assert all(n.startswith(("pose[A]", "pose[B]", "time[A->", "time[B->")) for n in space.names)
    assert len(space) == 2 * len(WALK_JOINTS) + 2
    vector = space.value.copy()
    vector[space.names.index("pose[A].thigh_l")] = -1.0
    vector[space.names.index("time[B->C]")] = 0.45
    moved = graph.with_vector(space, vector)
    assert moved.state("C").pose[WALK_JOINTS.index("thigh_r")] == -1.0
    assert moved.arc_from("D").duration == pytest.approx(0.45)  # D is held as long as B
    assert moved.arc_from("C").duration == pytest.approx(0.2)
    # The schedule runs A, B, then the same two with the legs swapped.
    t = np.array([0.1, 0.7])  # in A, then in C (A lasts 0.2 s, B 0.45 s)
    np.testing.assert_array_equal(moved.targets(t)[1], moved.state("C").pose)


def test_a_mirrored_graph_survives_storage():
    graph = walk()
    again = PoseGraph.from_dict(graph.to_dict())
    assert again == graph
    space = graph.parameter_space(WALK_RANGES)
    assert again.parameter_space(WALK_RANGES).names == space.names


def test_bad_mirrors_are_refused_with_the_state():
    with pytest.raises(GraphError, match="'C' mirrors 'A': give it no pose"):
        walk(C=WALK_A)
    with pytest.raises(GraphError, match="'E' is not a state"):
        g.cyclic(WALK_JOINTS, ["A", "B"], 0.5, {"A": WALK_A}, mirror={"E": "A"})
    with pytest.raises(GraphError, match="left/right joints"):
        g.cyclic(("hip", "knee"), ["A", "B"], 0.5, mirror={"B": "A"})
    with pytest.raises(GraphError, match="itself a mirror"):
        g.cyclic(WALK_JOINTS, ["A", "B", "C"], 0.6, mirror={"B": "A", "C": "B"})


def test_blender_side_names_pair_up():
    swap = g.mirror_permutation(("Spine", "Thigh.L", "Thigh.R", "Shin_L", "Shin_R"))
    np.testing.assert_array_equal(swap, [0, 2, 1, 4, 3])
