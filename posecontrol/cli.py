"""The command line: ``python -m posecontrol ...`` (and ``blender -c posecontrol ...``).

Every subcommand prints its summary as one JSON object on the last line of stdout, and
progress on stderr while it runs. The section-4 subcommands (``variations``, ``family``,
``figure12``) print their measured values the same way.

This module imports no Blender module: ``run --blend`` and ``bake`` come in as extensions,
``configure(subparsers)`` functions that ``__main__`` and Blender's command-line entry pass to
``main``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from .core import experiments, recipes
from .core.families import FamilyRangeError
from .core.progress import ProgressPrinter
from .core.synthesis import Controller, run_recipe, simulate_controller, summarize

Extension = Callable[[argparse._SubParsersAction], None]  # configure(subparsers)

BUDGET_HELP = {
    "seed": "override the recipe's seed",
    "trials": "total trial budget (both phases)",
    "threads": "simulation threads (default: one per core)",
}


def add_budget_options(parser, *names: str, threads_default: int | None = None,
                       **help: str) -> None:
    """The search-budget options ``--seed``, ``--trials``, ``--threads`` (those in ``names``,
    in that order) on ``parser``; ``help`` overrides a name's help text."""
    for name in names:
        kw = {"type": int, "help": help.get(name, BUDGET_HELP[name])}
        if name == "threads" and threads_default is not None:
            kw["default"] = threads_default
        parser.add_argument(f"--{name}", **kw)


def write_result(out: Path, *, summary: dict | None = None,
                 controllers: Mapping[str, Controller] = {},  # noqa: B006 (read only)
                 trajectory: tuple | None = None, history: np.ndarray | None = None) -> Path:
    """A result folder: ``<name>.json`` per controller, ``trajectory.npz`` from
    ``(trials, controller)``, ``history.csv``, and ``summary.json`` last."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name, controller in controllers.items():
        controller.save(out / f"{name}.json")
    if trajectory is not None:
        write_trajectory(out / "trajectory.npz", *trajectory)
    if history is not None:
        np.savetxt(out / "history.csv", history, delimiter=",",
                   header="score,best_score", comments="", fmt="%.6g")
    if summary is not None:
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return out


def write_trajectory(path: Path, trials, controller: Controller) -> None:
    c = controller.creature
    np.savez_compressed(
        path,
        times=trials.times,
        root=trials.root[0],
        joints=trials.joints[0],
        joint_names=np.array(c.joint_names),
        link_names=np.array([link.name for link in c.links]),
        ctrl=trials.ctrl[0],
        com=trials.com[0],
        endpoints=trials.endpoints[0],
        touching=trials.touching[0],
    )


def _figures(out: Path, trials, controller: Controller, history=None) -> list[str]:
    from .core import figures

    made = [str(figures.filmstrip(trials, controller.creature, out / "filmstrip.png",
                                  title=controller.recipe,
                                  mark_falls=controller.objective.counts_falls))]
    if history is not None and len(history):
        made.append(str(figures.score_curve(history, out / "score.png", title=controller.recipe)))
    return made


# -- synthesis: run, simulate, plot, mjcf --------------------------------------------------

def cmd_run(args) -> int:
    recipe = recipes.load(args.recipe)
    result = run_recipe(recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                        progress=ProgressPrinter(recipe.name))
    out = Path(args.out)
    summary = result.summary
    write_result(out, summary=summary, controllers={"controller": result.controller},
                 trajectory=(result.trials, result.controller), history=result.search.history)
    if args.filmstrip:
        summary["figures"] = _figures(out, result.trials, result.controller,
                                      result.search.history)
    for hook in args.after_run:
        summary.update(hook(args, recipe, result, out))
    summary["out"] = str(out)
    write_result(out, summary=summary)
    print(json.dumps(summary))
    return 0


def cmd_simulate(args) -> int:
    controller = Controller.load(args.controller)
    trials = simulate_controller(controller, horizon=args.horizon, timestep=args.timestep)
    allowed = controller.creature.ground_allowed
    summary = {"recipe": controller.recipe, "creature": controller.creature.name,
               **summarize(trials, controller.objective, allowed, creature=controller.creature,
                           graph=controller.graph), "seed": controller.seed}
    if args.out:
        out = write_result(Path(args.out), trajectory=(trials, controller))
        if args.filmstrip:
            summary["figures"] = _figures(out, trials, controller)
    print(json.dumps(summary))
    return 0


def cmd_plot(args) -> int:
    result = Path(args.result)
    controller = Controller.load(result / "controller.json")
    trials = simulate_controller(controller)
    history_path = result / "history.csv"
    history = np.loadtxt(history_path, delimiter=",", skiprows=1, ndmin=2) if (
        history_path.exists()) else None
    print(json.dumps({"figures": _figures(result, trials, controller, history)}))
    return 0


def cmd_mjcf(args) -> int:
    from .core.creature import to_mjcf
    from .core.creatures import bundled

    if Path(args.creature).suffix == ".json":
        creature = Controller.load(args.creature).creature
    else:
        creature = bundled(args.creature)
    Path(args.out).write_text(to_mjcf(creature))
    print(json.dumps({"creature": creature.name, "mjcf": args.out}))
    return 0


# -- parameterized motions (section 4): variations, family, figure12 -----------------------

def _nominal(source: str, *, seed, trials, threads) -> Controller:
    """A controller.json as is, or a recipe synthesized."""
    if Path(source).suffix == ".json":
        return Controller.load(source)
    return run_recipe(experiments.load_recipe(source), seed=seed, trials=trials,
                      threads=threads).controller


def cmd_variations(args) -> int:
    from .core.variations import Similarity, contact_sheet, explore, search_space

    nominal = _nominal(args.recipe, seed=args.seed, trials=args.trials, threads=args.threads)
    palette = explore(nominal, count=args.count, seed=args.palette_seed, threads=args.threads,
                      similarity=Similarity(args.metric, args.tolerance,
                                            upright=not args.allow_falls))
    out = Path(args.out)
    summary = palette.save(out, search_space(nominal))
    summary["contact_sheet"] = str(contact_sheet(palette, out / "contact_sheet.png",
                                                 threads=args.threads))
    summary["out"] = str(out)
    (out / "palette.json").write_text(json.dumps(summary, indent=1))
    summary.pop("sensitivity")
    print(json.dumps(summary))
    return 0


def _range_refused(exp, exc: FamilyRangeError) -> int:
    print(json.dumps({"family": exp.name, "error": str(exc), "target": exc.target,
                      "reachable": list(exc.reachable)}))
    return 3


def cmd_family(args) -> int:
    if experiments.is_experiment(args.recipe):
        exp = experiments.load(args.recipe)
    else:  # a synthesis recipe: derived ones give both ends, plain ones get a speed family
        recipe = recipes.load(args.recipe)
        exp = experiments.Experiment(
            f"{recipe.name}_family", Path(args.recipe), "family", recipe,
            args.measure or ("distance" if recipe.base is not None else "speed"),
            optimize={} if recipe.base is not None else {"objective": "speed"})
    if args.measure:
        exp = replace(exp, measure=args.measure)
    if args.schedule:
        return _family_schedule(args, exp)
    value = exp.value if args.value is None else args.value
    try:
        fam, solution, summary = experiments.run_family(
            exp, value if value == "mid" else float(value), tolerance=args.tolerance,
            strict=not args.closest, threads=args.threads, trials=args.trials)
    except FamilyRangeError as exc:
        return _range_refused(exp, exc)
    if args.out:
        out = write_result(Path(args.out), summary=summary,
                           controllers={"nominal": fam.nominal, "optimized": fam.optimized,
                                        "controller": solution.controller})
        summary["out"] = str(out)
    print(json.dumps(summary))
    return 0


def _family_schedule(args, exp) -> int:
    """``family RECIPE --schedule 0:V1,2.5:V2``: one motion following the keyed value, each
    state taking the controller solved for the value when it is entered."""
    from .core.scheduled import keyed, parse_keys, schedule

    times, values = parse_keys(args.schedule)
    fn = keyed(times, values, interpolation="linear" if args.ramp else "step")
    fam, _ = experiments.family(exp, threads=args.threads, trials=args.trials)
    try:
        run = schedule(fam, fn, horizon=args.horizon, tolerance=args.tolerance,
                       strict=not args.closest)
    except FamilyRangeError as exc:
        return _range_refused(exp, exc)
    else:
        summary = {"family": exp.name, "recipe": exp.recipe.name, "measure": fam.measure,
                   "reachable": [round(v, 4) for v in fam.reachable()],
                   "keys": [list(k) for k in zip(times, values)],
                   "interpolation": "linear" if args.ramp else "step", **run.summary()}
        if args.out:
            out = write_result(Path(args.out), summary=summary,
                               controllers={"nominal": fam.nominal, "optimized": fam.optimized},
                               trajectory=(run.trials, fam.nominal))
            summary["out"] = str(out)
        print(json.dumps(summary))
        return 0
    finally:
        fam.close()


def cmd_figure12(args) -> int:
    exp = experiments.load(args.recipe)
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    result = experiments.figure12(exp, threads=args.threads, trials=args.trials,
                                  picture=out / "figure12.png" if out else None)
    summary = result["summary"]
    if out is not None:
        out = write_result(out, summary=summary, controllers=result["controllers"])
        summary["out"] = str(out)
    print(json.dumps(summary))
    return 0


# -- the parser ----------------------------------------------------------------------------

def _parameterized_budget(parser) -> None:
    add_budget_options(parser, "threads", "trials", threads_default=1,
                       threads="simulation threads (default 1)",
                       trials="trial budget of the synthesis recipe")


def build_parser(extensions: Iterable[Extension] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="posecontrol", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="synthesize a recipe's controller")
    run.add_argument("recipe", help="recipe file (TOML), e.g. examples/walker_walk.toml")
    run.add_argument("--out", required=True, help="folder for the controller and results")
    add_budget_options(run, "seed", "trials", "threads")
    run.add_argument("--filmstrip", action="store_true",
                     help="draw filmstrip.png and score.png")
    run.set_defaults(func=cmd_run, after_run=[])  # hook(args, recipe, synthesis, out) -> dict

    sim = sub.add_parser("simulate", help="re-simulate a stored controller")
    sim.add_argument("controller", help="controller.json written by 'run'")
    sim.add_argument("--horizon", type=float, help="simulated seconds (default: as stored)")
    sim.add_argument("--timestep", type=float, help="override the timestep (s)")
    sim.add_argument("--out", help="folder for trajectory.npz (and the filmstrip)")
    sim.add_argument("--filmstrip", action="store_true")
    sim.set_defaults(func=cmd_simulate)

    plot = sub.add_parser("plot", help="draw the filmstrip and score curve of a stored result")
    plot.add_argument("result", help="folder written by 'run'")
    plot.set_defaults(func=cmd_plot)

    mjcf = sub.add_parser("mjcf", help="write a creature as MJCF for MuJoCo's viewer")
    mjcf.add_argument("creature", help="bundled creature name, or a controller.json")
    mjcf.add_argument("--out", required=True, help="MJCF file to write")
    mjcf.set_defaults(func=cmd_mjcf)

    v = sub.add_parser("variations", help="a palette of similar variations of a gait")
    v.add_argument("recipe", help="recipe (TOML) to synthesize, or a controller.json")
    v.add_argument("--out", required=True, help="folder for controllers, palette.json, PNG")
    v.add_argument("--count", type=int, default=9)
    add_budget_options(v, "seed", seed="override the synthesis recipe's seed")
    v.add_argument("--palette-seed", type=int, default=0, help="seed of the random directions")
    v.add_argument("--metric", default="speed", help="similarity metric (default speed)")
    v.add_argument("--tolerance", type=float, default=0.30, help="relative (default 0.30)")
    v.add_argument("--allow-falls", action="store_true", help="similar may fall")
    _parameterized_budget(v)
    v.set_defaults(func=cmd_variations)

    f = sub.add_parser("family", help="the blend of a motion family that reaches a value")
    f.add_argument("recipe", help="family recipe (examples/*_family.toml) or derived recipe")
    f.add_argument("--value", help="requested value (m/s, m), or 'mid' (default: recipe's)")
    f.add_argument("--measure", help="speed | distance | leap | stop_distance")
    f.add_argument("--tolerance", type=float, help="absolute tolerance on the value")
    f.add_argument("--closest", action="store_true",
                   help="out of range: return the closest blend instead of refusing")
    f.add_argument("--out", help="folder for nominal/optimized/controller.json, summary.json")
    f.add_argument("--schedule", metavar="T:V,...",
                   help="a value changing over time, e.g. 0:0.4,2.5:0.6 (s:value): one motion "
                   "whose states take the controller for the value when they are entered "
                   "(with --out: trajectory.npz); out of range: refused, or clipped and "
                   "flagged with --closest")
    f.add_argument("--ramp", action="store_true",
                   help="with --schedule: ramp linearly between keys (default: steps)")
    f.add_argument("--horizon", type=float,
                   help="with --schedule: seconds simulated (default: the recipe's horizon)")
    _parameterized_budget(f)
    f.set_defaults(func=cmd_family)

    g = sub.add_parser("figure12", help="Figure 12: controller vs kinematic interpolation")
    g.add_argument("recipe", help="e.g. examples/luxo_figure12.toml")
    g.add_argument("--out", help="folder for A/B/C/E controllers, summary.json and "
                   "figure12.png (A-E as strobes over the ground)")
    _parameterized_budget(g)
    g.set_defaults(func=cmd_figure12)

    for configure in extensions:
        configure(sub)
    return parser


def main(argv: list[str] | None = None, *, extensions: Iterable[Extension] = ()) -> int:
    args = build_parser(extensions).parse_args(argv)
    try:
        return args.func(args)
    except (recipes.RecipeError, ValueError, FileNotFoundError) as exc:
        print(f"posecontrol: error: {exc}", file=sys.stderr)
        return 2
