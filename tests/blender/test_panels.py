"""The panels as a user reads them: the creature box and the Bone panel show and edit the
fall rules, and each result's lines and list icon say how its gait check went or where its
simulation diverged (in the rig's bone names)."""

import types

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, TUMBLE, TUMBLE_S, draw_rig, hopper_with_poses, keys, synthesize_now

from posecontrol.blender import panels, synthesis
from posecontrol.blender.recipes import read_request


class Layout:
    """Stands in for a panel's layout: records its labels as (text, icon) and the settings it
    shows; rows, columns and boxes record into the same lists."""

    def __init__(self, labels=None, props=None, operators=None):
        self.labels = [] if labels is None else labels
        self.props = [] if props is None else props
        self.operators = [] if operators is None else operators  # (idname, text)

    def label(self, text="", icon="NONE"):
        self.labels.append((text, icon))

    def prop(self, data, name, **_kw):
        self.props.append((data, name))

    def panel(self, idname, default_closed=False):
        return self._nested(), self._nested()  # drawn open

    def operator(self, idname, text="", **_kw):
        self.operators.append((idname, text))
        return types.SimpleNamespace()  # its properties, which a panel may set

    def _nested(self, *_args, **_kw):
        return Layout(self.labels, self.props, self.operators)

    def __getattr__(self, name):  # row, column, box, operator, template_list, ...
        return self._nested


def _lines(layout):
    """The layout's labels with wrapped lines (continued beside a blank icon) joined."""
    lines = []
    for text, icon in layout.labels:
        if icon == "BLANK1" and lines:
            lines[-1] = (f"{lines[-1][0]} {text}", lines[-1][1])
        else:
            lines.append((text, icon))
    return lines


def _draw(panel, ob, **context):
    layout = Layout()
    panel.draw(type("Panel", (), {"layout": layout})(),
               type("Context", (), {"active_object": ob, "object": ob, **context})())
    return layout


def test_the_creature_box_and_the_bone_panel_show_and_edit_the_fall_rules(blank):
    ob = draw_rig(HOPPER)
    box = _draw(panels.VIEW3D_PT_posecontrol, ob)
    shown = [name for _, name in box.props]
    for rule in ("fall_pitch", "fall_height", "fall_turn"):
        assert f"use_{rule}" in shown and rule in shown
    assert shown.count("ground_contact") == len(ob.data.bones)  # one switch per bone
    assert ("May touch ground: shin.L, shin.R", "NONE") in box.labels

    bones = ob.data.bones
    foot = _draw(panels.BONE_PT_posecontrol, ob, bone=bones["shin.L"])
    # The Bone panel wraps its lines to the narrow Properties editor.
    assert "May touch the ground (touches it at rest)" in " ".join(t for t, _ in foot.labels)
    body = _draw(panels.BONE_PT_posecontrol, ob, bone=bones["body"])
    assert ("Touching the ground is a fall (clear of it at rest)"
            in " ".join(t for t, _ in body.labels))
    bones["body"].posecontrol.ground_contact = "YES"
    box = _draw(panels.VIEW3D_PT_posecontrol, ob)
    assert ("May touch ground: body, shin.L, shin.R", "NONE") in box.labels


def test_result_entry_and_panel_lines_for_a_passing_and_a_failing_gait(blank):
    standing = hopper_with_poses([(0.0, 0.0, 0.0, 0.0)] * 2)
    passed, level, message = synthesize_now(standing)
    assert passed.gait_outcome == "PASSED" and passed.trusted and not passed.warnings
    assert passed.schedule_text == ""  # a cycle has no searched copies to place
    assert level == "INFO" and "gait check: stays up for 2× horizon ✓" in message
    lines = panels.result_lines(passed)
    assert lines[0][0].startswith("Score ") and lines[0][0].endswith(" m")
    assert ("Gait check: stays up for 2× horizon ✓", "CHECKMARK") in lines
    assert all(icon != "ERROR" for _, icon in lines)

    assert ("Gait check: stays up for 2× horizon ✓", "CHECKMARK") in _lines(_draw(
        panels.VIEW3D_PT_posecontrol_synthesize, standing))

    tumbling = hopper_with_poses(TUMBLE, duration=TUMBLE_S)
    failed, _, _ = synthesize_now(tumbling)
    assert failed.gait_outcome == "FAILED" and failed.fell
    assert "fails the gait check" in failed.warnings
    assert failed.gait_text.startswith(f"falls at {failed.gait_fell_at:.1f} s: ")
    text = f"Gait check: {failed.gait_text}"
    assert (text, "ERROR") in panels.result_lines(failed)
    assert len(panels.result_lines(failed)) == 2  # the warning is that line, not said twice
    # drawn: in the result box, and the list marks the result
    assert (text, "ERROR") in _lines(_draw(panels.VIEW3D_PT_posecontrol_synthesize, tumbling))
    row = Layout()
    panels.POSECONTROL_UL_results.draw_item(None, bpy.context, row, None, failed, 0, None, "")
    assert row.labels[0] == (failed.name, "ERROR")
    panels.POSECONTROL_UL_results.draw_item(None, bpy.context, row, None, passed, 0, None, "")
    assert row.labels[3] == (passed.name, "CHECKMARK")

    # a one-off motion has no gait to check, and says so
    tumbling.posecontrol.topology = "linear"
    once, _, message = synthesize_now(tumbling)
    assert once.gait_outcome == "NONE" and "gait check" not in message
    assert ("No gait check: a one-off motion", "INFO") in panels.result_lines(once)


def test_a_result_searched_with_neighbours_says_how_many_of_them_fall(blank):
    hopper = hopper_with_poses([(0.0, 0.0, 0.0, 0.0)] * 2)
    s = hopper.posecontrol
    s.neighbours, s.neighbour_noise = 3, 0.2
    job = synthesis.Job(read_request(hopper))
    job.run()
    synthesis.apply_job(bpy.context, job)
    fell = job.synthesis.summary["neighbours"]["fell"]
    text = f"{fell} of 3 fall, each parameter moved 20 % of its range"
    result = s.results[-1]
    assert result.neighbours_text == text
    assert (f"Neighbours: {text}", "INFO") in panels.result_lines(result)
    s.neighbours = 0
    alone, _, _ = synthesize_now(hopper)
    assert not any(line.startswith("Neighbours") for line, _ in panels.result_lines(alone))


def test_a_blend_checked_result_says_how_its_blends_went(blank):
    # The drawn hopper's stand, unwound: searched as given (no trials), its blends with the
    # cycle are all the same motion, so they stand but their distance cannot grow along them.
    standing = hopper_with_poses([(0.0, 0.0, 0.0, 0.0)] * 2)
    s = standing.posecontrol
    s.unwind_cycles, s.unwind_searched, s.blend_check = 3, "A@2 B@2", "distance"
    result, _, message = synthesize_now(standing)
    text = "17 blends stand, distance not monotone (rho 0.00, needs 0.9)"
    assert result.blend_text == text and not result.blend_passed
    assert f"blend check: {text}" in message
    lines = panels.result_lines(result)
    assert (f"Blend check: {text}", "ERROR") in lines
    assert "fails the blend check" in result.warnings
    assert not any("fails the blend check" in line for line, _ in lines)  # said once
    # where in the motion to look for what the search made of the chain: A@2, one 0.6-s turn in
    assert ("Searched states begin at 0.60 s of 1.50 s", "TIME") in lines
    result.blend_text, result.blend_passed = "17 blends stand, leap monotone (rho 1.00) ✓", True
    assert ("Blend check: 17 blends stand, leap monotone (rho 1.00) ✓", "CHECKMARK") in _lines(
        _draw(panels.VIEW3D_PT_posecontrol_synthesize, standing))
    s.blend_check = "none"
    unchecked, _, message = synthesize_now(standing)
    assert unchecked.blend_text == "" and "blend check" not in message
    assert not any(line.startswith("Blend check") for line, _ in panels.result_lines(unchecked))
    s.unwind_run_up = 1.0  # a turn more in front, and the horizon grows by it
    run_up, _, _ = synthesize_now(standing)
    assert ("Searched states begin at 1.20 s of 2.10 s", "TIME") in panels.result_lines(run_up)


def test_a_diverged_synthesis_names_the_bone_and_shows_no_distance(blank):
    ob = hopper_with_poses([(0.0, 0.0, 0.0, 0.0)] * 2)
    absurd = ob.data.bones["shin.L"].posecontrol
    absurd.use_gains, absurd.kp, absurd.kd, absurd.torque_limit = True, 1e9, 0.0, 1e9
    result, level, message = synthesize_now(ob)
    assert result.diverged and not result.trusted and result.gait_outcome == "DIVERGED"
    assert "shin.L" in result.divergence  # the bone as the user named it, not link shin_L
    assert level == "WARNING" and "diverged at" in message and "shin.L" in message
    assert " m in " not in message  # never a distance
    lines = panels.result_lines(result)
    assert lines[0][1] == "ERROR" and lines[0][0].startswith("Diverged at")
    assert lines[1][1] == "ERROR" and lines[1][0].startswith("Gait check: diverges at")
    assert len(lines) == 2  # the core's two warnings are those lines
    assert not any(text.startswith("Score") for text, _ in lines)
    row = Layout()
    panels.POSECONTROL_UL_results.draw_item(None, bpy.context, row, None, result, 0, None, "")
    assert row.labels == [(result.name, "ERROR"), ("diverged", "NONE")]
    # what was baked is the motion before it blew up: no NaN keys
    baked = keys(result.action)
    assert baked and all(np.isfinite(k).all() for k in baked.values())
    assert bpy.ops.posecontrol.rebake() == {"FINISHED"}
    assert all(np.isfinite(k).all() for k in keys(result.action).values())


def test_a_result_that_sinks_offers_the_timestep_that_would_not(blank):
    """The drawn hopper's 60-trial gait (seed 3) strikes the ground at 3.5 m/s and sinks 13 mm
    at the default 4-ms step: its result box says so and offers the timestep it suggests,
    and synthesized again at that step the gait stays within 5 mm of the ground."""
    ob = draw_rig(HOPPER)
    for _ in range(2):
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    s = ob.posecontrol
    for state in s.states:
        state.duration = 0.25
    s.random_trials, s.local_trials, s.horizon, s.threads, s.seed = 40, 20, 2.0, 1, 3
    assert not bpy.ops.posecontrol.use_suggested_timestep.poll()  # no result yet
    sinking, _, _ = synthesize_now(ob)
    suggested = sinking.suggested_timestep
    assert 0.0 < suggested < s.timestep
    assert any(text.startswith("Contacts sink up to") and icon == "ERROR"
               for text, icon in panels.result_lines(sinking))
    button = ("posecontrol.use_suggested_timestep", f"Use {1000 * suggested:g}-ms Timestep")
    assert button in _draw(panels.VIEW3D_PT_posecontrol_synthesize, ob).operators
    assert bpy.ops.posecontrol.use_suggested_timestep() == {"FINISHED"}
    assert s.timestep == pytest.approx(suggested)

    followed, _, _ = synthesize_now(ob)
    assert followed.suggested_timestep == 0.0 and "sink" not in followed.warnings
    assert not followed.fell and followed.gait_outcome == "PASSED"
    assert not bpy.ops.posecontrol.use_suggested_timestep.poll()
    assert not any(name == button[0]
                   for name, _ in _draw(panels.VIEW3D_PT_posecontrol_synthesize, ob).operators)


def test_every_recipe_setting_is_in_the_panels(blank):
    # A setting stored on the armature but drawn nowhere is one the user cannot see or edit.
    from posecontrol.blender.graph import GraphSettings
    from posecontrol.blender.recipes import RecipeSettings

    bpy.ops.posecontrol.add_creature(creature="luxo")
    ob = bpy.context.active_object
    drawn = {name for panel in (panels.VIEW3D_PT_posecontrol_graph,
                                panels.VIEW3D_PT_posecontrol_objective)
             for _, name in _draw(panel, ob).props}
    settings = set(RecipeSettings.__annotations__) | set(GraphSettings.__annotations__)
    # the states are the list, the active one its cursor
    assert settings - drawn == {"states", "active_state"}
