"""Creatures as MJCF: every element named, limits and gains as specified, loads in MuJoCo."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from posecontrol.core.creature import Creature, CreatureError, Link
from posecontrol.core.creatures import BUNDLED, bundled, pd_gains
from posecontrol.core.mjcf import build_model, to_mjcf

NAMED_TAGS = ("body", "joint", "geom", "site", "camera", "light", "material", "texture")
SENSOR_TAGS = ("framepos", "subtreecom", "actuatorfrc")


def odd_creature() -> Creature:
    """Values with more digits than a short decimal: gains as a fresh rig would get them."""
    base = Link("base", None, (-0.1, 0.03), (0.1, 0.03), 0.03, 1.0,
                ground_contact_allowed=True)
    arm = Link("arm", "base", (0.0, 0.06), (0.0, 0.36), 1 / 47, 0.3 + 1 / 9,
               joint_range=(-1 / 3, 2 / 3), armature=1 / 700, **pd_gains(1.7, 0.33))
    return Creature("odd", (base, arm))


CREATURES = {**{name: make for name, make in BUNDLED.items()}, "odd": odd_creature}


@pytest.fixture(params=sorted(CREATURES))
def creature(request) -> Creature:
    return CREATURES[request.param]()


def test_bundled_creatures_have_the_papers_structure():
    walker = bundled("walker")
    assert len(walker.links) == 7 and len(walker.actuated) == 6
    cheetah = bundled("cheetah")
    assert len(cheetah.links) == 7 and len(cheetah.actuated) == 6
    luxo = bundled("luxo")
    assert luxo.root.name == "base" and luxo.root.ground_contact_allowed
    assert 1.0 < luxo.total_mass < 10.0
    assert 40.0 < walker.total_mass < 120.0
    with pytest.raises(KeyError, match="walker"):
        bundled("unicorn")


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


def test_creature_survives_storage(creature):
    again = Creature.from_dict(creature.to_dict())
    assert again == creature
    assert to_mjcf(again) == to_mjcf(creature)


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


# -- bad specs -----------------------------------------------------------------------------

BASE = Link("base", None, (-0.1, 0.0), (0.1, 0.0), 0.02, 1.0, ground_contact_allowed=True)
GAINS = {"kp": 10.0, "kd": 0.1, "torque_limit": 5.0}


def arm(**changes) -> Link:
    link = Link("arm", "base", (0.0, 0.0), (0.0, 0.3), 0.02, 0.5, **GAINS)
    return dataclasses.replace(link, **changes)


@pytest.mark.parametrize(
    "links, words",
    [
        ((arm(parent="arm2"), arm(name="arm2", parent="arm")), ["root", "found 0"]),
        ((BASE, dataclasses.replace(BASE, name="base2")), ["root", "base", "base2"]),
        ((BASE, arm(tail=(0.0, 0.0))), ["'arm'", "zero length"]),
        ((BASE, arm(parent="shoulder")), ["'arm'", "'shoulder'"]),
        ((BASE, arm(joint_range=(0.5, 0.5))), ["'arm'", "range", "empty"]),
        ((BASE, arm(joint_range=(1.0, -1.0))), ["'arm'", "range", "empty"]),
        ((BASE, arm(joint_range=(0.2, 1.0))), ["'arm'", "rest pose"]),
        ((BASE, arm(kp=0.0)), ["'arm'", "kp"]),
        ((BASE, arm(mass=0.0)), ["'arm'", "mass"]),
        ((BASE, arm(), arm()), ["'arm'", "twice"]),
        ((BASE, arm(name="root_x")), ["'root_x'", "reserved"]),
        ((BASE, arm(name="left arm")), ["'left arm'"]),
        ((), ["no links"]),
    ],
    ids=["no-root", "two-roots", "zero-length", "missing-parent", "empty-range",
         "reversed-range", "range-without-rest", "no-kp", "no-mass", "duplicate",
         "reserved-name", "bad-name", "no-links"],
)
def test_bad_specs_raise_creature_error(links, words):
    with pytest.raises(CreatureError) as info:
        Creature("bad", links)
    for word in words:
        assert word in str(info.value)
