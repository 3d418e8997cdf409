"""Fixtures the command-line tests share; the expensive ones run once a session."""

from __future__ import annotations

import pytest
from testkit import HOP

from posecontrol import cli


@pytest.fixture(scope="session")
def controller_json(tmp_path_factory):
    """A luxo_hop controller.json from a small run."""
    out = tmp_path_factory.mktemp("ctl") / "hop"
    assert cli.main(["run", HOP, "--out", str(out), "--trials", "20", "--threads", "1",
                     "--seed", "3"]) == 0
    return out / "controller.json"
