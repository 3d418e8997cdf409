"""The extension in a real Blender binary: installed from the zip the way a user installs it,
driven from its command line (`blender -b -c posecontrol`) and from its GUI under Xvfb, where
timers fire and the modal operator runs.

`make test-blender` provisions Debian's Blender (tools/provision-blender.sh) or uses
BLENDER=/path/to/blender, and passes it here as POSECONTROL_BLENDER; without it these tests
are skipped (plain `make test` runs the bpy-module tests instead).
"""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BLENDER = os.environ.get("POSECONTROL_BLENDER")
SHOTS = ROOT / "out" / "real-blender"

pytestmark = pytest.mark.skipif(
    not BLENDER, reason="no real Blender: run `make test-blender` (or set POSECONTROL_BLENDER)")


def blender(*args, env, cwd, timeout=600, check=True):
    run = subprocess.run([BLENDER, *args], capture_output=True, text=True, env=env, cwd=cwd,
                         timeout=timeout)
    if check:
        assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh user config with the extension installed from its zip, splash screen off."""
    home = tmp_path_factory.mktemp("blender")
    # The checkout may live outside the launcher's default binds (a CI clone under /check).
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(home / "user"),
           "POSECONTROL_BLENDER_BINDS": str(ROOT)}
    probe = blender("-b", "--python-expr",
                    "import sys; print('PYTHON', '%d.%d' % sys.version_info[:2])",
                    env=env, cwd=home)
    python = next(line.split()[1] for line in probe.stdout.splitlines()
                  if line.startswith("PYTHON "))
    dist = home / "dist"
    build = subprocess.run([sys.executable, str(ROOT / "tools" / "package.py"), "--only-current",
                            "--python", python, "--dist", str(dist)],
                           capture_output=True, text=True, cwd=ROOT)
    assert build.returncode == 0, build.stdout[-2000:] + build.stderr[-2000:]
    (zip_path,) = dist.glob("posecontrol-*-linux_x64.zip")
    install = blender("-b", "--command", "extension", "install-file", "-r", "user_default",
                      "-e", str(zip_path), env=env, cwd=home)
    assert "Installed" in install.stdout + install.stderr
    blender("-b", "--python-expr",
            "import bpy; bpy.context.preferences.view.show_splash = False; "
            "bpy.ops.wm.save_userpref()", env=env, cwd=home)
    return {"env": env, "home": home, "python": python}


def last_json(text):
    """The command's summary: its last JSON line (Blender's own banner may follow it)."""
    return json.loads(next(line for line in reversed(text.strip().splitlines())
                           if line.startswith("{")))


def test_command_line_synthesizes_writes_a_scene_and_bakes_it_again(installed):
    env, home = installed["env"], installed["home"]
    out = home / "hop"
    run = blender("-b", "-c", "posecontrol", "run", str(ROOT / "examples" / "luxo_hop.toml"),
                  "--out", str(out), "--trials", "60", "--blend", env=env, cwd=home)
    summary = last_json(run.stdout)
    assert summary["recipe"] == "luxo_hop" and summary["trials"] == 60
    assert not summary["diverged"]
    scene = Path(summary["blend"])
    assert scene.is_file() and (out / "controller.json").is_file()

    baked = home / "baked.blend"
    bake = blender("-b", "-c", "posecontrol", "bake", str(scene), "--armature",
                   summary["armature"], "--out", str(baked), env=env, cwd=home)
    assert baked.is_file()
    baked_summary = last_json(bake.stdout)
    assert baked_summary["armature"] == summary["armature"]
    assert f"gait check: {baked_summary['gait_check_text']}" in bake.stderr
    # the first bake is stashed on a muted NLA track; the new one plays
    script = ("import bpy, json; ad = bpy.data.objects[ARMATURE].animation_data; "
              "print(json.dumps({'action': ad.action.name, 'tracks': [[t.name, t.mute, "
              "[s.action.name for s in t.strips]] for t in ad.nla_tracks]}))")
    probe = blender("-b", str(baked), "--python-expr",
                    script.replace("ARMATURE", repr(summary["armature"])), env=env, cwd=home)
    animation = last_json(probe.stdout)
    stashed = [t for t in animation["tracks"] if t[0] == "[Action Stash]" and t[1]]
    assert stashed and animation["action"] not in stashed[0][2], animation


def test_gui_shows_progress_cancels_on_esc_and_finishes_a_second_run(installed):
    env, home = installed["env"], installed["home"]
    report_path = home / "gui" / "report.json"
    if SHOTS.exists():
        shutil.rmtree(SHOTS)
    gui = subprocess.Popen(
        [BLENDER, "--run", "xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", "blender",
         "--enable-event-simulate", "--gpu-backend", "opengl",
         "--window-geometry", "0", "0", "1600", "1000",
         "--python", str(Path(__file__).with_name("gui_session.py")), "--",
         str(report_path), str(SHOTS)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=home,
        start_new_session=True)
    try:
        output, _ = gui.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        os.killpg(gui.pid, signal.SIGKILL)  # Xvfb and Blender too, not just the launcher
        output, _ = gui.communicate()
    assert report_path.is_file(), output[-5000:]
    report = json.loads(report_path.read_text())
    assert report["errors"] == [], report["errors"]
    steps = {step["step"]: step for step in report["steps"]}
    assert steps["sidebar"]["category"] == "Pose Control"
    assert steps["invoke 1"]["status"] == ["RUNNING_MODAL"]
    assert 0.0 < steps["progress"]["fraction"] < 1.0
    assert "Synthesis" in steps["progress"]["status"]
    # Esc: the worker stops and nothing is written.
    assert steps["after esc"] == {**steps["after esc"], "running": 0, "results": 0,
                                  "actions": []}
    assert steps["invoke 2"]["status"] == ["RUNNING_MODAL"]
    finished = steps["finished"]
    assert finished["results"] == 1 and finished["animated"] == finished["action"]
    assert finished["fcurves"] > 0 and finished["trials"] > 0
    # the hop cycles: the result box says how its gait check went, marked when it failed
    assert finished["gait_check"] != "NONE" and finished["gait_text"]
    icon = "CHECKMARK" if finished["gait_check"] == "PASSED" else "ERROR"
    assert [f"Gait check: {finished['gait_text']}", icon] in finished["result_box"]
    standing = steps["standing"]
    assert standing["gait_check"] == "PASSED"
    assert ["Gait check: stays up for 2× horizon ✓", "CHECKMARK"] in standing["result_box"]
    # A bone deleted mid-run: the run is cancelled, naming it, and writes nothing.
    edited = steps["bone deleted during a run"]
    assert edited["outcome"] == ["CANCELLED", "ERROR", "Synthesis cancelled: bone 'head' was "
                                 "deleted during the run; nothing was written (synthesize "
                                 "again)"]
    assert edited["results"] == 2 and edited["unchanged"]
    # A file loaded mid-run: Blender ends the operator, the worker stops, nothing runs on.
    assert steps["invoke 5"]["status"] == ["RUNNING_MODAL"]
    assert steps["file loaded during a run"] == {**steps["file loaded during a run"],
                                                 "worker_alive": False, "running": 0,
                                                 "cancel_calls": 1}
    for shot in report["screenshots"]:
        assert Path(shot).stat().st_size > 10_000  # not an empty or black capture


def test_pose_library_states_and_a_fresh_walker_that_walks(installed):
    """Blender's own Create Pose Asset as a state (read, Show Pose), and Synthesize Motion on
    a fresh Add-menu Walker giving what `run walker_walk.toml` gives."""
    env, home = installed["env"], installed["home"]
    report_path, trials = home / "poses" / "report.json", 40
    blender("-b", "--python", str(Path(__file__).with_name("poses_session.py")), "--",
            str(report_path), str(trials), env=env, cwd=home)
    report = json.loads(report_path.read_text())
    assert report["errors"] == [], report["errors"]
    assert report["create"] == ["FINISHED"] and report["asset"]
    angles = pytest.approx([-0.4, 0.7, -0.3, 0.2, 0.5, -0.25], abs=1e-5)
    assert report["read"] == angles
    assert report["rest"] == pytest.approx([0.0] * 6, abs=1e-9)
    assert report["show"] == ["FINISHED"] and report["shown"] == angles

    run = blender("-b", "-c", "posecontrol", "run", str(ROOT / "examples" / "walker_walk.toml"),
                  "--out", str(home / "walk"), "--trials", str(trials), "--threads", "1",
                  env=env, cwd=home)
    summary = last_json(run.stdout)
    fresh = report["fresh"]
    assert fresh["trials"] == summary["trials"] == trials
    assert (fresh["score"], fresh["distance"]) == pytest.approx(
        (summary["score"], summary["distance_m"]), rel=1e-5)
    assert fresh["distance"] > 0.3  # it steps out; from rest poses it fell where it stood
