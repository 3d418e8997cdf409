"""Benchmark: slider -> blended controller -> re-simulated 5-s clip (the design loop).

``bench_blend_resimulate()`` is what ``make bench`` (``python -m benchmarks.bench_synthesis``)
calls; ``python -m benchmarks.bench_param`` runs it alone. The controllers only need to be of
one graph, so a short synthesis gives them; the timing does not depend on their quality.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from posecontrol.core import recipes
from posecontrol.core.blend import ControllerSpace
from posecontrol.core.synthesis import run_recipe

TARGET_MS = 100.0  # the budget for one slider change on a 5-s clip
ROOT = Path(__file__).resolve().parents[1]


def bench_blend_resimulate(recipe: str | Path = ROOT / "examples" / "walker_walk.toml", *,
                           horizon: float = 5.0, repeats: int = 30, trials: int = 20,
                           threads: int = 1) -> dict:
    """Median and worst ms of blend(k) + rollout of ``horizon`` s, over ``repeats`` sliders."""
    syn = run_recipe(recipes.load(recipe), trials=trials, threads=threads)
    a = syn.controller
    with ControllerSpace(a, threads=threads) as cs:
        x = cs.vector(a)
        rng = np.random.default_rng(0)
        step = 0.05 * (cs.upper - cs.lower) * rng.standard_normal(len(x))
        other = cs.controller(np.clip(x + step, cs.lower, cs.upper))
        cs.simulate([a], horizon)  # warm the simulator
        blend_ms, total_ms = [], []
        for k in np.linspace(0.0, 1.0, repeats):
            t0 = time.perf_counter()
            c = cs.combine([a, other], [k, 1.0 - k]).controller
            t1 = time.perf_counter()
            trials_out = cs.simulate([c], horizon)
            _ = trials_out.qpos[0], trials_out.root[0]  # what a bake reads
            t2 = time.perf_counter()
            blend_ms.append(1e3 * (t1 - t0))
            total_ms.append(1e3 * (t2 - t0))
        frames = trials_out.qpos.shape[1]
    total = np.array(total_ms)
    return {
        "bench": "blend_resimulate", "recipe": Path(recipe).stem, "creature": a.creature.name,
        "horizon_s": horizon, "frames": int(frames), "threads": threads, "repeats": repeats,
        "blend_ms_median": round(float(np.median(blend_ms)), 3),
        "total_ms_median": round(float(np.median(total)), 3),
        "total_ms_max": round(float(total.max()), 3),
        "target_ms": TARGET_MS, "within_target": bool(np.median(total) <= TARGET_MS),
    }


if __name__ == "__main__":
    for name in ("walker_walk", "luxo_hop"):
        print(json.dumps(bench_blend_resimulate(ROOT / "examples" / f"{name}.toml")))
