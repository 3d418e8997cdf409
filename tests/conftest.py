"""Fixtures shared by every test folder; the expensive ones are session-scoped."""

from __future__ import annotations

import pytest
from testkit import EXAMPLES


@pytest.fixture(scope="session")
def hop():
    """The Luxo hop synthesized once (one thread, the recipe's seed and budget)."""
    from posecontrol.core import recipes
    from posecontrol.core.synthesis import run_recipe

    return run_recipe(recipes.load(EXAMPLES / "luxo_hop.toml"), threads=1).controller
