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
