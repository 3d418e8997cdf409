"""How near each gait runs to the edge of falling: of N copies of its controller with every
parameter moved by a little noise, how many fall.

Usage: python tools/perturbed_falls.py RESULT... [--copies 64] [--noise 0.01,0.02,0.05]
                                                 [--horizon S] [--noise-seed 0]
       (result folders holding controller.json, or folders holding them, such as a sweep's
       --out)

Each copy adds to every searched parameter a normal draw of ``noise`` times that
parameter's range (the whole range the search may use: a joint's, a duration's), all
parameters at once, and runs from the controller's start for ``horizon`` (default: the
controller's own). A fall is judged by the creature's own fall rules, without the
objective's ``pitch_margin``: the margin is the search's, the fall is the tilt limit's.

The gait check asks whether the controller itself stays up; this asks how many of its
neighbours do. A leap, a blend or a variation moves a gait's parameters, and on a gait whose
neighbours mostly fall, most of those moves fall too (Luxo seed 9, 2026-12-24).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from result_folders import result_folders  # noqa: E402  (tools/, beside this script)

from posecontrol.core.controller import Controller  # noqa: E402
from posecontrol.core.objectives import distance  # noqa: E402
from posecontrol.core.problem import Problem  # noqa: E402


def perturbed_falls(controller: Controller, noise: list[float], copies: int,
                    horizon: float | None, seed: int) -> dict:
    objective = replace(controller.objective, pitch_margin=0.0)
    horizon = horizon or controller.horizon
    problem = Problem(controller.creature, controller.graph, objective, horizon,
                      controller.start, threads=1)
    try:
        origin, span = problem.space.value, problem.space.span
        rng = np.random.default_rng(seed)
        itself = problem.simulate(origin[None])
        row = {"recipe": controller.recipe, "seed": controller.seed, "horizon_s": horizon,
               "parameters": len(origin), "fell": bool(itself.fell[0]),
               "distance_m": round(float(distance(itself)[0]), 2),
               "copies": copies, "falls": {}}
        for sigma in noise:
            moved = problem.space.clip(origin + rng.normal(0.0, sigma, (copies, len(origin)))
                                       * span)
            row["falls"][f"{sigma:g}"] = int(np.sum(problem.simulate(moved).fell))
        return row
    finally:
        problem.close()


def table(rows: list[dict]) -> str:
    noise = list(rows[0]["falls"])
    head = ["seed", "itself over the horizon"] + [
        f"copies falling, noise {100 * float(s):g} % of each range" for s in noise]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for r in sorted(rows, key=lambda r: (r["recipe"], r["seed"])):
        itself = "**falls**" if r["fell"] else f"{r['distance_m']:.2f} m"
        cells = [str(r["seed"]), itself] + [f"{r['falls'][s]} of {r['copies']}" for s in noise]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="+", type=Path)
    parser.add_argument("--copies", type=int, default=64)
    parser.add_argument("--noise", default="0.01,0.02,0.05",
                        help="noise levels, each a fraction of every parameter's range")
    parser.add_argument("--horizon", type=float, default=None, help="s (default: its own)")
    parser.add_argument("--noise-seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="one JSON line a result")
    args = parser.parse_args(argv)
    noise = [float(s) for s in args.noise.split(",")]
    rows = []
    for folder in result_folders(args.results):
        row = perturbed_falls(Controller.load(folder / "controller.json"), noise, args.copies,
                              args.horizon, args.noise_seed)
        if args.json:
            print(json.dumps(row), flush=True)
        rows.append(row)
    if not args.json:
        print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
