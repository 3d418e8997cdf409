"""Sweeps: many synthesis runs from one TOML file, recipes x seeds x trial budgets x recipe
overrides, each run (a *task*) with its own result folder.

```toml
[sweep]
name = "cheetah_seeds"            # default: the file's name
recipes = ["../cheetah_bound.toml"]  # relative to this file
seeds = [1, 2, 3, 4, 5]           # default: each recipe's own seed
trials = 1600                     # total budget per task, as --trials; a list sweeps it
command = "run"                   # "variations": a palette of each run's controller;
                                  # "family": the blend of each recipe's family at a value
filmstrip = false                 # run: draw filmstrip.png and score.png per task

[overrides]                       # recipe keys by dotted name; a list is swept
"search.popsize" = [8, 16]        # (to set a key to a list, wrap it: [[0.2, 0.3]])

[variations]                      # command = "variations": the options of the command
count = 9
palette_seed = 5
metric = "speed"
tolerance = 0.3
allow_falls = false

[family]                          # command = "family": recipes are family recipes
value = "mid"                     # (examples/*_family.toml, ...) or synthesis recipes, as
measure = "speed"                 # `posecontrol family` takes them; a list of values is
tolerance = 0.01                  # swept; closest = true takes the nearest blend where the
closest = false                   # value is out of reach (else that task fails)
```

Every task's recipe is read and checked when the sweep is loaded, so a typo in the last
combination is refused before the first task runs, as ``file: [key] problem``.
"""

from __future__ import annotations

import itertools
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from . import experiments, recipes
from . import validation as v
from .objectives import MEASURES
from .validation import FieldError, InputError

COMMANDS = ("run", "variations", "family")
MAX_TASKS = 100_000  # a typo (seeds = 10^6 values) should not look like a sweep
_SWEEP_KEYS = {"name", "recipes", "seeds", "trials", "command", "filmstrip"}
VARIATION_DEFAULTS = {"count": 9, "palette_seed": 0, "metric": "speed", "tolerance": 0.30,
                      "allow_falls": False}
FAMILY_KEYS = {"value", "measure", "tolerance", "closest"}


class SweepError(InputError):
    """A sweep file that cannot be run: the message names the file, the key and the problem."""


@dataclass(frozen=True)
class Task:
    """One synthesis run of a sweep, its result in the folder ``id`` of the sweep's."""

    id: str
    command: str
    recipe: recipes.Recipe
    recipe_file: str  # as the sweep names it
    seed: int | None = None  # None: the recipe's own
    trials: int | None = None  # None: the recipe's budget
    overrides: dict = field(default_factory=dict)  # recipe keys set for this task
    variations: dict = field(default_factory=dict)  # command = "variations": its options
    filmstrip: bool = False
    # command = "family": the family (its recipe reseeded) and its options
    experiment: experiments.Experiment | None = None
    family: dict = field(default_factory=dict)

    def columns(self) -> dict:
        """What distinguishes this task, for the sweep's table."""
        value = {"value": self.family["value"]} if self.family else {}
        return {"task": self.id, "command": self.command, "recipe": self.recipe.name,
                "seed": self.recipe.search.seed if self.seed is None else self.seed,
                "trials": self.trials, **value,
                **{k: _plain(x) for k, x in self.overrides.items()}}


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    tasks: tuple[Task, ...]
    override_keys: tuple[str, ...] = ()


def load(path: str | Path) -> Sweep:
    """The sweep at ``path`` with every task's recipe checked; raises ``SweepError``."""
    path = Path(path)
    data = _read(path)
    try:
        return _build(data, path)
    except FieldError as exc:
        raise SweepError(path, exc.key, exc.problem) from None


def _read(path: Path) -> dict:
    if path.is_dir():
        raise SweepError(path, "file", "is a folder; name a sweep file (.toml)")
    try:
        if path.stat().st_size > recipes.MAX_RECIPE_BYTES:
            raise SweepError(path, "file", "is too large for a sweep file (a short TOML text)")
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise SweepError(path, "file", "no such sweep file") from None
    except UnicodeDecodeError:
        raise SweepError(path, "file", "not a text file (not UTF-8 TOML)") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(path, "file", f"not valid TOML: {exc}") from None
    except OSError as exc:
        raise SweepError(path, "file", f"cannot be read: {exc.strerror or exc}") from None


def _swept(value, key: str, check) -> tuple[list, bool]:
    """A key's values and whether it is swept (given as a list), each checked."""
    if isinstance(value, list):
        if not value:
            raise FieldError(key, "must not be an empty list")
        checked = [check(x, f"{key}[{i}]") for i, x in enumerate(value)]
        if len({repr(x) for x in checked}) != len(checked):
            raise FieldError(key, f"lists a value twice: {value!r}")
        return checked, True
    return [check(value, key)], False


def _build(data: dict, path: Path) -> Sweep:
    v.known_keys(data, {"sweep", "overrides", "variations", "family"}, "top level")
    head = v.table(v.required(data, "sweep"), "sweep")
    v.known_keys(head, _SWEEP_KEYS, "sweep")
    name = v.string(head.get("name", path.stem), "sweep.name")
    command = v.string(head.get("command", "run"), "sweep.command", choices=COMMANDS)
    files = v.string_list(v.required(head, "recipes", "sweep"), "sweep.recipes",
                          nonempty=True, unique=True)
    seeds, seeds_swept = _swept(head["seeds"], "sweep.seeds", lambda x, k: v.integer(
        x, k, high=v.MAX_SEED)) if "seeds" in head else ([None], False)
    budgets, budgets_swept = _swept(head["trials"], "sweep.trials", lambda x, k: v.integer(
        x, k, low=1, high=v.MAX_TRIALS)) if "trials" in head else ([None], False)
    filmstrip = v.boolean(head.get("filmstrip", False), "sweep.filmstrip")
    if filmstrip and command != "run":
        raise FieldError("sweep.filmstrip", "draws a run's filmstrip: needs command = \"run\"")
    variations = _variations(data.get("variations"), command)
    family, requests, requests_swept = _family(data.get("family"), command)

    overrides = v.table(data.get("overrides", {}), "overrides")
    axes, named = {}, []
    for key, value in overrides.items():
        values, swept = _swept(value, f"overrides.{key}", lambda x, k: x)
        axes[key] = values
        if swept:
            named.append(key)
    combos = [dict(zip(axes, values)) for values in itertools.product(*axes.values())]
    count = len(files) * len(seeds) * len(budgets) * len(combos) * len(requests)
    if count > MAX_TASKS:
        raise FieldError("sweep", f"makes {count} tasks (at most {MAX_TASKS})")

    tasks, taken = [], {}
    for file in files:
        where = path.parent / file
        if not where.is_file():
            raise FieldError("sweep.recipes", f"no recipe file {file!r} in {path.parent}")
        for combo in combos:
            exp = _experiment(where, combo, file, family) if command == "family" else None
            recipe = exp.recipe if exp is not None else _recipe(where, combo, file, named)
            for seed, budget, value in itertools.product(seeds, budgets, requests):
                label = [exp.name if exp is not None else recipe.name]
                if seeds_swept:
                    label.append(f"seed{seed}")
                if budgets_swept:
                    label.append(f"trials{budget}")
                if requests_swept:
                    label.append(f"value{value}")
                label += [f"{key.rsplit('.', 1)[-1]}{_plain(combo[key])}" for key in named]
                task_id = _folder_name("-".join(label))
                if task_id in taken:
                    raise FieldError("sweep", f"{taken[task_id]} and {file} both give the "
                                              f"task {task_id!r}; give the recipes distinct "
                                              f"[recipe] names")
                taken[task_id] = file
                task_exp = exp
                if exp is not None and seed is not None:
                    task_exp = replace(exp, recipe=experiments.reseeded(exp.recipe, seed))
                tasks.append(Task(task_id, command, recipe, file, seed, budget, combo,
                                  variations, filmstrip, task_exp,
                                  {**family, "value": value} if family else {}))
    return Sweep(name, path, tuple(tasks), tuple(axes))


def _recipe(where: Path, combo: Mapping, file: str, swept=()) -> recipes.Recipe:
    try:
        return recipes.load(where, overrides=combo)
    except recipes.RecipeError as exc:
        key = "sweep.recipes" if exc.key == "file" or not combo else "overrides"
        hint = ""
        if exc.key in swept:
            # A list-valued key given a plain list is swept one item a task, and the error
            # about one item alone does not say why the recipe saw it.
            hint = (f" (a list in [overrides] is swept, one value a task: to set "
                    f"{exc.key} to a list, wrap it in another: [[...]])")
        raise FieldError(key, f"{file}: [{exc.key}] {exc.problem}{hint}") from None


def _experiment(where: Path, combo: Mapping, file: str, family: dict):
    """The family a file gives: a family recipe's, or a synthesis recipe's own."""
    if experiments.is_experiment(where):
        if combo:
            raise FieldError("overrides", f"{file} is a family recipe; overrides set keys of "
                                          f"synthesis recipes only")
        try:
            exp = experiments.load(where)
        except recipes.RecipeError as exc:
            raise FieldError("sweep.recipes", f"{file}: [{exc.key}] {exc.problem}") from None
        if exp.kind != "family":
            raise FieldError("sweep.recipes", f"{file} is a {exp.kind} recipe, not a family")
        return replace(exp, measure=family.get("measure") or exp.measure)
    return experiments.of_recipe(_recipe(where, combo, file), family.get("measure"))


def _family(table, command: str) -> tuple[dict, list, bool]:
    """The family options, the values requested and whether they are swept."""
    if command != "family":
        if table is not None:
            raise FieldError("family", "sets a family's request: needs command = \"family\"")
        return {}, [None], False
    table = v.table(table or {}, "family")
    v.known_keys(table, FAMILY_KEYS, "family")
    out = {"measure": None, "tolerance": None, "closest": False}
    if "measure" in table:
        out["measure"] = v.string(table["measure"], "family.measure", choices=sorted(MEASURES))
    if "tolerance" in table:
        out["tolerance"] = v.positive(table["tolerance"], "family.tolerance")
    out["closest"] = v.boolean(table.get("closest", False), "family.closest")

    def value(x, key):
        return x if x == "mid" else v.number(x, key)

    if "value" not in table:
        return out, [None], False  # the family recipe's own (a synthesis recipe's: mid)
    values, swept = _swept(table["value"], "family.value", value)
    return out, values, swept


def _variations(table, command: str) -> dict:
    if table is None:
        return dict(VARIATION_DEFAULTS) if command == "variations" else {}
    if command != "variations":
        raise FieldError("variations", "sets a palette's options: needs command = "
                                       "\"variations\"")
    table = v.table(table, "variations")
    v.known_keys(table, VARIATION_DEFAULTS, "variations")
    out = {**VARIATION_DEFAULTS, **table}
    out["count"] = v.integer(out["count"], "variations.count", low=1, high=v.MAX_KEEP)
    out["palette_seed"] = v.integer(out["palette_seed"], "variations.palette_seed",
                                    high=v.MAX_SEED)
    out["metric"] = v.string(out["metric"], "variations.metric", choices=sorted(MEASURES))
    out["tolerance"] = v.positive(out["tolerance"], "variations.tolerance")
    out["allow_falls"] = v.boolean(out["allow_falls"], "variations.allow_falls")
    return out


def _plain(value) -> str | int | float | bool:
    return value if isinstance(value, (str, int, float, bool)) else repr(value)


def _folder_name(text: str) -> str:
    """A name every file system takes: what is not a letter, digit, '.', '_', '=' or '-'
    becomes '_'."""
    return re.sub(r"[^A-Za-z0-9._=-]", "_", text).strip(".") or "task"
