"""The Blender layer: bpy only, on top of posecontrol.core.

Importing this package does not import bpy; ``register`` does. Modules register in order
(property groups first, the command-line entry last) and unregister in reverse.
"""

from __future__ import annotations


def _modules():
    from . import (
        background,
        blend,
        cli,
        controller,
        creatures,
        families,
        graph,
        panels,
        props,
        synthesis,
        variations,
    )

    return (props, background, creatures, graph, synthesis, controller, variations, blend,
            families, panels, cli)


def register():
    for module in _modules():
        module.register()


def unregister():
    for module in reversed(_modules()):
        module.unregister()


def configure_cli(subparsers) -> None:
    """The command line's Blender extension (``run --blend/--render``, ``bake``)."""
    from . import cli

    cli.configure(subparsers, register=register)
