"""Result folders: an --out that holds a result is refused unless --force replaces it whole,
never the working folder; Ctrl-C leaves the best so far or the old result, never a mix."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from testkit import HOP, REPO, strict_json

from posecontrol import cli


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
    proc = start(tmp_path, "run", HOP, "--out", "hop", "--trials", "40000", "--threads", 1)
    out, err = interrupt_when(proc, "trial")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    messages = [line for line in err.splitlines()
                if line.startswith("posecontrol:") and "warning" not in line]
    assert len(messages) == 1 and "cancelled" in messages[0]
    summary = strict_json(out.splitlines()[-1])
    assert summary["cancelled"] and summary["trials"] < 40000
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


def test_force_never_replaces_the_working_folder(tmp_path, monkeypatch, capsys):
    (tmp_path / "summary.json").write_text("{}")
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", HOP, "--out", ".", "--force", "--trials", "20"]) == 2
    assert "working folder" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["summary.json"]
