"""The Blender layer: bpy only, on top of posecontrol.core.

Importing this package does not import bpy (the command line imports ``blender.cli`` for its
argument hooks); ``register`` does. Modules register in order and unregister in reverse.
"""

from __future__ import annotations

_MODULES = ("props", "operators", "background", "variations", "design", "panels", "cli")


def _modules():
    import importlib

    return [importlib.import_module(f".{name}", __name__) for name in _MODULES]


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()
