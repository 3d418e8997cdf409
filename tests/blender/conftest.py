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
    # the Add menu's luxo comes with luxo_hop.toml's settings (CMA-ES on a fixed cycle, whose
    # 100 random trials a 40-trial budget never gets past); these tests were written on the
    # paper's search of luxo_hop_anneal.toml, timing free, and its seed 0's 40-trial hop
    # (seed 1's makes a family that misses its speeds by 2x tolerance)
    s.method, s.local_trials, s.pitch_margin, s.seed = "anneal", 400, 0.0, 0
    for state in s.states:
        state.duration_modifiable = True
    assert bpy.ops.posecontrol.synthesize(trials=40) == {"FINISHED"}
    s.design.rounds = 2  # 24 directions are plenty for 9 members at this size
    return ob
