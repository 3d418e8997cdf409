"""Sweeps and batch bakes on a 2-node Ray cluster (``ray.cluster_utils.Cluster``, both nodes
on this machine): tasks land on both nodes and give what the serial run gives, byte for
byte; a failing task comes back with its error. Needs the [ray] extra (`make test-extras`)."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from testkit import EXAMPLES, REPO

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

from posecontrol import cli  # noqa: E402

HOP = (EXAMPLES / "luxo_hop.toml").as_posix()


@pytest.fixture(scope="module")
def cluster():
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    yield cluster
    if ray.is_initialized():
        ray.shutdown()
    cluster.shutdown()


def last_json(capsys) -> tuple[dict, str]:
    printed = capsys.readouterr()
    return json.loads(printed.out.strip().splitlines()[-1]), printed.err


def test_a_sweep_on_two_nodes_matches_the_serial_run_byte_for_byte(cluster, tmp_path, capsys):
    spec = tmp_path / "hop.toml"
    # 9,000,000 trials is past the cost limit: that task fails on its node, the others run
    spec.write_text(f'[sweep]\nrecipes = ["{HOP}"]\nseeds = [1, 2, 3]\ntrials = [30, 9000000]\n'
                    '[overrides]\n"recipe.horizon" = 2.0\n')
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "ray"), "--ray",
                     cluster.address]) == 1
    summary, err = last_json(capsys)
    assert summary["executor"] == "ray" and (summary["done"], summary["failed"]) == (3, 3)
    assert not ray.is_initialized()  # the command disconnects from the cluster it joined
    rows = json.loads((tmp_path / "ray" / "sweep.json").read_text())["tasks"]
    done = [r for r in rows if r["status"] == "done"]
    failed = [r for r in rows if r["status"] == "failed"]
    assert len({r["where"] for r in done}) == 2, [r["where"] for r in done]  # both nodes
    assert all(r["trials"] == 9000000 and "limit is 60 min" in r["error"] for r in failed)
    assert all(f"task {r['task']} failed" in err for r in failed)

    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "serial"),
                     "--workers", "1"]) == 1
    capsys.readouterr()
    for row in done:
        here = (tmp_path / "serial" / row["task"] / "controller.json").read_bytes()
        there = (tmp_path / "ray" / row["task"] / "controller.json").read_bytes()
        assert here == there, row["task"]
    assert len({(tmp_path / "ray" / r["task"] / "controller.json").read_bytes()
                for r in done}) == 3  # three seeds, three controllers: not a vacuous match


def test_bake_all_on_two_nodes(cluster, tmp_path, capsys):
    bpy = pytest.importorskip("bpy")
    import posecontrol.blender as extension

    extension.register()
    try:
        files = []
        for name, creature in (("a", "luxo"), ("b", "walker")):
            bpy.ops.wm.read_homefile(app_template="")
            bpy.ops.posecontrol.add_creature(creature=creature)
            bpy.context.active_object.posecontrol.horizon = 1.0
            files.append(tmp_path / f"{name}.blend")
            bpy.ops.wm.save_as_mainfile(filepath=str(files[-1]))
    finally:
        extension.unregister()
    out = tmp_path / "baked"
    assert cli.main(["bake-all", *map(str, files), "--out", str(out), "--trials", "10",
                     "--ray", cluster.address]) == 0
    summary, _ = last_json(capsys)
    assert summary["executor"] == "ray" and summary["baked"] == 2
    assert len({r["where"] for r in summary["results"]}) == 2  # SPREAD: one file per node
    for row, creature in zip(summary["results"], ("luxo", "walker")):
        assert row["armatures"] == [creature] and (out / row["file"].rsplit("/", 1)[1]).is_file()


def _children(pid: int) -> set[int]:
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(x) for x in (task / "children").read_text().split()}
    return found


def _alive(pids) -> set[int]:
    alive = set()
    for pid in pids:
        with contextlib.suppress(OSError):
            if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
                alive.add(pid)
    return alive


def test_ctrl_c_on_a_local_ray_cluster_stops_it_and_keeps_what_finished(tmp_path):
    spec = tmp_path / "hop.toml"
    spec.write_text(f'[sweep]\nrecipes = ["{HOP}"]\ntrials = [20, 40000]\n')
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "posecontrol", "sweep", str(spec), "--out",
                             "out", "--ray"], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    err, deadline = [], time.monotonic() + 180
    for line in proc.stderr:
        err.append(line)
        if "1/2 tasks ended" in line:
            started = _children(proc.pid)  # Ray's own processes: its cluster, its workers
            proc.send_signal(signal.SIGINT)
            break
        assert time.monotonic() < deadline, "".join(err)
    out, rest = proc.communicate(timeout=120)
    assert proc.returncode == 130, "".join(err) + rest
    rows = {r["task"]: r["status"] for r in json.loads(
        (tmp_path / "out" / "sweep.json").read_text())["tasks"]}
    assert rows == {"luxo_hop-trials20": "done", "luxo_hop-trials40000": "cancelled"}
    assert json.loads(out.strip().splitlines()[-1])["cancelled"] is True
    deadline = time.monotonic() + 30
    while _alive(started) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _alive(started)
