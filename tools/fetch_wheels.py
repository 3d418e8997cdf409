"""Download the wheels the extension bundles (never committed: wheels/ is ignored): the native
MuJoCo module per platform and Python, and pure-Python cma.

MuJoCo 4.x ships its compiled module, and ``mujoco/__init__.py`` itself, in ``mujoco_core``;
the ``mujoco`` wheel is pure Python and not needed inside Blender.

    python tools/fetch_wheels.py [--dest wheels] [--only-current [--python X.Y]]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import sysconfig
from pathlib import Path

MUJOCO_VERSION = "4.0.1"  # keep in step with requirements.txt
CMA_VERSION = "4.5.0"  # pure Python; the CMA-ES local search (numpy comes with Blender)
PYTHONS = ("3.11", "3.12", "3.13", "3.14")
# Blender 4.5-5.0 embed 3.11, 5.1+ embed 3.13; distribution builds (Debian's 5.2 runs on the
# system Python 3.14) may run on any CPython that MuJoCo ships a wheel for.
PLATFORMS = ("manylinux_2_28_x86_64", "macosx_11_0_arm64", "win_amd64")


def current_platform() -> str:
    plat = sysconfig.get_platform()
    if plat.startswith("linux") and plat.endswith("x86_64"):
        return "manylinux_2_28_x86_64"
    raise SystemExit(f"--only-current supports linux x86_64 only, not {plat}")


def fetch(dest: Path, pythons, platforms) -> list[Path]:
    dest.mkdir(parents=True, exist_ok=True)
    for py in pythons:
        for plat in platforms:
            tag = py.replace(".", "")
            if list(dest.glob(f"mujoco_core-{MUJOCO_VERSION}-cp{tag}-*{plat.split('_')[0]}*.whl")):
                continue
            subprocess.run(
                [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                 "--only-binary=:all:", "--platform", plat, "--python-version", py,
                 "--dest", str(dest), f"mujoco_core=={MUJOCO_VERSION}"],
                check=True,
            )
    if not list(dest.glob(f"cma-{CMA_VERSION}-*.whl")):
        subprocess.run(
            [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
             "--only-binary=:all:", "--dest", str(dest), f"cma=={CMA_VERSION}"],
            check=True,
        )
    return sorted([*dest.glob(f"mujoco_core-{MUJOCO_VERSION}-*.whl"),
                   *dest.glob(f"cma-{CMA_VERSION}-*.whl")])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dest", default="wheels")
    parser.add_argument("--only-current", action="store_true",
                        help="just one Python (this interpreter's unless --python) on linux "
                             "x86_64 (for tests)")
    parser.add_argument("--python", metavar="X.Y", help="with --only-current: that Python")
    args = parser.parse_args(argv)
    if args.only_current:
        pythons = (args.python or f"{sys.version_info.major}.{sys.version_info.minor}",)
        platforms = (current_platform(),)
    else:
        pythons, platforms = PYTHONS, PLATFORMS
    for wheel in fetch(Path(args.dest), pythons, platforms):
        print(wheel)
    return 0


if __name__ == "__main__":
    sys.exit(main())
