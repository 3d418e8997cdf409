"""`posecontrol bake-all`: several .blend files baked, each in a fresh process, saved whole
into --out or over themselves (the previous version kept as .blend1), a table of it all."""

import json

import bpy

from posecontrol import cli


def shot(path, creature: str | None) -> None:
    """A small shot: a bundled creature with its graph stored, 1 s long; or no creature."""
    bpy.ops.wm.read_homefile(app_template="")
    if creature is not None:
        bpy.ops.posecontrol.add_creature(creature=creature)
        bpy.context.active_object.posecontrol.horizon = 1.0
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


def summary_of(capsys) -> tuple[dict, str]:
    printed = capsys.readouterr()
    return json.loads(printed.out.strip().splitlines()[-1]), printed.err


def test_three_shots_are_baked_into_out_with_a_table(blank, tmp_path, capsys):
    files = []
    for name, creature in (("a", "luxo"), ("b", "walker"), ("c", "luxo")):
        files.append(tmp_path / f"{name}.blend")
        shot(files[-1], creature)
    before = {f: f.read_bytes() for f in files}
    out = tmp_path / "baked"
    assert cli.main(["bake-all", *map(str, files), "--out", str(out), "--trials", "12",
                     "--workers", "2"]) == 0
    summary, err = summary_of(capsys)
    assert (summary["files"], summary["baked"], summary["failed"]) == (3, 3, 0)
    assert all(f.read_bytes() == data for f, data in before.items())  # inputs untouched
    table = json.loads((out / "bake-all.json").read_text())["files"]
    assert [r["saved"] for r in table] == [str(out / f.name) for f in files]
    assert (out / "bake-all.csv").read_text().count("\n") == 4
    for row, creature in zip(table, ("luxo", "walker", "luxo")):
        assert row["status"] == "baked" and row["armatures"] == [creature]
        bpy.ops.wm.open_mainfile(filepath=row["saved"])
        ob = bpy.data.objects[creature]
        assert [r.name for r in ob.posecontrol.results] == ["Result 1"]
        assert ob.animation_data.action is ob.posecontrol.results[0].action
        assert ob.animation_data.action.name == row["details"][0]["action"]
        assert f"{row['file']}" in err
    assert sorted(p.name for p in out.iterdir()) == [
        "a.blend", "b.blend", "bake-all.csv", "bake-all.json", "c.blend"]  # nothing staged


def test_in_place_keeps_the_previous_version_and_a_bad_file_fails_alone(blank, tmp_path,
                                                                        capsys):
    good, empty = tmp_path / "good.blend", tmp_path / "empty.blend"
    shot(good, "luxo")
    shot(empty, None)
    original = good.read_bytes()
    assert cli.main(["bake-all", str(empty), str(good), "--trials", "8", "--workers", "1"]) == 1
    summary, err = summary_of(capsys)
    rows = {r["file"]: r for r in summary["results"]}
    assert rows[str(empty)]["status"] == "failed"
    assert "no armature has a graph stored on it" in rows[str(empty)]["error"]
    assert f"posecontrol: error: {empty}: " in err
    assert rows[str(good)]["status"] == "baked"
    assert (tmp_path / "good.blend1").read_bytes() == original
    assert not (tmp_path / "empty.blend1").exists()
    bpy.ops.wm.open_mainfile(filepath=str(good))
    assert len(bpy.data.objects["luxo"].posecontrol.results) == 1
    # --out never saves over an input
    assert cli.main(["bake-all", str(good), "--out", str(tmp_path)]) == 2
    assert "is an input" in capsys.readouterr().err
