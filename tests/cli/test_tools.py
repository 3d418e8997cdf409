"""The table tools behind README's measured figures (tools/), run as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from testkit import DERIVED_HEAD, GOOD_RECIPE, REPO

from posecontrol import cli

TOOLS = REPO / "tools"


def tool(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOLS / args[0]), *map(str, args[1:])],
                          capture_output=True, text=True, cwd=REPO, timeout=600)


def test_perturbed_falls_counts_the_controller_itself_when_nothing_moves(controller_json):
    folder = controller_json.parent
    summary = json.loads((folder / "summary.json").read_text())
    done = tool("perturbed_falls.py", folder, "--copies", "3", "--noise", "0,0.5", "--json")
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout.splitlines()[0])
    assert row["distance_m"] == pytest.approx(summary["distance_m"], abs=0.006)
    # Unmoved, every copy is the controller: all fall with it, or none does.
    assert row["falls"]["0"] == 3 * row["fell"]
    assert 0 <= row["falls"]["0.5"] <= 3
    table = tool("perturbed_falls.py", folder.parent, "--copies", "3", "--noise", "0")
    assert table.returncode == 0, table.stderr
    assert f"| {summary['seed']} | " in table.stdout
    assert f"| {3 * row['fell']} of 3 |" in table.stdout


def test_a_tool_refuses_a_folder_with_no_result_naming_it(tmp_path):
    done = tool("perturbed_falls.py", tmp_path)
    assert done.returncode != 0
    assert f"{tmp_path}: no summary.json in it or in its folders" in done.stderr


def test_leap_seeds_tabulates_a_leap_and_the_searches_that_ran_for_it(tmp_path):
    # A leap of the test lamp's gait, blend-checked as luxo_leap's, with a second base to
    # search on where it fails its checks (at this budget it does).
    (tmp_path / "base.toml").write_text(GOOD_RECIPE)
    (tmp_path / "leap.toml").write_text(
        DERIVED_HEAD.replace('base = "base.toml"', 'base = "base.toml"\nblend_check = "leap"')
        + 'modifiable = ["B@2"]\n[search]\nrandom_trials = 0\nlocal_trials = 4\n'
          '[fallback_base]\n"search.random_trials" = 2\n')
    out = tmp_path / "runs" / "leap"
    assert cli.main(["run", str(tmp_path / "leap.toml"), "--out", str(out), "--threads", "1",
                     "--seed", "4"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    done = tool("leap_seeds.py", tmp_path / "runs")
    assert done.returncode == 0, done.stderr
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")[1].strip(" |")
            for line in done.stdout.splitlines()[2:]}
    assert done.stdout.startswith("| `luxo_leap`, seed | 4 |")
    # The family's leap end is the result itself: its longest flight is the summary's.
    longest = max((f["length_m"] for f in summary["flights"]), default=0.0)
    assert rows["the family's longest flight, hop → leap (m)"].endswith(f"→ {longest:.2f}")
    kept = summary["fallback_base"]["kept"]
    assert rows["searched again"] == (
        f"on a second base, {'the first' if kept == 'first_search' else 'the second'} kept")
    # The blends the tool simulates again fall where the search's blend check saw them fall.
    cell = rows["the 17 blends with the hop: fall, rho"]
    falling = cell.split("(t = ")[1].rstrip(")").split(", ") if "(t = " in cell else []
    assert len(falling) == summary["blend_check"]["blends_fell"], cell
