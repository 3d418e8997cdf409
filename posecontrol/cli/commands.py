"""The commands: synthesis (run, simulate, plot, mjcf) and the parameterized motions of
section 4 (variations, family, figure12)."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core import experiments, recipes
from ..core.controller import Controller, simulate_controller
from ..core.families import FamilyRangeError
from ..core.mjcf import build_model
from ..core.progress import ProgressPrinter
from ..core.synthesis import divergence_fields, run_recipe, summarize
from ..core.trials import WARNINGS
from ..core.validation import FlagError, InputError
from .flags import EXIT_OUT_OF_RANGE, Refused
from .results import (
    check_out,
    draw_figures,
    dumps,
    finish,
    mujoco_warnings,
    relocated,
    result_folder,
    write_result,
)


def write_run(staging: Path, result, *, filmstrip: bool = False) -> dict:
    """A synthesis result's files (all but summary.json, which comes last) into the staging
    folder of ``result_folder``; returns the summary to complete and write."""
    summary = result.summary
    write_result(staging, controllers={"controller": result.controller},
                 trajectory=(result.trials, result.controller), history=result.search.history)
    if filmstrip:
        summary["figures"] = draw_figures(staging, result.trials, result.controller,
                                          result.search.history)
    return summary


def cmd_run(args) -> int:
    recipe = recipes.load(args.recipe)
    out = check_out(args.out, force=args.force)
    mark = WARNINGS.count
    result = run_recipe(recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                        progress=ProgressPrinter(recipe.name), cancel=args.cancel,
                        backend=args.backend)
    with result_folder(out, force=args.force) as staging:
        summary = write_run(staging, result, filmstrip=args.filmstrip)
        failed = None
        for hook in args.after_run:
            try:
                summary.update(hook(args, recipe, result, staging))
            except Exception as exc:  # noqa: BLE001 (re-raised once the search's result is kept)
                failed = exc
                summary["warnings"] = [*summary.get("warnings", []),
                                       f"{type(exc).__name__}: {exc}"]
                break
        summary.update(mujoco_warnings(mark))
        summary = relocated({**summary, "out": str(out)}, staging, out)
        write_result(staging, summary=summary)
    if failed is not None:
        raise RuntimeError(f"{failed} (the synthesized result is in {out})") from failed
    return finish(summary, out=out, cancelled=bool(summary.get("cancelled")))


def cmd_simulate(args) -> int:
    controller = Controller.load(args.controller)
    if args.timestep is not None:
        # As the creature would be at that step, its ground contact sized to it too (as a
        # sink warning's suggested timestep is meant): the step alone, with the contact's
        # time constant left at the stored step's, sank the kangaroo 6.6 mm at 1 ms where
        # a creature of 1-ms steps sinks 2.1 (2026-12-24).
        controller = replace(controller,
                             creature=replace(controller.creature, timestep=args.timestep))
    out = check_out(args.out, force=args.force) if args.out else None
    mark = WARNINGS.count
    trials = simulate_controller(controller, horizon=args.horizon)
    allowed = controller.creature.ground_allowed
    summary = {"recipe": controller.recipe, "creature": controller.creature.name,
               **summarize(trials, controller.objective, allowed, creature=controller.creature,
                           graph=controller.graph), "seed": controller.seed}
    summary["timestep"] = controller.timestep
    summary.update(divergence_fields(trials, build_model(controller.creature)))
    summary.update(mujoco_warnings(mark))
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            write_result(staging, trajectory=(trials, controller))
            if args.filmstrip:
                summary["figures"] = draw_figures(staging, trials, controller)
            summary = relocated({**summary, "out": str(out)}, staging, out)
            write_result(staging, summary=summary)
    return finish(summary, out=out)


def cmd_plot(args) -> int:
    result = Path(args.result)
    if not result.is_dir():
        raise InputError(result, "folder", "no such result folder (written by 'run --out')")
    controller = Controller.load(result / "controller.json")
    trials = simulate_controller(controller)
    history_path = result / "history.csv"
    history = np.loadtxt(history_path, delimiter=",", skiprows=1, ndmin=2) if (
        history_path.exists()) else None
    print(dumps({"figures": draw_figures(result, trials, controller, history)}))
    return 0


def cmd_mjcf(args) -> int:
    from ..core.creatures import BUNDLED, bundled
    from ..core.mjcf import to_mjcf

    target = Path(args.out)
    if target.is_dir():
        raise FlagError("--out", f"{target} is a folder; name the MJCF file to write")
    if target.exists() and not args.force:
        raise FlagError("--out", f"{target} exists; pass --force to overwrite it")
    if Path(args.creature).suffix == ".json":
        creature = Controller.load(args.creature).creature
    elif args.creature in BUNDLED:
        creature = bundled(args.creature)
    else:
        raise Refused(f"mjcf: no bundled creature {args.creature!r}; choose one of "
                      f"{sorted(BUNDLED)} or name a controller.json")
    text = to_mjcf(creature)
    staged = target.with_name(f".{target.name}.partial")
    staged.write_text(text)
    os.replace(staged, target)
    print(dumps({"creature": creature.name, "mjcf": args.out}))
    return 0


# -- parameterized motions (section 4): variations, family, figure12 -----------------------

def _nominal(source: str, *, seed, trials, threads, backend, cancel=None) -> Controller:
    """A controller.json as is, or a recipe synthesized (its trials on ``backend``)."""
    if Path(source).suffix == ".json":
        return Controller.load(source)
    return run_recipe(experiments.load_recipe(source), seed=seed, trials=trials,
                      threads=threads, backend=backend, cancel=cancel).controller


def write_palette(staging: Path, out: Path, palette, nominal: Controller, *, threads,
                  extra: dict) -> dict:
    """A palette's files, its contact sheet and palette.json (last) into the staging folder
    of ``result_folder`` for ``out``; returns the summary to print (without the
    sensitivity table palette.json keeps)."""
    from ..core.figures import contact_sheet
    from ..core.variations import search_space

    summary = palette.save(staging, search_space(nominal))
    summary["contact_sheet"] = str(contact_sheet(palette, staging / "contact_sheet.png",
                                                 threads=threads))
    summary.update(extra)
    summary = relocated({**summary, "out": str(out)}, staging, out)
    (staging / "palette.json").write_text(dumps(summary, indent=1))
    summary.pop("sensitivity")
    return summary


def cmd_variations(args) -> int:
    from ..core.variations import Similarity, explore

    out = check_out(args.out, force=args.force)
    mark = WARNINGS.count
    nominal = _nominal(args.recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                       backend=args.backend, cancel=args.cancel)
    palette = explore(nominal, count=args.count, seed=args.palette_seed, threads=args.threads,
                      similarity=Similarity(args.metric, args.tolerance,
                                            upright=not args.allow_falls), cancel=args.cancel)
    with result_folder(out, force=args.force) as staging:
        summary = write_palette(staging, out, palette, nominal, threads=args.threads,
                                extra={**mujoco_warnings(mark),
                                       "cancelled": args.cancel.is_set()})
    return finish(summary, out=out, cancelled=summary["cancelled"])


def _range_refused(exp, exc: FamilyRangeError) -> int:
    print(dumps({"family": exp.name, "error": str(exc), "target": exc.target,
                 "reachable": list(exc.reachable)}))
    print(f"posecontrol: error: {exc} (--closest takes the nearest blend)", file=sys.stderr)
    return EXIT_OUT_OF_RANGE


def cmd_family(args) -> int:
    if args.schedule is None and (args.ramp or args.horizon is not None):
        raise FlagError("--ramp" if args.ramp else "--horizon", "needs --schedule")
    if args.schedule is not None and args.value is not None:
        raise FlagError("--value", "give --value or --schedule, not both")
    out = check_out(args.out, force=args.force) if args.out else None
    if experiments.is_experiment(args.recipe):
        exp = experiments.load(args.recipe)
    else:  # a synthesis recipe: derived ones give both ends, plain ones get a speed family
        exp = experiments.of_recipe(recipes.load(args.recipe), args.measure)
    if args.measure:
        exp = replace(exp, measure=args.measure)
    if args.schedule:
        return _family_schedule(args, exp, out)
    value = exp.value if args.value is None else args.value
    try:
        fam, solution, summary = experiments.run_family(
            exp, value if value == "mid" else float(value), tolerance=args.tolerance,
            strict=not args.closest, threads=args.threads, trials=args.trials,
            backend=args.backend)
    except FamilyRangeError as exc:
        return _range_refused(exp, exc)
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            summary = write_family(staging, out, fam, solution, summary)
    return finish(summary, out=out)


def write_family(staging: Path, out: Path, fam, solution, summary: dict) -> dict:
    """A family's two ends, the solution's controller and summary.json into the staging
    folder of ``result_folder`` for ``out``."""
    summary = {**summary, "out": str(out)}
    write_result(staging, summary=summary,
                 controllers={"nominal": fam.nominal, "optimized": fam.optimized,
                              "controller": solution.controller})
    return summary


def _family_schedule(args, exp, out: Path | None) -> int:
    """``family RECIPE --schedule 0:V1,2.5:V2``: one motion following the keyed value, each
    state taking the controller solved for the value when it is entered."""
    from ..core.scheduled import keyed, schedule

    times, values = args.schedule
    fn = keyed(times, values, interpolation="linear" if args.ramp else "step")
    fam, _ = experiments.family(exp, threads=args.threads, trials=args.trials,
                                backend=args.backend)
    try:
        run = schedule(fam, fn, horizon=args.horizon, tolerance=args.tolerance,
                       strict=not args.closest)
    except FamilyRangeError as exc:
        return _range_refused(exp, exc)
    else:
        summary = {"family": exp.name, "recipe": exp.recipe.name, "measure": fam.measure,
                   "reachable": [round(x, 4) for x in fam.reachable()],
                   "keys": [list(k) for k in zip(times, values)],
                   "interpolation": "linear" if args.ramp else "step", **run.summary()}
        if out is not None:
            with result_folder(out, force=args.force) as staging:
                summary["out"] = str(out)
                write_result(staging, summary=summary,
                             controllers={"nominal": fam.nominal, "optimized": fam.optimized},
                             trajectory=(run.trials, fam.nominal))
        return finish(summary, out=out)
    finally:
        fam.close()


def cmd_figure12(args) -> int:
    out = check_out(args.out, force=args.force) if args.out else None
    exp = experiments.load(args.recipe)
    result = experiments.figure12(exp, threads=args.threads, trials=args.trials,
                                  backend=args.backend)
    summary = result["summary"]
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            summary["out"] = str(out)
            experiments.figure12_picture(result, staging / "figure12.png")
            summary["picture"] = str(out / "figure12.png")
            write_result(staging, summary=summary, controllers=result["controllers"])
    return finish(summary, out=out)


