"""The core runs without Blender: importing every core module never imports bpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from testkit import REPO

SCRIPT = """
import importlib, json, pkgutil, sys
import posecontrol.core as core
names = sorted(m.name for m in pkgutil.iter_modules(core.__path__, "posecontrol.core."))
for name in names:
    importlib.import_module(name)
print(json.dumps({"modules": names,
                  "bpy": sorted(m for m in sys.modules if m == "bpy" or m.startswith("bpy."))}))
"""


def test_core_imports_without_bpy():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    expected = {"creature", "creatures", "graph", "trials", "objectives", "search", "recipes",
                "synthesis", "figures"}
    assert {n.rsplit(".", 1)[1] for n in result["modules"]} >= expected
    assert result["bpy"] == [], f"core modules imported {result['bpy']}"
