"""The README's per-seed table of the cheetah's bound (``cheetah_bound``, Figure 4).

Usage: python tools/cheetah_seeds.py RESULT...   (result folders of cheetah_bound runs, or
                                                  folders holding them, such as a sweep's --out)

    python -m posecontrol sweep examples/sweeps/cheetah_seeds.toml --out DIR \\
        --workers 1 --threads 1
    python tools/cheetah_seeds.py DIR

A bound is one cycle of the graph's fixed period; the first, from standing, is left out, as
the recipe's score leaves it out. Body length is the summary's ``body_length_m`` (the rest
pose's extent); torso length is the torso link's. Flights are those of 20 ms or more that
take off within a judged bound. Nose up is the torso's steepest pitch above level, against the
fall rule's tilt limit, which the recipe's ``pitch_margin`` brings closer to level.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from result_folders import result_folders  # noqa: E402  (tools/, beside this script)

from posecontrol.core.controller import Controller  # noqa: E402

MIN_FLIGHT_S = 0.02


def from_folder(folder: Path) -> dict:
    """One seed's row figures from its summary.json, trajectory.npz and controller.json."""
    summary = json.loads((folder / "summary.json").read_text())
    if summary.get("recipe") != "cheetah_bound":
        raise SystemExit(f"{folder}: not a cheetah_bound result ({summary.get('recipe')})")
    controller = Controller.load(folder / "controller.json")
    period = sum(arc.duration for arc in controller.graph.arcs)
    torso = next(link for link in controller.creature.links if link.name == "torso").length
    bounds = summary["cycle_advance_m"][1:]
    if not bounds:
        raise SystemExit(f"{folder}: its horizon holds no bound after the first")
    flights = [f for f in summary["flights"] if f["duration_s"] >= MIN_FLIGHT_S]
    per_bound = [[f for f in flights if k * period <= f["start_s"] < (k + 1) * period]
                 for k in range(1, len(bounds) + 1)]
    # The root's pitch turns the torso's front end down when positive (about +y in MuJoCo).
    pitch = np.load(folder / "trajectory.npz")["root"][:, 2]
    return {
        "seed": summary["seed"],
        "speed": summary["speed_mps"],
        "shortest": min(bounds),
        "median": statistics.median(bounds),
        "body": summary["body_length_m"],
        "torso": torso,
        "flights": [len(fs) for fs in per_bound],
        "longest": [max((f["length_m"] for f in fs), default=0.0) for fs in per_bound],
        "nose_up_deg": float(np.degrees(-pitch.min())),
        "slip": summary["slip_m"] / summary["distance_m"],
        "sink_mm": 1000 * summary["penetration_max_m"],
        "strike": summary["strike_speed_mps"],
        "gait": "passed" if summary["gait_check"]["passed"] else "**failed**",
        "fell": summary["fell"],
    }


def table(rows: list[dict]) -> str:
    lines = ["| seed | speed (m/s) | bound, shortest / median (m) | body lengths, shortest / "
             "median (torso lengths) | flights per bound, longest (m) | nose up, most | slip | "
             "sink (strike) | gait check |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: r["seed"]):
        fell = " (**fell**)" if r["fell"] else ""
        lines.append(
            f"| {r['seed']}{fell} | {r['speed']:.2f} | {r['shortest']:.2f} / {r['median']:.2f} | "
            f"{r['shortest'] / r['body']:.2f} / {r['median'] / r['body']:.2f} "
            f"({r['shortest'] / r['torso']:.2f} / {r['median'] / r['torso']:.2f}) | "
            f"{min(r['flights'])}-{max(r['flights'])}, "
            f"{min(r['longest']):.2f}-{max(r['longest']):.2f} | {r['nose_up_deg']:.0f}° | "
            f"{100 * r['slip']:.1f} % | {r['sink_mm']:.1f} mm ({r['strike']:.1f} m/s) | "
            f"{r['gait']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="+", type=Path)
    args = parser.parse_args(argv)
    print(table([from_folder(f) for f in result_folders(args.results)]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
