"""Bakes that behave like Blender's own: each bone's rotation mode, the replaced action
stashed, cycles, frame ranges, and a rig that stays where the user put it."""

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, draw_rig

from posecontrol.blender import bake, poselib
from posecontrol.blender.controller import stored_controller
from posecontrol.blender.recipes import read_request
from posecontrol.blender.rig import read_rig
from posecontrol.core.controller import simulate_controller

MODES = {"leg.L": "QUATERNION", "shin.L": "AXIS_ANGLE", "leg.R": "ZXY", "shin.R": "XYZ"}


def _hopper(name="hopper", bones=HOPPER, *, horizon=0.8):
    ob = draw_rig(bones, name)
    s = ob.posecontrol
    s.horizon, s.threads = horizon, 1
    for _ in "AB":
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}  # the rest pose, twice
        s.states[-1].duration = 0.2
    return ob


def _values(action, path):
    return {fc.array_index: fc for fc in poselib.fcurves(action) if fc.data_path == path}


def test_bones_keep_their_rotation_mode_and_keys_evaluate_to_the_core(blank):
    ob = _hopper()
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    for bone in ("leg.L", "shin.L", "leg.R"):  # roll: local Z along -y, a Z hinge
        ob.data.edit_bones[bone].align_roll((0, -1, 0))
    bpy.ops.object.mode_set(mode="OBJECT")  # shin.R keeps its default roll: no bone axis
    for bone, mode in MODES.items():
        ob.pose.bones[bone].rotation_mode = mode
    scene = bpy.context.scene
    scene.render.fps = 25  # frames on simulation steps

    assert bpy.ops.posecontrol.synthesize(trials=6) == {"FINISHED"}
    assert {b: ob.pose.bones[b].rotation_mode for b in MODES} == MODES  # nothing switched
    action = ob.posecontrol.results[0].action
    trials = simulate_controller(stored_controller(ob.posecontrol.results[0]))
    at = bake.frame_times(trials.times[-1], 25)
    want = bake.sample(trials.times, trials.qpos[0], at)
    rig = read_rig(ob)
    frames = scene.frame_start + np.arange(len(at))
    prop = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}
    for channel in rig.joint_channels:
        mode = MODES[channel.bone]
        assert channel.rotation_path.endswith(prop.get(mode, "rotation_euler"))
        curves = _values(action, channel.rotation_path)
        # one Euler channel where the hinge is a bone axis; all of them where it is not
        assert len(curves) == {"QUATERNION": 4, "AXIS_ANGLE": 4}.get(
            mode, 1 if channel.hinge_axis else 3)
    # the evaluated pose (Blender reading the keys in each mode) is the core's trajectory
    got = []
    for f in frames:
        scene.frame_set(int(f))
        got.append(poselib.current_pose(ob, rig))
    np.testing.assert_allclose(got, want[:, 3:], atol=1e-5)
    # and Blender poses the bones so: the evaluated tails are where MuJoCo put them
    for i in (0, len(at) // 2, len(at) - 1):
        scene.frame_set(int(frames[i]))
        ends = trials.endpoints[0, i * 10]
        for k, link in enumerate(rig.creature.links):
            pb = ob.pose.bones[rig.channel(link.name).bone]
            np.testing.assert_allclose([pb.tail.x, pb.tail.z - rig.ground],
                                       ends[k, 1, [0, 2]], atol=2e-4)


def test_the_replaced_action_is_stashed_on_a_muted_track_once(blank):
    ob = _hopper()
    rig = read_rig(ob)
    mine = bpy.data.actions.new("my hop")
    poselib.write_pose(ob, rig, "unused", [0.0] * 4)  # an asset in the file, untouched
    ad = ob.animation_data_create()
    ad.action = mine
    times = np.arange(101) * 0.004
    qpos = np.zeros((len(times), 7))
    qpos[:, 3] = 0.5 * np.sin(10 * times)
    first = bake.bake(ob, rig, times, qpos, scene=bpy.context.scene, name="bake one")
    second = bake.bake(ob, rig, times, qpos, scene=bpy.context.scene, name="bake two")
    assert ad.action is second
    tracks = {strip.action: track for track in ad.nla_tracks for strip in track.strips}
    assert set(tracks) == {mine, first}  # each replaced action once, nothing lost
    assert all(t.mute and t.name == "[Action Stash]" for t in tracks.values())
    bake.bake(ob, rig, times, qpos, scene=bpy.context.scene, name="bake three")
    ad.action = mine
    bake.bake(ob, rig, times, qpos, scene=bpy.context.scene, name="bake four")
    assert sum(strip.action is mine for t in ad.nla_tracks for strip in t.strips) == 1


def test_a_gait_bakes_as_one_cycling_period_from_a_chosen_frame(blank):
    ob = _hopper(horizon=1.0)
    s = ob.posecontrol
    s.use_cycle, s.use_start_frame, s.start_frame, s.set_frame_range = True, True, 37, True
    scene = bpy.context.scene
    scene.render.fps = 24  # a 0.4 s period is 9.6 frames: the cycle closes between frames
    options = bake.BakeOptions.read(s, read_request(ob).recipe.graph)
    assert options == bake.BakeOptions(start=37.0, period=pytest.approx(0.4),
                                       set_frame_range=True)
    graph = read_request(ob).recipe.graph
    assert bake.cycle_note(s, graph, 0.3).startswith("; the horizon is shorter than one period")

    assert bpy.ops.posecontrol.synthesize(trials=6) == {"FINISHED"}
    result = s.results[0]
    trials = simulate_controller(stored_controller(result))
    rig = read_rig(ob)
    for fc in poselib.fcurves(result.action):
        (cycles,) = [m for m in fc.modifiers if m.type == "CYCLES"]
        offset = fc.data_path == rig.root.location_path
        assert cycles.mode_after == ("REPEAT_OFFSET" if offset else "REPEAT")
        start, end = fc.keyframe_points[0].co.x, fc.keyframe_points[-1].co.x
        assert (start, end) == pytest.approx((37.0, 37.0 + 0.4 * 24))
    assert (scene.frame_start, scene.frame_end) == (37, 47)
    # the keys are the last whole period of the motion (0.4 to 0.8 s), and the cycle
    # goes on: a period later every joint is where it was, the root one stride further
    at = np.array([0.4, 0.4 + 5 / 24, 0.8])  # key times: no interpolation between frames
    want = bake.sample(trials.times, trials.qpos[0], at)
    for k, (t, angles) in enumerate(zip(at - 0.4, want[:, 3:])):
        later = (0.0, 0.4) if k == 1 else (0.0,)  # mid-period: the same a period on
        for f in (37 + 24 * (t + dt) for dt in later):
            scene.frame_set(int(f), subframe=f - int(f))
            got = poselib.current_pose(ob, rig)
            np.testing.assert_allclose(got, angles, atol=1e-5, err_msg=f"frame {f}")
    stride = want[2, 0] - want[0, 0]  # m the root moved forward in the period

    def root_x(frame: float) -> float:
        scene.frame_set(int(frame), subframe=frame - int(frame))
        return ob.pose.bones["body"].head.x

    start = root_x(37)
    assert root_x(37 + 9.6) - start == pytest.approx(stride, abs=1e-5)
    assert root_x(37 + 2 * 9.6) - start == pytest.approx(2 * stride, abs=1e-5)


def test_a_plain_bake_starts_on_the_chosen_frame_and_sets_the_range(blank):
    ob = _hopper()
    rig = read_rig(ob)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end, scene.render.fps = 1, 250, 25
    times = np.arange(101) * 0.004
    qpos = np.zeros((len(times), 7))
    action = bake.bake(ob, rig, times, qpos, scene=scene, name="plain",
                       options=bake.BakeOptions(start=101))
    frames = {fc.keyframe_points[0].co.x for fc in poselib.fcurves(action)}
    lasts = {fc.keyframe_points[-1].co.x for fc in poselib.fcurves(action)}
    assert frames == {101.0} and lasts == {111.0}  # 0.4 s at 25 fps
    assert (scene.frame_start, scene.frame_end) == (1, 250)  # the range is left alone
    bake.bake(ob, rig, times, qpos, scene=scene, name="ranged",
              options=bake.BakeOptions(start=101, set_frame_range=True))
    assert (scene.frame_start, scene.frame_end) == (101, 111)


def _halved(bones):
    return [(n, p, tuple(v / 2 for v in h), tuple(v / 2 for v in t)) for n, p, h, t in bones]


def test_a_moved_rig_gives_the_same_motion_in_its_own_frame(blank):
    at_origin = _hopper("origin")
    placed = _hopper("placed", _halved(HOPPER))
    placed.location, placed.rotation_euler = (3.0, -1.0, 0.7), (0.0, 0.0, 0.6)
    placed.scale = (2.0, 2.0, 2.0)
    bpy.context.view_layer.update()
    scene = bpy.context.scene
    scene.render.fps = 25
    for ob in (at_origin, placed):
        bpy.context.view_layer.objects.active = ob
        assert bpy.ops.posecontrol.synthesize(trials=6) == {"FINISHED"}
    controllers = [stored_controller(ob.posecontrol.results[0])
                   for ob in (at_origin, placed)]
    a, b = (simulate_controller(c) for c in controllers)
    np.testing.assert_allclose(a.qpos, b.qpos, atol=1e-6)  # the same simulation

    to_own = placed.matrix_world.inverted()
    for frame in (1, 6, 11, 21):
        scene.frame_set(frame)
        for name in ("body", "shin.L", "shin.R"):
            want = at_origin.matrix_world @ at_origin.pose.bones[name].tail
            world = placed.matrix_world @ placed.pose.bones[name].tail
            # world -> the placed rig's frame (its units are half a metre)
            np.testing.assert_allclose(2 * (to_own @ world), want, atol=1e-5)
