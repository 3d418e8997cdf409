"""The MuJoCo Warp trial backend (``--backend warp``) against the C MuJoCo reference.

Runs on Warp's CPU device (no GPU is assumed): the same controllers from the same starts
must give the same trials, to float32 precision, as ``mujoco.rollout``. The tests that
need the extras skip where they are absent (``make test``); ``make test-extras`` runs them
in their own virtual environment, and CI runs that.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from testkit import EXAMPLES, REPO, sweep_spec

from posecontrol import cli
from posecontrol.core import recipes
from posecontrol.core import validation as v
from posecontrol.core.backends import backend_simulator
from posecontrol.core.controller import simulate_controller
from posecontrol.core.creatures import walker
from posecontrol.core.graph import cyclic
from posecontrol.core.mjcf import build_model
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.trials import Simulator

needs_warp = pytest.mark.skipif(
    not all(__import__("importlib.util").util.find_spec(m) for m in ("warp", "mujoco_warp")),
    reason="the warp extras (mujoco-warp, warp-lang) are not installed here; "
           "make test-extras runs these tests in .venv-extras")

STEPS = 250  # 1 s of the walker at 4 ms
QPOS_TOLERANCE = 6e-5  # m or rad over STEPS: what issue 11 saw for the walker on Warp's CPU


@pytest.fixture(scope="module")
def walker_pair():
    cm = build_model(walker())
    reference = Simulator(cm, threads=1)
    warp = backend_simulator("warp", cm, threads=1)
    yield cm, reference, warp
    reference.close()
    warp.close()


def _walker_controls(sim, horizon: float) -> np.ndarray:
    """The rest pose held, the walker_walk recipe's sketch, and six random gaits (seed 0):
    standing, walking and falling over."""
    creature = sim.cm.creature
    graph = cyclic(creature.joint_names, "ABCD", 1.2)
    space = graph.parameter_space(creature.joint_ranges)
    random = [graph.with_vector(space, x) for x in space.sample(np.random.default_rng(0), 6)]
    sketch = recipes.load(EXAMPLES / "walker_walk.toml").graph
    ctrl = sim.controls([sketch, *random], horizon)
    return np.concatenate([np.zeros_like(ctrl[:1]), ctrl])


@needs_warp
def test_warp_trials_agree_with_c_mujoco(walker_pair):
    cm, reference, warp = walker_pair
    ctrl = _walker_controls(reference, (STEPS - 1) * reference.dt)
    a, b = reference.run(ctrl), warp.run(ctrl)
    assert warp.device_name == "cpu"
    assert b.qpos.shape == a.qpos.shape == (len(ctrl), STEPS, cm.model.nq)
    assert np.abs(a.qpos - b.qpos).max() < QPOS_TOLERANCE
    assert np.abs(a.qvel - b.qvel).max() < 0.01  # rad/s, over stiff contacts
    assert np.abs(a.com - b.com).max() < QPOS_TOLERANCE
    # What the search reads off a trial: the same falls at the same frame, the same distance.
    assert a.fell.any() and not a.fell.all()
    np.testing.assert_array_equal(b.fell, a.fell)
    np.testing.assert_array_equal(b.fall_frame, a.fall_frame)
    np.testing.assert_array_equal(b.touching, a.touching)
    np.testing.assert_allclose(b.root[:, -1, 0], a.root[:, -1, 0], atol=1e-4)
    np.testing.assert_allclose(b.energy, a.energy, rtol=1e-3, atol=1e-3)
    assert not b.diverged.any()
    np.testing.assert_array_equal(b.clock, a.clock)


@needs_warp
def test_warp_dynamics_match_to_float32_off_the_ground(walker_pair):
    """Lifted 2 m clear of the ground (no contact for 100 steps), the two engines integrate
    the same articulated body and PD servos: they part only by float32 rounding."""
    cm, _, _ = walker_pair
    start = cm.initial_state().copy()
    start[cm.qpos_slice.start + 1] += 2.0
    with Simulator(cm, threads=1, initial_state=start) as reference, \
            backend_simulator("warp", cm, threads=1, initial_state=start) as warp:
        ctrl = _walker_controls(reference, 0.4)
        a, b = reference.run(ctrl), warp.run(ctrl)
    assert a.touching.sum() == 0
    assert np.abs(a.qpos - b.qpos).max() < 5e-6
    assert np.abs(a.torque - b.torque).max() < 0.05  # N m


@needs_warp
def test_warp_runs_each_row_from_its_own_start(walker_pair):
    """Robust scoring runs every controller from several starts, one per row."""
    cm, reference, warp = walker_pair
    starts = np.array([cm.initial_state(pitch=p) for p in (-0.05, 0.0, 0.05)])
    ctrl = np.zeros((3, 100, cm.model.nu))
    a, b = reference.run(ctrl, starts), warp.run(ctrl, starts)
    assert np.abs(a.qpos - b.qpos).max() < QPOS_TOLERANCE
    assert len({round(float(x), 3) for x in b.qpos[:, 50, 2]}) == 3  # three pitches kept


@needs_warp
def test_search_on_warp_is_rechecked_on_the_cpu_reference():
    """A search whose trials ran on Warp returns C MuJoCo's trajectory and score for its
    best controller, and the summary says so."""
    recipe = recipes.load(EXAMPLES / "luxo_hop.toml")
    recipe = replace(recipe, horizon=1.5, validate_gait=False)
    result = run_recipe(recipe, trials=12, threads=1, backend="warp")
    s = result.summary
    assert s["backend"] == "warp"
    check = s["backend_check"]
    assert check["rechecked_on"] == "mujoco" and check["device"] == "cpu"
    assert "C MuJoCo" in check["note"]
    again = simulate_controller(result.controller)
    np.testing.assert_array_equal(result.trials.qpos, again.qpos)  # the result is C's
    assert check["reference_score"] == s["score"]
    assert abs(check["search_score"] - check["reference_score"]) < 1e-3
    # (at 12 trials the hop may also fail its gait check: that warning is not Warp's)
    assert ("the search ran on MuJoCo Warp's CPU device (no CUDA GPU here), far slower than "
            "the mujoco backend: it pays only on a GPU") in s["warnings"]
    json.dumps(s, allow_nan=False)


@needs_warp
def test_a_sweep_runs_each_tasks_search_on_warp(tmp_path, capsys):
    """``sweep --backend warp``: each task's search on Warp, its result C MuJoCo's."""
    path = sweep_spec(tmp_path, '[sweep]\nrecipes = ["HOP"]\nseeds = [1, 2]\ntrials = 8\n'
                                '[overrides]\n"recipe.horizon" = 1.0\n'
                                '"recipe.validate_gait" = false\n')
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1",
                     "--backend", "warp"]) == 0
    head = json.loads((out / "sweep.json").read_text())
    assert head["backend"] == "warp"
    for row in head["tasks"]:
        s = json.loads((out / row["task"] / "summary.json").read_text())
        assert s["backend"] == "warp" and s["backend_check"]["rechecked_on"] == "mujoco"
        assert s["score"] == s["backend_check"]["reference_score"]


def test_the_reference_backend_is_the_default():
    recipe = replace(recipes.load(EXAMPLES / "luxo_hop.toml"), horizon=0.5,
                     validate_gait=False)
    s = run_recipe(recipe, trials=4, threads=1).summary
    assert s["backend"] == "mujoco" and "backend_check" not in s


BLOCKED = """
import importlib, json, pkgutil, sys
import numpy as np
sys.modules["warp"] = None  # as if not installed: importing it raises ImportError
sys.modules["mujoco_warp"] = None
import posecontrol.core as core
for m in pkgutil.iter_modules(core.__path__, "posecontrol.core."):
    importlib.import_module(m.name)
from posecontrol.core.mjcf import build_model
from posecontrol.core.creatures import walker
from posecontrol.core.backends import backend_simulator
cm = build_model(walker())
with backend_simulator("mujoco", cm, threads=1) as sim:
    assert not sim.run(np.zeros((1, 26, cm.model.nu))).fell[0]
try:
    backend_simulator("warp", cm, threads=1)
except ImportError as exc:
    print(json.dumps({"error": str(exc)}))
"""


def test_the_core_runs_without_the_warp_packages():
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", BLOCKED], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    error = json.loads(proc.stdout.strip().splitlines()[-1])["error"]
    assert "mujoco-warp" in error and "requirements-extras.txt" in error


def test_backend_flag_names_the_choices_and_what_is_missing(monkeypatch):
    with pytest.raises(v.FlagError, match="must be one of mujoco, warp, got 'gpu'"):
        v.flag_backend("gpu")
    assert v.flag_backend("mujoco") == "mujoco"
    import importlib.util

    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None)
    with pytest.raises(v.FlagError, match="requirements-extras.txt"):
        v.flag_backend("warp")


def test_run_refuses_a_missing_backend_before_any_search(tmp_path):
    """Where the extras are absent, --backend warp is bad input (exit 2), said in one line."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    script = ("import sys; sys.modules['mujoco_warp'] = None\n"
              "import importlib.util as u; real = u.find_spec\n"
              "u.find_spec = lambda n, *a: None if n == 'mujoco_warp' else real(n, *a)\n"
              "from posecontrol.cli import main; sys.exit(main())")
    proc = subprocess.run([sys.executable, "-c", script, "run",
                           str(EXAMPLES / "luxo_hop.toml"), "--out", str(tmp_path / "r"),
                           "--backend", "warp"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "--backend" in proc.stderr and "requirements-extras.txt" in proc.stderr
    assert not (tmp_path / "r").exists()
