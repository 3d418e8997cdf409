"""``python -m posecontrol`` and the ``posecontrol`` command ``pip install .`` makes."""

import sys


def console() -> None:
    try:
        from .blender import configure_cli  # imports bpy only when its subcommands run
        from .cli import main
    except KeyboardInterrupt:  # Ctrl-C while numpy and mujoco load: no traceback either
        sys.exit(130)
    sys.exit(main(extensions=[configure_cli]))


if __name__ == "__main__":
    console()
