"""The bundled walker and its walk: the creature's geometry keeps stepping off the fall
detector, and the recipe's keyframe sketch already walks (it is where search climbs from)."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import EXAMPLES

from posecontrol.core import recipes
from posecontrol.core.creatures import bundled, walker
from posecontrol.core.mjcf import build_model
from posecontrol.core.trials import Simulator


def _feet(cm):
    names = [link.name for link in cm.creature.links]
    return [names.index("foot_l"), names.index("foot_r")]


def _steps(trials, cm, b=0, clearance=0.03, advance=0.1):
    """Per foot: airborne spells that lift the foot by ``clearance`` and carry it forward."""
    feet = _feet(cm)
    low = trials.endpoints[b][:, feet][..., 2].min(-1) - cm.radii[feet]  # (nframe, 2)
    mid = trials.endpoints[b][:, feet][..., 0].mean(-1)
    steps = []
    for k in range(2):
        air = np.concatenate([[0], (low[:, k] > 0.01).astype(int), [0]])
        edges = np.diff(air)
        count = 0
        for a, z in zip(np.where(edges == 1)[0], np.where(edges == -1)[0]):
            if low[a:z, k].max() > clearance and mid[z - 1, k] - mid[a, k] > advance:
                count += 1
        steps.append(count)
    return steps


def test_walker_stands_still_at_rest():
    cm = build_model(walker())
    sim = Simulator(cm, threads=1)
    trials = sim.run(np.zeros((1, sim.frame_count(5.0), cm.model.nu)))
    assert not trials.fell[0]
    assert abs(trials.com[0, -1, 0] - trials.com[0, 0, 0]) < 0.05  # settles, stays put


def test_shin_clears_the_ground_over_a_flat_foot():
    """A flat, loaded foot must leave the shin's end well above the fall detector's 5 mm."""
    w = walker()
    for side in "lr":
        shin, foot = w.link(f"shin_{side}"), w.link(f"foot_{side}")
        assert foot.head[1] - foot.radius == 0.0 and foot.tail[1] == foot.head[1]
        assert foot.head[1] - shin.radius >= 0.015


def test_the_walk_recipes_sketch_walks():
    recipe = recipes.load(EXAMPLES / "walker_walk.toml")
    cm = build_model(recipe.creature)
    sim = Simulator(cm, threads=1)
    trials = sim.run_graphs([recipe.graph], recipe.horizon)
    assert not trials.fell[0]
    distance = trials.com[0, -1, 0] - trials.com[0, 0, 0]
    assert distance / recipe.horizon > 0.3  # m/s
    left, right = _steps(trials, cm)
    assert left >= 3 and right >= 3 and abs(left - right) <= 1
    # The torso stays upright (well inside the fall rule) and the toes do not sink.
    assert np.abs(trials.qpos[0, :, 2]).max() < 0.5
    feet = _feet(cm)
    assert (trials.endpoints[0][:, feet][..., 2].min() - 0.05) > -0.02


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
