"""What the command line refuses, and how: a bad flag, file or --out in one line naming it,
before any search and with nothing made or changed; an unexpected failure in one line
pointing to --debug; the exit codes in the help."""

from __future__ import annotations

import json
import os

import pytest
from testkit import HOP

from posecontrol import cli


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


def test_exit_codes_are_in_the_help():
    text = cli.build_parser().format_help()
    assert "130" in text and "diverged" in text
    run_help = cli.build_parser()._subparsers._group_actions[0].choices["run"].format_help()
    assert "--force" in run_help and "--debug" in run_help and "130" in run_help




