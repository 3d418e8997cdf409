"""The extension zip carries MuJoCo for every CPython a supported Blender may run on."""

import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import fetch_wheels  # noqa: E402

# Blender 4.5-5.0 embed 3.11, 5.1+ embed 3.13, Debian's 5.2 runs on the system's 3.14.
SUPPORTED_PYTHONS = ("3.11", "3.12", "3.13", "3.14")
WHEEL_TAGS = {"linux-x64": "manylinux", "macos-arm64": "macosx_11_0_arm64",
              "windows-x64": "win_amd64"}


def test_every_supported_python_and_platform_gets_a_mujoco_wheel():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    listed = manifest["wheels"]
    assert set(SUPPORTED_PYTHONS) <= set(fetch_wheels.PYTHONS)
    for platform in manifest["platforms"]:
        for python in SUPPORTED_PYTHONS:
            tag = "cp" + python.replace(".", "")
            matches = [w for w in listed if f"-{tag}-{tag}-" in w and WHEEL_TAGS[platform] in w]
            assert matches, f"no mujoco_core wheel for {tag} on {platform} in the manifest"
            assert all(fetch_wheels.MUJOCO_VERSION in w for w in matches)


def _pins(path: Path) -> dict[str, str]:
    lines = (line.split("#")[0].strip() for line in path.read_text().splitlines())
    return dict(line.split("==") for line in lines if line)


def test_pyproject_pins_what_the_requirements_files_pin():
    """`pip install .` gets the versions the tests run on; its extras those of .venv-extras."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = _pins(ROOT / "requirements.txt")
    for requirement in project["dependencies"]:
        name, version = requirement.split(";")[0].strip().split("==")
        if name in runtime:
            assert runtime[name] == version, requirement
        else:  # numpy: as each Blender's bpy pins it
            pinned = {_pins(ROOT / f).get(name) for f in ("requirements-blender53.txt",
                                                           "requirements-blender45.txt")}
            assert version in pinned, requirement
    extras = {r.split("==")[0]: r.split("==")[1] for reqs in project["optional-dependencies"]
              .values() for r in reqs if ";" not in r}
    for name, version in _pins(ROOT / "requirements-extras.txt").items():
        assert extras.get(name) == version, name
    assert project["scripts"]["posecontrol"] == "posecontrol.__main__:console"
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["version"] == project["version"]
    assert "/pyproject.toml" in manifest["build"]["paths_exclude_pattern"]
