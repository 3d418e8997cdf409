"""The command line refuses what it cannot do, in one line, and never loses or mixes a result."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from testkit import EXAMPLES, REPO

from posecontrol import cli

HOP = str(EXAMPLES / "luxo_hop.toml")


def strict_json(text: str) -> dict:
    def refuse(constant):
        raise ValueError(f"{constant} is not strict JSON")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def controller_json(tmp_path_factory):
    """A luxo_hop controller.json from a small run."""
    out = tmp_path_factory.mktemp("ctl") / "hop"
    assert cli.main(["run", HOP, "--out", str(out), "--trials", "20", "--threads", "1",
                     "--seed", "3"]) == 0
    return out / "controller.json"


@pytest.fixture
def bad_files(tmp_path, controller_json):
    data = json.loads(controller_json.read_text())
    (tmp_path / "a_list.json").write_text("[1, 2]")
    (tmp_path / "not_json.json").write_text("{creature: walker")
    (tmp_path / "no_graph.json").write_text(json.dumps({k: x for k, x in data.items()
                                                        if k != "graph"}))
    (tmp_path / "folder.toml").mkdir()
    (tmp_path / "a_file").write_text("mine")
    (tmp_path / "my_stuff").mkdir()
    (tmp_path / "my_stuff" / "notes.txt").write_text("mine")
    return tmp_path


# argv (in tmp_path; CTL is the controller), exit code, what stderr must name
BAD_INPUTS = [
    (["simulate", "CTL", "--horizon", "0"], 2, ["--horizon", "0"]),
    (["simulate", "CTL", "--horizon", "inf"], 2, ["--horizon", "finite"]),
    (["simulate", "CTL", "--horizon", "-1"], 2, ["--horizon", "-1"]),
    (["simulate", "CTL", "--horizon", "nan"], 2, ["--horizon", "finite"]),
    (["simulate", "CTL", "--timestep", "0"], 2, ["--timestep"]),
    (["simulate", "CTL", "--timestep", "1"], 2, ["--timestep", "0.05"]),
    (["run", HOP, "--out", "o", "--threads", "-1"], 2, ["--threads", "-1"]),
    (["run", HOP, "--out", "o", "--threads", "two"], 2, ["--threads", "two"]),
    (["run", HOP, "--out", "o", "--seed", "abc"], 2, ["--seed", "abc"]),
    (["run", HOP, "--out", "o", "--seed", "1.5"], 2, ["--seed", "1.5"]),
    (["run", HOP, "--out", "o", "--trials", "0"], 2, ["--trials", "0"]),
    (["variations", HOP, "--out", "o", "--count", "0"], 2, ["--count"]),
    (["variations", HOP, "--out", "o", "--tolerance", "-0.3"], 2, ["--tolerance"]),
    (["family", HOP, "--value", "nan"], 2, ["--value", "finite"]),
    (["family", HOP, "--value", "fast"], 2, ["--value", "fast"]),
    (["family", HOP, "--schedule", "0:x"], 2, ["--schedule", "0:x"]),
    (["family", HOP, "--schedule", "1:0.4,0.5:0.6"], 2, ["--schedule", "increase"]),
    (["family", HOP, "--schedule", "0:inf"], 2, ["--schedule", "finite"]),
    (["family", HOP, "--schedule", "0:0.4", "--horizon", "inf"], 2, ["--horizon"]),
    (["family", HOP, "--ramp"], 2, ["--ramp", "--schedule"]),
    (["mjcf", "dragon", "--out", "x.xml"], 2, ["dragon", "walker"]),
    (["mjcf", "walker", "--out", "my_stuff"], 2, ["--out", "folder"]),
    (["mjcf", "walker", "--out", "a_file"], 2, ["--out", "--force"]),
    (["run", "folder.toml", "--out", "o"], 2, ["folder.toml", "[file]", "folder"]),
    (["run", "missing.toml", "--out", "o"], 2, ["missing.toml"]),
    (["simulate", "a_list.json"], 2, ["a_list.json", "[file]", "JSON object"]),
    (["simulate", "not_json.json"], 2, ["not_json.json"]),
    (["simulate", "no_graph.json"], 2, ["no_graph.json", "[graph]"]),
    (["simulate", "missing.json"], 2, ["missing.json"]),
    (["plot", "nowhere"], 2, ["nowhere", "[folder]"]),
    (["run", HOP, "--out", "a_file"], 2, ["--out", "a_file", "not a folder"]),
    (["run", HOP, "--out", "my_stuff"], 2, ["--out", "my_stuff", "not a posecontrol result"]),
    (["run", HOP, "--out", "my_stuff", "--force"], 2, ["--out", "not a posecontrol result"]),
    (["simulate", "CTL", "--out", "a_file"], 2, ["--out", "a_file"]),
]


@pytest.mark.parametrize("argv, code, named", BAD_INPUTS, ids=[" ".join(
    a if a != HOP else "HOP" for a in argv) for argv, _, _ in BAD_INPUTS])
def test_bad_input_is_one_clear_line_naming_it(argv, code, named, bad_files, controller_json,
                                               monkeypatch, capsys):
    monkeypatch.chdir(bad_files)

    def no_search(*args, **kwargs):
        pytest.fail("the search ran before the input was refused")

    monkeypatch.setattr(cli.commands, "run_recipe", no_search)
    argv = [str(controller_json) if a == "CTL" else a for a in argv]
    assert cli.main(argv) == code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    message = captured.err.strip().splitlines()[-1]
    assert "error" in message
    for name in named:
        assert name in message, f"{name!r} not in {message!r}"
    # Nothing was made or changed.
    assert not (bad_files / "o").exists() and not (bad_files / "x.xml").exists()
    assert (bad_files / "a_file").read_text() == "mine"
    assert os.listdir(bad_files / "my_stuff") == ["notes.txt"]


def test_a_second_run_into_the_same_out_is_refused_and_force_replaces_it_whole(
        tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["run", HOP, "--out", "hop", "--trials", "20", "--threads", "1"]
    assert cli.main([*argv, "--seed", "1"]) == 0
    (tmp_path / "hop" / "filmstrip.png").write_bytes(b"of the first run")
    before = {p.name: p.read_bytes() for p in (tmp_path / "hop").iterdir()}
    capsys.readouterr()

    assert cli.main([*argv, "--seed", "2"]) == 2
    assert "--force" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in (tmp_path / "hop").iterdir()} == before

    assert cli.main([*argv, "--seed", "2", "--force"]) == 0
    summary = strict_json(capsys.readouterr().out.splitlines()[-1])
    after = sorted(os.listdir(tmp_path / "hop"))
    assert after == ["controller.json", "history.csv", "summary.json", "trajectory.npz"]
    assert json.loads((tmp_path / "hop" / "controller.json").read_text())["seed"] == 2
    assert summary["seed"] == 2 and summary["out"] == "hop"
    assert sorted(os.listdir(tmp_path)) == ["hop"]  # no staging folder left beside it


def test_an_unexpected_error_is_one_line_pointing_to_debug(tmp_path, monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("the search broke")

    monkeypatch.setattr(cli.commands, "run_recipe", broken)
    argv = ["run", HOP, "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the search broke" in err and "--debug" in err
    assert "Traceback" not in err
    assert cli.main([*argv, "--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "the search broke" in err
    assert not (tmp_path / "o").exists()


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


def test_exit_codes_are_in_the_help():
    text = cli.build_parser().format_help()
    assert "130" in text and "diverged" in text
    run_help = cli.build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    assert "--force" in run_help and "--debug" in run_help and "130" in run_help


# -- Ctrl-C, as a user presses it: the command runs in its own process ----------------------

SCRIPT = """
import sys, time
from posecontrol import cli
from posecontrol.cli import results
if "--slow-write" in sys.argv:  # a slow disk: time to press Ctrl-C between files
    sys.argv.remove("--slow-write")
    write = results.write_trajectory
    def slow(*args):
        print("writing", file=sys.stderr, flush=True)
        time.sleep(2.0)
        write(*args)
    results.write_trajectory = slow
sys.exit(cli.main(sys.argv[1:]))
"""


def start(tmp_path, *args):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-c", SCRIPT, *map(str, args)], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def interrupt_when(proc, text: str, times: int = 1, timeout: float = 120.0) -> tuple[str, str]:
    """SIGINT ``times`` times once ``text`` appears on stderr; the process's out and err."""
    err = []
    deadline = time.monotonic() + timeout
    for line in proc.stderr:
        err.append(line)
        if text in line:
            for _ in range(times):
                proc.send_signal(signal.SIGINT)
                time.sleep(0.2)
            break
        assert time.monotonic() < deadline, "no progress on stderr"
    out, rest = proc.communicate(timeout=timeout)
    return out, "".join(err) + rest


def test_ctrl_c_during_the_search_writes_the_best_so_far_marked_cancelled(tmp_path):
    proc = start(tmp_path, "run", HOP, "--out", "hop", "--trials", "100000", "--threads", 1)
    out, err = interrupt_when(proc, "trial")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    messages = [line for line in err.splitlines()
                if line.startswith("posecontrol:") and "warning" not in line]
    assert len(messages) == 1 and "cancelled" in messages[0]
    summary = strict_json(out.splitlines()[-1])
    assert summary["cancelled"] and summary["trials"] < 100000
    saved = tmp_path / "hop"
    assert json.loads((saved / "summary.json").read_text())["cancelled"] is True
    assert (saved / "controller.json").is_file() and (saved / "trajectory.npz").is_file()


def old_result(tmp_path):
    assert cli.main(["run", HOP, "--out", str(tmp_path / "hop"), "--trials", "20",
                     "--threads", "1", "--seed", "1"]) == 0
    return {p.name: p.read_bytes() for p in (tmp_path / "hop").iterdir()}


def test_ctrl_c_while_writing_lets_the_new_result_finish(tmp_path, capsys):
    old_result(tmp_path)
    proc = start(tmp_path, "run", HOP, "--out", "hop", "--trials", 20, "--threads", 1,
                 "--seed", 2, "--force", "--slow-write")
    out, err = interrupt_when(proc, "writing")
    assert proc.returncode == 0, err  # the search had finished: nothing was cancelled
    assert "Traceback" not in err
    assert json.loads((tmp_path / "hop" / "controller.json").read_text())["seed"] == 2
    assert sorted(os.listdir(tmp_path / "hop")) == [
        "controller.json", "history.csv", "summary.json", "trajectory.npz"]
    assert sorted(os.listdir(tmp_path)) == ["hop"]


def test_ctrl_c_twice_while_writing_leaves_the_old_result_intact(tmp_path):
    before = old_result(tmp_path)
    proc = start(tmp_path, "run", HOP, "--out", "hop", "--trials", 20, "--threads", 1,
                 "--seed", 2, "--force", "--slow-write")
    out, err = interrupt_when(proc, "writing", times=2)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "nothing was written" in err
    assert {p.name: p.read_bytes() for p in (tmp_path / "hop").iterdir()} == before
    assert sorted(os.listdir(tmp_path)) == ["hop"]  # the half-written folder is gone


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


def test_force_never_replaces_the_working_folder(tmp_path, monkeypatch, capsys):
    (tmp_path / "summary.json").write_text("{}")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", HOP, "--out", ".", "--force", "--trials", "20"]) == 2
    assert "working folder" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["summary.json"]
