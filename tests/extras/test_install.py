"""`pip install .` gives the `posecontrol` command outside the checkout (`make test-extras`
installs it into .venv-extras)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from testkit import EXAMPLES, REPO

COMMAND = Path(sys.executable).parent / "posecontrol"
pytestmark = pytest.mark.skipif(not COMMAND.exists(), reason="posecontrol is not pip-installed "
                                "in this environment (make test-extras installs it)")


def test_the_installed_command_runs_from_anywhere(tmp_path):
    env = {"PATH": str(COMMAND.parent), "HOME": str(tmp_path)}  # no PYTHONPATH to the checkout
    where = subprocess.run([sys.executable, "-c", "import posecontrol; print(posecontrol.__file__)"
                            ], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    installed = Path(where.stdout.strip())
    assert "site-packages" in installed.parts and not installed.is_relative_to(REPO / "posecontrol")
    helped = subprocess.run([str(COMMAND), "--help"], cwd=tmp_path, env=env,
                            capture_output=True, text=True, check=True)
    assert all(name in helped.stdout for name in ("run", "sweep", "bake-all", "bake"))
    ran = subprocess.run([str(COMMAND), "run", str(EXAMPLES / "luxo_hop.toml"), "--out", "hop",
                          "--trials", "12", "--threads", "1"], cwd=tmp_path, env=env,
                         capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout.strip().splitlines()[-1])["trials"] == 12
    assert (tmp_path / "hop" / "controller.json").is_file()
