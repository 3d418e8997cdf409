import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import pytest
from blenderkit import not_empty
from testkit import REPO

from posecontrol.blender import cli as blender_cli
from posecontrol.blender import render
from posecontrol.blender.recipes import read_request
from posecontrol.core import recipes
from posecontrol.core.problem import gait_check_text
from posecontrol.core.synthesis import run_recipe


def test_run_blend_render_then_bake_through_the_cli_callback(blank, tmp_path, capsys):
    out = tmp_path / "luxo"
    code = blender_cli.command([
        "run", str(REPO / "examples" / "luxo_hop.toml"), "--out", str(out), "--trials", "12",
        "--threads", "1", "--blend", "--render", "--resolution", "160", "90",
        "--render-step", "20"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    blend = Path(summary["blend"])
    assert blend.exists() and (out / "controller.json").exists()
    frames = sorted((out / "frames").glob("*.png"))
    assert len(frames) == summary["frame_count"] >= 5
    assert not_empty(frames[0]) > 0.01  # the creature and the ground are in view
    assert not_empty(Path(summary["strobe"])) > 0.01
    if summary["clip"]:
        assert Path(summary["clip"]).stat().st_size > 1000
    assert (summary["render_engine"], summary["render_resolution"]) == ("workbench", [160, 90])
    assert _size(frames[0]) == (160, 90)

    # The scene as saved renders at 1080p in Workbench; a user's own size and engine are
    # what `bake --render` renders with.
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    r = bpy.context.scene.render
    assert (r.engine, r.resolution_x, r.resolution_y) == ("BLENDER_WORKBENCH", 1920, 1080)
    r.resolution_x, r.resolution_y = 128, 72
    bpy.ops.wm.save_mainfile()
    baked, clip = tmp_path / "again.blend", tmp_path / "again"
    code = blender_cli.command(["bake", str(blend), "--armature", summary["armature"],
                                "--trials", "6", "--threads", "1", "--out", str(baked),
                                "--render", str(clip), "--render-step", "30"])
    assert code == 0
    printed = capsys.readouterr()
    baked_summary = json.loads(printed.out.strip().splitlines()[-1])
    # a hop cycles: its gait check is in the summary, said on stderr as on the panel
    text = baked_summary["gait_check_text"]
    assert baked_summary["gait_check"] is not None
    assert text == gait_check_text(baked_summary["gait_check"])
    assert f"gait check: {text}" in printed.err
    assert (baked_summary["render_engine"], baked_summary["render_resolution"]) == (
        "workbench", [128, 72])
    assert _size(sorted((clip / "frames").glob("*.png"))[0]) == (128, 72)
    bpy.ops.wm.open_mainfile(filepath=str(baked))
    ob = bpy.data.objects[summary["armature"]]
    assert [r.name for r in ob.posecontrol.results] == ["Result 1", "Result 2"]
    assert ob.animation_data.action is ob.posecontrol.results[1].action
    assert ob.posecontrol.results[1].gait_text == text


def test_a_derived_recipes_scene_redoes_its_search_on_the_base_cycle(blank, tmp_path, capsys):
    # The stop unwinds its base's synthesized hop: the scene keeps that hop as its states
    # and the stop's unwinding, settle term and blend check, so Synthesize Motion there
    # searches the stop as `run` did, its blends with the hop going on checked.
    out = tmp_path / "stop"
    code = blender_cli.command(["run", str(REPO / "examples" / "luxo_stop.toml"), "--out",
                                str(out), "--trials", "4", "--threads", "1", "--blend"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert not any("without its blend check" in w for w in summary["warnings"])
    chosen = json.loads((out / "controller.json").read_text())["graph"]
    bpy.ops.wm.open_mainfile(filepath=summary["blend"])
    ob = bpy.data.objects[summary["armature"]]
    recipe = read_request(ob).recipe
    stop = recipes.load(REPO / "examples" / "luxo_stop.toml").objective
    assert (recipe.objective.settle_weight, recipe.objective.settle_after) == (
        stop.settle_weight, stop.settle_after)
    assert (recipe.blend_check, recipe.blend_guard) == ("stop_distance", 3)
    redone = run_recipe(recipe, threads=1).summary
    assert redone["blend_check"]["measure"] == "stop_distance"
    assert redone["blend_check"]["passed"] == summary["blend_check"]["passed"]
    graph = recipe.graph
    assert [s.name for s in graph.states] == [s["name"] for s in chosen["states"]]
    # The stop is the last of the recipe's four cycles, after the run-up's own in front.
    last = 4 + summary["run_up_cycles"]
    assert [s.name for s in graph.states if s.modifiable] == [f"{n}@{last}" for n in "ABC"]
    assert recipe.horizon == pytest.approx(json.loads((out / "controller.json").read_text())
                                           ["horizon"])
    # At 4 trials no stop stands, so the run searched again with the landing before the stop
    # too: the scene holds that second chain, the same chain with one more copy searched.
    searched = [s["name"] for s in chosen["states"] if s["modifiable"]]
    assert [s.name for s in recipe.fallback_graph.states if s.modifiable] == [
        f"C@{last - 1}", *(f"{n}@{last}" for n in "ABC")]
    if "fallback" in summary:
        assert searched == [s.name for s in recipe.fallback_graph.states if s.modifiable]
    else:
        assert searched == [s.name for s in graph.states if s.modifiable]
    # The copies search leaves alone are the base's hop, as the run had them.
    for state, ran in zip(graph.states, chosen["states"]):
        if ran["name"] not in searched:
            assert state.pose == pytest.approx(ran["pose"], abs=1e-6), state.name


def _size(png: Path) -> tuple[int, int]:
    image = bpy.data.images.load(str(png))
    try:
        return tuple(image.size)
    finally:
        bpy.data.images.remove(image)


def test_render_engines_on_request_and_the_scenes_own_otherwise(blank):
    scene = blank.scene
    scene.render.engine = "CYCLES"
    scene.render.resolution_x, scene.render.resolution_y = 1000, 500
    scene.render.resolution_percentage = 50
    assert render.setup(scene) == {"engine": "cycles", "resolution": [500, 250]}
    eevee = render.setup(scene, engine="eevee", resolution=(320, 180))
    assert eevee == {"engine": "eevee", "resolution": [320, 180]}
    assert scene.render.engine.startswith("BLENDER_EEVEE")
    assert render.setup(scene, engine="workbench")["engine"] == "workbench"


def test_bake_names_a_missing_armature(blank, tmp_path, capsys):
    path = tmp_path / "empty.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    assert blender_cli.command(["bake", str(path), "--armature", "nobody"]) == 2
    assert "no armature 'nobody'" in capsys.readouterr().err


def test_export_mjcf(blank, tmp_path):
    bpy.ops.posecontrol.add_creature(creature="luxo")
    path = tmp_path / "luxo.xml"
    assert bpy.ops.posecontrol.export_mjcf(filepath=str(path)) == {"FINISHED"}
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 3


def test_register_unregister_twice_through_the_root_entry(registered):
    import importlib.util
    import sys

    registered.unregister()
    try:
        spec = importlib.util.spec_from_file_location(
            "posecontrol_entry", REPO / "__init__.py", submodule_search_locations=[str(REPO)])
        entry = importlib.util.module_from_spec(spec)
        sys.modules["posecontrol_entry"] = entry
        spec.loader.exec_module(entry)
        for _ in range(2):
            entry.register()
            assert hasattr(bpy.types, "POSECONTROL_OT_synthesize")
            assert hasattr(bpy.types.Object, "posecontrol")
            assert hasattr(bpy.types, "VIEW3D_PT_posecontrol")
            entry.unregister()
            assert not hasattr(bpy.types, "POSECONTROL_OT_synthesize")
            assert not hasattr(bpy.types.Object, "posecontrol")
    finally:
        for name in [m for m in sys.modules if m.startswith("posecontrol_entry")]:
            del sys.modules[name]
        registered.register()


@pytest.mark.parametrize("argv, named", [
    (["bake", "missing.blend", "--armature", "Walker"], ["missing.blend", "no such .blend"]),
    (["bake", "folder.blend", "--armature", "Walker"], ["folder.blend", "folder"]),
    (["bake", "missing.blend", "--armature", "Walker", "--fps", "0"], ["--fps", "0"]),
    (["bake", "missing.blend", "--armature", "Walker", "--seed", "-1"], ["--seed", "-1"]),
])
def test_bake_refuses_bad_input_in_one_line(tmp_path, argv, named):
    (tmp_path / "folder.blend").mkdir()
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "posecontrol", *argv], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    message = proc.stderr.strip().splitlines()[-1]
    for name in named:
        assert name in message, f"{name!r} not in {message!r}"
