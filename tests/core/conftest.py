"""Shared helpers for the core tests (pure numpy + mujoco, no bpy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from testkit import EXAMPLES, REPO

from posecontrol.core.creature import Creature, Link
from posecontrol.core.creatures import BUNDLED, pd_gains


def make_small_creature(**arm) -> Creature:
    """A two-link test creature: a flat base on the ground and one actuated arm."""
    params = {"joint_range": (-1.0, 1.0), "kp": 30.0, "kd": 0.6, "torque_limit": 10.0,
              "armature": 0.002}
    params.update(arm)
    return Creature(
        "testbot",
        (
            Link("base", None, (-0.1, 0.03), (0.1, 0.03), 0.03, 1.0,
                 ground_contact_allowed=True),
            Link("arm", "base", (0.0, 0.06), (0.0, 0.36), 0.02, 0.3, **params),
        ),
    )


@pytest.fixture(scope="session")
def walker_family():
    """The walker's speed family (walker_walk to a slow walk found from it)."""
    from posecontrol.core import experiments

    fam, _ = experiments.family(experiments.load(EXAMPLES / "walker_speed_family.toml"),
                                threads=2)
    yield fam
    fam.close()


@pytest.fixture
def small_creature():
    """The factory ``small_creature(**arm link changes) -> Creature``."""
    return make_small_creature


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def repo() -> Path:
    return REPO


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
    """Each bundled creature, and one whose values have more digits than a short decimal."""
    return CREATURES[request.param]()
