"""The creature's side of an armature: each bone's ground contact and the fall rules
round-trip between the bones and the creature, and the Bone panel's lines say what the rig
makes of a bone."""

from __future__ import annotations

import math

import pytest
from blenderkit import HOPPER, draw_rig, roll_bone

from posecontrol.blender.creature import describe_bone
from posecontrol.blender.creatures import build_armature
from posecontrol.blender.rig import read_rig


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


def test_bone_panel_lines_name_the_hinge_range_and_ground(blank):
    ob = draw_rig(HOPPER)
    roll_bone(ob, "leg.L", (0, -1, 0))
    pb = ob.pose.bones["leg.L"]
    pb.use_ik_limit_z, pb.ik_min_z, pb.ik_max_z = True, math.radians(-30), math.radians(60)
    lines = [line for _, line in describe_bone(ob, "leg.L")]
    assert lines[0] == "Hinge: the bone's Z axis (negated); limit it in Local Space"
    assert lines[1] == "Range: -60° to 30°"
    assert lines[2] == "Touching the ground is a fall (clear of it at rest)"
    shin = [line for _, line in describe_bone(ob, "shin.R")]
    assert "no bone axis" in shin[0] and "roll" in shin[0]  # default roll: no hinge axis
    assert shin[1] == "Range: -90° to 90° (default: no limit set)"
    assert shin[2] == "May touch the ground (touches it at rest)"
    assert describe_bone(ob, "body")[0][1].startswith("Root link")
    pb.use_ik_limit_x = True  # a broken rig: the panel says why
    icon, line = describe_bone(ob, "body")[0]
    assert icon == "ERROR" and "'leg.L'" in line
