"""Symmetric gaits: a state that mirrors another takes its pose with left and right swapped
and its time, and is not searched; recipes say so with [graph] mirror and fixed_timing."""

from __future__ import annotations

import numpy as np
import pytest

from posecontrol.core import graph as g
from posecontrol.core import recipes
from posecontrol.core.graph import GraphError, PoseGraph

JOINTS = ("waist", "thigh_l", "shin_l", "thigh_r", "shin_r")
RANGES = np.array([[-1.0, 1.0], [-1.6, 0.6], [0.0, 2.4], [-1.6, 0.6], [0.0, 2.4]])
A = (0.1, -0.5, 0.9, 0.2, 0.3)
B = (0.0, 0.1, 0.2, -0.4, 0.7)


def walk(**poses) -> PoseGraph:
    return g.cyclic(JOINTS, ["A", "B", "C", "D"], [0.2, 0.3, 0.2, 0.3],
                    {"A": A, "B": B, **poses}, mirror={"C": "A", "D": "B"})


def test_mirrored_states_swap_the_legs_and_keep_the_rest():
    graph = walk()
    poses = dict(zip([s.name for s in graph.states], graph.poses()))
    np.testing.assert_array_equal(poses["C"], (0.1, 0.2, 0.3, -0.5, 0.9))
    np.testing.assert_array_equal(poses["D"], (0.0, -0.4, 0.7, 0.1, 0.2))


def test_search_sees_only_the_originals_and_moves_the_mirrors_with_them():
    graph = walk()
    space = graph.parameter_space(RANGES)
    assert all(n.startswith(("pose[A]", "pose[B]", "time[A->", "time[B->")) for n in space.names)
    assert len(space) == 2 * len(JOINTS) + 2
    vector = space.value.copy()
    vector[space.names.index("pose[A].thigh_l")] = -1.0
    vector[space.names.index("time[B->C]")] = 0.45
    moved = graph.with_vector(space, vector)
    assert moved.state("C").pose[JOINTS.index("thigh_r")] == -1.0
    assert moved.arc_from("D").duration == pytest.approx(0.45)  # D is held as long as B
    assert moved.arc_from("C").duration == pytest.approx(0.2)
    # The schedule runs A, B, then the same two with the legs swapped.
    t = np.array([0.1, 0.7])  # in A, then in C (A lasts 0.2 s, B 0.45 s)
    np.testing.assert_array_equal(moved.targets(t)[1], moved.state("C").pose)


def test_a_mirrored_graph_survives_storage():
    graph = walk()
    again = PoseGraph.from_dict(graph.to_dict())
    assert again == graph
    space = graph.parameter_space(RANGES)
    assert again.parameter_space(RANGES).names == space.names


def test_bad_mirrors_are_refused_with_the_state():
    with pytest.raises(GraphError, match="'C' mirrors 'A': give it no pose"):
        walk(C=A)
    with pytest.raises(GraphError, match="'E' is not a state"):
        g.cyclic(JOINTS, ["A", "B"], 0.5, {"A": A}, mirror={"E": "A"})
    with pytest.raises(GraphError, match="left/right joints"):
        g.cyclic(("hip", "knee"), ["A", "B"], 0.5, mirror={"B": "A"})
    with pytest.raises(GraphError, match="itself a mirror"):
        g.cyclic(JOINTS, ["A", "B", "C"], 0.6, mirror={"B": "A", "C": "B"})


def test_blender_side_names_pair_up():
    swap = g.mirror_permutation(("Spine", "Thigh.L", "Thigh.R", "Shin_L", "Shin_R"))
    np.testing.assert_array_equal(swap, [0, 2, 1, 4, 3])


def _recipe(tmp_path, graph_lines: str):
    path = tmp_path / "r.toml"
    path.write_text(
        '[recipe]\ncreature = "walker"\n[graph]\ntopology = "cyclic"\n'
        'states = ["A", "B", "C", "D"]\ndurations = [0.2, 0.23, 0.2, 0.23]\n' + graph_lines)
    return path


def test_recipe_mirror_and_fixed_timing(tmp_path):
    r = recipes.load(_recipe(tmp_path, 'mirror = { C = "A", D = "B" }\nfixed_timing = true\n'))
    space = r.graph.parameter_space(r.creature.joint_ranges)
    assert len(space) == 12 and not any(n.startswith("time[") for n in space.names)
    r = recipes.load(_recipe(tmp_path, 'mirror = { C = "A", D = "B" }\n'))
    assert len(r.graph.parameter_space(r.creature.joint_ranges)) == 14


@pytest.mark.parametrize("lines, message", [
    ('mirror = ["C", "A"]\n', r"\[graph.mirror\] must be a table"),
    ('mirror = { C = "X" }\n', "'X', which is not a state"),
    ('fixed_timing = "yes"\n', r"\[graph.fixed_timing\] must be true or false"),
])
def test_recipe_refuses_bad_mirror_or_timing(tmp_path, lines, message):
    with pytest.raises(recipes.RecipeError, match=message):
        recipes.load(_recipe(tmp_path, lines))


def test_the_from_timing_recipe_gives_no_poses(repo):
    r = recipes.load(repo / "examples" / "walker_walk_from_timing.toml")
    assert not np.any(r.graph.poses())  # all at rest: search starts from the timing alone
    assert [s.mirror_of for s in r.graph.states] == [None, None, "A", "B"]
