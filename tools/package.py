"""Build the extension zips with Blender's own tool and validate them.

    python tools/package.py [--only-current [--python X.Y]] [--dist dist]

Downloads the MuJoCo wheels (tools/fetch_wheels.py), stages what ships (the manifest's
[build] rules apply), and runs ``blender_ext.py build --split-platforms`` then ``validate``
on each zip. ``--only-current`` builds just linux-x64 for this interpreter's Python (tests).
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPS = ("__init__.py", "blender_manifest.toml", "posecontrol", "examples", "README.md",
         "LICENSE")
WHEEL_PLATFORMS = {"manylinux": "linux-x64", "macosx": "macos-arm64", "win_amd64": "windows-x64"}

sys.path.insert(0, str(ROOT / "tools"))
import fetch_wheels  # noqa: E402


def blender_ext() -> Path:
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("package needs the bpy module (make venv) for Blender's blender_ext.py")
    for location in spec.submodule_search_locations:
        found = sorted(Path(location).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if found:
            return found[-1]
    raise SystemExit("blender_ext.py not found inside the bpy module")


def stage(wheels: list[Path], where: Path) -> Path:
    if where.exists():
        shutil.rmtree(where)
    where.mkdir(parents=True)
    for name in SHIPS:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, where / name, ignore=shutil.ignore_patterns("__pycache__"))
        elif src.exists():
            shutil.copy2(src, where / name)
    (where / "wheels").mkdir()
    for wheel in wheels:
        shutil.copy2(wheel, where / "wheels" / wheel.name)
    # The manifest lists exactly the wheels staged, and the platforms they cover.
    text = (where / "blender_manifest.toml").read_text()
    platforms = sorted({p for key, p in WHEEL_PLATFORMS.items()
                        for w in wheels if key in w.name})
    listed = "".join(f'  "./wheels/{w.name}",\n' for w in wheels)
    text = re.sub(r"wheels = \[.*?\]\n", f"wheels = [\n{listed}]\n", text, flags=re.S)
    text = re.sub(r"platforms = \[.*?\]\n",
                  "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n", text)
    tomllib.loads(text)  # still valid TOML
    (where / "blender_manifest.toml").write_text(text)
    return where


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dist", default=str(ROOT / "dist"))
    parser.add_argument("--only-current", action="store_true")
    parser.add_argument("--python", metavar="X.Y",
                        help="with --only-current: the Python of the Blender that installs the "
                             "zip (a distribution's Blender runs on the system's), not this one")
    args = parser.parse_args(argv)
    python = args.python or f"{sys.version_info.major}.{sys.version_info.minor}"
    fetch_args = ["--dest", str(ROOT / "wheels")] + (
        ["--only-current", "--python", python] if args.only_current else [])
    fetch_wheels.main(fetch_args)
    if args.only_current:
        tag = "cp" + python.replace(".", "")
        wheels = sorted((ROOT / "wheels").glob(f"mujoco_core-*-{tag}-*manylinux*.whl"))
    else:
        wheels = sorted((ROOT / "wheels").glob("mujoco_core-*.whl"))
    wheels += sorted((ROOT / "wheels").glob(f"cma-{fetch_wheels.CMA_VERSION}-py3-none-any.whl"))
    dist = Path(args.dist)
    dist.mkdir(parents=True, exist_ok=True)
    source = stage(wheels, dist / "stage")
    tool = blender_ext()
    subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(source),
                    "--output-dir", str(dist), "--split-platforms"], check=True)
    shutil.rmtree(source)
    zips = sorted(dist.glob("posecontrol-*.zip"))
    for z in zips:
        subprocess.run([sys.executable, str(tool), "validate", str(z)], check=True)
        print(z)
    return 0


if __name__ == "__main__":
    sys.exit(main())
