import json
import math

import bpy
import numpy as np
import pytest
from blenderkit import HOPPER, TUMBLE, TUMBLE_S, draw_rig, hopper_with_poses, keys, synthesize_now

from posecontrol.blender import background, bake, poselib, synthesis
from posecontrol.blender.controller import stored_controller
from posecontrol.blender.recipes import Request, read_request
from posecontrol.blender.rig import read_rig
from posecontrol.core.controller import Controller, simulate_controller


def _walker(horizon=0.6):
    bpy.ops.posecontrol.add_creature(creature="walker")
    ob = bpy.context.active_object
    ob.posecontrol.horizon = horizon
    ob.posecontrol.threads = 1
    return ob


def test_pose_assets_round_trip_euler_and_quaternion(blank):
    rng = np.random.default_rng(0)
    for ob in (_walker(), draw_rig(HOPPER)):
        rig = read_rig(ob)
        ranges = rig.creature.joint_ranges
        angles = rng.uniform(ranges[:, 0], ranges[:, 1])
        action = poselib.write_pose(ob, rig, f"{ob.name} test pose", angles)
        assert action.asset_data is not None  # a pose-library entry
        np.testing.assert_allclose(poselib.read_pose(ob, rig, action), angles, atol=1e-6)
        poselib.apply_pose(ob, rig, angles)
        np.testing.assert_allclose(poselib.current_pose(ob, rig), angles, atol=1e-6)


def test_add_state_from_current_pose(blank):
    ob = draw_rig(HOPPER)
    rig = read_rig(ob)
    poselib.apply_pose(ob, rig, (0.3, 0.6, -0.2, 0.4))
    assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    states = ob.posecontrol.states
    assert [s.name for s in states] == ["A", "B"]
    np.testing.assert_allclose(poselib.read_pose(ob, rig, states[0].pose),
                               (0.3, 0.6, -0.2, 0.4), atol=1e-6)
    assert bpy.ops.posecontrol.state_move(direction="UP") == {"FINISHED"}
    assert [s.name for s in states] == ["B", "A"]


def test_synthesize_in_background_end_to_end(blank):
    ob = _walker()
    rig = read_rig(ob)
    # the user's own pose asset for state A and the user's own action
    mine = poselib.write_pose(ob, rig, "my pose A", [0.1, 0.2, 0.0, -0.3, 0.4, 0.0])
    ob.posecontrol.states[0].pose = mine
    before = keys(mine)
    user_action = bpy.data.actions.new("my walk")
    ob.animation_data_create().action = user_action

    assert bpy.ops.posecontrol.synthesize(trials=20) == {"FINISHED"}
    s = ob.posecontrol
    assert len(s.results) == 1
    result = s.results[0]
    after = keys(mine)
    assert after.keys() == before.keys() and all(
        np.array_equal(after[k], before[k]) for k in before)
    assert s.states[0].pose is mine  # never overwritten
    # the user's action is stashed on a muted NLA track, as Blender's own Stash does
    stashed = [t for t in ob.animation_data.nla_tracks
               if any(strip.action is user_action for strip in t.strips)]
    assert len(stashed) == 1 and stashed[0].mute and stashed[0].name == "[Action Stash]"
    assert ob.animation_data.action is result.action is not user_action
    synthesized = [a for a in bpy.data.actions if "(synthesized 1)" in a.name]
    assert len(synthesized) == 4 and all(a.asset_data is not None for a in synthesized)

    controller = Controller.from_dict(json.loads(result.controller.as_string()))
    assert controller.creature == rig.creature
    # the stored controller re-simulates to the poses stored as new assets
    by_state = {st.name: st.pose for st in controller.graph.states}
    for action in synthesized:
        state = action.name.split()[1]
        np.testing.assert_allclose(poselib.read_pose(ob, rig, action), by_state[state],
                                   atol=1e-6)

    # and re-bakes to the same keys, deterministically
    assert bpy.ops.posecontrol.rebake() == {"FINISHED"}
    again = s.results[0].action
    assert again is not ob.posecontrol.results[0].controller
    first = keys(bpy.data.actions["walker posecontrol 1"])
    assert keys(again).keys() == first.keys()
    for key in first:
        np.testing.assert_allclose(keys(again)[key], first[key], atol=1e-6)


@pytest.mark.parametrize("fps", [25, 24])
def test_bake_parity_with_the_core_trajectory(blank, fps):
    ob = _walker(horizon=1.0)
    scene = bpy.context.scene
    scene.render.fps = fps
    scene.frame_start = 10
    assert bpy.ops.posecontrol.synthesize(trials=8) == {"FINISHED"}
    result = ob.posecontrol.results[0]
    controller = stored_controller(result)
    trials = simulate_controller(controller)
    rig = read_rig(ob)
    at = bake.frame_times(controller.horizon, fps)
    want = bake.sample(trials.times, trials.qpos[0], at)
    step = round(1 / fps / controller.timestep)
    if fps == 25:  # 40 ms frames land on the walker's 2 ms steps: no interpolation at all
        np.testing.assert_array_equal(want, trials.qpos[0][::step])
    curves = {(fc.data_path, fc.array_index): fc for fc in poselib.fcurves(result.action)}
    frames = scene.frame_start + np.arange(len(at))
    for j, channel in enumerate(rig.joint_channels):
        fc = curves[(channel.rotation_path, channel.axis)]
        got = [channel.sign * fc.evaluate(f) for f in frames]
        np.testing.assert_allclose(got, want[:, 3 + j], atol=1e-5)
    # the evaluated pose puts every bone where MuJoCo put its link (root motion included)
    root_fc = curves[(rig.root.location_path, 0)]
    assert len(root_fc.keyframe_points) == len(at)
    for i in (0, len(at) // 2, len(at) - 1):
        scene.frame_set(int(frames[i]))
        if fps == 25:
            ends = trials.endpoints[0, i * step]
            for k, link in enumerate(rig.creature.links):
                pb = ob.pose.bones[rig.channel(link.name).bone]
                np.testing.assert_allclose([pb.head.x, pb.head.z], ends[k, 0, [0, 2]],
                                           atol=2e-4)
                np.testing.assert_allclose([pb.tail.x, pb.tail.z], ends[k, 1, [0, 2]],
                                           atol=2e-4)


def test_bake_of_a_quaternion_rig_matches_mujoco(blank):
    ob = draw_rig(HOPPER)
    s = ob.posecontrol
    s.horizon, s.threads = 0.4, 1
    bpy.context.scene.render.fps = 25  # frames on simulation steps
    for _ in "AB":
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}  # the rest pose, twice
        s.states[-1].duration = 0.2
    assert bpy.ops.posecontrol.synthesize(trials=6) == {"FINISHED"}
    controller = stored_controller(s.results[0])
    trials = simulate_controller(controller)
    rig = read_rig(ob)
    scene = bpy.context.scene
    for i in (0, 5, 10):
        scene.frame_set(scene.frame_start + i)
        ends = trials.endpoints[0, i * 10]
        for k, link in enumerate(rig.creature.links):
            pb = ob.pose.bones[rig.channel(link.name).bone]
            # the simulation's ground is the rig's rest floor, ``rig.ground`` in the armature
            np.testing.assert_allclose([pb.tail.x, pb.tail.z - rig.ground],
                                       ends[k, 1, [0, 2]], atol=2e-4)


def test_bake_writes_keys_in_bulk_quickly(blank):
    import time

    ob = _walker()
    rig = read_rig(ob)
    bpy.context.scene.render.fps = 25
    times = np.arange(3001) * 0.004
    qpos = np.zeros((len(times), 9))
    qpos[:, 3:] = np.sin(times)[:, None]
    started = time.perf_counter()
    action = bake.bake(ob, rig, times, qpos, scene=bpy.context.scene, name="bulk")
    elapsed = time.perf_counter() - started
    assert len(next(iter(poselib.fcurves(action))).keyframe_points) == 301
    assert elapsed < 0.5, elapsed  # keyframe_insert in a loop takes seconds at this size


def test_cancel_leaves_the_scene_unchanged(blank):
    ob = _walker(horizon=2.0)
    before = (sorted(a.name for a in bpy.data.actions), sorted(t.name for t in bpy.data.texts),
              len(ob.posecontrol.results))
    job = synthesis.Job(read_request(ob, trials=4000))
    synthesis.JOBS[ob.name] = job
    job.start()
    job.cancel.set()
    job.thread.join(30)
    assert not job.running
    status, level, _ = background.finish(bpy.context, job, synthesis.apply_job)
    synthesis.JOBS.pop(ob.name)
    assert status == "CANCELLED"
    after = (sorted(a.name for a in bpy.data.actions), sorted(t.name for t in bpy.data.texts),
             len(ob.posecontrol.results))
    assert after == before and ob.animation_data is None


def test_reloading_the_file_cancels_a_running_search(blank):
    ob = _walker(horizon=2.0)
    job = synthesis.Job(read_request(ob, trials=100000))
    synthesis.JOBS[ob.name] = job
    job.start()
    bpy.ops.wm.read_homefile(app_template="")
    assert job.cancel.is_set() and not job.running and not synthesis.JOBS


def test_worker_errors_reach_the_user(blank):
    ob = _walker()
    job = synthesis.Job(read_request(ob))
    job.request = Request(ob.name, job.request.rig,
                                    job.request.recipe.__class__(**{
                                        **job.request.recipe.__dict__, "horizon": -1.0}))
    job.run()
    status, level, message = background.finish(bpy.context, job, synthesis.apply_job)
    assert status == "CANCELLED" and level == "ERROR" and "failed" in message


# -- fall rules as synthesis sees them ---------------------------------------------------

def _turn(result) -> float:
    """How far (rad) the result's root turned from its start, in the core's simulation."""
    pitch = simulate_controller(stored_controller(result)).qpos[0, :, 2]
    return float(np.max(np.abs(pitch - pitch[0])))


def test_a_fall_on_a_link_that_may_not_touch_names_it_in_the_rigs_bone_names(blank):
    # Drawn with Automatic ground contact, only the shins rest on the ground: the thigh
    # hitting it is the fall, and the result says so in the rig's own names (leg.L, not
    # leg_L), so that the animator knows which bone's Ground Contact to look at.
    ob = hopper_with_poses(TUMBLE, duration=TUMBLE_S)
    allowed = [link.name for link in read_rig(ob).creature.links if link.ground_contact_allowed]
    assert allowed == ["shin_L", "shin_R"]
    tumbled, level, message = synthesize_now(ob)
    assert tumbled.gait_outcome == "FAILED" and not tumbled.trusted
    assert tumbled.gait_text == (f"falls at {tumbled.gait_fell_at:.1f} s: leg.L touched the "
                                 f"ground (only shin.L, shin.R may)")
    assert tumbled.gait_text in tumbled.warnings and tumbled.gait_text in message
    # the thigh really is on the ground then, in the core's simulation of the result
    trials = simulate_controller(stored_controller(tumbled), horizon=2 * ob.posecontrol.horizon)
    frame = int(trials.fall_frame[0])
    assert trials.times[frame] == pytest.approx(tumbled.gait_fell_at, abs=1e-6)
    assert trials.touching[0, frame, [link.name for link in read_rig(ob).creature.links
                                      ].index("leg_L")]


def test_a_hand_drawn_rig_that_cartwheels_has_fallen_by_default(blank):
    ob = hopper_with_poses(TUMBLE, duration=TUMBLE_S)
    for bone in ob.data.bones:  # every link may touch the ground: only turning can fall
        bone.posecontrol.ground_contact = "YES"
    assert read_rig(ob).creature.fall_turn == pytest.approx(math.pi / 2)

    tumbled, level, message = synthesize_now(ob)
    assert _turn(tumbled) > 2 * math.pi  # it really goes head over heels
    assert tumbled.fell and tumbled.gait_outcome == "FAILED" and not tumbled.trusted
    assert 0 < tumbled.gait_fell_at < 1.0
    # the rule it broke, where it is edited: the turn (Fall Turn, 90° by default)
    assert tumbled.gait_text == (f"falls at {tumbled.gait_fell_at:.1f} s: the root turned more "
                                 f"than 90° from its start")
    assert level == "WARNING" and "do not trust" in message and tumbled.gait_text in message

    # the same motion with the rule off is no fall: the turn was the reason
    ob.posecontrol.use_fall_turn = False
    assert read_rig(ob).creature.fall_turn is None
    spun, _, _ = synthesize_now(ob)
    assert not spun.fell and _turn(spun) > 2 * math.pi

    # an objective that asks the root to turn (getting up) turns the rule off too
    ob.posecontrol.use_fall_turn, ob.posecontrol.objective = True, "uprightness"
    getting_up, _, _ = synthesize_now(ob)
    assert not getting_up.fell
