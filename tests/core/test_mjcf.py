"""Creatures as MJCF: every element named, limits and gains as specified, loads in MuJoCo."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from testkit import G, rod, trial_from_rest

from posecontrol.core.creatures import BUNDLED, bundled
from posecontrol.core.measurements import penetration
from posecontrol.core.mjcf import build_model, to_mjcf
from posecontrol.core.trials import Simulator

NAMED_TAGS = ("body", "joint", "geom", "site", "camera", "light", "material", "texture")
SENSOR_TAGS = ("framepos", "subtreecom", "actuatorfrc")


def test_every_mjcf_element_is_named(creature):
    root = ET.fromstring(to_mjcf(creature))
    defaults = set(root.find("default").iter())  # class defaults carry no names
    for tag in NAMED_TAGS:
        for el in set(root.iter(tag)) - defaults:
            assert el.get("name"), f"unnamed <{tag}> in {creature.name}"
    for el in root.find("actuator"):
        assert el.get("name"), f"unnamed actuator <{el.tag}>"
    for el in root.find("sensor"):
        assert el.get("name"), f"unnamed sensor <{el.tag}>"
    # ... and so is every object of the compiled model (the world body is MuJoCo's own).
    m = build_model(creature).model
    for objtype, count in [
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody), (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom), (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu), (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
    ]:
        names = [mujoco.mj_id2name(m, objtype, i) for i in range(count)]
        assert all(names), f"{objtype}: {names}"
        assert len(set(names)) == len(names), f"{objtype}: duplicate names {names}"


def test_mjcf_matches_the_spec(creature):
    cm = build_model(creature)
    m = cm.model
    assert m.nu == len(creature.actuated)
    assert [m.joint(i).name for i in range(3)] == ["root_x", "root_z", "root_pitch"]
    assert m.nq == 3 + len(creature.actuated) == m.nv
    assert m.opt.timestep == creature.timestep
    for link in creature.links:
        assert m.body(link.name).mass[0] == pytest.approx(link.mass, rel=1e-12)
        geom = m.geom(link.name)
        assert geom.size[0] == link.radius
        # The capsule spans head to tail.
        assert 2 * geom.size[1] == pytest.approx(link.length, abs=1e-9)
    for link in creature.actuated:
        joint = m.joint(link.name)
        assert joint.limited[0]
        np.testing.assert_array_equal(joint.range, link.joint_range)
        assert joint.armature[0] == link.armature
        act = m.actuator(link.name)
        assert act.trnid[0] == joint.id
        # MuJoCo's position actuator with kv: force = kp (ctrl - q) - kv qdot.
        assert act.gainprm[0] == link.kp
        np.testing.assert_array_equal(act.biasprm[:3], [0.0, -link.kp, -link.kd])
        assert act.forcelimited[0] and act.ctrllimited[0]
        np.testing.assert_array_equal(act.forcerange, [-link.torque_limit, link.torque_limit])
        np.testing.assert_array_equal(act.ctrlrange, link.joint_range)


def test_rest_pose_geometry(creature):
    """At rest (every joint 0) the sites sit at each link's head and tail, as specified."""
    cm = build_model(creature)
    d = mujoco.MjData(cm.model)
    mujoco.mj_forward(cm.model, d)
    for link in creature.links:
        head = d.site(f"{link.name}_head").xpos
        tail = d.site(f"{link.name}_tail").xpos
        np.testing.assert_allclose(head[[0, 2]], link.head, atol=1e-9)
        np.testing.assert_allclose(tail[[0, 2]], link.tail, atol=1e-9)
        assert head[1] == tail[1] == 0.0


def test_mjcf_file_loads_in_mujoco(tmp_path, creature):
    path = tmp_path / f"{creature.name}.xml"
    path.write_text(to_mjcf(creature))
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))


def test_pd_law_torque(small_creature):
    """A held joint pushes with kp (q_d - q) - kd qdot, clipped to the torque limit."""
    creature = small_creature(kp=20.0, kd=0.5, torque_limit=3.0)
    cm = build_model(creature)
    m, d = cm.model, mujoco.MjData(cm.model)
    arm = cm.joint_qpos[0]
    dof = m.jnt_dofadr[m.joint("arm").id]
    d.qpos[arm], d.qvel[dof], d.ctrl[0] = 0.05, 0.4, 0.15
    mujoco.mj_forward(m, d)
    assert d.actuator_force[0] == pytest.approx(20.0 * (0.15 - 0.05) - 0.5 * 0.4)
    d.ctrl[0] = 0.9
    mujoco.mj_forward(m, d)
    assert d.actuator_force[0] == pytest.approx(3.0)


# -- ground contact: links stay on top of the ground -------------------------------------

def test_a_resting_rod_does_not_sink():
    trials, cm = trial_from_rest(rod(), 1.0)
    assert penetration(trials, cm.radii)[0] < 0.0005


def test_a_landing_sinks_no_further_than_one_step_of_its_fall():
    """Dropped from 20 cm, the rod lands at 2 m/s; the contact stops it within about the
    8 mm it falls in one 4-ms step (the default contact let it sink about 2 cm)."""
    trials, cm = trial_from_rest(rod(), 1.0, lift=0.2)
    landing_speed = math.sqrt(2 * G * 0.2)
    assert penetration(trials, cm.radii)[0] < landing_speed * cm.model.opt.timestep


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_a_bundled_creature_dropped_on_the_ground_lands_on_top_of_it(name):
    """Dropped relaxed (every servo holding the rest pose) from 15 to 25 cm, landing at 1.7
    to 2.2 m/s at six different phases of its step, no link goes 5 mm into the ground. At
    the earlier 4-ms steps the deepest landing sank 7 mm (Luxo, walker) and 12 mm (the
    cheetah, whose light feet soaked the contact up, see mjcf.py)."""
    cm = build_model(bundled(name))
    starts = np.repeat(cm.initial_state()[None], 6, axis=0)
    starts[:, cm.qpos_slice.start + 1] += np.linspace(0.15, 0.25, 6)  # root z
    with Simulator(cm, threads=1) as sim:
        trials = sim.run(np.zeros((6, sim.frame_count(0.6), cm.model.nu)), starts)
    assert not trials.diverged.any()
    assert penetration(trials, cm.radii).max() < 0.005
