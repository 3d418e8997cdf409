import math

import bpy
import pytest
from blenderkit import HOPPER, draw_rig

from posecontrol.blender.rig import RigError, read_rig
from posecontrol.core.creature import build_model
from posecontrol.core.creatures import BUNDLED


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_rig_reads_back_as_the_core_creature(blank, name):
    assert bpy.ops.posecontrol.add_creature(creature=name) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob.type == "ARMATURE" and ob.posecontrol.states
    got, want = read_rig(ob).creature, BUNDLED[name]()
    # exactly the core's creature, so a rig synthesizes what the recipe would
    assert got == want
    # a skin to render, a ground and a camera that follows the root
    skins = [o for o in bpy.data.objects if o.parent is ob and o.type == "MESH"]
    assert len(skins) == len(want.links)
    assert "posecontrol ground" in bpy.data.objects
    cam = bpy.context.scene.camera
    assert cam.constraints[0].target is ob


def test_hand_drawn_rig_gets_working_defaults(blank):
    ob = draw_rig(HOPPER)
    rig = read_rig(ob)
    c = rig.creature
    assert c.joint_names == ("leg_L", "shin_L", "leg_R", "shin_R")
    assert all(ch.mode == "QUATERNION" for ch in rig.channels)  # default roll
    feet = {link.name for link in c.links if link.ground_contact_allowed}
    assert feet == {"shin_L", "shin_R"}
    for link in c.actuated:
        assert link.kp > 0 and link.torque_limit > 0 and link.mass > 0
        assert link.joint_range == pytest.approx((-math.pi / 2, math.pi / 2))
    build_model(c)  # MuJoCo accepts it


def test_limit_rotation_and_ik_limits_set_joint_ranges(blank):
    ob = draw_rig(HOPPER)
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in ob.data.edit_bones:
        eb.align_roll((0, -1, 0))  # local Z = -y: hinge angle = -euler z
    bpy.ops.object.mode_set(mode="OBJECT")
    con = ob.pose.bones["leg.L"].constraints.new("LIMIT_ROTATION")
    con.owner_space = "LOCAL"
    con.use_limit_z, con.min_z, con.max_z = True, -0.5, 1.0
    pb = ob.pose.bones["shin.R"]
    pb.use_ik_limit_z, pb.ik_min_z, pb.ik_max_z = True, -2.0, 0.25
    c = read_rig(ob).creature
    assert c.link("leg_L").joint_range == pytest.approx((-1.0, 0.5))
    assert c.link("shin_R").joint_range == pytest.approx((-0.25, 2.0))


def _bad(mutate):
    ob = draw_rig(HOPPER)
    mutate(ob)
    with pytest.raises(RigError) as err:
        read_rig(ob)
    return str(err.value)


def test_bad_rigs_name_the_bone_and_the_problem(blank):
    empty = bpy.data.objects.new("empty_rig", bpy.data.armatures.new("empty_rig"))
    bpy.context.scene.collection.objects.link(empty)
    with pytest.raises(RigError, match="no bones"):
        read_rig(empty)

    def out_of_plane(ob):
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        ob.data.edit_bones["shin.R"].tail.y = 0.2
        bpy.ops.object.mode_set(mode="OBJECT")
    assert "'shin.R' leaves the x/z plane" in _bad(out_of_plane)

    def too_short(ob):
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        eb = ob.data.edit_bones["shin.L"]
        eb.tail = eb.head + type(eb.head)((1e-4, 0, 0))
        bpy.ops.object.mode_set(mode="OBJECT")
    assert "'shin.L' is too short" in _bad(too_short)

    def two_roots(ob):
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        ob.data.edit_bones["leg.R"].parent = None
        bpy.ops.object.mode_set(mode="OBJECT")
    message = _bad(two_roots)
    assert "several root bones" in message and "leg.R" in message

    def ik_constraint(ob):
        ob.pose.bones["shin.L"].constraints.new("IK")
    assert "'shin.L'" in _bad(ik_constraint) and "not supported" in _bad(ik_constraint)

    def world_space_limit(ob):
        con = ob.pose.bones["leg.L"].constraints.new("LIMIT_ROTATION")
        con.use_limit_x = True
    assert "'leg.L'" in _bad(world_space_limit) and "roll" in _bad(world_space_limit)

    def range_without_rest(ob):
        pb = ob.pose.bones["leg.R"]
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode="EDIT")
        ob.data.edit_bones["leg.R"].align_roll((0, 1, 0))
        bpy.ops.object.mode_set(mode="OBJECT")
        pb.use_ik_limit_z, pb.ik_min_z, pb.ik_max_z = True, 0.0, 0.0
    assert "'leg.R'" in _bad(range_without_rest)
