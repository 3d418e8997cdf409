"""posecontrol as a Blender extension: the thin entry point Blender's loader calls.

Everything lives in ``posecontrol/``; imports stay relative because an installed extension
is namespaced as ``bl_ext.<repo>.posecontrol``.
"""


def register():
    from .posecontrol import blender

    blender.register()


def unregister():
    from .posecontrol import blender

    blender.unregister()
