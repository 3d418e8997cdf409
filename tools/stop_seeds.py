"""The README's per-seed table of the Luxo stop (``luxo_stop``, Figure 7B).

Usage: python tools/stop_seeds.py RESULT...   (result folders of luxo_stop runs, or folders
                                               holding them, such as a sweep's --out)
       python tools/stop_seeds.py --run [--seeds 1,2,3,4,5] [--recipe FILE] [--threads N]

A run's result folder holds summary.json (with ``settled_cycles``, the hops from the stop's
first modifiable state until the centre of mass stays within 2 cm of where it ends) and
trajectory.npz. For a folder written before the summary carried it, the figure is taken from
its trajectory.npz and controller.json. ``--run`` synthesizes each seed here (the base hop
reseeded too) instead; ``examples/sweeps/luxo_stop_seeds.toml`` does the same as a sweep:

    python -m posecontrol sweep examples/sweeps/luxo_stop_seeds.toml --out DIR \\
        --workers 1 --threads 1
    python tools/stop_seeds.py DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from result_folders import result_folders  # noqa: E402  (tools/, beside this script)

from posecontrol.core import recipes  # noqa: E402
from posecontrol.core.controller import Controller  # noqa: E402
from posecontrol.core.objectives import stop_distance  # noqa: E402
from posecontrol.core.synthesis import rest_fields, run_recipe  # noqa: E402

RECIPE = ROOT / "examples" / "luxo_stop.toml"


def _rested(folder: Path) -> dict:
    """settled_s and settled_cycles from a result folder's trajectory and controller."""
    trajectory = np.load(folder / "trajectory.npz")
    controller = Controller.load(folder / "controller.json")
    summary = json.loads((folder / "summary.json").read_text())
    trials = _Trials(trajectory["com"][None], times=trajectory["times"],
                     fell=np.array([summary["fell"]]))
    return rest_fields(trials, controller.graph)


class _Trials(SimpleNamespace):
    """What the measures read of a batch of trials, from a stored trajectory's arrays."""

    def __init__(self, com: np.ndarray, **fields):
        super().__init__(com=com, **fields)

    def __len__(self) -> int:
        return len(self.com)


def from_folder(folder: Path) -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    if summary.get("recipe") != "luxo_stop" and "settled_cycles" not in summary:
        raise SystemExit(f"{folder}: not a stop's result ({summary.get('recipe')})")
    if "settled_cycles" not in summary:
        summary.update(_rested(folder))
    if "modifiable_begins_s" not in summary:  # written before the summary carried it
        controller = Controller.load(folder / "controller.json")
        summary["modifiable_begins_s"] = controller.graph.modifiable_span(controller.horizon)[0]
    com = np.load(folder / "trajectory.npz")["com"]
    summary["stop_distance_m"] = float(stop_distance(_Trials(com[None]))[0])
    return summary


def cell_blends(s: dict) -> str:
    check = s.get("blend_check")
    if check is None:
        return "-"
    rho = "-" if check["blends_fell"] >= 16 else f"{check['spearman']:.2f}"
    return f"{check['blends_fell']}, {rho}"


def table(summaries: list[dict], own_seed: int) -> str:
    summaries = sorted(summaries, key=lambda s: (s["seed"] != own_seed, s["seed"]))
    head = [f"own ({s['seed']})" if s["seed"] == own_seed else str(s["seed"]) for s in summaries]

    def settled(s):
        return "-" if s.get("settled_cycles") is None else f"{s['settled_cycles']:.2f}"

    def hop(s):
        return "-" if s.get("base_distance_m") is None else f"{s['base_distance_m']:.2f}"

    def begins(s):
        # The hop's last advance before the stop: a stop from a hop still getting under way
        # shows a small one (its run-up too short for its cycle).
        if s.get("modifiable_begins_s") is None:
            return "-"
        before = s.get("cycle_advance_m") or [float("nan")]
        return f"{s['modifiable_begins_s']:.2f} s, {before[-1]:.2f} m"

    rows = [
        ("its fast hop (m over the hop's horizon)", hop),
        ("the stop begins; the hop before it advanced", begins),
        ("falls", lambda s: "**yes**" if s["fell"] else "no"),
        ("stop measure x_max + (x_max - x_end) (m)", lambda s: f"{s['stop_distance_m']:.2f}"),
        ("settled, hops after the stop begins", settled),
        ("the 17 blends with the hop going on: fall, rho", cell_blends),
        ("sink (mm)", lambda s: f"{1000 * s['penetration_max_m']:.1f}"),
    ]
    lines = ["| `luxo_stop`, seed | " + " | ".join(head) + " |",
             "|---|" + "---|" * len(summaries)]
    lines += [f"| {name} | " + " | ".join(cell(s) for s in summaries) + " |"
              for name, cell in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="*", type=Path)
    parser.add_argument("--run", action="store_true", help="synthesize each seed here")
    parser.add_argument("--seeds", default="1,2,3,4,5")
    parser.add_argument("--recipe", type=Path, default=RECIPE)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    recipe = recipes.load(args.recipe)
    if args.run == bool(args.results):
        parser.error("name result folders or --run, not both")
    if args.run:
        summaries = []
        for seed in (int(s) for s in args.seeds.split(",")):
            result = run_recipe(recipe, seed=seed, threads=args.threads)
            summary = result.summary
            summary["stop_distance_m"] = float(stop_distance(result.trials)[0])
            print(f"seed {seed}: settled {summary['settled_cycles']} hops, fell "
                  f"{summary['fell']}, blends {summary.get('blend_check')}", file=sys.stderr)
            summaries.append(summary)
    else:
        summaries = [from_folder(f) for f in result_folders(args.results)]
    print(table(summaries, recipe.search.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
