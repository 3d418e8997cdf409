"""The section-4 experiments as recipes: families (Figures 6D, 7C, a walker speed family) and
the Figure-12 comparison, read from ``examples/*.toml`` files with a ``[parameterized]`` table.

```toml
[parameterized]
kind = "family"          # or "figure12"
recipe = "luxo_leap.toml"  # the synthesis recipe the controllers come from
measure = "leap"         # objectives.MEASURES
value = "mid"            # the request: a number, or "mid" (halfway between the two ends)
[optimize]               # optional: the optimized end found from the recipe's controller
objective = "speed"
local_trials = 200
seed = 2
[variations]             # figure12 and `posecontrol variations`
seed = 0
tolerance = 0.3
```
A derived recipe (``base = ...``) gives both ends at once: its base's controller (in the
unwound graph) and its own result. A plain recipe gives the nominal; ``[optimize]`` then finds
the optimized end by directional exploration (as for variations, but keeping the best
standing controller under the objective) followed by modify-and-test.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import recipes
from .blend import ControllerSpace
from .families import Family, derived_ends, optimize_from
from .figures import strobe_rows
from .kinematic import compare, ground_measures, interpolate
from .mjcf import build_model
from .objectives import MEASURES, Objective
from .synthesis import Synthesis, run_recipe
from .variations import Similarity, explore

KINDS = ("family", "figure12")


@dataclass(frozen=True)
class Experiment:
    name: str
    path: Path
    kind: str
    recipe: recipes.Recipe
    measure: str = "speed"
    value: float | str = "mid"
    optimize: dict = field(default_factory=dict)
    variations: dict = field(default_factory=dict)
    figure12: dict = field(default_factory=dict)
    description: str = ""


def is_experiment(path: str | Path) -> bool:
    try:
        with Path(path).open("rb") as f:
            return "parameterized" in tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return False


def load(path: str | Path) -> Experiment:
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise recipes.RecipeError(path, "file", "no such recipe file") from None
    head = data.get("parameterized")
    if not isinstance(head, dict):
        raise recipes.RecipeError(path, "parameterized", "a parameterized recipe needs this table")
    kind = head.get("kind", "family")
    if kind not in KINDS:
        raise recipes.RecipeError(path, "parameterized.kind",
                                  f"must be one of {KINDS}, got {kind!r}")
    if "recipe" not in head:
        raise recipes.RecipeError(path, "parameterized.recipe", "name the synthesis recipe")
    recipe = recipes.load(path.parent / head["recipe"])
    value = head.get("value", "mid")
    if not (value == "mid" or isinstance(value, (int, float))):
        raise recipes.RecipeError(path, "parameterized.value", f"a number or 'mid', got {value!r}")
    return Experiment(head.get("name", path.stem), path, kind, recipe,
                      head.get("measure", "speed"), value, dict(data.get("optimize", {})),
                      dict(data.get("variations", {})), dict(data.get("figure12", {})),
                      head.get("description", ""))


def of_recipe(recipe: recipes.Recipe, measure: str | None = None) -> Experiment:
    """The family a synthesis recipe gives: a derived one's base and own result as its two
    ends (measured by distance unless ``measure``), a plain one's controller and the
    fastest found from it (a speed family)."""
    derived = recipe.base is not None
    return Experiment(f"{recipe.name}_family", recipe.path, "family", recipe,
                      measure or ("distance" if derived else "speed"),
                      optimize={} if derived else {"objective": "speed"})


def reseeded(recipe: recipes.Recipe, seed: int) -> recipes.Recipe:
    """``recipe`` searched from ``seed``, its base too (as ``run_recipe(seed=...)`` does)."""
    from dataclasses import replace

    base, fallback_base = (None if r is None else reseeded(r, seed)
                           for r in (recipe.base, recipe.fallback_base))
    return replace(recipe, search=replace(recipe.search, seed=seed), base=base,
                   fallback_base=fallback_base)


def load_recipe(path: str | Path) -> recipes.Recipe:
    """The synthesis recipe a file names: an experiment's, or the file itself."""
    return load(path).recipe if is_experiment(path) else recipes.load(path)


def _objective(table: dict) -> Objective:
    # ``target``: an end that reaches a value (a slow walk) rather than the most of it.
    return Objective(kind=table.get("objective", "speed"), falls=table.get("falls", "reject"),
                     target=table.get("target"))


# -- families ------------------------------------------------------------------------------

def family(exp: Experiment, *, threads: int | None = 1, synthesis: Synthesis | None = None,
           trials: int | None = None, backend: str = "mujoco") -> tuple[Family, Synthesis]:
    """The experiment's family and the synthesis its controllers came from (its search's
    trials on ``backend``; the family's blends on C MuJoCo)."""
    syn = synthesis or run_recipe(exp.recipe, trials=trials, threads=threads, backend=backend)
    if exp.recipe.base is not None and not exp.optimize:
        nominal, optimized = derived_ends(exp.recipe, syn)
    else:
        opt = exp.optimize
        nominal = syn.controller
        optimized = optimize_from(nominal, _objective(opt), seed=int(opt.get("seed", 0)),
                                  directions=int(opt.get("directions", 24)),
                                  local_trials=int(opt.get("local_trials", 100)),
                                  threads=threads)
    return Family(exp.name, nominal, optimized, exp.measure, threads=threads), syn


def request(fam: Family, value: float | str) -> float:
    if value == "mid":
        c = fam.curve()
        return 0.5 * float(c.values[0] + c.values[-1])
    return float(value)


def run_family(exp: Experiment, value: float | str | None = None, *, tolerance=None,
               strict: bool = True, threads: int | None = 1, trials: int | None = None,
               backend: str = "mujoco"):
    fam, syn = family(exp, threads=threads, trials=trials, backend=backend)
    try:
        target = request(fam, exp.value if value is None else value)
        solution = fam.solve(target, tolerance=tolerance, strict=strict)
        return fam, solution, {**fam.summary(), "request": solution.summary(fam.unit),
                               "recipe": exp.recipe.name}
    finally:
        fam.close()


# -- Figure 12 -------------------------------------------------------------------------------

def _pick_variation(palette, pick: str) -> int:
    """Which palette member is B: ``pitch`` = the one whose base pitch departs furthest from
    the nominal's during the motion (the paper's B tilts the front of the base further down)."""
    if pick == "pitch":
        with ControllerSpace(palette.nominal) as cs:
            trials = cs.simulate([palette.nominal, *palette.controllers()])
        pitch = trials.root[..., 2]
        return int(np.argmax(np.abs(pitch[1:] - pitch[:1]).max(axis=1)))
    return int(pick) - 1


def figure12(exp: Experiment, *, threads: int | None = 1, trials: int | None = None,
             picture: str | Path | None = None, backend: str = "mujoco") -> dict:
    """A nominal, B a variation, C their controller midpoint, D the kinematic midpoint,
    E = C blended with a fast gait; returns their measured values and, given ``picture``, draws
    the five as strobes over the same ground (``figures.strobe_rows``: D's penetration, sliding
    and floating show) and returns its path as ``picture``. The nominal's search runs its
    trials on ``backend``, the rest on C MuJoCo."""
    syn = run_recipe(exp.recipe, trials=trials, threads=threads, backend=backend)
    a = syn.controller
    var = exp.variations
    palette = explore(a, seed=int(var.get("seed", 0)), threads=threads,
                      similarity=Similarity(var.get("metric", "speed"),
                                            float(var.get("tolerance", 0.3))))
    cs = ControllerSpace(a, threads=threads)
    try:
        f12 = exp.figure12
        b_index = _pick_variation(palette, f12.get("pick", "pitch"))
        b = palette.variations[b_index].controller
        k = float(f12.get("k", 0.5))
        c = cs.combine([a, b], [k, 1.0 - k], recipe="12C controller midpoint").controller
        fast = optimize_from(a, _objective(exp.optimize or {"objective": "speed"}),
                             seed=int(exp.optimize.get("seed", 0)),
                             local_trials=int(exp.optimize.get("local_trials", 100)),
                             threads=threads)
        mix = float(f12.get("fast_mix", 0.5))
        e = cs.combine([c, fast], [1.0 - mix, mix], recipe="12E C with a fast gait").controller
        runs = cs.simulate([a, b, c, e])
        cm = cs.problem.cm
        d = interpolate(cm, runs.take(0), a.graph, runs.take(1), b.graph, k)
        spd = MEASURES["speed"][0](runs)
        ground = compare(cm, runs.take(2), d)
        out = {
            "figure": "12", "recipe": exp.recipe.name, "variation": b_index + 1,
            "speed_mps": {n: round(float(v), 4) for n, v in zip("ABCE", spd)},
            "fell": {n: bool(v) for n, v in zip("ABCE", runs.fell)},
            "ground": {**ground,
                       "A": _ground(cm, runs.take(0)), "B": _ground(cm, runs.take(1))},
            "k": k, "fast_mix": mix,
        }
        result = {"summary": out, "controllers": {"A": a, "B": b, "C": c, "E": e, "fast": fast},
                  "trials": runs, "kinematic": d, "palette": palette}
        if picture is not None:
            result["picture"] = figure12_picture(result, picture)
            out["picture"] = str(result["picture"])
        return result
    finally:
        cs.close()


def figure12_picture(result: dict, path: str | Path) -> Path:
    """``figure12``'s A-E as strobes over the same ground (``figures.strobe_rows``), so that
    the kinematic blend D's penetration, sliding and floating show beside C."""
    runs, d, s = result["trials"], result["kinematic"], result["summary"]
    k, mix = s["k"], s["fast_mix"]

    def simulated(i, label):
        falls = " (falls)" if runs.fell[i] else ""
        return f"{label}{falls}", runs.endpoints[i], runs.com[i]

    rows = [simulated(0, "A nominal"), simulated(1, f"B variation {s['variation']}"),
            simulated(2, f"C controller blend {k:g} A + {1 - k:g} B"),
            (f"D kinematic blend {k:g} A + {1 - k:g} B", d.endpoints, d.com),
            simulated(3, f"E {1 - mix:g} C + {mix:g} fast")]
    cm = build_model(result["controllers"]["A"].creature)
    return strobe_rows(rows, cm, float(runs.times[1] - runs.times[0]), path,
                       title=f"Figure 12, {s['recipe']}")


def _ground(cm, trials) -> dict:
    return ground_measures(trials.endpoints[0], cm, float(trials.times[1] - trials.times[0]),
                           trials.com[0])
