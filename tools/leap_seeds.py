"""Print README's per-seed table of the Luxo leap (Figure 6B-D) as markdown.

Usage: python tools/leap_seeds.py DIR...

Each DIR is a ``run`` result folder of ``luxo_leap`` (its ``summary.json`` and
``controller.json``) or a sweep folder holding such results (``examples/sweeps/
luxo_leap_seeds.toml``); columns go in seed order. The leap cycle is the cycle (from one
entry into the hop's first pose to the next) in which the longest flight takes off; its ratio
is its centre-of-mass advance over the median of the other cycles' (the target: 1.5 or more,
with its flight the longest, in length and in duration). The family target: none of the 17
blends with the hop falls, and the longest flight is monotone in the blend (|rho| >= 0.9).
The gait check is the result's own (the chain runs on into the hop for twice the horizon,
and at half the timestep): a leap that the hop after it does not absorb falls there.
"""

from __future__ import annotations

import json
import statistics
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from result_folders import result_folders  # noqa: E402  (tools/, beside this script)

from posecontrol.core.controller import Controller  # noqa: E402
from posecontrol.core.objectives import longest_flight  # noqa: E402
from posecontrol.core.problem import (  # noqa: E402
    BLEND_MONOTONE,
    BLEND_SAMPLES,
    Problem,
    gait_check_text,
)

RATIO = 1.5  # the issue's target: the leap cycle's advance over the others' median


def cycle_starts(controller: Controller, horizon: float) -> list[float]:
    """Times (s) at which the schedule enters a copy of its first pose: the cycles'
    starts, as ``cycle_advance_m`` counts them."""
    starts, visited = controller.graph.segments(horizon)
    home = controller.graph.start.split("@")[0]
    return [float(t) for t, name in zip(starts, visited, strict=True)
            if name.split("@")[0] == home]


def hop_graph(leap):
    """The unwound chain with the hop's values: every modifiable copy back at its cycle
    state's pose (the cycle the chain goes back into) and each searched time at the one it
    was stepped from: the t = 0 end of the family."""
    cycle = {s.name: s.pose for s in leap.states if "@" not in s.name}
    states = tuple(replace(s, pose=cycle[s.name.split("@")[0]]) if s.modifiable else s
                   for s in leap.states)
    arcs = tuple(replace(a, duration=a.reference) if a.modifiable else a for a in leap.arcs)
    return replace(leap, states=states, arcs=arcs)


def family(controller: Controller) -> dict:
    """The family's 17 blends from the hop (t = 0) to the leap (t = 1), simulated again:
    the longest flight at each end, and the t of the blends that fall."""
    problem = Problem(controller.creature, controller.graph, controller.objective,
                      controller.horizon, controller.start, threads=1)
    try:
        leap = problem.space.value
        hop = hop_graph(controller.graph).parameter_space(controller.creature.joint_ranges).value
        ts = np.linspace(0.0, 1.0, BLEND_SAMPLES)
        trials = problem.simulate(hop[None, :] + ts[:, None] * (leap - hop)[None, :])
        flight = longest_flight(trials)
        return {"reach_m": (float(flight[0]), float(flight[-1])),
                "falling_t": [float(t) for t, f in zip(ts, trials.fell | trials.diverged,
                                                      strict=True) if f]}
    finally:
        problem.close()


def measure(folder: Path) -> dict:
    """The leap figures of one result folder."""
    summary = json.loads((folder / "summary.json").read_text())
    controller = Controller.load(folder / "controller.json")
    advance = summary["cycle_advance_m"]
    flights = summary["flights"]
    entries = cycle_starts(controller, summary["sim_s"])
    longest = max(flights, key=lambda f: f["length_m"]) if flights else None
    row = {"seed": summary["seed"], "hop_m": summary.get("base_distance_m"),
           "fell": summary["fell"], "blends": summary.get("blend_check"),
           "gait": gait_check_text(summary.get("gait_check")),
           "again": searched_again(summary), **family(controller)}
    if longest is None:
        return {**row, "cycle": None}
    # The cycle that the take-off falls in: the last entry at or before it.
    cycle = max(i for i, t in enumerate(entries) if t <= longest["start_s"] + 1e-9)
    cycle = min(cycle, len(advance) - 1)
    others = advance[:cycle] + advance[cycle + 1:]
    median = statistics.median(others) if others else float("nan")
    lasting = max(f["duration_s"] for f in flights)
    return {**row, "cycle": cycle, "advance_m": advance[cycle],
            "ratio": advance[cycle] / median if median > 0 else float("inf"),
            "length_m": longest["length_m"], "duration_s": longest["duration_s"],
            "longest_lasting": longest["duration_s"] >= lasting}


def searched_again(summary: dict) -> str:
    """Which of the recipe's second searches ran, and which result was kept."""
    runs = [(why, summary[key]["kept"]) for key, why in (
        ("count_falls_fallback", "falls counted"), ("fallback_base", "on a second base"))
        if key in summary]
    return "; ".join(f"{why}, {'the second' if kept != 'first_search' else 'the first'} kept"
                     for why, kept in runs) or "no"


def leap_holds(m: dict) -> bool:
    return (m["cycle"] is not None and not m["fell"] and m["ratio"] >= RATIO
            and m["longest_lasting"])


def family_holds(m: dict) -> bool:
    b = m["blends"]
    return b is not None and b["blends_fell"] == 0 and abs(b["spearman"]) >= BLEND_MONOTONE


def cells(m: dict) -> list[str]:
    hop = "-" if m["hop_m"] is None else f"{m['hop_m']:.2f}"
    if m["cycle"] is None:
        leap = flight = "no flight"
    else:
        leap = f"{m['ratio']:.2f} ({m['advance_m']:.2f} m)"
        what = "yes" if m["longest_lasting"] else "longest, not the longest-lasting"
        flight = f"{what}: {m['length_m']:.2f} m, {m['duration_s']:.2f} s"
    b = m["blends"]
    blends = "-" if b is None else f"{b['blends_fell']}, {b['spearman']:.2f}"
    if m["falling_t"]:
        blends += " (t = " + ", ".join(f"{16 * t:.0f}/16" for t in m["falling_t"]) + ")"
    reach = f"{m['reach_m'][0]:.2f} → {m['reach_m'][1]:.2f}"
    both = {(True, True): "both", (True, False): "the leap", (False, True): "the family",
            (False, False): "neither"}[leap_holds(m), family_holds(m)]
    return [hop, leap, flight, reach, blends, m["gait"], m["again"], both]


def table(measured: list[dict]) -> str:
    measured = sorted(measured, key=lambda m: m["seed"])
    names = ["its hop (m over the hop's horizon)", "leap cycle / median of the others",
             "its flight the longest (length, duration)",
             "the family's longest flight, hop → leap (m)",
             "the 17 blends with the hop: fall, rho", "gait check", "searched again",
             "targets met"]
    columns = [cells(m) for m in measured]
    lines = ["| `luxo_leap`, seed | " + " | ".join(str(m["seed"]) for m in measured) + " |",
             "|---|" + "---|" * len(measured)]
    lines += [f"| {name} | " + " | ".join(c[i] for c in columns) + " |"
              for i, name in enumerate(names)]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    folders = result_folders([Path(a) for a in argv])
    if not folders:
        print(f"no result folders (with summary.json) in {' '.join(argv)}", file=sys.stderr)
        return 2
    print(table([measure(f) for f in folders]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
