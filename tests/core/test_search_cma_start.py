"""CMA-ES with the gait gate keeps a passing start that nothing it tries beats."""

from __future__ import annotations

import numpy as np

from posecontrol.core.graph import ParameterSpace
from posecontrol.core.search import SearchSettings, synthesize


def test_cma_returns_the_passing_start_when_every_move_is_worse():
    space = ParameterSpace(("a", "b"), np.zeros(2), np.ones(2), np.full(2, 0.05),
                           np.array([0.5, 0.5]))
    start = np.array([0.5, 0.5])

    def evaluate(x):
        return -np.abs(x - start).sum(axis=1), np.zeros(len(x), bool)  # best at the start

    settings = SearchSettings(random_trials=1, keep=1, local_trials=64, method="cma",
                              popsize=8, seed=3)
    result = synthesize(space, evaluate, settings, start=start, check=lambda x: True)
    np.testing.assert_array_equal(result.best.vector, start)
    assert result.validated
