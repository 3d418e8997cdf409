"""Bad input is refused up front with the file and the key named, never with a traceback
from deep inside numpy or MuJoCo: recipes, controller files, numeric flags, work too big to
run. A fuzz test throws arbitrary values at every recipe field."""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from testkit import DERIVED_HEAD, GOOD_RECIPE

from posecontrol.core import cost, recipes
from posecontrol.core import validation as v
from posecontrol.core.controller import Controller, simulate_controller
from posecontrol.core.graph import GraphError, ParameterSpace, cyclic
from posecontrol.core.mjcf import build_model
from posecontrol.core.recipes import RecipeError
from posecontrol.core.search import EVAL_CHUNK, SearchSettings, synthesize
from posecontrol.core.synthesis import run_recipe
from posecontrol.core.trials import Simulator
from posecontrol.core.validation import ControllerError, FieldError, FlagError

GOOD = GOOD_RECIPE

DERIVED = DERIVED_HEAD + """modifiable = ["B@2", "C@2"]
"""


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_good_recipes_load(tmp_path):
    write(tmp_path, GOOD, "base.toml")
    assert recipes.load(tmp_path / "base.toml").graph.state("A").pose[0] == 0.3
    derived = recipes.load(write(tmp_path, DERIVED, "derived.toml"))
    assert [s.name for s in derived.graph.states if s.modifiable] == ["B@2", "C@2"]


# (what is changed in GOOD: old text, new text), the key the error must name. Every recipe
# case of issue 9, and the neighbours of each.
RECIPE_CASES = {
    "pitch-a-list": ("[objective]", "[start]\npitch = [1.0]\n\n[objective]", "start.pitch"),
    "pitch-nan": ("[objective]", "[start]\npitch = nan\n\n[objective]", "start.pitch"),
    "pitch-a-string": ("[objective]", '[start]\npitch = "up"\n\n[objective]', "start.pitch"),
    "start-joint-out-of-range": ("[objective]",
                                 "[start]\njoints = { lower_arm = 3.0 }\n\n[objective]",
                                 "start.joints.lower_arm"),
    "start-joints-a-list": ("[objective]", "[start]\njoints = [0.1]\n\n[objective]",
                            "start.joints"),
    "pose-a-list": ("[graph.poses.A]\nlower_arm = 0.3", "[graph.poses]\nA = [0.1]",
                    "graph.poses.A"),
    "pose-angle-a-list": ("lower_arm = 0.3", "lower_arm = [0.1]", "graph.poses.A.lower_arm"),
    "pose-100-rad": ("lower_arm = 0.3", "lower_arm = 100.0", "graph.poses.A.lower_arm"),
    "pose-nan": ("lower_arm = 0.3", "lower_arm = nan", "graph.poses.A.lower_arm"),
    "pose-a-bool": ("lower_arm = 0.3", "lower_arm = true", "graph.poses.A.lower_arm"),
    "durations-a-number": ("period = 0.6", "durations = 0.6", "graph.durations"),
    "durations-strings": ("period = 0.6", 'durations = ["0.2", "0.2", "0.2"]',
                          "graph.durations[0]"),
    "durations-too-few": ("period = 0.6", "durations = [0.2, 0.2]", "graph.durations"),
    "durations-inf": ("period = 0.6", "durations = [0.2, inf, 0.2]", "graph.durations[1]"),
    "period-and-durations": ("period = 0.6", "period = 0.6\ndurations = [0.2, 0.2, 0.2]",
                             "graph"),
    "period-tiny": ("period = 0.6", "period = 1e-7", "graph.period"),
    "period-nan": ("period = 0.6", "period = nan", "graph.period"),
    "period-a-bool": ("period = 0.6", "period = true", "graph.period"),
    "states-a-string": ('states = ["A", "B", "C"]', 'states = "ABC"', "graph.states"),
    "states-repeated": ('states = ["A", "B", "C"]', 'states = ["A", "B", "A"]', "graph.states"),
    "fixed-on-a-cycle": ("period = 0.6", 'period = 0.6\nfixed = ["A"]', "graph"),
    "horizon-inf": ("horizon = 1.0", "horizon = inf", "recipe.horizon"),
    "horizon-nan": ("horizon = 1.0", "horizon = nan", "recipe.horizon"),
    "horizon-a-day": ("horizon = 1.0", "horizon = 86400.0", "recipe.horizon"),
    "horizon-a-string": ("horizon = 1.0", 'horizon = "1"', "recipe.horizon"),
    "name-a-number": ('name = "ok"', "name = 3", "recipe.name"),
    "validate-gait-a-string": ("horizon = 1.0", 'horizon = 1.0\nvalidate_gait = "no"',
                               "recipe.validate_gait"),
    "validate-gait-a-number": ("horizon = 1.0", "horizon = 1.0\nvalidate_gait = 0",
                               "recipe.validate_gait"),
    "creature-dragon": ('creature = "luxo"', 'creature = "dragon"', "recipe.creature"),
    "creature-a-list": ('creature = "luxo"', 'creature = ["luxo"]', "recipe.creature"),
    "temperature-zero": ("local_trials = 4", "local_trials = 4\ntemperature = 0",
                         "search.temperature"),
    "temperature-negative": ("local_trials = 4", "local_trials = 4\ntemperature = -1",
                             "search.temperature"),
    "temperature-nan": ("local_trials = 4", "local_trials = 4\ntemperature = nan",
                        "search.temperature"),
    "cooling-zero": ("local_trials = 4", "local_trials = 4\ncooling = 0", "search.cooling"),
    "cooling-negative": ("local_trials = 4", "local_trials = 4\ncooling = -0.5",
                         "search.cooling"),
    "cooling-above-one": ("local_trials = 4", "local_trials = 4\ncooling = 2.0",
                          "search.cooling"),
    "seed-a-string": ("local_trials = 4", 'local_trials = 4\nseed = "abc"', "search.seed"),
    "seed-negative": ("local_trials = 4", "local_trials = 4\nseed = -1", "search.seed"),
    "trials-a-billion": ("local_trials = 4", "local_trials = 1000000000",
                         "search.local_trials"),
    "trials-a-bool": ("local_trials = 4", "local_trials = true", "search.local_trials"),
    "keep-zero": ("local_trials = 4", "local_trials = 4\nkeep = 0", "search.keep"),
    "batch-a-float": ("local_trials = 4", "local_trials = 4\nbatch = 2.0", "search.batch"),
    "method-unknown": ("local_trials = 4", 'local_trials = 4\nmethod = "magic"',
                       "search.method"),
    "spread-nan": ("local_trials = 4", "local_trials = 4\nrandom_spread = nan",
                   "search.random_spread"),
    "fall-penalty-a-bool": ('kind = "distance"', 'kind = "distance"\nfall_penalty = true',
                            "objective.fall_penalty"),
    "fall-penalty-nan": ('kind = "distance"', 'kind = "distance"\nfall_penalty = nan',
                         "objective.fall_penalty"),
    "energy-weight-inf": ('kind = "distance"', 'kind = "distance"\nenergy_weight = inf',
                          "objective.energy_weight"),
    "energy-weight-a-string": ('kind = "distance"', 'kind = "distance"\nenergy_weight = "high"',
                               "objective.energy_weight"),
    "slide-weight-negative": ('kind = "distance"', 'kind = "distance"\nslide_weight = -1',
                              "objective.slide_weight"),
    "falls-unknown": ('kind = "distance"', 'kind = "distance"\nfalls = "sometimes"',
                      "objective.falls"),
    "start-a-number": ("[recipe]", "start = 1.0\n\n[recipe]", "start"),
}


@pytest.mark.parametrize("old, new, key", RECIPE_CASES.values(), ids=RECIPE_CASES.keys())
def test_bad_recipe_field_names_file_and_key(tmp_path, old, new, key):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(RecipeError) as info:
        recipes.load(path)
    assert info.value.key == key
    assert str(info.value).startswith(f"{path}: [{key}] ")


DERIVED_CASES = {
    "cycles-a-bool": ("cycles = 2", "cycles = true", "graph.cycles"),
    "cycles-a-float": ("cycles = 2", "cycles = 2.0", "graph.cycles"),
    "cycles-a-million": ("cycles = 2", "cycles = 1000000", "graph.cycles"),
    "modifiable-a-string": ('modifiable = ["B@2", "C@2"]', 'modifiable = "C@2"',
                            "graph.modifiable"),
    "then-unknown": ("cycles = 2", 'cycles = 2\nthen = "loop"', "graph.then"),
    "period-on-unwound": ("cycles = 2", "cycles = 2\nperiod = 0.6", "graph"),
    "base-a-number": ('base = "base.toml"', "base = 3", "recipe.base"),
}


@pytest.mark.parametrize("old, new, key", DERIVED_CASES.values(), ids=DERIVED_CASES.keys())
def test_bad_derived_recipe_field_names_file_and_key(tmp_path, old, new, key):
    write(tmp_path, GOOD, "base.toml")
    assert old in DERIVED
    path = write(tmp_path, DERIVED.replace(old, new, 1), "derived.toml")
    with pytest.raises(RecipeError) as info:
        recipes.load(path)
    assert info.value.key == key
    assert str(info.value).startswith(f"{path}: [{key}] ")


def test_unreadable_recipe_files_are_named(tmp_path):
    cases = {
        "a folder": tmp_path,
        "missing": tmp_path / "missing.toml",
        "binary": tmp_path / "binary.toml",
        "large": tmp_path / "large.toml",
        "not toml": write(tmp_path, "[recipe\nname = 1", "broken.toml"),
    }
    cases["binary"].write_bytes(bytes(range(256)) * 4)
    cases["large"].write_bytes(b"\xff\x00" * 5_000_000)  # 10 MB
    for what, path in cases.items():
        with pytest.raises(RecipeError) as info:
            recipes.load(path)
        assert info.value.key == "file", what
        assert str(info.value).startswith(f"{path}: [file] "), what
    with pytest.raises(RecipeError, match="folder"):
        recipes.load(tmp_path)
    with pytest.raises(RecipeError, match="10.0 MB"):
        recipes.load(cases["large"])


# -- controller files ------------------------------------------------------------------------

@pytest.fixture()
def stored(tmp_path) -> dict:
    """A controller as stored by ``Controller.save`` (no synthesis needed to check loading)."""
    recipe = recipes.load(write(tmp_path, GOOD, "ok.toml"))
    controller = Controller(recipe.creature, recipe.graph, recipe.horizon, recipe.start,
                            recipe.objective, recipe.name, 0)
    controller.save(tmp_path / "controller.json")
    return json.loads((tmp_path / "controller.json").read_text())


def _link(data, name):
    return next(link for link in data["creature"]["links"] if link["name"] == name)


def _edit(change):
    def edit(data):
        change(data)
        return data
    return edit


CONTROLLER_CASES = {
    "a-list": (lambda d: [d], "file"),
    "a-number": (lambda d: 3, "file"),
    "no-format": (_edit(lambda d: d.pop("format")), "format"),
    "no-creature": (_edit(lambda d: d.pop("creature")), "creature"),
    "no-graph": (_edit(lambda d: d.pop("graph")), "graph"),
    "no-horizon": (_edit(lambda d: d.pop("horizon")), "horizon"),
    "unknown-key": (_edit(lambda d: d.update(colour="red")), "file"),
    "extra-link-field": (_edit(lambda d: _link(d, "head").update(colour="red")),
                         "creature.links.head"),
    "link-missing-mass": (_edit(lambda d: _link(d, "head").pop("mass")),
                          "creature.links.head.mass"),
    "kp-nan": (_edit(lambda d: _link(d, "lower_arm").update(kp=math.nan)),
               "creature.links.lower_arm.kp"),
    "mass-nan": (_edit(lambda d: _link(d, "base").update(mass=math.nan)),
                 "creature.links.base.mass"),
    "kp-a-string": (_edit(lambda d: _link(d, "lower_arm").update(kp="stiff")),
                    "creature.links.lower_arm.kp"),
    "head-one-number": (_edit(lambda d: _link(d, "head").update(head=[0.1])),
                        "creature.links.head.head"),
    "contact-a-string": (_edit(lambda d: _link(d, "base").update(ground_contact_allowed="yes")),
                         "creature.links.base.ground_contact_allowed"),
    "creature-a-list": (_edit(lambda d: d.update(creature=[])), "creature"),
    "graph-a-string": (_edit(lambda d: d.update(graph="A->B")), "graph"),
    "links-an-object": (_edit(lambda d: d["creature"].update(links={})), "creature.links"),
    "timestep-zero": (_edit(lambda d: d["creature"].update(timestep=0)), "creature.timestep"),
    "pose-100-rad": (_edit(lambda d: d["graph"]["states"][0]["pose"].__setitem__(0, 100.0)),
                     "graph.states.A.pose.lower_arm"),
    "pose-one-angle": (_edit(lambda d: d["graph"]["states"][0].update(pose=[0.1])),
                       "graph.states.A.pose"),
    "pose-nan": (_edit(lambda d: d["graph"]["states"][0]["pose"].__setitem__(1, math.nan)),
                 "graph.states.A.pose[1]"),
    "duration-inf": (_edit(lambda d: d["graph"]["arcs"][0].update(duration=math.inf)),
                     "graph.arcs.A->B.duration"),
    "states-an-object": (_edit(lambda d: d["graph"].update(states={})), "graph.states"),
    "extra-arc-field": (_edit(lambda d: d["graph"]["arcs"][0].update(speed=1)),
                        "graph.arcs[0]"),
    "seed-a-string": (_edit(lambda d: d.update(seed="abc")), "seed"),
    "horizon-inf": (_edit(lambda d: d.update(horizon=math.inf)), "horizon"),
    "start-pitch-nan": (_edit(lambda d: d["start"].update(pitch=math.nan)), "start.pitch"),
    "start-joint-unknown": (_edit(lambda d: d["start"].update(joints={"tail": 0.1})),
                            "start.joints"),
    "objective-kind-unknown": (_edit(lambda d: d["objective"].update(kind="height")),
                               "objective.kind"),
    "objective-extra": (_edit(lambda d: d["objective"].update(bonus=1)), "objective"),
    "fall-penalty-nan": (_edit(lambda d: d["objective"].update(fall_penalty=math.nan)),
                         "objective.fall_penalty"),
}


@pytest.mark.parametrize("change, key", CONTROLLER_CASES.values(), ids=CONTROLLER_CASES.keys())
def test_bad_controller_names_file_and_key(tmp_path, stored, change, key):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(change(stored)))  # NaN and Infinity as Python writes them
    with pytest.raises(ControllerError) as info:
        Controller.load(path)
    assert info.value.key == key
    assert str(info.value).startswith(f"{path}: [{key}] ")


def test_unreadable_controller_files_are_named(tmp_path):
    (tmp_path / "broken.json").write_text('{"format": ')
    (tmp_path / "binary.json").write_bytes(bytes(range(256)))
    for path in (tmp_path, tmp_path / "missing.json", tmp_path / "broken.json",
                 tmp_path / "binary.json"):
        with pytest.raises(ControllerError) as info:
            Controller.load(path)
        assert str(info.value).startswith(f"{path}: [file] ")


def test_a_saved_controller_is_strict_json_and_loads_back(tmp_path, stored):
    text = (tmp_path / "controller.json").read_text()

    def refuse(name):
        raise AssertionError(f"{name} in controller.json")

    assert json.loads(text, parse_constant=refuse) == stored
    loaded = Controller.load(tmp_path / "controller.json")
    assert json.loads(json.dumps(loaded.to_dict())) == stored


def test_a_non_finite_controller_is_not_written(tmp_path, stored):
    good = Controller.from_dict(stored)
    bad = dataclasses.replace(good, horizon=math.nan)
    with pytest.raises(ControllerError, match="non-finite"):
        bad.save(tmp_path / "nan.json")
    assert not (tmp_path / "nan.json").exists()


# -- numeric flags ----------------------------------------------------------------------------

FLAG_CASES = [
    (v.flag_horizon, "inf"), (v.flag_horizon, "nan"), (v.flag_horizon, "0"),
    (v.flag_horizon, "-1"), (v.flag_horizon, "abc"), (v.flag_horizon, 1e9),
    (v.flag_timestep, "0"), (v.flag_timestep, "1e-9"), (v.flag_timestep, "-0.004"),
    (v.flag_timestep, "1"), (v.flag_threads, "-1"), (v.flag_threads, "0"),
    (v.flag_threads, "1.5"), (v.flag_threads, True), (v.flag_trials, "0"),
    (v.flag_trials, "1000000000"), (v.flag_trials, "1e3"), (v.flag_seed, "-1"),
    (v.flag_seed, "abc"), (v.flag_seed, 2**64),
]


@pytest.mark.parametrize("check, value", FLAG_CASES,
                         ids=[f"{c.__name__}={val!r}" for c, val in FLAG_CASES])
def test_bad_flag_is_refused_naming_the_flag(check, value):
    flag = "--" + check.__name__.removeprefix("flag_")
    with pytest.raises(FlagError) as info:
        check(value)
    assert info.value.flag == flag
    assert str(info.value).startswith(f"{flag}: ")
    assert "got" in info.value.problem


def test_good_flags_come_back_parsed():
    assert v.flag_horizon("2.5") == 2.5
    assert v.flag_timestep(0.002) == 0.002
    assert v.flag_threads("2") == 2
    assert v.flag_trials(500) == 500
    assert v.flag_seed("7") == 7


# -- cost and bounds ----------------------------------------------------------------------------

def test_a_day_of_trials_is_refused_before_simulating(tmp_path):
    recipe = recipes.load(write(tmp_path, GOOD, "ok.toml"))
    with pytest.raises(cost.CostError) as info:
        run_recipe(recipe, trials=v.MAX_TRIALS, threads=1)
    message = str(info.value)
    assert "--trials" in message and "h at" in message
    assert info.value.steps > cost.MAX_STEPS


def test_a_huge_rollout_is_refused_with_its_memory_estimate(tmp_path, stored):
    controller = Controller.from_dict(stored)
    with pytest.raises(cost.CostError) as info:
        simulate_controller(controller, horizon=v.MAX_HORIZON, timestep=v.MIN_TIMESTEP)
    message = str(info.value)
    assert "GiB" in message and "--timestep" in message and "--horizon" in message
    assert info.value.memory > cost.memory_limit()


def test_bad_simulate_arguments_are_refused(stored):
    controller = Controller.from_dict(stored)
    for horizon in (0, -1.0, math.inf):
        with pytest.raises(FieldError, match=r"\[horizon\]"):
            simulate_controller(controller, horizon=horizon)
    with pytest.raises(FieldError, match=r"\[timestep\]"):
        simulate_controller(controller, timestep=0.0)


def test_graph_schedule_is_bounded():
    graph = cyclic(("j",), ("A", "B"), 1e-7)
    with pytest.raises(GraphError, match="transitions"):
        graph.segments(10.0)


def test_generate_and_test_draws_one_chunk_at_a_time(monkeypatch):
    """A budget of millions is streamed (and cancellable), and its draws are exactly those
    of one big draw: the same seed gives the same controllers either way."""
    space = ParameterSpace(("a", "b"), np.array([-1.0, -2.0]), np.array([1.0, 2.0]),
                           np.array([0.1, 0.2]), np.zeros(2))
    sizes, seen = [], []
    sample = ParameterSpace.sample
    monkeypatch.setattr(ParameterSpace, "sample",
                        lambda self, rng, count, **kw: sizes.append(count)
                        or sample(self, rng, count, **kw))
    cancel = threading.Event()

    def evaluate(x):
        seen.append(x.copy())
        if sum(map(len, seen)) >= 3 * EVAL_CHUNK:
            cancel.set()
        return -np.sum(x**2, axis=1), np.zeros(len(x), dtype=bool)

    result = synthesize(space, evaluate, SearchSettings(random_trials=5_000_000, seed=4),
                        start=np.zeros(2), cancel=cancel)
    assert result.cancelled and result.trials == 3 * EVAL_CHUNK
    assert max(sizes) <= EVAL_CHUNK
    expected = sample(space, np.random.default_rng(4), 3 * EVAL_CHUNK - 1)
    assert np.array_equal(np.vstack(seen), np.vstack([np.zeros((1, 2)), expected]))


def test_mujoco_warnings_are_kept_not_logged_in_the_working_directory(tmp_path, monkeypatch,
                                                                      stored):
    monkeypatch.chdir(tmp_path)
    # Another copy of the package (Blender's installed extension) installs its own handler.
    mujoco.set_mju_user_warning(lambda message: None)
    creature = Controller.from_dict(stored).creature
    unstable = dataclasses.replace(creature, links=tuple(
        dataclasses.replace(link, kp=link.kp * 1e9, kd=0.0, torque_limit=1e12)
        if link.parent else link for link in creature.links))
    with Simulator(build_model(unstable), threads=2) as sim:
        graph = cyclic(unstable.joint_names, ("A", "B"), 0.4,
                       {"A": [1.0, -2.0, 1.0], "B": [-1.0, 2.0, -1.0]})
        trials = sim.run_graphs([graph] * 3, 1.0)
    assert trials.diverged.all()
    assert sim.warning_count >= 1
    assert any("unstable" in w and "Time =" in w for w in sim.warnings)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


# -- fuzz ---------------------------------------------------------------------------------------

def _toml(value) -> str:
    """One TOML value (tomllib reads; nothing in the standard library writes)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(x) for x in value) + "]"
    return "{" + ", ".join(f"{_string(k)} = {_toml(x)}" for k, x in value.items()) + "}"


def _string(text: str) -> str:
    """A TOML basic string: printable characters as they are, the rest escaped."""
    def char(c):
        if c in '"\\':
            return "\\" + c
        return c if c.isprintable() else f"\\U{ord(c):08X}"
    return '"' + "".join(map(char, text)) + '"'


def _document(data: dict) -> str:
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        lines += [f"{_string(k)} = {_toml(x)}" for k, x in table.items()]
    return "\n".join(lines) + "\n"


# Edge values often (each branch of one_of is drawn about as often as the others), then any.
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])
EDGES = st.sampled_from([0, 1, -1, 2, 0.0, 0.5, -0.5, 1.0, 1e-7, 1e7, 1e300, True, False,
                         "", "A", "0.5", [], {}])
SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-2**63, max_value=2**63 - 1), st.booleans(),
    st.text(st.characters(exclude_categories=("Cs",)), max_size=8),  # TOML: no surrogates
    st.sampled_from(["A", "B", "C", "luxo", "cyclic", "linear", "anneal", "cma", "reject"]),
)
POSE_KEYS = st.sampled_from(["A", "B", "lower_arm", "upper_arm", "head", "x"])
ANY = NONFINITE | EDGES | SCALARS
VALUES = st.one_of(
    NONFINITE, EDGES, SCALARS, st.lists(ANY, max_size=4),
    st.dictionaries(POSE_KEYS, ANY | st.dictionaries(POSE_KEYS, ANY, max_size=3), max_size=3),
)
LINEAR = """
[recipe]
name = "lin"
creature = "luxo"
horizon = 1.0

[graph]
topology = "linear"
states = ["A", "B", "C"]
durations = [0.2, 0.3]
fixed = ["C"]

[graph.poses.C]
head = 0.2

[search]
random_trials = 4
local_trials = 4
"""
# Each field is fuzzed in a recipe where it applies: (recipe, section, key).
FIELDS = [
    *[(GOOD, "recipe", k) for k in ("name", "creature", "horizon", "description",
                                    "validate_gait")],
    *[(GOOD, "graph", k) for k in ("topology", "states", "period", "poses")],
    *[(LINEAR, "graph", k) for k in ("states", "durations", "poses", "fixed")],
    *[(DERIVED, "graph", k) for k in ("topology", "cycles", "modifiable", "then")],
    (DERIVED, "recipe", "base"),
    *[(GOOD, "objective", k) for k in ("kind", "energy_weight", "slide_weight", "falls",
                                       "fall_penalty")],
    *[(GOOD, "search", k) for k in ("random_trials", "keep", "local_trials", "method",
                                    "batch", "paper_exact", "temperature", "cooling", "seed",
                                    "random_spread")],
    *[(GOOD, "start", k) for k in ("pitch", "joints")],
]
NAMES = {GOOD: "cyclic", LINEAR: "linear", DERIVED: "derived"}


# Every field gets its own examples (hypothesis alone returns to a few favourites), each
# with, at times, a second field of the same recipe changed too.
@pytest.mark.parametrize("field", FIELDS, ids=[f"{NAMES[r]}-{s}.{k}" for r, s, k in FIELDS])
@settings(max_examples=10, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=VALUES, other=st.none() | st.tuples(st.sampled_from(FIELDS), VALUES))
def test_fuzzed_recipe_fields_give_a_clear_error_or_a_valid_recipe(tmp_path, field, value,
                                                                   other):
    text = field[0]
    write(tmp_path, GOOD, "base.toml")
    data = tomllib.loads(text)
    data.setdefault("start", {})
    for (recipe, section, key), new in [(field, value)] + ([other] if other else []):
        if recipe is text:
            data.setdefault(section, {})[key] = new
    path = write(tmp_path, _document(data), "fuzz.toml")
    try:
        recipe = recipes.load(path)
    except RecipeError as exc:
        assert str(exc).startswith(f"{path}: [") and exc.problem
        return
    # A recipe that loads is one that can run: every number finite and within range.
    assert 0 < recipe.horizon <= v.MAX_HORIZON
    ranges = recipe.creature.joint_ranges
    poses = recipe.graph.poses()
    assert np.all(np.isfinite(poses))
    assert np.all((poses >= ranges[:, 0]) & (poses <= ranges[:, 1]))
    assert all(math.isfinite(a.duration) and a.duration >= recipe.creature.timestep
               for a in recipe.graph.arcs)
    assert isinstance(recipe.validate_gait, bool)
    assert all(math.isfinite(x) for x in dataclasses.astuple(recipe.objective)
               if isinstance(x, float))
    s = recipe.search
    assert s.temperature is None or s.temperature > 0
    assert 0 < s.cooling <= 1 and isinstance(s.paper_exact, bool)
    assert math.isfinite(recipe.start.pitch)
    recipe.graph.segments(recipe.horizon)  # schedulable
