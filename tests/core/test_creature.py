"""Creatures as data: a spec that cannot be a creature is refused naming the link and the
problem, and a creature survives storage."""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import pytest

from posecontrol.core.creature import Creature, CreatureError, Link
from posecontrol.core.creatures import luxo
from posecontrol.core.mjcf import to_mjcf


def test_creature_survives_storage(creature):
    again = Creature.from_dict(creature.to_dict())
    assert again == creature
    assert to_mjcf(again) == to_mjcf(creature)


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


@pytest.mark.parametrize("rule, value", [("fall_turn", -1.0), ("fall_turn", 0.0),
                                         ("fall_pitch", float("nan")), ("fall_height", "low"),
                                         ("fall_turn", True)])
def test_a_bad_fall_rule_is_refused_by_name(rule, value):
    with pytest.raises(CreatureError, match=rule):
        replace(luxo(), **{rule: value})
