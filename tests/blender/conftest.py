"""Blender tests: the extension is registered once per session and Blender is reset to its
factory startup file before every test (the MolecularNodes way)."""

import pytest

bpy = pytest.importorskip("bpy")

import posecontrol.blender as extension  # noqa: E402


@pytest.fixture(scope="session")
def registered():
    extension.register()
    yield extension
    extension.unregister()


@pytest.fixture
def blank(registered):
    bpy.ops.wm.read_homefile(app_template="")
    yield bpy.context
    bpy.ops.wm.read_homefile(app_template="")


def draw_rig(bones, name="drawn"):
    """A hand-drawn armature: ``bones`` is [(name, parent, head xyz, tail xyz)], default roll
    (so hinge channels are quaternions unless the bone happens to align)."""
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for bone, parent, head, tail in bones:
        eb = arm.edit_bones.new(bone)
        eb.head, eb.tail = head, tail
        if parent:
            eb.parent = made[parent]
        made[bone] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


HOPPER = [  # a little two-legged hopper drawn in front view; names are not identifiers
    ("body", None, (0, 0, 0.5), (0.4, 0, 0.55)),
    ("leg.L", "body", (0.0, 0, 0.5), (-0.05, 0, 0.25)),
    ("shin.L", "leg.L", (-0.05, 0, 0.25), (0.05, 0, 0.02)),
    ("leg.R", "body", (0.35, 0, 0.5), (0.38, 0, 0.25)),
    ("shin.R", "leg.R", (0.38, 0, 0.25), (0.45, 0, 0.02)),
]
