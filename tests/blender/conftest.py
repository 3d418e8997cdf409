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
