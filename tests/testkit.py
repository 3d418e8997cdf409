"""Plain constants and helpers the tests share (no fixtures: those are in conftest.py)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from posecontrol.core import graph as g
from posecontrol.core.creature import Creature, Link
from posecontrol.core.mjcf import build_model
from posecontrol.core.objectives import Objective
from posecontrol.core.problem import Problem
from posecontrol.core.trials import Simulator

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
HOP = (EXAMPLES / "luxo_hop.toml").as_posix()  # the hop recipe, as a flag or in a TOML file

# A small valid Luxo recipe that the recipe and validation tests vary one key at a time.
GOOD_RECIPE = """
[recipe]
name = "ok"
creature = "luxo"
horizon = 1.0

[graph]
topology = "cyclic"
states = ["A", "B", "C"]
period = 0.6

[graph.poses.A]
lower_arm = 0.3

[objective]
kind = "distance"

[search]
random_trials = 4
local_trials = 4
"""


# A recipe derived from base.toml (GOOD_RECIPE) by unwinding two of its cycles: its modifiable
# states and the rest follow.
DERIVED_HEAD = """
[recipe]
name = "derived"
base = "base.toml"

[graph]
topology = "unwound"
cycles = 2
"""


def absurd_head(lamp: Creature) -> Creature:
    """Luxo with a head actuator far too stiff for its inertia at this timestep."""
    links = tuple(replace(link, kp=1e9, torque_limit=1e9, kd=0.0, armature=0.0)
                  if link.name == "head" else link for link in lamp.links)
    return replace(lamp, links=links)


# The rod and the wheel: contact measures on constructed motions with a known answer.
G = 9.81  # m/s^2
RADIUS = 0.03  # m, the rod's


def rod(friction: float = 1.0) -> Creature:
    """A straight 0.6-m rod lying on the ground, one capsule; a creature needs an actuated
    link, so a light one sits inside it, clear of the ground."""
    return Creature("rod", (
        Link("rod", None, (0.0, RADIUS), (0.6, RADIUS), RADIUS, 4.0),
        Link("core", "rod", (0.3, RADIUS), (0.31, RADIUS), 0.01, 0.01,
             joint_range=(-0.5, 0.5), kp=10.0, kd=0.1, torque_limit=5.0),
    ), friction=friction)


def wheel() -> Creature:
    """A 10-cm disc: in the x/z plane, a capsule a millimetre long is a circle."""
    return Creature("wheel", (
        Link("rim", None, (0.0, 0.1), (0.001, 0.1), 0.1, 1.0),
        Link("hub", "rim", (0.0, 0.1), (0.001, 0.1), 0.01, 0.01,
             joint_range=(-0.5, 0.5), kp=10.0, kd=0.1, torque_limit=5.0),
    ))


def trial_from_rest(creature: Creature, seconds: float, *, vx: float = 0.0,
                    pitch_rate: float = 0.0, lift: float = 0.0):
    """One trial of the creature from rest on the ground, given a push and a lift."""
    cm = build_model(creature)
    init = cm.initial_state()
    qpos, qvel = init[cm.qpos_slice], init[cm.qvel_slice]
    qpos[1] += lift
    qvel[0], qvel[2] = vx, pitch_rate
    init[cm.qpos_slice], init[cm.qvel_slice] = qpos, qvel
    with Simulator(cm, threads=1, initial_state=init) as sim:
        nstep = sim.frame_count(seconds)
        trials = sim.run(np.zeros((1, nstep, cm.model.nu)))
    return trials, cm


def arm_swing_problem(creature, start):
    """The small creature swinging its arm up and down, scored on uprightness (falls ignored),
    from ``start``: a problem whose trials stand on the base."""
    graph = g.linear(creature.joint_names, ["A", "B"], [0.3], {"A": [0.5], "B": [-0.5]})
    return Problem(creature, graph, Objective("uprightness", falls="ignore"), 1.0, start,
                   threads=1)


def strict_json(text: str) -> dict:
    def refuse(constant):
        raise ValueError(f"{constant} is not strict JSON")

    return json.loads(text, parse_constant=refuse)


def sweep_spec(tmp_path, text: str, name: str = "hop.toml") -> Path:
    """A sweep file ``name`` in ``tmp_path`` whose HOP (and ../luxo_leap_medium.toml) are the
    bundled recipes."""
    path = tmp_path / name
    path.write_text(text.replace("HOP", HOP).replace("../luxo_leap_medium.toml", (
        EXAMPLES / "luxo_leap_medium.toml").as_posix()))
    return path
