"""Run in a fresh interpreter by test_blender_install.py: install the built zip into a
temporary BLENDER_USER_RESOURCES, enable it, and synthesize through it. The venv's own
mujoco is hidden so that `import mujoco` must come from the bundled wheel."""

import importlib.abc
import importlib.machinery
import json
import site
import sys

VENV_SITE = set(site.getsitepackages())


class HideVenvMujoco(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        if fullname != "mujoco" and not fullname.startswith("mujoco."):
            return None
        if fullname != "mujoco":
            return None  # submodules follow the package's own __path__
        paths = [p for p in sys.path if p not in VENV_SITE]
        return importlib.machinery.PathFinder.find_spec(fullname, paths)


sys.meta_path.insert(0, HideVenvMujoco())

# isort: off
import bpy  # noqa: E402  (bpy before addon_utils)
import addon_utils  # noqa: E402,F401
# isort: on

zip_path = sys.argv[1]
bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                         enable_on_install=True)
assert "bl_ext.user_default.posecontrol" in sys.modules, sorted(
    m for m in sys.modules if m.startswith("bl_ext"))
bpy.ops.posecontrol.add_creature(creature="luxo")
ob = bpy.context.active_object
ob.posecontrol.horizon, ob.posecontrol.threads = 0.5, 1
status = bpy.ops.posecontrol.synthesize(trials=6)
import mujoco  # noqa: E402

print(json.dumps({"status": sorted(status), "results": len(ob.posecontrol.results),
                  "mujoco": mujoco.__file__, "action": ob.animation_data.action.name}))
