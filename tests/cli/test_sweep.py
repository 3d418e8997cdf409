"""`posecontrol sweep`: a sweep file checked as a recipe is, every task's result folder, one
table, the same controllers in this process and on a pool, a failing task alone, Ctrl-C."""

import contextlib
import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from testkit import REPO, sweep_spec

from posecontrol import cli
from posecontrol.core import sweeps


def table(out: Path) -> list[dict]:
    return json.loads((out / "sweep.json").read_text())["tasks"]


@pytest.mark.parametrize("body, key, problem", [
    ('[sweep]\nrecipe = ["HOP"]', "[sweep]", "unknown keys ['recipe']"),
    ('[sweep]\nseeds = [1]', "[sweep.recipes]", "missing"),
    ('[sweep]\nrecipes = ["HOP"]\nseeds = [1, -2]', "[sweep.seeds[1]]",
     "must be an integer between 0"),
    ('[sweep]\nrecipes = ["HOP"]\nseeds = [1, 1]', "[sweep.seeds]", "lists a value twice"),
    ('[sweep]\nrecipes = ["HOP"]\ntrials = []', "[sweep.trials]", "must not be an empty list"),
    ('[sweep]\nrecipes = ["nowhere.toml"]', "[sweep.recipes]", "no recipe file 'nowhere.toml'"),
    ('[sweep]\nrecipes = ["HOP"]\n[overrides]\n"search.popsiz" = [4, 8]', "[overrides]",
     "[search] unknown keys ['popsiz']"),
    ('[sweep]\nrecipes = ["HOP"]\n[overrides]\n"search.batch" = [4, 0]', "[overrides]",
     "[search.batch] must be an integer"),
    ('[sweep]\nrecipes = ["HOP"]\n[overrides]\n"graph.states" = ["A", "B"]', "[overrides]",
     "must be a list of names, got 'A' (a list in [overrides] is swept, one value a task: "
     "to set graph.states to a list, wrap it in another: [[...]])"),
    ('[sweep]\nrecipes = ["HOP"]\n[variations]\ncount = 3', "[variations]",
     'needs command = "variations"'),
    ('[sweep]\nrecipes = ["HOP"]\ncommand = "variations"\n[variations]\nmetric = "x"',
     "[variations.metric]", "must be one of"),
    ('[sweep]\nrecipes = ["HOP"]\nseeds = [[1]]', "[sweep.seeds[0]]", "must be an integer"),
    ("[sweep\n", "[file]", "not valid TOML"),
    ('[sweep]\nrecipes = ["HOP"]\n[family]\nvalue = 1', "[family]",
     'needs command = "family"'),
    ('[sweep]\nrecipes = ["HOP"]\ncommand = "family"\n[family]\nvalue = ["mid", "x"]',
     "[family.value[1]]", "must be a number"),
    ('[sweep]\nrecipes = ["../luxo_leap_medium.toml"]\ncommand = "family"\n[overrides]\n'
     '"search.batch" = 2', "[overrides]", "is a family recipe"),
])
def test_a_bad_sweep_file_is_refused_naming_the_key(tmp_path, capsys, body, key, problem):
    path = sweep_spec(tmp_path, body)
    with pytest.raises(sweeps.SweepError) as caught:
        sweeps.load(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: {key} ") and problem in message, message
    # the command line says it in one line and exits 2, before any work
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"posecontrol: error: {message}"
    assert not (tmp_path / "out").exists()


def test_serial_and_pool_give_the_same_controllers_byte_for_byte(tmp_path, capsys):
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\nseeds = [1, 2, 3]\ntrials = 30\n'
                                '[overrides]\n"recipe.horizon" = 2.0\n')
    outs = {}
    for workers in (1, 2):
        outs[workers] = tmp_path / f"w{workers}"
        assert cli.main(["sweep", str(path), "--out", str(outs[workers]),
                         "--workers", str(workers)]) == 0
        printed = capsys.readouterr()
        summary = json.loads(printed.out.strip().splitlines()[-1])
        assert summary["executor"] == ("serial" if workers == 1 else "pool")
        assert summary["backend"] == "mujoco"  # the default, in the table's head
        assert (summary["done"], summary["failed"]) == (3, 0)
        assert "sweep hop: 3/3 tasks ended, 0 failed" in printed.err
    rows = table(outs[2])
    assert [r["status"] for r in rows] == ["done"] * 3
    with (outs[2] / "sweep.csv").open() as f:
        assert [r["task"] for r in csv.DictReader(f)] == [r["task"] for r in rows]
    for row in rows:
        folder = outs[2] / row["task"]
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["out"] == str(folder) and summary["seed"] == row["seed"]
        assert row["score"] == summary["score"] and summary["trials"] == 30
        assert ((outs[1] / row["task"] / "controller.json").read_bytes()
                == (folder / "controller.json").read_bytes())
    # seeds differ, so the controllers do: the comparison above is not vacuous
    assert len({(outs[2] / r["task"] / "controller.json").read_bytes() for r in rows}) == 3
    # an earlier sweep is replaced only with --force, and then whole
    assert cli.main(["sweep", str(path), "--out", str(outs[2])]) == 2
    assert "pass --force" in capsys.readouterr().err
    (outs[2] / "luxo_hop-seed9").mkdir()
    assert cli.main(["sweep", str(path), "--out", str(outs[2]), "--force"]) == 0
    assert sorted(p.name for p in outs[2].iterdir()) == sorted(
        [r["task"] for r in rows] + ["sweep.csv", "sweep.json"])


def test_a_failing_task_is_reported_and_the_others_finish(tmp_path, capsys):
    # 9,000,000 trials is past the cost limit: refused when that task starts
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\ntrials = [20, 9000000, 25]\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "2"]) == 1
    printed = capsys.readouterr()
    rows = {r["task"]: r for r in table(out)}
    assert [rows[t]["status"] for t in ("luxo_hop-trials20", "luxo_hop-trials9000000",
                                        "luxo_hop-trials25")] == ["done", "failed", "done"]
    failed = rows["luxo_hop-trials9000000"]
    assert failed["error"].startswith("CostError") or "limit is 60 min" in failed["error"]
    assert "limit is 60 min" in failed["error"] and "Traceback" in failed["traceback"]
    assert f"task luxo_hop-trials9000000 failed: {failed['error']}" in printed.err
    assert not (out / "luxo_hop-trials9000000").exists()
    assert (out / "luxo_hop-trials25" / "controller.json").is_file()
    assert json.loads(printed.out.strip().splitlines()[-1])["failed"] == 1


def _children(pid: int) -> set[int]:
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(x) for x in (task / "children").read_text().split()}
    return found


def _alive(pids) -> dict[int, str]:
    alive = {}
    for pid in pids:
        with contextlib.suppress(OSError):
            stat = Path(f"/proc/{pid}/stat").read_text()
            if stat.rsplit(")", 1)[1].split()[0] != "Z":
                alive[pid] = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
    return alive


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads /proc")
def test_ctrl_c_stops_every_task_and_keeps_what_finished(tmp_path):
    path = sweep_spec(tmp_path,
                      '[sweep]\nrecipes = ["HOP"]\nseeds = [1, 2]\ntrials = [20, 40000]\n')
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "posecontrol", "sweep", str(path), "--out",
                             "out", "--workers", "2"], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err = []
    deadline = time.monotonic() + 120
    for line in proc.stderr:
        err.append(line)
        if "1/4 tasks ended" in line:
            workers = _children(proc.pid)  # the two workers (and a resource tracker)
            proc.send_signal(signal.SIGINT)  # the driver only, as a scheduler would send it
            break
        assert time.monotonic() < deadline, "".join(err)
    out, rest = proc.communicate(timeout=60)
    err = "".join(err) + rest
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert len(workers) >= 2
    deadline = time.monotonic() + 10  # the resource tracker ends once it sees the pipe close
    while (alive := _alive(workers)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not alive, alive
    rows = {r["task"]: r["status"] for r in table(tmp_path / "out")}
    assert rows["luxo_hop-seed1-trials20"] == "done"
    assert rows["luxo_hop-seed1-trials40000"] == rows["luxo_hop-seed2-trials40000"] == (
        "cancelled")
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["cancelled"] is True and summary["cancelled_tasks"] >= 2
    kept = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert kept == sorted([t for t, s in rows.items() if s == "done"]
                          + ["sweep.csv", "sweep.json"]), kept  # no half-written folder


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="Ray is installed")
def test_ray_where_it_is_not_installed_is_refused_saying_how_to_get_it(tmp_path, capsys):
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--ray"]) == 2
    assert "pip install 'posecontrol[ray]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_family_sweep_writes_each_familys_ends_and_its_blend(tmp_path, capsys):
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\nseeds = [1]\ntrials = 20\n'
                                'command = "family"\n[family]\nclosest = true\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 0
    capsys.readouterr()
    [row] = table(out)
    assert row["task"] == "luxo_hop_family-seed1" and row["status"] == "done"
    folder = out / row["task"]
    assert {p.name for p in folder.iterdir()} == {"nominal.json", "optimized.json",
                                                  "controller.json", "summary.json"}
    summary = json.loads((folder / "summary.json").read_text())
    lo, hi = summary["reachable"]
    assert row["reachable"] == f"{lo:g}..{hi:g}" and lo <= row["reached"] <= hi
    middle = (summary["nominal_value"] + summary["optimized_value"]) / 2  # 4 places each
    assert summary["request"]["target"] == pytest.approx(middle, abs=1e-4)
    assert json.loads((folder / "nominal.json").read_text())["seed"] == 1


@pytest.mark.skipif(importlib.util.find_spec("mujoco_warp") is not None,
                    reason="the warp extras are installed here")
def test_sweep_refuses_a_missing_backend_before_any_task(tmp_path, capsys):
    """Where the extras are absent, a GPU sweep asked for by --backend warp is bad input
    (exit 2) before any task runs, not a table of failed tasks."""
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\nseeds = [1, 2]\ntrials = 4\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"),
                     "--backend", "warp"]) == 2
    err = capsys.readouterr().err
    assert "--backend" in err and "requirements-extras.txt" in err
    assert not (tmp_path / "out").exists()
