"""Design through selection (Figure 11) in Blender: the palette of copies, the blend sliders,
Keep / Replace Palette and the family sliders. Tiny budgets: a 1.2-s Luxo hop, one thread."""

import json

import bpy
import numpy as np
import pytest
from blenderkit import keys, matches_motion, same

from posecontrol.blender import bake, families, synthesis
from posecontrol.blender import blend as blend_ui
from posecontrol.core.blend import DesignSpace
from posecontrol.core.objectives import distance, speed
from posecontrol.core.synthesis import Controller, simulate_controller


@pytest.fixture
def luxo(blank):
    """A Luxo with one synthesized (short) hop: the user's result 1."""
    bpy.ops.posecontrol.add_creature(creature="luxo")
    ob = bpy.context.active_object
    s = ob.posecontrol
    s.horizon, s.threads = 1.2, 1
    assert bpy.ops.posecontrol.synthesize(trials=40) == {"FINISHED"}
    s.design.rounds = 2  # 24 directions are plenty for 9 members at this size
    return ob


def _palette(ob):
    assert bpy.ops.posecontrol.variations_generate() == {"FINISHED"}
    return ob.posecontrol.design


def test_palette_shows_nine_labelled_similar_copies_in_their_own_collection(luxo):
    ob = luxo
    d = _palette(ob)
    assert len(d.variations) == 9
    coll = d.collection
    assert coll.name in bpy.context.scene.collection.children
    copies = [o for o in coll.objects if o.type == "ARMATURE"]
    labels = [o for o in coll.objects if o.type == "FONT"]
    assert len(copies) == 9 and len(labels) == 9
    assert not any(o.name in coll.objects for o in (ob, *ob.children))  # main one stays out

    nominal = synthesis.stored_controller(ob.posecontrol.results[0])
    v0 = float(speed(simulate_controller(nominal))[0])
    assert d.nominal_value == pytest.approx(v0, abs=1e-6)
    lo, hi = 0.7 * v0, 1.3 * v0  # the default criterion: within 30 % of the nominal's speed
    cells = set()
    for item in d.variations:
        copy = item.object
        assert copy in copies and item.label in labels
        # the label and the name say the speed the copy's controller really reaches
        ctl = Controller.from_dict(json.loads(item.controller_json))
        v = float(speed(simulate_controller(ctl))[0])
        assert v == pytest.approx(item.value, abs=1e-6)
        assert lo <= v <= hi
        assert f"{v:.3f} m/s" in item.label.data.body and f"{v:.3f} m/s" in copy.name
        # it plays its own baked motion, small, beside the main creature
        motion = keys(copy.animation_data.action)
        frames = int(1.2 * bake.scene_fps(bpy.context.scene)) + 1  # 1.2 s at the scene's fps
        assert all(len(k) == frames for k in motion.values())
        assert copy.scale[0] == pytest.approx(d.copy_scale) and copy.location.x < ob.location.x
        cells.add((round(copy.location.x, 4), round(copy.location.z, 4)))
    xs, zs = {c[0] for c in cells}, {c[1] for c in cells}
    assert len(cells) == 9 and len(xs) == 3 and len(zs) == 3  # a 3 x 3 grid
    # the members differ from one another and from the nominal
    motions = [keys(item.object.animation_data.action) for item in d.variations]
    path = ('pose.bones["base"].location', 0)
    assert len({round(float(m[path][-1, 1]), 6) for m in motions}) > 1
    # the main creature plays the centre (every slider at 0): the user's result, re-baked
    assert ob.animation_data.action == d.action
    assert same(d.action, ob.posecontrol.results[0].action)

    # deleting the palette removes its collection and copies
    assert bpy.ops.posecontrol.variations_clear() == {"FINISHED"}
    assert "luxo variations" not in bpy.data.collections and not len(d.variations)
    assert not any("variation" in o.name for o in bpy.data.objects)


def test_sliders_rebake_live_into_one_action(luxo):
    ob = luxo
    d = _palette(ob)
    nominal_action = ob.posecontrol.results[0].action
    action = d.action
    actions = len(bpy.data.actions)

    d.variations[2].weight = 1.0  # all the way: the main creature moves like member 3
    assert ob.animation_data.action == action and d.action == action
    assert same(action, d.variations[2].object.animation_data.action)
    assert not same(action, nominal_action)
    assert d.last_rebake_ms < 250  # ~10 ms on this machine; generous for loaded CI

    d.variations[2].weight = 0.5
    d.variations[5].weight = 0.25
    assert not same(action, nominal_action)
    assert not same(action, d.variations[2].object.animation_data.action)
    # the keys are the blend's own motion: the core design space at the same sliders
    nominal = Controller.from_dict(json.loads(d.nominal_json))
    axes = [Controller.from_dict(json.loads(v.controller_json)) for v in d.variations]
    w = [v.weight for v in d.variations]
    with DesignSpace(nominal, axes) as space:
        trials = space.simulate(w)
    assert matches_motion(action, ob, trials)
    assert d.blend_speed == pytest.approx(float(speed(trials)[0]), abs=1e-6)

    assert len(bpy.data.actions) == actions  # replaced in place, not piled up
    for item in d.variations:
        item.weight = 0.0
    assert same(action, nominal_action)  # back to 0: the nominal keys exactly


def test_keep_adds_a_result_and_replace_recentres_on_it(luxo):
    ob = luxo
    s = ob.posecontrol
    d = _palette(ob)
    mine = s.results[0]
    text_before, keys_before = mine.controller.as_string(), keys(mine.action)
    states_before = [(st.name, st.pose) for st in s.states]
    d.variations[0].weight = 0.6
    d.variations[4].weight = 0.3
    blend = blend_ui.current_controller(ob)

    assert bpy.ops.posecontrol.design_keep() == {"FINISHED"}
    assert len(s.results) == 2
    kept = s.results[1]
    stored = synthesis.stored_controller(kept)
    assert [st.pose for st in stored.graph.states] == [st.pose for st in blend.graph.states]
    assert [a.duration for a in stored.graph.arcs] == [a.duration for a in blend.graph.arcs]
    assert stored.graph.states != synthesis.stored_controller(mine).graph.states
    entries = [a for a in bpy.data.actions if "(synthesized 2)" in a.name]
    assert len(entries) == 3 and all(a.asset_data is not None for a in entries)
    assert kept.distance == pytest.approx(float(distance(simulate_controller(stored))[0]),
                                          abs=1e-4)
    # the user's result, its keys and the graph's own pose assets are untouched
    assert mine.controller.as_string() == text_before and keys(mine.action).keys() == (
        keys_before.keys())
    assert all(np.array_equal(keys(mine.action)[k], keys_before[k]) for k in keys_before)
    assert [(st.name, st.pose) for st in s.states] == states_before

    assert bpy.ops.posecontrol.variations_generate(source="BLEND") == {"FINISHED"}
    centre = Controller.from_dict(json.loads(d.nominal_json))
    assert [st.pose for st in centre.graph.states] == [st.pose for st in blend.graph.states]
    assert all(v.weight == 0.0 for v in d.variations) and len(d.variations) == 9
    assert len([c for c in bpy.data.collections if c.name.startswith("luxo variations")]) == 1
    assert len([o for o in d.collection.objects if o.type == "ARMATURE"]) == 9
    assert same(d.action, kept.action)  # the main creature now plays the kept blend


def test_family_speed_slider_reaches_values_or_says_out_of_range(luxo):
    ob = luxo
    d = ob.posecontrol.design
    d.family_kind, d.family_end = "GAIT", "SEARCH"
    d.family_directions, d.family_local_trials = 6, 6
    assert bpy.ops.posecontrol.family_build() == {"FINISHED"}
    lo, hi = d.family_low, d.family_high
    assert hi > lo + 0.01
    d.family_accuracy = 0.05 * (hi - lo)
    target = 0.5 * (lo + hi)
    d.family_speed = target  # the slider: solves and re-bakes
    assert d.family_reached == pytest.approx(target, abs=d.family_accuracy)
    assert "reached" in d.family_message
    action = ob.animation_data.action
    assert action == d.action and not same(action, ob.posecontrol.results[0].action)
    # the keys are the motion of a controller that reaches that speed
    reached = simulate_controller(families.family(ob).controller_at(d.family_t))
    assert float(speed(reached)[0]) == pytest.approx(d.family_reached, abs=1e-6)
    assert matches_motion(action, ob, reached)

    before = keys(action)
    with pytest.raises(RuntimeError, match="outside what it reaches"):
        bpy.ops.posecontrol.family_set(value=hi + 1.0)
    assert "outside what it reaches" in d.family_message
    after = keys(action)
    assert all(np.array_equal(after[k], before[k]) for k in before)  # motion unchanged

    assert bpy.ops.posecontrol.family_set(value=lo + 0.25 * (hi - lo)) == {"FINISHED"}
    assert d.family_reached == pytest.approx(lo + 0.25 * (hi - lo), abs=d.family_accuracy)

    d.family_kind = "LEAP"  # a speed family does not answer leap sizes
    with pytest.raises(RuntimeError, match="Build Family again"):
        bpy.ops.posecontrol.family_set(value=0.1)
