"""Run every synthesis recipe in examples/ and write the README's results table.

Usage: python tools/results_table.py README.md   (``make results``)
       python tools/results_table.py README.md RECIPE...   (re-measure only those rows)

The table sits between the README's ``<!-- results:start -->`` and ``<!-- results:end -->``
markers; everything in it is measured by this run on this machine.
"""

from __future__ import annotations

import os
import platform
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from posecontrol.core import recipes  # noqa: E402
from posecontrol.core.problem import gait_check_text  # noqa: E402
from posecontrol.core.synthesis import run_recipe  # noqa: E402

START, END = "<!-- results:start -->", "<!-- results:end -->"


OFFLINE_TRIALS = 10_000  # a recipe with a larger budget is an offline search (an hour or more)


def synthesis_recipes() -> tuple[list[Path], list[Path]]:
    """(recipes the table runs, offline searches it only names); parameterization files
    (with a [parameterized] table) are neither."""
    paths, offline = [], []
    for path in sorted((ROOT / "examples").glob("*.toml")):
        with path.open("rb") as f:
            if "parameterized" in tomllib.load(f):
                continue
        search = recipes.load(path).search
        budget = search.random_trials + search.local_trials
        (offline if budget > OFFLINE_TRIALS else paths).append(path)
    return paths, offline


def row(path: Path) -> str:
    result = run_recipe(recipes.load(path))
    s = result.summary
    checks = s.get("gait_check")
    robust = "-" if checks is None else ("yes" if checks["passed"] else
                                         f"no ({gait_check_text(checks)})")
    if s["diverged"]:
        return (f"| {s['recipe']} | {s['creature']} | diverged: {s['divergence']['what']} "
                f"| | | | {robust} | | | {s['trials']} | |")
    own = s["wall_s"] - (result.base.summary["wall_s"] if result.base else 0.0)
    print(f"{s['recipe']}: {s}", file=sys.stderr)
    return (f"| {s['recipe']} | {s['creature']} | {s['score']:.3f} | {s['distance_m']:.2f} | "
            f"{s['speed_mps']:.2f} | {'yes' if s['fell'] else 'no'} | {robust} | "
            f"{1000 * s['penetration_max_m']:.1f} | {s['slip_m']:.2f} | "
            f"{s['trials']} | {own:.1f} |")


def table() -> str:
    paths, offline = synthesis_recipes()
    rows = [row(p) for p in paths]
    skipped = ", ".join(f"`{p.stem}`" for p in offline)
    when = time.strftime("%Y-%m-%d")
    return "\n".join([
        f"Measured by `make results` on {when}: {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, default seeds and budgets. *fell*: the chosen controller "
        "fell within the horizon (a recovery, which starts fallen, fell if it did not get up "
        "and stay up); *robust*: the gait check, upright for twice the horizon and within 10 % "
        "distance at half the timestep (every recipe whose graph cycles; in brackets why not). "
        "*sink*: the deepest any link went below the ground; *slip*: how far links in contact "
        "skidded, summed. Wall time excludes a derived recipe's base synthesis."
        + (f" Offline searches, not run here (over {OFFLINE_TRIALS:,} trials): {skipped}."
           if offline else ""),
        "",
        "| recipe | creature | score | distance (m) | speed (m/s) | fell | robust | sink (mm) "
        "| slip (m) | trials | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
    ])


def rerow(old_table: str, names: list[str]) -> str:
    """The table with the rows of the named recipes re-measured, the others as they were."""
    paths, _ = synthesis_recipes()
    by_name = {p.stem: p for p in paths}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise SystemExit(f"not a recipe of the table: {', '.join(unknown)}")
    lines = old_table.strip("\n").split("\n")
    for name in names:
        fresh = row(by_name[name])
        at = [i for i, line in enumerate(lines) if line.startswith(f"| {name} |")]
        if not at:
            raise SystemExit(f"the table has no row for {name}: run it whole")
        lines[at[0]] = fresh
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    readme = Path(argv[1]) if len(argv) > 1 else ROOT / "README.md"
    text = readme.read_text()
    if START not in text or END not in text:
        print(f"{readme}: no {START} ... {END} markers to fill", file=sys.stderr)
        return 1
    head, rest = text.split(START, 1)
    old, tail = rest.split(END, 1)
    body = rerow(old, argv[2:]) if len(argv) > 2 else table()
    # Read again: the README may have been edited while the recipes ran.
    text = readme.read_text()
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{START}\n{body}\n{END}{tail}")
    print(f"wrote the results table to {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
