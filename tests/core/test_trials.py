"""Batched trials: equal to a plain mj_step loop, frame semantics, falls, divergence."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from testkit import absurd_head

from posecontrol.core import graph as g
from posecontrol.core.creature import DEFAULT_FALL_TURN, Creature, Link, resting_contacts
from posecontrol.core.creatures import bundled, luxo
from posecontrol.core.mjcf import build_model
from posecontrol.core.objectives import DIVERGED_SCORE, Objective
from posecontrol.core.synthesis import divergence_fields
from posecontrol.core.trials import Simulator, diagnose_divergence, fallen_frames, first_fall


def plain_loop(cm, init, ctrl):
    """The reference: a fresh MjData per trial, one mj_step per control row."""
    m = cm.model
    nbatch, nstep, _ = ctrl.shape
    qpos = np.empty((nbatch, nstep, m.nq))
    qvel = np.empty((nbatch, nstep, m.nv))
    sensors = np.empty((nbatch, nstep, m.nsensordata))
    after = np.empty((nbatch, m.nq))
    for b in range(nbatch):
        d = mujoco.MjData(m)
        mujoco.mj_setState(m, d, init, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for k in range(nstep):
            qpos[b, k], qvel[b, k] = d.qpos, d.qvel
            d.ctrl[:] = ctrl[b, k]
            mujoco.mj_step(m, d)
            sensors[b, k] = d.sensordata
        after[b] = d.qpos
    return qpos, qvel, sensors, after


def sensor(cm, name):
    m = cm.model
    s = m.sensor(name)
    return slice(m.sensor_adr[s.id], m.sensor_adr[s.id] + m.sensor_dim[s.id])


@pytest.mark.parametrize("name", ["luxo", "walker"])
def test_batched_trials_equal_a_plain_mj_step_loop(name, rng):
    cm = build_model(bundled(name))
    ranges = cm.creature.joint_ranges
    nstep = 150
    # Three different controllers: random poses held for random stretches.
    ctrl = np.repeat(rng.uniform(ranges[:, 0], ranges[:, 1], size=(3, nstep // 10, cm.model.nu)),
                     10, axis=1)
    with Simulator(cm, threads=2) as sim:
        trials = sim.run(ctrl)
        init = sim.initial_state
    qpos, qvel, sensors, _ = plain_loop(cm, init, ctrl)
    assert not np.array_equal(qpos[0], qpos[1])  # the controllers really differ
    np.testing.assert_array_equal(trials.qpos, qpos)
    np.testing.assert_array_equal(trials.qvel, qvel)
    np.testing.assert_array_equal(trials.com, sensors[..., sensor(cm, "com")])
    for i, link in enumerate(cm.creature.links):
        np.testing.assert_array_equal(trials.endpoints[:, :, i, 0],
                                      sensors[..., sensor(cm, f"{link.name}_head_pos")])
        np.testing.assert_array_equal(trials.endpoints[:, :, i, 1],
                                      sensors[..., sensor(cm, f"{link.name}_tail_pos")])
    for j, joint in enumerate(cm.creature.joint_names):
        np.testing.assert_array_equal(trials.torque[..., j],
                                      sensors[..., sensor(cm, f"{joint}_torque")][..., 0])
    assert trials.qpos.shape == (3, nstep, cm.model.nq)
    assert not trials.diverged.any()


def test_threads_do_not_change_results(rng):
    cm = build_model(bundled("luxo"))
    ranges = cm.creature.joint_ranges
    ctrl = rng.uniform(ranges[:, 0], ranges[:, 1], size=(5, 120, cm.model.nu))
    with Simulator(cm, threads=1) as one, Simulator(cm, threads=2) as two:
        a, b = one.run(ctrl), two.run(ctrl)
        c = two.run(ctrl[::-1])  # another order in the batch: each trial is independent
    for field in ("qpos", "qvel", "com", "torque", "fell", "fall_frame", "energy"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        np.testing.assert_array_equal(getattr(a, field), getattr(c, field)[::-1], err_msg=field)


def test_frame_k_is_the_state_step_k_starts_from(rng):
    cm = build_model(bundled("luxo"))
    ranges = cm.creature.joint_ranges
    ctrl = rng.uniform(ranges[:, 0], ranges[:, 1], size=(2, 60, cm.model.nu))
    with Simulator(cm, threads=1) as sim:
        trials = sim.run(ctrl)
        init = sim.initial_state
        dt = sim.dt
        # Frame 0 is the initial state, with its own sensors.
        d = mujoco.MjData(cm.model)
        mujoco.mj_setState(cm.model, d, init, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(cm.model, d)
        np.testing.assert_array_equal(trials.qpos[:, 0], np.tile(d.qpos, (2, 1)))
        np.testing.assert_allclose(trials.com[:, 0], np.tile(d.subtree_com[1], (2, 1)),
                                   atol=1e-12)
        np.testing.assert_allclose(trials.times, np.arange(60) * dt)
        np.testing.assert_array_equal(trials.ctrl, ctrl)
        # Frame k+1 is the state after step k: a shorter run ends where the longer one is.
        shorter = sim.run(ctrl[:, :31])
    _, _, _, after = plain_loop(cm, init, ctrl[:, :30])
    np.testing.assert_array_equal(trials.qpos[:, 30], after)
    np.testing.assert_array_equal(shorter.qpos, trials.qpos[:, :31])


def test_graph_schedule_becomes_the_controls():
    creature = bundled("luxo")
    cm = build_model(creature)
    poses = {"A": (0.2, -0.4, 0.1), "B": (-0.3, 0.5, -0.2)}
    graph = g.cyclic(creature.joint_names, ["A", "B"], [0.1, 0.2], poses)
    with Simulator(cm, threads=1) as sim:
        ctrl = sim.controls([graph], 1.0)
        trials = sim.run_graphs([graph], 1.0)
    assert ctrl.shape == (1, sim.frame_count(1.0), 3)
    times = np.arange(ctrl.shape[1]) * sim.dt
    np.testing.assert_array_equal(ctrl[0], graph.targets(times))
    np.testing.assert_array_equal(trials.ctrl, ctrl)
    with Simulator(cm, threads=1) as sim, pytest.raises(ValueError, match="joints"):
        sim.controls([g.cyclic(("a", "b", "c"), ["A"], 1.0)], 1.0)


def test_energy_is_actuator_work(rng):
    cm = build_model(bundled("luxo"))
    ranges = cm.creature.joint_ranges
    ctrl = rng.uniform(ranges[:, 0], ranges[:, 1], size=(2, 100, cm.model.nu))
    ctrl[1] = 0.0  # holding the rest pose costs next to nothing
    with Simulator(cm, threads=1) as sim:
        trials = sim.run(ctrl)
    work = np.abs(trials.torque * trials.qvel[..., 3:]).sum(axis=(1, 2)) * sim.dt
    np.testing.assert_allclose(trials.energy, work)
    assert trials.energy[0] > 10 * trials.energy[1] >= 0


def test_standing_still_is_no_fall_and_lying_down_is():
    creature = bundled("luxo")
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        nstep = sim.frame_count(1.0)
        rest = sim.run(np.zeros((1, nstep, cm.model.nu)))
        on_side = Simulator(cm, threads=1, initial_state=cm.initial_state(pitch=1.5))
        with on_side:
            lying = on_side.run(np.zeros((1, nstep, cm.model.nu)))
    assert not rest.fell[0] and rest.fall_frame[0] == nstep
    assert rest.touching[0, :, 0].all()  # the base rests on the ground throughout
    assert lying.fell[0] and lying.fall_frame[0] < 10
    assert not lying.diverged[0]


# -- divergence ------------------------------------------------------------------------

def test_absurd_gain_diverges_and_is_scored_not_raised(small_creature):
    creature = small_creature(kp=1e9, kd=0.0, torque_limit=1e12, armature=0.0)
    cm = build_model(creature)
    with Simulator(cm, threads=2) as sim:
        nstep = sim.frame_count(0.5)
        ctrl = np.zeros((2, nstep, 1))
        ctrl[1] = 0.9
        trials = sim.run(ctrl)
    assert trials.diverged.all()
    assert trials.fell.all()  # a failed trial never counts as standing
    assert np.all(np.isfinite(trials.energy))
    for obj in (Objective("distance"), Objective("speed"), Objective("stop"),
                Objective("uprightness"), Objective("distance", falls="ignore")):
        np.testing.assert_array_equal(obj.score(trials, cm.ground_allowed), DIVERGED_SCORE)


@pytest.mark.parametrize("speed", [1e6, np.nan, np.inf])
def test_bad_initial_velocity_diverges(small_creature, speed):
    cm = build_model(small_creature())
    init = cm.initial_state()
    init[cm.qvel_slice.start] = speed  # root x velocity
    with Simulator(cm, threads=1, initial_state=init) as sim:
        nstep = sim.frame_count(0.2)
        trials = sim.run(np.zeros((2, nstep, 1)))
    assert trials.diverged.all()
    np.testing.assert_array_equal(
        Objective("distance").score(trials, cm.ground_allowed), DIVERGED_SCORE)


def test_one_diverging_trial_leaves_the_others_alone():
    """In one batch, a controller that blows up (a NaN target) is flagged alone."""
    cm = build_model(bundled("luxo"))
    with Simulator(cm, threads=2) as sim:
        nstep = sim.frame_count(0.5)
        ctrl = np.zeros((4, nstep, cm.model.nu))
        ctrl[2, 40:, 1] = np.nan
        trials = sim.run(ctrl)
    np.testing.assert_array_equal(trials.diverged, [False, False, True, False])
    scores = Objective("distance").score(trials, cm.ground_allowed)
    assert scores[2] == DIVERGED_SCORE
    assert np.all(scores[[0, 1, 3]] > DIVERGED_SCORE)
    np.testing.assert_array_equal(trials.qpos[0], trials.qpos[3])


# -- falls -------------------------------------------------------------------------------

def inchworm(**rules) -> Creature:
    """A hand-drawn rig like the issue's: four segments lying flat, every one on the ground
    at rest (so a rig marks every one as allowed to touch), no fall rules of its own."""
    gains = {"joint_range": (-1.5, 1.5), "kp": 20.0, "kd": 0.5, "torque_limit": 10.0,
             "armature": 0.002}
    xs = [0.0, 0.15, 0.30, 0.45, 0.60]
    links = [Link("seg0", None, (xs[0], 0.03), (xs[1], 0.03), 0.03, 0.3,
                  ground_contact_allowed=True)]
    for i in range(1, 4):
        links.append(Link(f"seg{i}", f"seg{i - 1}", (xs[i], 0.03), (xs[i + 1], 0.03), 0.03,
                          0.3, ground_contact_allowed=True, **gains))
    return Creature("inchworm", tuple(links), **rules)


def tossed(cm, spin: float, height: float = 1.5):
    """A start state in the air, the root spinning at ``spin`` rad/s: a somersault."""
    state = cm.initial_state()
    m = cm.model
    state[cm.qpos_slice][m.jnt_qposadr[m.joint("root_z").id]] += height
    state[cm.qvel_slice][m.jnt_dofadr[m.joint("root_pitch").id]] = spin
    return state


def run_still(creature: Creature, seconds: float, state=None):
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        ctrl = np.zeros((1, sim.frame_count(seconds), cm.model.nu))
        return cm, sim.run(ctrl, state)


def test_a_rig_where_every_link_may_touch_still_falls_when_it_cartwheels():
    worm = inchworm()
    assert resting_contacts(worm) == ("seg0", "seg1", "seg2", "seg3")
    assert worm.fall_turn == DEFAULT_FALL_TURN and worm.fall_pitch is None
    cm = build_model(worm)
    _, trials = run_still(worm, 1.0, tossed(cm, spin=8.0))
    turned = np.abs(trials.root[0, :, 2] - trials.root[0, 0, 2])
    assert turned.max() > math.pi  # it went over
    assert trials.fell[0]
    fall = trials.fall_frame[0]
    # The fall is the moment it turned past a quarter turn, not later when it landed.
    assert turned[fall] > DEFAULT_FALL_TURN >= turned[fall - 1]


def test_tilt_is_an_orientation_and_the_turn_counts_every_revolution():
    pitch = np.linspace(0.0, 2 * math.pi, 101)[None, :]  # one full flip, upright at the end
    no_contact = np.zeros((1, 101, 4), dtype=bool)
    height = np.ones((1, 101))
    tilt_only = replace(luxo(), fall_turn=None)  # fall_pitch 1 rad
    down = fallen_frames(tilt_only, pitch, no_contact, height)[0]
    assert down[50] and not down[0] and not down[-1]  # upside down mid-flip, upright after
    down = fallen_frames(luxo(), pitch, no_contact, height)[0]
    assert down[-1]  # the turn rule: a flip is a fall even though it lands upright
    assert down[np.argmax(pitch[0] > DEFAULT_FALL_TURN):].all()


def test_a_get_up_must_hold_inside_the_trial():
    """Up for the whole hold is a get-up; up only in the last moments of the horizon is not
    (search flung the walker upright at the very end when the hold could run past it)."""
    down = np.ones((3, 20), dtype=bool)
    down[0, 12:] = False  # up for the last 8 frames, a full hold of 5
    down[1, 17:] = False  # up for the last 3 frames only
    down[2, 5:12] = False  # up for 7 frames, then down again
    fell, fall_frame = first_fall(down, hold_frames=5)
    assert fell.tolist() == [False, True, True]
    assert fall_frame.tolist() == [20, 0, 12]


def reaching_arm(allowed: bool) -> Creature:
    """A base on the ground and an arm that can bend down far enough to touch it."""
    return Creature("reacher", (
        Link("base", None, (-0.25, 0.03), (0.25, 0.03), 0.03, 3.0,
             ground_contact_allowed=True),
        Link("arm", "base", (0.0, 0.06), (0.0, 0.36), 0.02, 0.2, joint_range=(-2.2, 2.2),
             kp=30.0, kd=0.6, torque_limit=10.0, armature=0.002,
             ground_contact_allowed=allowed),
    ))


@pytest.mark.parametrize("allowed", [False, True])
def test_a_link_that_does_not_rest_on_the_ground_touching_it_is_a_fall(allowed):
    creature = reaching_arm(allowed)
    assert resting_contacts(creature) == ("base",)
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        ctrl = np.full((1, sim.frame_count(1.5), 1), 2.2)  # swing the arm down to the ground
        trials = sim.run(ctrl)
    arm_touched = trials.touching[0, :, 1]
    assert arm_touched.any()
    assert trials.fell[0] != allowed
    if not allowed:
        assert trials.fall_frame[0] == np.argmax(arm_touched)


# -- divergence named --------------------------------------------------------------------

def test_a_diverged_simulation_names_the_joint_that_blew_up():
    creature = absurd_head(luxo())
    cm = build_model(creature)
    with Simulator(cm, threads=1) as sim:
        # Holding still is enough: the spring overshoots the head's sag under gravity.
        trials = sim.run(np.zeros((1, sim.frame_count(1.0), cm.model.nu)))
    assert trials.diverged[0]
    diagnosis = diagnose_divergence(trials, cm)
    assert diagnosis["joint"] == "head" and diagnosis["stiffest_actuator"] == "head"
    assert diagnosis["at_s"] < 0.1
    assert "head" in diagnosis["what"]
    fields = divergence_fields(trials, cm)
    assert fields["diverged"] and fields["distance_m"] is None and fields["score"] is None
    json.dumps(fields, allow_nan=False)


def test_a_nan_desired_angle_is_named_by_its_actuator_and_time():
    cm = build_model(luxo())
    with Simulator(cm, threads=1) as sim:
        ctrl = np.zeros((1, sim.frame_count(1.0), cm.model.nu))
        ctrl[0, 100:, 1] = np.nan
        trials = sim.run(ctrl)
    assert trials.diverged[0] and trials.fell[0]
    diagnosis = diagnose_divergence(trials, cm)
    assert diagnosis["kind"] == "ctrl" and diagnosis["joint"] == "upper_arm"
    assert diagnosis["at_s"] == pytest.approx(100 * cm.model.opt.timestep)
    assert "upper_arm" in diagnosis["what"]


def test_a_calm_lamp_is_not_diverged():
    cm, trials = run_still(luxo(), 1.0)
    assert not trials.diverged[0] and diagnose_divergence(trials, cm) is None
