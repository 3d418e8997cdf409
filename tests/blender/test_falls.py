"""Fall rules on a rig, the gait check on every cyclic result, divergence named (issue 7),
as a user meets them: the creature box and the bones' settings, the result entry, its panel
lines and the operator's report."""

import math

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, draw_rig, keys

from posecontrol.blender import panels, synthesis
from posecontrol.blender.controller import stored_controller
from posecontrol.blender.creatures import build_armature
from posecontrol.blender.poselib import apply_pose
from posecontrol.blender.recipes import read_request
from posecontrol.blender.rig import RigError, read_rig
from posecontrol.core.controller import simulate_controller

# Two kicks that tumble the hopper head over heels (three turns in 3 s; found by trying 300
# random two-state graphs with tools at hand, not tuned against these tests).
TUMBLE = ((-1.53, -0.05, -1.0, 1.48), (1.25, 1.45, 0.33, 0.05))
TUMBLE_S = 0.43  # s per state


def _hopper(poses, duration=0.3, horizon=1.5):
    """The hand-drawn hopper with a cyclic graph of ``poses`` that synthesis keeps as drawn
    (no trials): what the gait check and the fall rules see is exactly that motion."""
    ob = draw_rig(HOPPER)
    rig = read_rig(ob)
    for pose in poses:
        apply_pose(ob, rig, pose)
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    s = ob.posecontrol
    for state in s.states:
        state.duration = duration
    s.random_trials = s.local_trials = 0
    s.horizon, s.threads = horizon, 1
    return ob


class Layout:
    """Stands in for a panel's layout: records its labels as (text, icon) and the settings it
    shows; rows, columns and boxes record into the same lists."""

    def __init__(self, labels=None, props=None):
        self.labels = [] if labels is None else labels
        self.props = [] if props is None else props

    def label(self, text="", icon="NONE"):
        self.labels.append((text, icon))

    def prop(self, data, name, **_kw):
        self.props.append((data, name))

    def panel(self, idname, default_closed=False):
        return self._nested(), self._nested()  # drawn open

    def _nested(self, *_args, **_kw):
        return Layout(self.labels, self.props)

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


def _synthesize(ob):
    """Synthesize as the operator does; (result entry, report level, report line)."""
    job = synthesis.Job(read_request(ob))
    job.run()
    assert job.error is None
    status, level, message = synthesis.apply_job(bpy.context, job)
    assert status == "FINISHED"
    return ob.posecontrol.results[-1], level, message


def _turn(result) -> float:
    """How far (rad) the result's root turned from its start, in the core's simulation."""
    pitch = simulate_controller(stored_controller(result)).qpos[0, :, 2]
    return float(np.max(np.abs(pitch - pitch[0])))


def test_a_hand_drawn_rig_that_cartwheels_has_fallen_by_default(blank):
    ob = _hopper(TUMBLE, duration=TUMBLE_S)
    for bone in ob.data.bones:  # every link may touch the ground: only turning can fall
        bone.posecontrol.ground_contact = "YES"
    assert read_rig(ob).creature.fall_turn == pytest.approx(math.pi / 2)

    tumbled, level, message = _synthesize(ob)
    assert _turn(tumbled) > 2 * math.pi  # it really goes head over heels
    assert tumbled.fell and tumbled.gait_outcome == "FAILED" and not tumbled.trusted
    assert 0 < tumbled.gait_fell_at < 1.0 and tumbled.gait_text.startswith("falls at")
    assert level == "WARNING" and "do not trust" in message and "falls at" in message

    # the same motion with the rule off is no fall: the turn was the reason
    ob.posecontrol.use_fall_turn = False
    assert read_rig(ob).creature.fall_turn is None
    spun, _, _ = _synthesize(ob)
    assert not spun.fell and _turn(spun) > 2 * math.pi

    # an objective that asks the root to turn (getting up) turns the rule off too
    ob.posecontrol.use_fall_turn, ob.posecontrol.objective = True, "uprightness"
    getting_up, _, _ = _synthesize(ob)
    assert not getting_up.fell


def test_may_touch_ground_round_trips_between_bones_and_the_creature(blank):
    ob = draw_rig(HOPPER)
    feet = {link.name for link in read_rig(ob).creature.links if link.ground_contact_allowed}
    assert feet == {"shin_L", "shin_R"}  # "At Rest": the links resting on the ground
    bones = ob.data.bones
    bones["body"].posecontrol.ground_contact = "YES"
    bones["shin.R"].posecontrol.ground_contact = "NO"
    s = ob.posecontrol
    s.use_fall_pitch, s.fall_pitch = True, math.radians(60)
    s.fall_turn = math.radians(135)
    creature = read_rig(ob).creature
    assert creature.fall_rules == {
        "fall_pitch": pytest.approx(math.pi / 3), "fall_height": None,
        "fall_turn": pytest.approx(3 * math.pi / 4),
        "ground_contact_allowed": ["body", "shin_L"]}

    # and back: an armature built from that creature reads with the same rules
    again = build_armature(creature, name="again", skin=False)
    assert read_rig(again).creature.fall_rules == creature.fall_rules
    assert again.data.bones["leg_L"].posecontrol.ground_contact == "NO"
    s.use_fall_turn = False
    built = build_armature(read_rig(ob).creature, name="no turn", skin=False)
    assert not built.posecontrol.use_fall_turn and read_rig(built).creature.fall_turn is None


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


def test_fall_rules_refuse_values_that_are_no_angle(blank):
    ob = draw_rig(HOPPER)
    s = ob.posecontrol
    s.fall_turn = -1.0  # the UI's bounds: a positive angle
    assert s.fall_turn > 0
    s.fall_turn = float("nan")  # Python can still set NaN; reading the rig refuses it
    with pytest.raises(RigError, match="Fall Turn must be a positive number"):
        read_rig(ob)
    s.use_fall_turn = False  # a rule that is off is not read
    assert read_rig(ob).creature.fall_turn is None


def test_result_entry_and_panel_lines_for_a_passing_and_a_failing_gait(blank):
    standing = _hopper([(0.0, 0.0, 0.0, 0.0)] * 2)
    passed, level, message = _synthesize(standing)
    assert passed.gait_outcome == "PASSED" and passed.trusted and not passed.warnings
    assert level == "INFO" and "gait check: stays up for 2× horizon ✓" in message
    lines = panels.result_lines(passed)
    assert lines[0][0].startswith("Score ") and lines[0][0].endswith(" m")
    assert ("Gait check: stays up for 2× horizon ✓", "CHECKMARK") in lines
    assert all(icon != "ERROR" for _, icon in lines)

    assert ("Gait check: stays up for 2× horizon ✓", "CHECKMARK") in _lines(_draw(
        panels.VIEW3D_PT_posecontrol_synthesize, standing))

    tumbling = _hopper(TUMBLE, duration=TUMBLE_S)
    failed, _, _ = _synthesize(tumbling)
    assert failed.gait_outcome == "FAILED" and failed.fell
    assert "fails the gait check" in failed.warnings
    text = f"Gait check: falls at {failed.gait_fell_at:.1f} s"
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
    once, _, message = _synthesize(tumbling)
    assert once.gait_outcome == "NONE" and "gait check" not in message
    assert ("No gait check: a one-off motion", "INFO") in panels.result_lines(once)


def test_a_diverged_synthesis_names_the_bone_and_shows_no_distance(blank):
    ob = _hopper([(0.0, 0.0, 0.0, 0.0)] * 2)
    absurd = ob.data.bones["shin.L"].posecontrol
    absurd.use_gains, absurd.kp, absurd.kd, absurd.torque_limit = True, 1e9, 0.0, 1e9
    result, level, message = _synthesize(ob)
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
