"""``make bench``: throughput and synthesis wall times, measured side by side in one run.

Prints one line per measurement and a JSON object with all of them on the last line.
Targets (issue 2): engine / raw rollout >= 0.9; paper-scale gait synthesis (100 + 400
trials x 5 s) <= 5 s; the Luxo leap <= 2 s (the paper: about an hour).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from benchmarks.bench_param import bench_blend_resimulate
from posecontrol.core import recipes
from posecontrol.core.creatures import walker
from posecontrol.core.graph import cyclic
from posecontrol.core.mjcf import build_model
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.trials import Simulator, default_threads

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"
REPEATS = 5


def _best_of_interleaved(*fns, repeats=REPEATS) -> list[float]:
    """Best wall time of each function, alternating them so that load from elsewhere on the
    machine and warm-up hit all of them alike."""
    best = [np.inf] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t)
    return best


def throughput(threads: int) -> dict:
    """100 random walker controllers x 5 s: the engine as search uses it (rollout + trial
    analysis, scratch buffers) against a bare ``mujoco.rollout`` call on the same model,
    initial state and controls."""
    creature = walker()
    cm = build_model(creature)
    graph = cyclic(creature.joint_names, "ABCD", 1.2)
    space = graph.parameter_space(creature.joint_ranges)
    vectors = space.sample(np.random.default_rng(0), 100)
    sim = Simulator(cm, threads=threads)
    ctrl = sim.controls([graph.with_vector(space, x) for x in vectors], 5.0)
    init = sim.initial_state[None, :]
    with rollout.Rollout(nthread=threads if threads > 1 else 0) as pool:
        datas = [mujoco.MjData(cm.model) for _ in range(threads)]
        raw, engine = _best_of_interleaved(
            lambda: pool.rollout([cm.model], datas, init, ctrl),
            lambda: sim.run(ctrl, scratch=True))
    sim.close()
    steps = ctrl.shape[0] * ctrl.shape[1]
    return {
        "trials": ctrl.shape[0],
        "steps": steps,
        "raw_rollout_s": round(raw, 4),
        "engine_s": round(engine, 4),
        "engine_vs_raw": round(raw / engine, 3),
        "engine_us_per_step": round(1e6 * engine / steps, 3),
        "sim_s_per_wall_s": round(ctrl.shape[0] * 5.0 / engine, 1),
    }


def synthesis_wall(name: str, threads: int) -> dict:
    recipe = recipes.load(EXAMPLES / f"{name}.toml")
    result = run_recipe(recipe, threads=threads)
    s = result.summary
    out = {"wall_s": s["wall_s"], "trials": s["trials"], "score": round(s["score"], 4),
           "distance_m": s["distance_m"], "fell": s["fell"], "check_s": s["check_s"],
           "check_trials": s["check_trials"]}
    if s.get("gait_check") is not None:
        out["robust"] = s["gait_check"]["passed"]
    if result.base is not None:
        out["base_wall_s"] = result.base.summary["wall_s"]
        out["own_wall_s"] = round(s["wall_s"] - result.base.summary["wall_s"], 3)
    return out


METHODS = {  # label: search settings overrides
    "anneal, batch 4": {"method": "anneal"},
    "greedy, batch 4": {"method": "greedy"},
    "cma-es": {"method": "cma"},
    "paper (anneal, one at a time)": {"method": "anneal", "paper_exact": True},
}
COMPARE_SEEDS = (1, 2, 3)
# The comparison's own local budget where the recipe's would make it hours: the cheetah's
# 4,000 trials at 1-ms steps are 6-10 minutes a run, twelve runs here; 1,500 is the budget
# the README's methods table was first measured at.
COMPARE_LOCAL_TRIALS = {"cheetah_bound": 1500}


def compare_methods(name: str, threads: int) -> dict:
    """The local phase's methods on one recipe, over a few seeds: mean best score, how many
    results pass the gait checks, and mean wall time."""
    from dataclasses import replace

    recipe = recipes.load(EXAMPLES / f"{name}.toml")
    if name in COMPARE_LOCAL_TRIALS:
        recipe = replace(recipe, search=replace(recipe.search,
                                                local_trials=COMPARE_LOCAL_TRIALS[name]))
    out = {}
    for label, overrides in METHODS.items():
        scores, robust, walls = [], 0, []
        for seed in COMPARE_SEEDS:
            variant = replace(recipe, search=replace(recipe.search, seed=seed, **overrides))
            s = run_recipe(variant, threads=threads).summary
            scores.append(s["score"])
            robust += bool((s.get("gait_check") or {}).get("passed", False))
            walls.append(s["wall_s"])
        out[label] = {"mean_score": round(float(np.mean(scores)), 4),
                      "scores": [round(v, 4) for v in scores],
                      "robust": f"{robust}/{len(COMPARE_SEEDS)}",
                      "mean_wall_s": round(float(np.mean(walls)), 2),
                      "trials": recipe.search.random_trials + recipe.search.local_trials}
    return out


def main() -> int:
    threads = default_threads()
    report = {"threads": threads, "timestep_s": walker().timestep}
    print(f"threads {threads}, timestep {report['timestep_s']} s", file=sys.stderr)
    report["throughput"] = tp = throughput(threads)
    print(f"throughput: engine {tp['engine_s']} s vs raw rollout {tp['raw_rollout_s']} s for "
          f"{tp['trials']} x 5 s walker trials: ratio {tp['engine_vs_raw']} (target >= 0.9), "
          f"{tp['sim_s_per_wall_s']} simulated s per wall s")
    # walker_walk_from_timing searches from the timing alone with ten times the paper's
    # budget (5,000 trials), so ten times the paper-scale target.
    for name, target in (("walker_walk", 5.0), ("walker_walk_from_timing", 50.0),
                         ("cheetah_bound", 5.0), ("luxo_leap", 2.0)):
        report[name] = r = synthesis_wall(name, threads)
        own = r.get("own_wall_s", r["wall_s"])
        print(f"{name}: {own} s for its own {r['trials']} trials (target <= {target} s), of "
              f"which {r['check_s']} s for {r['check_trials']} robustness-check trials"
              + (f", plus {r['base_wall_s']} s for its base recipe" if "base_wall_s" in r else "")
              + f"; score {r['score']}, fell {r['fell']}"
              + (f", robust {r['robust']}" if "robust" in r else ""))
    for name in ("luxo_hop", "cheetah_bound"):
        report[f"methods_{name}"] = table = compare_methods(name, threads)
        for label, r in table.items():
            print(f"{name} with {label} ({r['trials']} trials): mean score "
                  f"{r['mean_score']} over seeds "
                  f"{list(COMPARE_SEEDS)} {r['scores']}, robust {r['robust']}, "
                  f"{r['mean_wall_s']} s each")

    report["blend_resimulate"] = b = bench_blend_resimulate()
    print(f"blend -> re-simulated 5-s walker clip (core): median {b['total_ms_median']} ms, "
          f"worst {b['total_ms_max']} ms, of which blending {b['blend_ms_median']} ms "
          "(target <= 100 ms)")
    # The Blender slider needs bpy and resets the scene: measured in a process of its own.
    done = subprocess.run([sys.executable, "-m", "benchmarks.bench_design"],
                          capture_output=True, text=True, cwd=REPO)
    if done.returncode == 0:
        report["slider_rebake"] = b = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"Blender {b['blender']} variation slider -> re-simulate -> re-bake of a "
              f"{b['horizon_s']}-s clip: median {b['total_ms_median']} ms, worst "
              f"{b['total_ms_max']} ms (target <= 100 ms)")
    else:
        print(f"Blender slider bench failed: {done.stderr.strip()[-300:]}")
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
