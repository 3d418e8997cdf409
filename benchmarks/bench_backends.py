"""``make bench``: trials per second of the two trial backends side by side.

Random walker controllers of 5 s (what the search runs), in batches of the sizes search
uses: a modify-and-test step (4), a CMA-ES generation (16), a chunk of the random phase or a
sweep (100). C MuJoCo (``mujoco.rollout`` through ``Simulator``) against MuJoCo Warp
(``WarpSimulator``) on the device Warp picks: the first CUDA GPU, else its CPU device. Where
the warp packages are absent it says so and measures the reference alone.

Prints one line per measurement and a JSON object with all of them on the last line.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time

import numpy as np

from posecontrol.core.backends import backend_simulator
from posecontrol.core.creatures import walker
from posecontrol.core.graph import cyclic
from posecontrol.core.mjcf import build_model
from posecontrol.core.trials import Simulator, default_threads

BATCHES = (4, 16, 100)
HORIZON_S = 5.0
REPEATS = 2  # best of: the first Warp run of a shape also allocates its worlds


def _trials_per_s(sim, ctrl: np.ndarray, repeats: int = REPEATS) -> float:
    """The best of ``repeats`` runs of the batch, as search runs it (scratch buffers)."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        sim.run(ctrl, scratch=True)
        best = min(best, time.perf_counter() - t)
    return round(len(ctrl) / best, 2)


def main() -> int:
    threads = default_threads()
    cm = build_model(walker())
    graph = cyclic(cm.creature.joint_names, "ABCD", 1.2)
    space = graph.parameter_space(cm.creature.joint_ranges)
    vectors = space.sample(np.random.default_rng(0), max(BATCHES))
    reference = Simulator(cm, threads=threads)
    ctrl = reference.controls([graph.with_vector(space, x) for x in vectors], HORIZON_S)
    missing = [m for m in ("mujoco_warp", "warp") if importlib.util.find_spec(m) is None]
    warp = None if missing else backend_simulator("warp", cm, threads=threads)
    report = {"creature": "walker", "horizon_s": HORIZON_S, "threads": threads,
              "steps_per_trial": ctrl.shape[1],
              "warp_device": warp.device_name if warp else None,
              "warp_missing": missing or None, "batches": {}}
    if warp is None:
        print(f"warp backend: absent here (no module {', '.join(missing)}): "
              f"make venv-extras, then make bench; measuring mujoco alone", file=sys.stderr)
    else:
        started = time.perf_counter()
        warp.run(ctrl[:1, :3])  # Warp compiles its kernels on the first step (cached after)
        report["warp_first_step_s"] = round(time.perf_counter() - started, 2)
        print(f"warp backend on device {warp.device_name}; its first step took "
              f"{report['warp_first_step_s']} s (kernels compiled or loaded)", file=sys.stderr)
    for n in BATCHES:
        row = {"mujoco_trials_per_s": _trials_per_s(reference, ctrl[:n])}
        if warp is not None:
            row["warp_trials_per_s"] = _trials_per_s(warp, ctrl[:n])
            row["warp_vs_mujoco"] = round(row["warp_trials_per_s"] / row["mujoco_trials_per_s"],
                                          3)
        report["batches"][n] = row
        line = (f"{n:>4} x {HORIZON_S:g} s walker trials: mujoco "
                f"{row['mujoco_trials_per_s']} trials/s")
        line += (f", warp ({warp.device_name}) {row['warp_trials_per_s']} trials/s "
                 f"({row['warp_vs_mujoco']}x)" if warp is not None else ", warp absent")
        print(line)
    reference.close()
    if warp is not None:
        warp.close()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
