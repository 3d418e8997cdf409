"""Print README's per-seed table of the Luxo leap (Figure 6B-D) as markdown.

Usage: python tools/leap_seeds.py DIR...

Each DIR is a ``run`` result folder of ``luxo_leap`` (its ``summary.json`` and
``controller.json``) or a sweep folder holding such results (``examples/sweeps/
luxo_leap_seeds.toml``); columns go in seed order. The leap cycle is the cycle (from one
entry into the hop's first pose to the next) in which the longest flight takes off; its ratio
is its centre-of-mass advance over the median of the other cycles' (the target: 1.5 or more,
with its flight the longest, in length and in duration). The family target: none of the 17
blends with the hop falls, and the longest flight is monotone in the blend (|rho| >= 0.9).
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from posecontrol.core.controller import Controller  # noqa: E402
from posecontrol.core.problem import BLEND_MONOTONE  # noqa: E402

RATIO = 1.5  # the issue's target: the leap cycle's advance over the others' median


def result_folders(paths: list[Path]) -> list[Path]:
    """The result folders named, or held one level down by a sweep folder named."""
    found = []
    for path in paths:
        if (path / "summary.json").is_file():
            found.append(path)
        else:
            found += sorted(p.parent for p in path.glob("*/summary.json"))
    return found


def cycle_starts(controller: Controller, horizon: float) -> list[float]:
    """Times (s) at which the schedule enters a copy of its first pose: the cycles'
    starts, as ``cycle_advance_m`` counts them."""
    starts, visited = controller.graph.segments(horizon)
    home = controller.graph.start.split("@")[0]
    return [float(t) for t, name in zip(starts, visited, strict=True)
            if name.split("@")[0] == home]


def measure(folder: Path) -> dict:
    """The leap figures of one result folder."""
    summary = json.loads((folder / "summary.json").read_text())
    controller = Controller.load(folder / "controller.json")
    advance = summary["cycle_advance_m"]
    flights = summary["flights"]
    entries = cycle_starts(controller, summary["sim_s"])
    longest = max(flights, key=lambda f: f["length_m"]) if flights else None
    row = {"seed": summary["seed"], "hop_m": summary.get("base_distance_m"),
           "fell": summary["fell"], "blends": summary.get("blend_check")}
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
        leap = f"{m['ratio']:.1f} ({m['advance_m']:.2f} m)"
        what = "yes" if m["longest_lasting"] else "longest, not the longest-lasting"
        flight = f"{what}: {m['length_m']:.2f} m, {m['duration_s']:.2f} s"
    b = m["blends"]
    blends = "-" if b is None else f"{b['blends_fell']}, {b['spearman']:.2f}"
    both = {(True, True): "both", (True, False): "the leap", (False, True): "the family",
            (False, False): "neither"}[leap_holds(m), family_holds(m)]
    return [hop, leap, flight, blends, both]


def table(measured: list[dict]) -> str:
    measured = sorted(measured, key=lambda m: m["seed"])
    names = ["its hop (m in 4 s)", "leap cycle / median of the others",
             "its flight the longest (length, duration)",
             "the 17 blends with the hop: fall, rho", "targets met"]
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
