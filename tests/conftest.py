"""Fixtures shared by every test folder; the expensive ones are session-scoped."""

from __future__ import annotations

from pathlib import Path

import pytest

# What `run examples/luxo_hop.toml --threads 1` (seed 2) synthesized on 2026-12-23, with
# bpy 5.3/Python 3.13. The search follows the CPU's BLAS kernels, so each machine and Python
# synthesizes a hop of its own: on that day's machine bpy 4.5/Python 3.11's hop sat on so
# sharp a maximum that every palette member stayed within 0.5 % of its speed. The tests that
# take this hop test what is built on a hop (variations, blends, families, figures), so they
# take the same one everywhere; the recipe's own search is tested by running it.
HOP = Path(__file__).parent / "data" / "luxo_hop_seed2.controller.json"


@pytest.fixture(scope="session")
def hop():
    """The Luxo hop of luxo_hop.toml's seed, as synthesized once and stored (see HOP)."""
    from testkit import EXAMPLES

    from posecontrol.core import recipes
    from posecontrol.core.controller import Controller

    hop = Controller.load(HOP)
    # The file carries its rig and objective: refuse it once the recipe's have moved on.
    recipe = recipes.load(EXAMPLES / "luxo_hop.toml")
    assert (hop.creature, hop.objective, hop.horizon) == (
        recipe.creature, recipe.objective, recipe.horizon), f"{HOP.name} is stale: re-store it"
    return hop
