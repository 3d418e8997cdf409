import sys

from .blender import configure_cli  # imports bpy only when its subcommands run
from .cli import main

sys.exit(main(extensions=[configure_cli]))
