"""The table tools behind README's measured figures (tools/), run as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from testkit import REPO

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
