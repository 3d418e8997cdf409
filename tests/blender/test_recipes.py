"""A recipe stored on an armature reads back as the same recipe, so that Synthesize Motion in
a scene redoes the search that made it: every bundled recipe, derived ones included."""

import tomllib
from dataclasses import replace

import pytest

bpy = pytest.importorskip("bpy")

from testkit import EXAMPLES  # noqa: E402

from posecontrol.blender.recipes import read_request, store_recipe  # noqa: E402
from posecontrol.core import recipes  # noqa: E402
from posecontrol.core.derived import rebase, rebased_horizon  # noqa: E402
from posecontrol.core.graph import GraphError  # noqa: E402

# Every synthesis recipe; a [parameterized] file builds a figure on recipes and is not one.
RECIPES = sorted(p.name for p in EXAMPLES.glob("*.toml")
                 if "parameterized" not in tomllib.loads(p.read_text()))


def _armature(creature: str):
    bpy.ops.posecontrol.add_creature(creature=creature)
    return bpy.context.active_object


@pytest.mark.parametrize("name", RECIPES)
def test_a_stored_recipe_reads_back_as_the_recipe(blank, name):
    recipe = recipes.load(EXAMPLES / name)
    ob = _armature(recipe.creature.name)
    # A derived recipe unwinds its base's synthesized cycle; the base's sketch stands in.
    base_graph = recipe.base.graph if recipe.base is not None else None
    store_recipe(ob, recipe, base_graph=base_graph)
    read = read_request(ob).recipe
    expected = rebase(recipe, base_graph) if base_graph is not None else recipe.graph
    assert read.objective == recipe.objective
    # A run-up (the stop's) unwinds its turns in front of the stored cycle, as the run did.
    assert ob.posecontrol.unwind_run_up == pytest.approx(recipe.run_up)
    assert read.horizon == pytest.approx(rebased_horizon(recipe, base_graph)
                                         if base_graph is not None else recipe.horizon)
    assert (read.start.pitch, read.start.samples, read.start.pitch_jitter) == pytest.approx(
        (recipe.start.pitch, recipe.start.samples, recipe.start.pitch_jitter))
    assert read.start.joint_vector(recipe.creature) == pytest.approx(
        recipe.start.joint_vector(recipe.creature), abs=1e-6)
    assert read.graph.topology == expected.topology
    assert [(s.name, s.modifiable) for s in read.graph.states] == [
        (s.name, s.modifiable) for s in expected.states]
    for got, want in zip(read.graph.states, expected.states):
        assert got.pose == pytest.approx(want.pose, abs=1e-6), got.name
    assert [(a.source, a.target, a.modifiable) for a in read.graph.arcs] == [
        (a.source, a.target, a.modifiable) for a in expected.arcs]
    assert [a.duration for a in read.graph.arcs] == pytest.approx(
        [a.duration for a in expected.arcs])
    assert read.search == recipe.search
    assert (read.blend_check, read.blend_guard) == (recipe.blend_check, recipe.blend_guard)
    # The second search's chain (a stop's landing before it too), renumbered as the first's.
    if recipe.fallback_graph is None:
        assert read.fallback_graph is None
    else:
        wider = rebase(replace(recipe, graph=recipe.fallback_graph), base_graph)
        assert [(s.name, s.modifiable) for s in read.fallback_graph.states] == [
            (s.name, s.modifiable) for s in wider.states]
    if recipe.blend_check:  # blended with the cycle the chain was unwound from
        assert [(s.name, s.pose) for s in read.unwound_from.states] == [
            (s.name, pytest.approx(s.pose, abs=1e-6)) for s in base_graph.states]


def test_a_leap_term_reads_back_as_set(blank):
    # The bundled leap sets the weight and the penalty and keeps the default ratio: all
    # three, set otherwise.
    recipe = recipes.load(EXAMPLES / "luxo_leap.toml")
    recipe = replace(recipe, objective=replace(recipe.objective, leap_weight=5.0,
                                               leap_ratio=1.6, leap_penalty=12.0))
    ob = _armature("luxo")
    store_recipe(ob, recipe, base_graph=recipe.base.graph)
    s = ob.posecontrol
    assert (s.leap_weight, s.leap_ratio, s.leap_penalty) == pytest.approx((5.0, 1.6, 12.0))
    assert read_request(ob).recipe.objective == recipe.objective


def test_a_searchs_neighbours_read_back_as_set(blank):
    recipe = recipes.load(EXAMPLES / "luxo_hop.toml")
    recipe = replace(recipe, search=replace(recipe.search, neighbours=6, neighbour_noise=0.02,
                                            neighbour_penalty=0.3))
    ob = _armature("luxo")
    store_recipe(ob, recipe)
    s = ob.posecontrol
    assert (s.neighbours, s.neighbour_noise, s.neighbour_penalty) == pytest.approx((6, 0.02, 0.3))
    assert read_request(ob).recipe.search == recipe.search
    # The panel takes as many as a recipe may ask for, and no more.
    from posecontrol.core.search import MAX_NEIGHBOURS

    assert s.bl_rna.properties["neighbours"].hard_max == MAX_NEIGHBOURS


def test_the_run_up_unwinds_more_turns_of_the_scenes_cycle_in_front(blank):
    # The stop's recipe on the fast hop's 0.45-s sketch: 2 s of it before A@4 takes two more
    # turns, so the searched copies are the sixth and the horizon 0.9 s longer.
    recipe = recipes.load(EXAMPLES / "luxo_stop.toml")
    ob = _armature("luxo")
    store_recipe(ob, recipe, base_graph=recipe.base.graph)
    s = ob.posecontrol
    read = read_request(ob).recipe
    assert [n.name for n in read.graph.states if n.modifiable] == ["A@6", "B@6", "C@6"]
    assert [n.name for n in read.fallback_graph.states if n.modifiable] == [
        "C@5", "A@6", "B@6", "C@6"]
    assert read.horizon == pytest.approx(4.9)
    assert read.graph.modifiable_span(read.horizon)[0] == pytest.approx(2.25)
    s.unwind_run_up = 0.0
    plain = read_request(ob).recipe
    assert [n.name for n in plain.graph.states if n.modifiable] == ["A@4", "B@4", "C@4"]
    assert [n.name for n in plain.fallback_graph.states if n.modifiable] == [
        "C@3", "A@4", "B@4", "C@4"]
    # It searches more copies, not others; and only of an unwound chain.
    s.unwind_fallback = "C@3 A@4"
    with pytest.raises(GraphError, match=r"If None Stands: .*\['B@4', 'C@4'\]"):
        read_request(ob)
    s.unwind_fallback, s.unwind_cycles, s.blend_check = "C@3 A@4 B@4 C@4", 0, "none"
    with pytest.raises(GraphError, match="If None Stands"):
        read_request(ob)
    s.unwind_fallback = ""
    assert read_request(ob).recipe.fallback_graph is None
    assert plain.horizon == pytest.approx(4.0)


def test_an_unwound_recipe_is_refused_without_the_cycle_it_unwinds(blank):
    recipe = recipes.load(EXAMPLES / "luxo_stop.toml")
    ob = _armature("luxo")
    before = [s.name for s in ob.posecontrol.states]
    with pytest.raises(GraphError, match="base's synthesized graph"):
        store_recipe(ob, recipe)
    assert [s.name for s in ob.posecontrol.states] == before


def test_searched_copies_name_states_of_the_chain(blank):
    ob = _armature("luxo")
    s = ob.posecontrol
    s.unwind_cycles, s.unwind_searched = 2, "A@2 B@3"
    with pytest.raises(GraphError, match=r"\['B@3'\] are not states of the chain"):
        read_request(ob)
    s.unwind_searched = "A@2, B@2"
    graph = read_request(ob).recipe.graph
    assert [n.name for n in graph.states if n.modifiable] == ["A@2", "B@2"]


def test_a_blend_check_needs_an_unwound_graph(blank):
    ob = _armature("luxo")
    ob.posecontrol.blend_check = "leap"
    with pytest.raises(GraphError, match="Blend Check .leap. blends the searched states with "
                                         "the cycle they were unwound from: set Unwind Cycles"):
        read_request(ob)
    ob.posecontrol.unwind_cycles, ob.posecontrol.unwind_searched = 3, "A@2 B@2"
    recipe = read_request(ob).recipe
    assert recipe.blend_check == "leap" and recipe.graph.topology == "unwound"
    assert [s.name for s in recipe.unwound_from.states] == [s.name for s in ob.posecontrol.states]
