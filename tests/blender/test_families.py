"""A keyframed family slider (issue 4): the bake follows the animated Speed state by state.
Tiny budgets, as in the variations tests: a 1.2-s Luxo hop, one thread, a 6 + 6 trial family."""

import json

import bpy
import numpy as np
import pytest
from blenderkit import keys, matches_motion, same

from posecontrol.blender import bake, blend, families, panels, poselib
from posecontrol.core.controller import Controller, simulate_controller
from posecontrol.core.families import Family
from posecontrol.core.objectives import speed
from posecontrol.core.scheduled import keyed, schedule

PATH = "posecontrol.design.family_speed"


@pytest.fixture
def luxo_family(luxo):
    """The Luxo with a speed family built from its hop."""
    ob = luxo
    d = ob.posecontrol.design
    d.family_kind, d.family_end = "GAIT", "SEARCH"
    d.family_directions, d.family_local_trials = 6, 6
    assert bpy.ops.posecontrol.family_build() == {"FINISHED"}
    assert d.family_high > d.family_low + 0.05
    return ob


def _value_fcurve(action):
    return next(fc for fc in poselib.fcurves(action) if fc.data_path == PATH)


def _family(d):
    return Family("check", Controller.from_dict(json.loads(d.family_nominal_json)),
                  Controller.from_dict(json.loads(d.family_optimized_json)), "speed",
                  threads=1)


def _key_step(ob, slow, fast, frame):
    """Key the Speed slider: ``slow`` from frame 1, ``fast`` from ``frame`` on (constant)."""
    d = ob.posecontrol.design
    d.family_speed = slow  # the slider re-bakes (a constant slow gait)
    ob.keyframe_insert(PATH, frame=1)
    d.family_speed = fast
    ob.keyframe_insert(PATH, frame=frame)
    fc = families.family_value_fcurve(ob, "GAIT")
    for key in fc.keyframe_points:
        key.interpolation = "CONSTANT"
    return fc


def test_keyframed_speed_bakes_a_gait_that_changes_controller_after_the_key(luxo_family):
    ob = luxo_family
    d = ob.posecontrol.design
    scene = bpy.context.scene
    fps = bake.scene_fps(scene)
    prop = d.bl_rna.properties["family_speed"]
    assert prop.is_animatable
    lo, hi = d.family_low, d.family_high
    slow, fast = lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo)
    user = ob.posecontrol.results[0].action
    user_keys = keys(user, "pose.")

    d.family_speed = slow
    constant_slow = {k: v.copy() for k, v in keys(d.action, "pose.").items()}
    change = 14  # frame; 13/24 s is off the 1.5-ms simulation grid: no state starts on it
    fc = _key_step(ob, slow, fast, change)
    actions = len(bpy.data.actions)

    assert bpy.ops.posecontrol.family_bake_animated() == {"FINISHED"}
    action = ob.animation_data.action
    assert action == d.action and len(bpy.data.actions) == actions
    assert "followed the animated speed" in d.family_message and "changes at" in d.family_message

    # the per-visit report: the value asked is the F-curve where the state began; the
    # controller changes exactly at the first state entered at or after the key
    report = json.loads(d.family_schedule_json)
    visits = report["schedule"]
    frames = [scene.frame_start + v["time"] * fps for v in visits]
    for v, f in zip(visits, frames):
        assert v["requested"] == pytest.approx(fc.evaluate(f), abs=1e-6)
    first_fast = next(i for i, f in enumerate(frames) if f >= change)
    assert 0 < first_fast < len(visits) - 1
    targets = [v["target"] for v in visits]
    assert len(set(targets[:first_fast])) == 1 and len(set(targets[first_fast:])) == 1
    assert targets[first_fast - 1] != targets[first_fast]
    assert report["changes_at"] == [visits[first_fast]["time"]]
    tol = report["tolerance"]
    for v in visits:
        assert abs(v["reached"] - v["requested"]) <= 1.5 * tol + 1e-9

    # the keys are the core's scheduled motion for that step (an independent family)
    step = keyed([0.0, (change - scene.frame_start) / fps],
                 [fc.evaluate(1.0), fc.evaluate(float(change))])
    fam = _family(d)
    try:
        core = schedule(fam, step, tolerance=d.family_accuracy or None)
    finally:
        fam.close()
    assert [v.state for v in core.visits] == [v["state"] for v in visits]
    assert [v.target for v in core.visits] == pytest.approx([v["target"] for v in visits],
                                                            abs=1e-6)
    horizon = ob.posecontrol.horizon
    assert matches_motion(action, ob, core.trials, horizon, prefix="pose.")
    # ... which is neither the constant slow gait nor the constant fast one
    assert not all(np.allclose(keys(action, "pose.")[k], constant_slow[k]) for k in constant_slow)
    fast_alone = simulate_controller(families.family(ob).solve(visits[-1]["target"]).controller)
    assert not matches_motion(action, ob, fast_alone, horizon, prefix="pose.")
    assert float(speed(core.trials)[0]) != pytest.approx(float(speed(fast_alone)[0]), abs=1e-4)

    # the slider stays animated, and the user's own result is untouched
    assert families.family_value_fcurve(ob, "GAIT") is not None
    assert _value_fcurve(action).keyframe_points[1].co[0] == change
    assert keys(user, "pose.").keys() == user_keys.keys()
    assert all(np.array_equal(keys(user, "pose.")[k], user_keys[k]) for k in user_keys)

    # the panel lists where the controller changed
    lines = []

    class Layout:
        def column(self, **_):
            return self

        def label(self, text="", **_):
            lines.append(text)

    panels._draw_schedule(Layout(), d.family_schedule_json)
    assert len(lines) == 2 and lines[1].startswith(f"{visits[first_fast]['time']:.2f} s")


def test_unanimated_value_is_a_plain_rebake(luxo_family):
    ob = luxo_family
    d = ob.posecontrol.design
    target = 0.5 * (d.family_low + d.family_high)
    with blend.suspended():
        d.family_speed = target  # no re-bake yet
    assert families.family_value_fcurve(ob, "GAIT") is None
    assert bpy.ops.posecontrol.family_bake_animated() == {"FINISHED"}
    assert ob.animation_data.action == d.action
    assert d.family_schedule_json == "" and d.family_message.startswith("reached")
    solved = families.family(ob).solve(d.family_speed, tolerance=d.family_accuracy or None)
    assert d.family_reached == pytest.approx(solved.value, abs=1e-6)  # a float32 property
    assert matches_motion(d.action, ob, solved.trials, ob.posecontrol.horizon, prefix="pose.")


def test_keys_on_the_users_action_are_carried_into_the_design_action(luxo_family):
    ob = luxo_family
    d = ob.posecontrol.design
    user = ob.posecontrol.results[0].action
    assert ob.animation_data.action == user and d.action is None  # no slider moved yet
    lo, hi = d.family_low, d.family_high
    with blend.suspended():
        d.family_speed = lo + 0.3 * (hi - lo)
        ob.keyframe_insert(PATH, frame=1)
        d.family_speed = lo + 0.7 * (hi - lo)
        ob.keyframe_insert(PATH, frame=20)
    mine = [tuple(k.co) for k in _value_fcurve(user).keyframe_points]

    assert bpy.ops.posecontrol.family_bake_animated() == {"FINISHED"}
    assert ob.animation_data.action == d.action != user
    carried = _value_fcurve(d.action)
    assert [tuple(k.co) for k in carried.keyframe_points] == pytest.approx(mine)
    assert [k.interpolation for k in carried.keyframe_points] == [
        k.interpolation for k in _value_fcurve(user).keyframe_points]
    assert [tuple(k.co) for k in _value_fcurve(user).keyframe_points] == mine  # left as it was
    report = json.loads(d.family_schedule_json)
    assert len({v["target"] for v in report["schedule"]}) > 1  # a Bezier ramp: it speeds up
    reached = [v["target"] for v in report["schedule"]]
    assert reached[-1] > reached[0]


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
