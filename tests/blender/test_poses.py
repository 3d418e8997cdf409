"""Pose-library entries as the graph's states: any pose asset reads as the hinge angles that
were posed, a pose that is not one is refused naming the bone, a missing asset names the
state, and scenes (the Add menu's, `run --blend`'s) hold their recipe's graph."""

import json
import math
from pathlib import Path

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, draw_rig
from mathutils import Quaternion
from testkit import REPO

from posecontrol.blender import cli as blender_cli
from posecontrol.blender import poselib
from posecontrol.blender.graph import graph_from_settings
from posecontrol.blender.recipes import read_request
from posecontrol.blender.rig import read_rig
from posecontrol.core import recipes
from posecontrol.core.graph import GraphError
from posecontrol.core.synthesis import run_recipe

RECIPES = {"walker": "walker_walk.toml", "luxo": "luxo_hop.toml",
           "cheetah": "cheetah_bound.toml"}
ANGLES = {"walker": (-0.4, 0.7, -0.3, 0.2, 0.5, -0.25), "drawn": (0.3, 0.6, -0.45, 0.4)}


def _pose_about_hinges(ob, angles, mode: str) -> None:
    """Turn each joint bone about its hinge by ``angles`` (rad), stored in rotation ``mode``
    as an animator's rotate tool would (any Euler order, quaternion or axis-angle)."""
    rig = read_rig(ob)
    for channel, angle in zip(rig.joint_channels, angles):
        pbone = ob.pose.bones[channel.bone]
        pbone.rotation_mode = mode
        q = Quaternion(channel.hinge, angle)
        if mode == "QUATERNION":
            pbone.rotation_quaternion = q
        elif mode == "AXIS_ANGLE":
            axis, turn = q.to_axis_angle()
            pbone.rotation_axis_angle = (turn, *axis)
        else:
            pbone.rotation_euler = q.to_euler(mode)


def _create_pose_asset(ob, name: str):
    """Blender's own Create Pose Asset (pose library), all bones selected, in pose mode."""
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="POSE")
    for pbone in ob.pose.bones:
        if hasattr(pbone, "select"):  # 5.x
            pbone.select = True
        else:
            pbone.bone.select = True
    assert bpy.ops.poselib.create_pose_asset(
        pose_name=name, asset_library_reference="LOCAL") == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    return bpy.data.actions[name]


def _rolled_hopper():
    """The hand-drawn hopper with every bone rolled 40 degrees: no bone axis is the hinge."""
    ob = draw_rig(HOPPER)
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in ob.data.edit_bones:
        eb.roll = math.radians(40.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


@pytest.mark.parametrize("rig_kind, mode", [
    ("walker", "QUATERNION"),  # the Add menu's walker, its bones switched to quaternions
    ("drawn", "ZXY"),
    ("drawn", "AXIS_ANGLE"),
    ("drawn", "QUATERNION"),
])
def test_pose_library_assets_read_as_the_angles_posed(blank, rig_kind, mode):
    if rig_kind == "walker":
        bpy.ops.posecontrol.add_creature(creature="walker")
        ob = bpy.context.active_object
    else:
        ob = _rolled_hopper()
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    angles = ANGLES[rig_kind]
    _pose_about_hinges(ob, angles, mode)
    asset = _create_pose_asset(ob, "my pose")
    assert asset.asset_data is not None
    rig = read_rig(ob)
    np.testing.assert_allclose(poselib.read_pose(ob, rig, asset), angles, atol=1e-5)

    # picked as a state's pose, it is what synthesis searches from and what Show Pose shows
    s = ob.posecontrol
    s.states[0].pose = asset
    graph = graph_from_settings(s, rig)
    np.testing.assert_allclose(graph.states[0].pose, angles, atol=1e-5)
    for pbone in ob.pose.bones:  # back to rest in whatever mode
        pbone.rotation_quaternion, pbone.rotation_euler = (1, 0, 0, 0), (0, 0, 0)
        pbone.rotation_axis_angle = (0, 0, 1, 0)
    s.active_state = 0
    assert bpy.ops.posecontrol.state_apply() == {"FINISHED"}
    np.testing.assert_allclose(poselib.current_pose(ob, rig), angles, atol=1e-5)


def test_a_pose_off_the_hinge_is_refused_naming_the_bone(blank):
    bpy.ops.posecontrol.add_creature(creature="walker")
    ob = bpy.context.active_object
    rig = read_rig(ob)
    _pose_about_hinges(ob, ANGLES["walker"], "QUATERNION")
    shin = ob.pose.bones["shin_r"]
    shin.rotation_quaternion = shin.rotation_quaternion @ Quaternion((0, 1, 0), 0.3)  # twist
    asset = _create_pose_asset(ob, "twisted")
    with pytest.raises(poselib.PoseError, match=r"bone 'shin_r' is rotated 17\.2"):
        poselib.read_pose(ob, rig, asset)

    s = ob.posecontrol
    s.states[2].pose = asset
    with pytest.raises(GraphError, match=r"state 'C': pose asset 'twisted': bone 'shin_r'"):
        read_request(ob)
    with pytest.raises(RuntimeError, match=r"state 'C': .* bone 'shin_r'"):
        bpy.ops.posecontrol.synthesize(trials=4)  # the error reaches the user as a report
    assert not len(s.results)
    s.active_state = 2
    before = [tuple(pb.matrix_basis.col[0]) for pb in ob.pose.bones]
    with pytest.raises(RuntimeError, match=r"bone 'shin_r'"):
        bpy.ops.posecontrol.state_apply()
    assert [tuple(pb.matrix_basis.col[0]) for pb in ob.pose.bones] == before
    # and the current pose cannot become a state either
    with pytest.raises(RuntimeError, match=r"the current pose of 'walker': bone 'shin_r'"):
        bpy.ops.posecontrol.state_add()
    assert len(s.states) == 4


def test_an_asset_of_another_armature_is_refused(blank):
    bpy.ops.posecontrol.add_creature(creature="walker")
    walker = bpy.context.active_object
    hopper = draw_rig(HOPPER)
    assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    walker.posecontrol.states[0].pose = hopper.posecontrol.states[0].pose
    with pytest.raises(GraphError, match=r"state 'A': .* none of the joint bones of 'walker'"):
        read_request(walker)


def test_a_state_whose_asset_was_deleted_is_an_error_naming_it(blank):
    bpy.ops.posecontrol.add_creature(creature="walker")
    ob = bpy.context.active_object
    s = ob.posecontrol
    bpy.data.actions.remove(s.states[1].pose)
    with pytest.raises(GraphError, match=r"state 'B' has no pose asset"):
        read_request(ob)
    with pytest.raises(RuntimeError, match=r"state 'B' has no pose asset"):
        bpy.ops.posecontrol.synthesize(trials=4)
    assert not len(s.results)
    s.active_state = 1
    with pytest.raises(RuntimeError, match=r"state 'B' has no pose asset"):
        bpy.ops.posecontrol.state_apply()


@pytest.mark.parametrize("creature", ["walker", "luxo", "cheetah"])
def test_a_fresh_add_menu_creature_holds_its_recipes_graph(blank, creature):
    assert bpy.ops.posecontrol.add_creature(creature=creature) == {"FINISHED"}
    ob = bpy.context.active_object
    recipe = recipes.load(REPO / "examples" / RECIPES[creature])
    got = read_request(ob).recipe
    assert got.graph.states == recipe.graph.states  # names, poses from the pose assets
    assert got.graph.start == recipe.graph.start and got.graph.topology == "cyclic"
    # durations as a float property holds them: a period of 0.6 s split in three is
    # 0.19999999999999998 in the recipe and 0.2 here
    assert [(a.source, a.target, a.modifiable) for a in got.graph.arcs] == [
        (a.source, a.target, a.modifiable) for a in recipe.graph.arcs]
    assert [a.duration for a in got.graph.arcs] == pytest.approx(
        [a.duration for a in recipe.graph.arcs], rel=1e-7)
    assert got.objective == recipe.objective
    assert got.search == recipe.search and got.horizon == recipe.horizon
    assert got.validate_gait == recipe.validate_gait and got.creature == recipe.creature
    assert all(state.pose.asset_data is not None for state in ob.posecontrol.states)


def test_synthesize_on_a_fresh_walker_is_the_recipes_run(blank):
    bpy.ops.posecontrol.add_creature(creature="walker")
    ob = bpy.context.active_object
    ob.posecontrol.threads = 1
    assert bpy.ops.posecontrol.synthesize(trials=8) == {"FINISHED"}
    result = ob.posecontrol.results[0]
    run = run_recipe(recipes.load(REPO / "examples" / "walker_walk.toml"), trials=8, threads=1)
    assert (result.score, result.distance) == pytest.approx(
        (run.summary["score"], run.summary["distance_m"]), rel=1e-6)
    assert result.distance > 0.3  # the sketch steps forward; from rest poses it falls


def test_synthesize_on_a_fresh_luxo_is_the_recipes_run_despite_single_precision(blank):
    """The Luxo's 0.6-s period splits into durations that Blender holds only to float32; at the
    recipe's own budget the search meets durations on the step grid, where that used to tell."""
    bpy.ops.posecontrol.add_creature(creature="luxo")
    ob = bpy.context.active_object
    ob.posecontrol.threads = 1
    assert bpy.ops.posecontrol.synthesize(trials=500) == {"FINISHED"}
    result = ob.posecontrol.results[0]
    run = run_recipe(recipes.load(REPO / "examples" / "luxo_hop.toml"), trials=500, threads=1)
    assert (result.score, result.distance) == pytest.approx(
        (run.summary["score"], run.summary["distance_m"]), rel=1e-6)


@pytest.mark.parametrize("recipe_file", ["walker_walk.toml", "walker_recover.toml",
                                         "walker_walk_from_timing.toml", "luxo_hop.toml"])
def test_run_blend_then_synthesizing_the_saved_scene_reproduces_it(blank, tmp_path, capsys,
                                                                    recipe_file):
    out = tmp_path / "run"
    assert blender_cli.command([
        "run", str(REPO / "examples" / recipe_file), "--out", str(out), "--trials", "8",
        "--seed", "3", "--threads", "1", "--blend"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])

    bpy.ops.wm.open_mainfile(filepath=first["blend"])
    ob = bpy.data.objects[first["armature"]]
    recipe = recipes.load(REPO / "examples" / recipe_file)
    rig = read_rig(ob)
    for item, state in zip(ob.posecontrol.states, recipe.graph.states, strict=True):
        assert item.pose is not None and item.pose.asset_data is not None
        np.testing.assert_allclose(poselib.read_pose(ob, rig, item.pose), state.pose,
                                   atol=1e-6)
    stored = read_request(ob).recipe
    assert stored.objective == recipe.objective
    ranges = rig.creature.joint_ranges
    assert (stored.graph.parameter_space(ranges).names
            == recipe.graph.parameter_space(ranges).names)  # mirrored, fixed timing: the same
    start = stored.start
    assert start.pitch == recipe.start.pitch
    np.testing.assert_array_equal(start.joint_vector(rig.creature),
                                  recipe.start.joint_vector(rig.creature))
    assert ob.posecontrol.seed == 3

    again = tmp_path / "again.blend"
    assert blender_cli.command(["bake", first["blend"], "--armature", first["armature"],
                                "--threads", "1", "--out", str(again)]) == 0
    second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("score", "distance_m", "fell", "trials", "seed"):
        assert second[key] == pytest.approx(first[key], rel=1e-9), key
    assert Path(second["blend"]) == again.resolve()
