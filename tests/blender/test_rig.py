import math

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, draw_rig, roll_bone

from posecontrol.blender import rig as rig_module
from posecontrol.blender.rig import RigError, read_rig
from posecontrol.core import graph
from posecontrol.core.creatures import BUNDLED
from posecontrol.core.measurements import penetration
from posecontrol.core.mjcf import build_model
from posecontrol.core.trials import Simulator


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


# A kangaroo drawn in front view: it rests on its tail and its foot, whose light bone hangs
# on a stiff automatic joint (kd sized for the whole body it lifts).
KANGAROO = [
    ("body", None, (0.0, 0, 0.45), (0.35, 0, 0.6)),
    ("head", "body", (0.35, 0, 0.6), (0.5, 0, 0.7)),
    ("tail", "body", (0.0, 0, 0.45), (-0.45, 0, 0.03)),
    ("thigh", "body", (0.1, 0, 0.45), (0.2, 0, 0.28)),
    ("shin", "thigh", (0.2, 0, 0.28), (0.05, 0, 0.1)),
    ("foot", "shin", (0.05, 0, 0.1), (0.25, 0, 0.02)),
]


def _sinks_mm(ob) -> np.ndarray:
    """The deepest sink (mm) of each of 40 random two-state gaits (seeded) that stays up."""
    creature = read_rig(ob).creature
    ranges = 0.5 * creature.joint_ranges
    rng = np.random.default_rng(7)
    gaits = [graph.cyclic(creature.joint_names, ["A", "B"], 0.5,
                          {name: list(rng.uniform(ranges[:, 0], ranges[:, 1]))
                           for name in ("A", "B")}) for _ in range(40)]
    with Simulator(build_model(creature), threads=1) as sim:
        trials = sim.run_graphs(gaits, 3.0)
    radii = np.array([link.radius for link in creature.links])
    return 1000 * penetration(trials, radii)[~trials.fell]


def test_a_drawn_rigs_light_foot_does_not_punch_through_the_ground(blank, monkeypatch):
    ob = draw_rig(KANGAROO, "kangaroo")
    ob.data.bones["foot"].posecontrol.ground_contact = "YES"
    sinks = _sinks_mm(ob)
    assert len(sinks) >= 8  # enough of them stand to judge by
    # 2026-12-24: median 4.8 mm, the deepest 7.0, of the 11 standing
    assert np.median(sinks) < 5.0 and sinks.max() < 10.0
    # the automatic rotor inertia is what holds it: without it the same gaits sank the foot
    # 27 mm (median), 34 at the deepest
    monkeypatch.setattr(rig_module, "ROTOR_STEPS", 0.0)
    assert np.median(_sinks_mm(ob)) > 20.0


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


def test_a_limit_outside_local_space_is_refused_with_the_fix(blank):
    ob = draw_rig(HOPPER)
    roll_bone(ob, "leg.L", (0, -1, 0))  # local Z along -y: the hinge is Z
    con = ob.pose.bones["leg.L"].constraints.new("LIMIT_ROTATION")  # World Space, as added
    con.use_limit_z, con.min_z, con.max_z = True, -0.5, 1.0
    with pytest.raises(RigError) as err:
        read_rig(ob)
    message = str(err.value)
    assert "'leg.L'" in message and "World Space" in message
    assert "set its Owner space to Local Space" in message and "limiting Z" in message
    con.owner_space = "LOCAL"  # the fix the message names
    assert read_rig(ob).creature.link("leg_L").joint_range == pytest.approx((-1.0, 0.5))


def test_a_limit_on_a_non_hinge_axis_is_refused_naming_the_hinge(blank):
    ob = draw_rig(HOPPER)
    roll_bone(ob, "shin.L", (1, 0, 0))  # a bone hanging down: local X along -y, the hinge
    roll_bone(ob, "leg.R", (0, -1, 0))  # local Z along -y
    rig = read_rig(ob)
    assert rig.channel("shin_L").hinge_axis == "X"
    assert rig.channel("leg_R").hinge_axis == "Z"

    con = ob.pose.bones["shin.L"].constraints.new("LIMIT_ROTATION")
    con.owner_space = "LOCAL"
    con.use_limit_z, con.min_z, con.max_z = True, -0.5, 1.0  # the legs' axis, not the shin's
    with pytest.raises(RigError) as err:
        read_rig(ob)
    message = str(err.value)
    assert "'shin.L'" in message and "limits Z" in message
    assert "its hinge is its X axis; limit X instead" in message
    con.use_limit_z, con.use_limit_x, con.min_x, con.max_x = False, True, -0.5, 1.0
    assert read_rig(ob).creature.link("shin_L").joint_range == pytest.approx((-1.0, 0.5))

    pb = ob.pose.bones["leg.R"]
    pb.use_ik_limit_x = True  # IK limits on the wrong axis too
    with pytest.raises(RigError, match="'leg.R'.*IK limits are on X.*hinge is its Z axis"):
        read_rig(ob)


def _halved(bones):
    return [(n, p, tuple(v / 2 for v in h), tuple(v / 2 for v in t)) for n, p, h, t in bones]


def test_a_moved_turned_scaled_rig_is_the_same_creature(blank):
    at_origin = read_rig(draw_rig(HOPPER, "origin"))
    ob = draw_rig(_halved(HOPPER), "placed")
    ob.location = (3.0, -1.0, 0.7)
    ob.rotation_euler = (0.0, 0.0, 0.6)
    ob.scale = (2.0, 2.0, 2.0)
    bpy.context.view_layer.update()
    placed = read_rig(ob)
    assert placed.scale == pytest.approx(2.0)
    # the creature is simulated at its size in the scene: the rig drawn at full size
    for a, b in zip(at_origin.creature.links, placed.creature.links):
        assert a.name == b.name and a.parent == b.parent
        assert a.head == pytest.approx(b.head) and a.tail == pytest.approx(b.tail)
        assert a.radius == pytest.approx(b.radius) and a.mass == pytest.approx(b.mass)
        assert a.kp == pytest.approx(b.kp) and a.joint_range == pytest.approx(b.joint_range)
        assert a.ground_contact_allowed == b.ground_contact_allowed
    # the ground: the rest floor, in each rig's own units
    assert placed.ground * 2 == pytest.approx(at_origin.ground)

    ob.rotation_euler = (0.2, 0.0, 0.6)
    bpy.context.view_layer.update()
    with pytest.raises(RigError, match="'placed' is tilted"):
        read_rig(ob)
    ob.rotation_euler, ob.scale = (0.0, 0.0, 0.6), (2.0, 1.0, 2.0)
    bpy.context.view_layer.update()
    with pytest.raises(RigError, match="uniform.*Ctrl A > Scale"):
        read_rig(ob)


def test_a_chosen_ground_object_is_the_ground(blank):
    ob = draw_rig(_halved(HOPPER), "placed")
    ob.location, ob.scale = (0.0, 0.0, 0.7), (2.0, 2.0, 2.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.1))  # top at z = 0.6
    ob.posecontrol.ground_object = bpy.context.active_object
    bpy.context.view_layer.update()
    assert read_rig(ob).ground == pytest.approx((0.6 - 0.7) / 2)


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
