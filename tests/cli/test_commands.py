"""The commands (run, simulate, mjcf, family, figure12), run as a user would:
python -m posecontrol ..., or cli.main in this process."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from testkit import EXAMPLES, HOP, REPO, strict_json

from posecontrol import cli
from posecontrol.cli import main

SUMMARY_KEYS = {"recipe", "creature", "score", "trials", "wall_s", "sim_s", "distance_m",
                "speed_mps", "fell", "seed"}


def posecontrol(*args, timeout=240):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "posecontrol", *map(str, args)], cwd=REPO,
                          env=env, capture_output=True, text=True, timeout=timeout)


def last_json(stdout: str) -> dict:
    lines = [line for line in stdout.splitlines() if line.strip()]
    assert lines, "no output on stdout"
    return json.loads(lines[-1])


@pytest.fixture(scope="module")
def hop_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hop")
    proc = posecontrol("run", "examples/luxo_hop.toml", "--out", out, "--trials", 30,
                       "--threads", 1, "--seed", 5)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_run_prints_a_json_summary_and_writes_the_controller(hop_run):
    out, proc = hop_run
    summary = last_json(proc.stdout)
    assert SUMMARY_KEYS <= set(summary)
    assert summary["recipe"] == "luxo_hop" and summary["creature"] == "luxo"
    assert summary["trials"] == 30 and summary["seed"] == 5
    # the whole steps nearest the 8-s horizon: 5,333 of Luxo's 1.5 ms
    assert summary["sim_s"] == pytest.approx(8.0, abs=summary["timestep"] / 2)
    assert summary["speed_mps"] == pytest.approx(summary["distance_m"] / summary["sim_s"],
                                                 abs=1e-3)
    assert isinstance(summary["fell"], bool) and summary["wall_s"] > 0
    controller = json.loads((out / "controller.json").read_text())
    assert controller["seed"] == 5
    assert controller["creature"]["name"] == "luxo"
    assert {"graph", "horizon", "timestep", "start"} <= set(controller)
    assert controller["graph"]["topology"] == "cyclic"
    assert [s["name"] for s in controller["graph"]["states"]] == ["A", "B", "C"]
    assert json.loads((out / "summary.json").read_text())["score"] == summary["score"]
    # Progress goes to stderr, not into the summary.
    assert "trial" in proc.stderr


def test_simulate_reproduces_the_run(hop_run):
    out, proc = hop_run
    ran = last_json(proc.stdout)
    sim = posecontrol("simulate", out / "controller.json")
    assert sim.returncode == 0, sim.stderr
    again = last_json(sim.stdout)
    assert again["distance_m"] == ran["distance_m"]
    assert again["fell"] == ran["fell"]
    assert again["score"] == pytest.approx(ran["score"], rel=1e-12, abs=1e-12)
    assert again["recipe"] == "luxo_hop" and again["seed"] == 5


def test_simulate_at_another_timestep_is_the_creature_at_that_step(hop_run, tmp_path, capsys):
    """A finer step from a sink warning is tried with ``simulate --timestep``: the result is
    the creature's at that step, its ground contact sized to it too, not the stored contact's
    time constant stepped finer."""
    from dataclasses import replace

    from posecontrol.core.controller import Controller

    out, _ = hop_run
    controller = Controller.load(out / "controller.json")
    finer = controller.timestep / 2
    assert main(["simulate", str(out / "controller.json"), "--timestep", str(finer)]) == 0
    stepped = last_json(capsys.readouterr().out)
    assert stepped["timestep"] == finer
    replace(controller, creature=replace(controller.creature, timestep=finer)).save(
        tmp_path / "finer.json")
    assert main(["simulate", str(tmp_path / "finer.json")]) == 0
    rebuilt = last_json(capsys.readouterr().out)
    for key in ("score", "distance_m", "penetration_max_m", "timestep"):
        assert stepped[key] == rebuilt[key], key


def test_bad_recipe_exits_non_zero_naming_file_and_key(tmp_path):
    text = (REPO / "examples" / "luxo_hop.toml").read_text()
    bad = tmp_path / "broken_hop.toml"
    bad.write_text(text.replace('topology = "cyclic"', 'topology = "cyclic"\nwobble = 3'))
    proc = posecontrol("run", bad, "--out", tmp_path / "out", "--trials", 4)
    assert proc.returncode != 0
    assert "broken_hop.toml" in proc.stderr
    assert "graph" in proc.stderr and "wobble" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "controller.json").exists()


def test_missing_recipe_file_exits_non_zero(tmp_path):
    proc = posecontrol("run", tmp_path / "nope.toml", "--out", tmp_path / "out")
    assert proc.returncode != 0
    assert "nope.toml" in proc.stderr and "Traceback" not in proc.stderr


def test_mjcf_subcommand_writes_a_loadable_model(tmp_path):
    import mujoco

    path = tmp_path / "walker.xml"
    proc = posecontrol("mjcf", "walker", "--out", path)
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc.stdout)["creature"] == "walker"
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 6


def test_cli_family_schedule_prints_the_visits_and_writes_the_trajectory(tmp_path, capsys):
    hop = (EXAMPLES / "luxo_hop.toml").read_text().replace("horizon = 8.0", "horizon = 1.2")
    (tmp_path / "hop.toml").write_text(hop)
    (tmp_path / "fam.toml").write_text(
        '[parameterized]\nkind = "family"\nrecipe = "hop.toml"\nmeasure = "speed"\n'
        '[optimize]\nobjective = "speed"\ndirections = 6\nlocal_trials = 6\n')
    out = tmp_path / "out"
    code = main(["family", str(tmp_path / "fam.toml"), "--trials", "40", "--out", str(out),
                 "--schedule", "0:-9.0,0.5:9.0", "--closest"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    lo, hi = summary["reachable"]
    visits = summary["schedule"]
    assert [v["requested"] for v in visits] == [-9.0 if v["time"] < 0.5 else 9.0 for v in visits]
    assert all(v["clipped"] for v in visits)  # both keys lie outside the family
    assert {round(v["target"], 4) for v in visits} == {lo, hi}
    assert summary["changes_at"] == [next(v["time"] for v in visits if v["time"] >= 0.5)]
    saved = np.load(out / "trajectory.npz")
    assert saved["times"][-1] == pytest.approx(1.2) and saved["ctrl"].shape[1] == 3
    assert json.loads((out / "summary.json").read_text())["visits"] == len(visits)

    # as for --value, the command refuses an out-of-range request unless --closest
    assert main(["family", str(tmp_path / "fam.toml"), "--trials", "40",
                 "--schedule", "0:9.0"]) == 4  # EXIT_OUT_OF_RANGE
    refused = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "outside what it reaches" in refused["error"] and refused["target"] == 9.0
    assert main(["family", str(tmp_path / "fam.toml"), "--trials", "40",
                 "--schedule", "0:x"]) == 2


def test_cli_figure12_out_writes_the_picture_beside_the_controllers(tmp_path, capsys):
    hop = (EXAMPLES / "luxo_hop.toml").read_text().replace("horizon = 8.0", "horizon = 1.2")
    (tmp_path / "hop.toml").write_text(hop)
    (tmp_path / "f12.toml").write_text(
        '[parameterized]\nkind = "figure12"\nrecipe = "hop.toml"\n'
        '[optimize]\nobjective = "speed"\nlocal_trials = 6\n')
    out = tmp_path / "out"
    code = main(["figure12", str(tmp_path / "f12.toml"), "--trials", "40", "--out", str(out)])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0
    assert summary["figure"] == "12" and summary["picture"] == str(out / "figure12.png")
    assert (out / "figure12.png").stat().st_size > 20_000
    assert {p.name for p in out.glob("*.json")} >= {"A.json", "B.json", "C.json", "E.json",
                                                    "summary.json"}
    assert json.loads((out / "summary.json").read_text())["picture"] == summary["picture"]


def test_divergence_exits_3_naming_what_and_when_with_strict_json(
        tmp_path, controller_json, monkeypatch, capsys):
    data = json.loads(controller_json.read_text())
    for link in data["creature"]["links"]:
        if link["name"] == "head":  # far too stiff for its inertia: the solver blows up
            link.update(kp=1e9, torque_limit=1e9, kd=0.0, armature=0.0)
    (tmp_path / "stiff.json").write_text(json.dumps(data))
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate", "stiff.json", "--out", "sim"]) == cli.EXIT_DIVERGED
    captured = capsys.readouterr()
    summary = strict_json(captured.out.splitlines()[-1])
    assert summary["diverged"] and summary["score"] is None
    assert "head" in summary["divergence"]["what"]
    error = captured.err.strip().splitlines()[-1]
    assert "diverged at" in error and " s" in error and "head" in error
    # The result is kept, in strict JSON; MuJoCo's warnings are in it and on stderr.
    assert strict_json((tmp_path / "sim" / "summary.json").read_text())["diverged"]
    assert summary["mujoco_warning_count"] >= 1
    assert "MuJoCo" in captured.err and "Traceback" not in captured.err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_a_failing_after_run_hook_keeps_the_search_result(tmp_path, capsys):
    def broken_blend(args, recipe, synthesis, out):
        raise RuntimeError("Blender could not save scene.blend")

    def extension(sub):
        sub.choices["run"].set_defaults(after_run=[broken_blend])

    out = tmp_path / "hop"
    assert cli.main(["run", HOP, "--out", str(out), "--trials", "20", "--threads", "1"],
                     extensions=[extension]) == 1
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert "could not save scene.blend" in message and str(out) in message
    assert (out / "controller.json").is_file()
    assert "could not save" in json.loads((out / "summary.json").read_text())["warnings"][-1]


# Each command's first step that searches: cut short there, as Ctrl-C, since the command
# would run a whole search.
SEARCHES = {"family": "experiments.run_family", "variations": "run_recipe",
            "figure12": "experiments.figure12"}


@pytest.mark.parametrize("command", sorted(SEARCHES))
def test_a_parameterized_command_searches_on_the_backend_asked_for(command, monkeypatch,
                                                                   capsys, tmp_path):
    seen = {}

    def cut_short(*args, **options):
        seen.update(options)
        raise KeyboardInterrupt

    monkeypatch.setattr(f"posecontrol.cli.commands.{SEARCHES[command]}", cut_short)
    recipe = str(EXAMPLES / "luxo_figure12.toml") if command == "figure12" else HOP
    argv = [command, recipe, "--out", str(tmp_path / "out")]
    assert main([*argv, "--backend", "mujoco"]) == cli.EXIT_CANCELLED
    assert seen["backend"] == "mujoco"
    assert not (tmp_path / "out").exists()
    if importlib.util.find_spec("mujoco_warp") is None:
        # without the extras, warp is refused before any work, saying what to install
        seen.clear()
        assert main([*argv, "--backend", "warp"]) == 2
        assert "requirements-extras.txt" in capsys.readouterr().err and not seen
