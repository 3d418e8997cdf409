"""Design through selection (Figure 11) in Blender: the palette of copies, the blend sliders,
Keep / Replace Palette and the family sliders. Tiny budgets: a 1.2-s Luxo hop, one thread."""

import json

import bpy
import pytest
from blenderkit import keys, same

from posecontrol.blender import bake
from posecontrol.blender.controller import stored_controller
from posecontrol.core.controller import Controller, simulate_controller
from posecontrol.core.objectives import speed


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

    nominal = stored_controller(ob.posecontrol.results[0])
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
