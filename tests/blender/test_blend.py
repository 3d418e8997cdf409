"""Design through selection in Blender: the variation sliders re-bake live into one action,
Keep stores the blend as a result."""

import json

import bpy
import numpy as np
import pytest
from blenderkit import keys, matches_motion, same

from posecontrol.blender import blend as blend_ui
from posecontrol.blender.controller import stored_controller
from posecontrol.core.blend import DesignSpace
from posecontrol.core.controller import Controller, simulate_controller
from posecontrol.core.objectives import distance, speed


def _palette(ob):
    assert bpy.ops.posecontrol.variations_generate() == {"FINISHED"}
    return ob.posecontrol.design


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
    stored = stored_controller(kept)
    assert [st.pose for st in stored.graph.states] == [st.pose for st in blend.graph.states]
    assert [a.duration for a in stored.graph.arcs] == [a.duration for a in blend.graph.arcs]
    assert stored.graph.states != stored_controller(mine).graph.states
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
