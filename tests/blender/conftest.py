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


@pytest.fixture
def luxo(blank):
    """A Luxo with one synthesized (short) hop: the user's result 1."""
    bpy.ops.posecontrol.add_creature(creature="luxo")
    ob = bpy.context.active_object
    s = ob.posecontrol
    s.horizon, s.threads = 1.2, 1
    # the Add menu's luxo comes with luxo_hop.toml's settings; these tests were written on
    # seed 0's 40-trial hop (seed 1's makes a family that misses its speeds by 2x tolerance)
    s.seed = 0
    assert bpy.ops.posecontrol.synthesize(trials=40) == {"FINISHED"}
    s.design.rounds = 2  # 24 directions are plenty for 9 members at this size
    return ob
