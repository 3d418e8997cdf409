"""Plain constants and helpers the tests share (no fixtures: those are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"

# A small valid Luxo recipe that the recipe and validation tests vary one key at a time.
GOOD_RECIPE = """
[recipe]
name = "ok"
creature = "luxo"
horizon = 1.0

[graph]
topology = "cyclic"
states = ["A", "B", "C"]
period = 0.6

[graph.poses.A]
lower_arm = 0.3

[objective]
kind = "distance"

[search]
random_trials = 4
local_trials = 4
"""
