import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from testkit import REPO


def test_built_zip_installs_and_synthesizes_in_a_fresh_session(tmp_path):
    dist = tmp_path / "dist"
    build = subprocess.run([sys.executable, str(REPO / "tools" / "package.py"),
                            "--only-current", "--dist", str(dist)],
                           capture_output=True, text=True, cwd=REPO)
    if build.returncode and "pip" in build.stderr and "download" in build.stderr.lower():
        pytest.skip(f"could not download the MuJoCo wheel: {build.stderr[-300:]}")
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    (zip_path,) = dist.glob("posecontrol-*-linux_x64.zip")
    with zipfile.ZipFile(zip_path) as zf:
        tops = {name.split("/")[0] for name in zf.namelist()}
    assert {"posecontrol", "__init__.py", "blender_manifest.toml"} <= tops
    assert not tops & {"benchmarks", "tests", "tools", "ruff.toml", "pytest.ini"}, tops
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(tmp_path / "user")}
    run = subprocess.run([sys.executable, str(Path(__file__).with_name("install_check.py")),
                          str(zip_path)], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["status"] == ["FINISHED"] and report["results"] == 1
    assert str(tmp_path / "user") in report["mujoco"]  # the bundled wheel, not the venv's
