"""Sweep files: every combination of recipes, seeds, budgets and overrides is a task named by
what varies, and the bundled sweeps load."""

from __future__ import annotations

import pytest
from testkit import EXAMPLES, sweep_spec

from posecontrol.core import sweeps


def test_the_tasks_are_every_combination_named_by_what_varies(tmp_path):
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\nseeds = [1, 2]\ntrials = 50\n'
                                '[overrides]\n"search.batch" = [2, 4]\n"recipe.horizon" = 2.0\n')
    sweep = sweeps.load(path)
    assert [t.id for t in sweep.tasks] == [
        "luxo_hop-seed1-batch2", "luxo_hop-seed2-batch2",
        "luxo_hop-seed1-batch4", "luxo_hop-seed2-batch4"]
    assert {(t.seed, t.trials, t.recipe.search.batch, t.recipe.horizon)
            for t in sweep.tasks} == {(s, 50, b, 2.0) for s in (1, 2) for b in (2, 4)}


@pytest.mark.parametrize("path", sorted((EXAMPLES / "sweeps").glob("*.toml")), ids=lambda p: p.name)
def test_the_example_sweeps_load(path):
    sweep = sweeps.load(path)
    assert sweep.tasks and len({t.id for t in sweep.tasks}) == len(sweep.tasks)
