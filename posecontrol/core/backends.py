"""Trial backends: where a search's trials run.

"mujoco" is C MuJoCo through ``mujoco.rollout`` (``trials.Simulator``), the reference every
result is simulated on; "warp" is MuJoCo Warp (``warp_trials.WarpSimulator``), an optional
extra that is imported only when asked for.
"""

from __future__ import annotations

import numpy as np

from .creature import CreatureModel
from .trials import Simulator
from .validation import TRIAL_BACKENDS

BACKENDS = tuple(TRIAL_BACKENDS)


def backend_simulator(backend: str, creature_model: CreatureModel, *,
                      threads: int | None = None,
                      initial_state: np.ndarray | None = None) -> Simulator:
    """A simulator that runs trials on ``backend``. "warp" needs the extras
    (requirements-extras.txt): without them an ImportError says what to install."""
    if backend == "mujoco":
        return Simulator(creature_model, threads=threads, initial_state=initial_state)
    if backend == "warp":
        from .warp_trials import WarpSimulator  # loads warp (seconds): only when asked for

        return WarpSimulator(creature_model, threads=threads, initial_state=initial_state)
    raise ValueError(f"unknown trial backend {backend!r}; choose one of {', '.join(BACKENDS)}")
