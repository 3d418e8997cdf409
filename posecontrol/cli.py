"""The command line: ``python -m posecontrol ...`` (and ``blender -c posecontrol ...``).

Every subcommand prints its summary as one JSON object on the last line of stdout, and
progress on stderr while it runs. The section-4 subcommands (``variations``, ``family``,
``figure12``) print their measured values the same way.

This module imports no Blender module: ``run --blend`` and ``bake`` come in as extensions,
``configure(subparsers)`` functions that ``__main__`` and Blender's command-line entry pass to
``main``.

Exit codes: 0 done; 1 an unexpected failure (one line; ``--debug`` prints the traceback);
2 bad input (a flag, a file, an ``--out`` that is refused, work past the cost limits);
3 the simulation diverged (the result is still written, ``"diverged": true``); 4 a family
value outside what the family reaches (``family`` without ``--closest``); 130 cancelled with
Ctrl-C (the best result so far is written, ``"cancelled": true``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np

from .core import experiments, recipes
from .core import validation as v
from .core.creature import build_model
from .core.families import FamilyRangeError
from .core.objectives import MEASURES
from .core.progress import ProgressPrinter
from .core.synthesis import (
    Controller,
    divergence_fields,
    run_recipe,
    simulate_controller,
    summarize,
)
from .core.trials import WARNINGS
from .core.validation import FieldError, FlagError, InputError

Extension = Callable[[argparse._SubParsersAction], None]  # configure(subparsers)

EXIT_FAILED, EXIT_INPUT, EXIT_DIVERGED, EXIT_OUT_OF_RANGE, EXIT_CANCELLED = 1, 2, 3, 4, 130
EXIT_CODES = """exit codes:
  0    done
  1    an unexpected failure (run again with --debug for the traceback)
  2    bad input: a flag, a file, an --out that is refused, work past the cost limits
  3    the simulation diverged (the result is written, with "diverged": true)
  4    family: the value lies outside what the family reaches (see --closest)
  130  cancelled with Ctrl-C (the best result so far is written, "cancelled": true)"""
RESULT_FILES = ("summary.json", "palette.json")  # a folder holding one is a result


class Refused(Exception):
    """Work the command line will not do, with the exit code that says why."""

    def __init__(self, message: str, code: int = EXIT_INPUT):
        self.code = code
        super().__init__(message)


# -- flags: checked when parsed, so nothing non-finite or out of range reaches the core ----

def flag_type(check: Callable, flag: str) -> Callable[[str], object]:
    """An argparse ``type=`` from a ``validation.flag_*`` check: argparse then prints
    ``argument --flag: problem`` and exits 2."""
    def convert(text: str):
        try:
            return check(text, flag)
        except FlagError as exc:
            raise argparse.ArgumentTypeError(exc.problem) from None

    convert.__name__ = flag.lstrip("-")
    return convert


def _checked(parse: Callable, check: Callable) -> Callable:
    """A ``validation.flag_*``-style check from a parser and a ``validation`` field check."""
    def flag_check(text, flag: str):
        try:
            value = parse(text.strip())
        except ValueError:
            kind = "an integer" if parse is int else "a number"
            raise FlagError(flag, f"must be {kind}, got {text!r}") from None
        try:
            return check(value, flag)
        except FieldError as exc:
            raise FlagError(flag, exc.problem) from None

    return flag_check


def flag_positive(text, flag: str, *, high: float | None = None) -> float:
    return _checked(float, lambda x, key: v.positive(x, key, high=high))(text, flag)


def flag_count(text, flag: str, *, high: int = v.MAX_KEEP) -> int:
    return _checked(int, lambda x, key: v.integer(x, key, low=1, high=high))(text, flag)


def flag_value(text, flag: str = "--value"):
    """A family value: a finite number, or ``mid`` (the middle of what the family reaches)."""
    if text.strip() == "mid":
        return "mid"
    return _checked(float, lambda x, key: v.number(x, key))(text, flag)


def flag_schedule(text, flag: str = "--schedule") -> tuple[list[float], list[float]]:
    """``T:V,...`` keys: times increasing from 0 at most ``MAX_HORIZON`` s, finite values."""
    from .core.scheduled import parse_keys

    try:
        times, values = parse_keys(text)
        for i, (at, value) in enumerate(zip(times, values)):
            v.number(at, f"key {i + 1} time", low=0.0, high=v.MAX_HORIZON, unit="s")
            v.number(value, f"key {i + 1} value")
    except FieldError as exc:
        raise FlagError(flag, f"{exc.key} {exc.problem}") from None
    except ValueError as exc:
        raise FlagError(flag, str(exc)) from None
    return times, values


BUDGET_HELP = {
    "seed": "override the recipe's seed",
    "trials": "total trial budget (both phases)",
    "threads": "simulation threads (default: one per core)",
    "backend": "where the search's trials run: mujoco (default) or warp (MuJoCo Warp, on a "
               "GPU where there is one); the best controller is re-simulated on mujoco",
}
BUDGET_CHECKS = {"seed": v.flag_seed, "trials": v.flag_trials, "threads": v.flag_threads,
                 "backend": v.flag_backend}


def add_budget_options(parser, *names: str, threads_default: int | None = None,
                       **help: str) -> None:
    """The search-budget options ``--seed``, ``--trials``, ``--threads`` (those in ``names``,
    in that order) on ``parser``; ``help`` overrides a name's help text."""
    for name in names:
        kw = {"type": flag_type(BUDGET_CHECKS[name], f"--{name}"),
              "help": help.get(name, BUDGET_HELP[name])}
        if name == "threads" and threads_default is not None:
            kw["default"] = threads_default
        if name == "backend":
            kw["default"] = "mujoco"
        parser.add_argument(f"--{name}", **kw)


# -- result folders: checked before the work, written beside, renamed into place ------------

def check_out(out: str | Path, *, force: bool = False, flag: str = "--out") -> Path:
    """``out`` as a folder the command may fill, checked before any work: a new or empty
    folder, or (with ``force``) a folder holding an earlier result, which is replaced whole.
    A file, or a folder of other things, is refused: nothing the user had is overwritten."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FlagError(flag, f"{out} is a file, not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not any((out / name).is_file() for name in RESULT_FILES):
            raise FlagError(flag, f"{out} holds files that are not a posecontrol result; "
                                  f"name a new or empty folder")
        if not force:
            raise FlagError(flag, f"{out} holds another result; pass --force to replace it, "
                                  f"or name a new folder")
        if Path.cwd().resolve().is_relative_to(out.resolve()):
            raise FlagError(flag, f"{out} holds the working folder; it cannot be replaced")
    ancestor = out.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise FlagError(flag, f"{ancestor} is a file, so {out} cannot be made")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise FlagError(flag, f"cannot write in {ancestor}")
    return out


@contextlib.contextmanager
def result_folder(out: Path, *, force: bool = False):
    """A fresh folder beside ``out`` to write the result in; on leaving without an error it
    replaces ``out`` by renames, so ``out`` holds either what it held or the whole new
    result, never a mix. An error or Ctrl-C while writing leaves ``out`` as it was."""
    check_out(out, force=force)
    place = Path(out).resolve()  # "." and ".." have no name to put a folder beside
    place.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{place.name}.", suffix=".partial",
                                    dir=place.parent))
    try:
        yield staging
        check_out(out, force=force)  # nothing else took the place while the work ran
        with _sigint_held():
            old = None
            if place.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{place.name}.", suffix=".old",
                                            dir=place.parent))
                os.replace(place, old)
            os.replace(staging, place)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


@contextlib.contextmanager
def _sigint_held():
    """Ctrl-C waits until the block ends: the two renames of a swap are not torn apart."""
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    mask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        mask(signal.SIG_UNBLOCK, {signal.SIGINT})


def relocated(data, staging: Path, out: Path):
    """``data`` with the paths under ``staging`` named where they end up, under ``out``."""
    if isinstance(data, dict):
        return {k: relocated(x, staging, out) for k, x in data.items()}
    if isinstance(data, list):
        return [relocated(x, staging, out) for x in data]
    if isinstance(data, str):
        for was, now in ((str(staging.resolve()), str(out.resolve())), (str(staging), str(out))):
            if data.startswith(was):
                return now + data[len(was):]
    return data


def strict(data):
    """``data`` as strict JSON allows: a non-finite float becomes null."""
    if isinstance(data, dict):
        return {k: strict(x) for k, x in data.items()}
    if isinstance(data, (list, tuple)):
        return [strict(x) for x in data]
    if isinstance(data, float) and not math.isfinite(data):
        return None
    return data


def dumps(data, **kw) -> str:
    return json.dumps(strict(data), allow_nan=False, **kw)


def write_result(out: Path, *, summary: dict | None = None,
                 controllers: Mapping[str, Controller] = {},  # noqa: B006 (read only)
                 trajectory: tuple | None = None, history: np.ndarray | None = None) -> Path:
    """A result folder: ``<name>.json`` per controller, ``trajectory.npz`` from
    ``(trials, controller)``, ``history.csv``, and ``summary.json`` last. Write into the
    folder of ``result_folder``, never straight into the user's ``--out``."""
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
        (out / "summary.json").write_text(dumps(summary, indent=1))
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

def finish(summary: dict, *, out: Path | None = None, cancelled: bool = False) -> int:
    """Print the summary (strict JSON, last line of stdout), the warnings on stderr, and
    return the exit code: divergence is an error, a cancel is 130."""
    for warning in summary.get("warnings", []):
        if not (summary.get("diverged") and warning.startswith("the simulation diverged")):
            print(f"posecontrol: warning: {warning}", file=sys.stderr)  # else the error says it
    for warning in summary.get("mujoco_warnings", []):
        print(f"posecontrol: warning: MuJoCo: {warning}", file=sys.stderr)
    print(dumps(summary), flush=True)
    where = f"; the result is in {out}" if out is not None else ""
    if summary.get("diverged"):
        cause = summary.get("divergence") or {}
        at = f" at {cause['at_s']} s" if cause.get("at_s") is not None else ""
        what = f": {cause['what']}" if cause.get("what") else ""
        print(f"posecontrol: error: the simulation diverged{at}{what}{where}", file=sys.stderr)
        return EXIT_DIVERGED
    if cancelled:
        best = summary.get("score")
        score = f" (score {best:.4f})" if isinstance(best, float) and math.isfinite(best) else ""
        print(f"posecontrol: cancelled: the best result so far{score} is marked "
              f"\"cancelled\": true{where}", file=sys.stderr)
        return EXIT_CANCELLED
    return 0


def mujoco_warnings(mark: int) -> dict:
    """Summary fields for MuJoCo's warnings since ``WARNINGS.count`` was ``mark``: they go
    to the summary and stderr, never to MUJOCO_LOG.TXT in the working directory."""
    count = WARNINGS.count - mark
    return {"mujoco_warnings": WARNINGS.since(mark)[:20], "mujoco_warning_count": count} if (
        count) else {"mujoco_warning_count": 0}


def cmd_run(args) -> int:
    recipe = recipes.load(args.recipe)
    out = check_out(args.out, force=args.force)
    mark = WARNINGS.count
    result = run_recipe(recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                        progress=ProgressPrinter(recipe.name), cancel=args.cancel,
                        backend=args.backend)
    summary = result.summary
    with result_folder(out, force=args.force) as staging:
        write_result(staging, controllers={"controller": result.controller},
                     trajectory=(result.trials, result.controller),
                     history=result.search.history)
        if args.filmstrip:
            summary["figures"] = _figures(staging, result.trials, result.controller,
                                          result.search.history)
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
    out = check_out(args.out, force=args.force) if args.out else None
    mark = WARNINGS.count
    trials = simulate_controller(controller, horizon=args.horizon, timestep=args.timestep)
    allowed = controller.creature.ground_allowed
    summary = {"recipe": controller.recipe, "creature": controller.creature.name,
               **summarize(trials, controller.objective, allowed, creature=controller.creature,
                           graph=controller.graph), "seed": controller.seed}
    summary.update(divergence_fields(trials, build_model(controller.creature, args.timestep)))
    summary.update(mujoco_warnings(mark))
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            write_result(staging, trajectory=(trials, controller))
            if args.filmstrip:
                summary["figures"] = _figures(staging, trials, controller)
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
    print(dumps({"figures": _figures(result, trials, controller, history)}))
    return 0


def cmd_mjcf(args) -> int:
    from .core.creature import to_mjcf
    from .core.creatures import BUNDLED, bundled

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

def _nominal(source: str, *, seed, trials, threads, cancel=None) -> Controller:
    """A controller.json as is, or a recipe synthesized."""
    if Path(source).suffix == ".json":
        return Controller.load(source)
    return run_recipe(experiments.load_recipe(source), seed=seed, trials=trials,
                      threads=threads, cancel=cancel).controller


def cmd_variations(args) -> int:
    from .core.variations import Similarity, contact_sheet, explore, search_space

    out = check_out(args.out, force=args.force)
    mark = WARNINGS.count
    nominal = _nominal(args.recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                       cancel=args.cancel)
    palette = explore(nominal, count=args.count, seed=args.palette_seed, threads=args.threads,
                      similarity=Similarity(args.metric, args.tolerance,
                                            upright=not args.allow_falls), cancel=args.cancel)
    with result_folder(out, force=args.force) as staging:
        summary = palette.save(staging, search_space(nominal))
        summary["contact_sheet"] = str(contact_sheet(palette, staging / "contact_sheet.png",
                                                     threads=args.threads))
        summary.update(mujoco_warnings(mark), cancelled=args.cancel.is_set())
        summary = relocated({**summary, "out": str(out)}, staging, out)
        (staging / "palette.json").write_text(dumps(summary, indent=1))
    summary.pop("sensitivity")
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
        recipe = recipes.load(args.recipe)
        exp = experiments.Experiment(
            f"{recipe.name}_family", Path(args.recipe), "family", recipe,
            args.measure or ("distance" if recipe.base is not None else "speed"),
            optimize={} if recipe.base is not None else {"objective": "speed"})
    if args.measure:
        exp = replace(exp, measure=args.measure)
    if args.schedule:
        return _family_schedule(args, exp, out)
    value = exp.value if args.value is None else args.value
    try:
        fam, solution, summary = experiments.run_family(
            exp, value if value == "mid" else float(value), tolerance=args.tolerance,
            strict=not args.closest, threads=args.threads, trials=args.trials)
    except FamilyRangeError as exc:
        return _range_refused(exp, exc)
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            summary["out"] = str(out)
            write_result(staging, summary=summary,
                         controllers={"nominal": fam.nominal, "optimized": fam.optimized,
                                      "controller": solution.controller})
    return finish(summary, out=out)


def _family_schedule(args, exp, out: Path | None) -> int:
    """``family RECIPE --schedule 0:V1,2.5:V2``: one motion following the keyed value, each
    state taking the controller solved for the value when it is entered."""
    from .core.scheduled import keyed, schedule

    times, values = args.schedule
    fn = keyed(times, values, interpolation="linear" if args.ramp else "step")
    fam, _ = experiments.family(exp, threads=args.threads, trials=args.trials)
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
    result = experiments.figure12(exp, threads=args.threads, trials=args.trials)
    summary = result["summary"]
    if out is not None:
        with result_folder(out, force=args.force) as staging:
            summary["out"] = str(out)
            experiments.figure12_picture(result, staging / "figure12.png")
            summary["picture"] = str(out / "figure12.png")
            write_result(staging, summary=summary, controllers=result["controllers"])
    return finish(summary, out=out)


# -- the parser ----------------------------------------------------------------------------

def _parameterized_budget(parser) -> None:
    add_budget_options(parser, "threads", "trials", threads_default=1,
                       threads="simulation threads (default 1)",
                       trials="trial budget of the synthesis recipe")


FORCE_HELP = "replace the result already in --out (otherwise refused)"
DEBUG_HELP = "on an unexpected error, print the traceback"


def build_parser(extensions: Iterable[Extension] = ()) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="posecontrol", description=__doc__.splitlines()[0],
                                     epilog=EXIT_CODES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True)
    horizon = flag_type(v.flag_horizon, "--horizon")

    run = sub.add_parser("run", help="synthesize a recipe's controller")
    run.add_argument("recipe", help="recipe file (TOML), e.g. examples/walker_walk.toml")
    run.add_argument("--out", required=True, help="folder for the controller and results")
    add_budget_options(run, "seed", "trials", "threads", "backend")
    run.add_argument("--filmstrip", action="store_true",
                     help="draw filmstrip.png and score.png")
    run.set_defaults(func=cmd_run, after_run=[],  # hook(args, recipe, synthesis, out) -> dict
                     cancellable=True)

    sim = sub.add_parser("simulate", help="re-simulate a stored controller")
    sim.add_argument("controller", help="controller.json written by 'run'")
    sim.add_argument("--horizon", type=horizon, help="simulated seconds (default: as stored)")
    sim.add_argument("--timestep", type=flag_type(v.flag_timestep, "--timestep"),
                     help="override the timestep (s)")
    sim.add_argument("--out", help="folder for trajectory.npz, summary.json (and the filmstrip)")
    sim.add_argument("--filmstrip", action="store_true")
    sim.set_defaults(func=cmd_simulate)

    plot = sub.add_parser("plot", help="draw the filmstrip and score curve of a stored result")
    plot.add_argument("result", help="folder written by 'run'")
    plot.set_defaults(func=cmd_plot)

    mjcf = sub.add_parser("mjcf", help="write a creature as MJCF for MuJoCo's viewer")
    mjcf.add_argument("creature", help="bundled creature name, or a controller.json")
    mjcf.add_argument("--out", required=True, help="MJCF file to write")
    mjcf.add_argument("--force", action="store_true", help="overwrite an existing --out file")
    mjcf.set_defaults(func=cmd_mjcf)

    var = sub.add_parser("variations", help="a palette of similar variations of a gait")
    var.add_argument("recipe", help="recipe (TOML) to synthesize, or a controller.json")
    var.add_argument("--out", required=True, help="folder for controllers, palette.json, PNG")
    var.add_argument("--count", type=flag_type(flag_count, "--count"), default=9)
    add_budget_options(var, "seed", seed="override the synthesis recipe's seed")
    var.add_argument("--palette-seed", type=flag_type(v.flag_seed, "--palette-seed"),
                     default=0, help="seed of the random directions")
    var.add_argument("--metric", default="speed", choices=sorted(MEASURES),
                     help="similarity metric (default speed)")
    var.add_argument("--tolerance", type=flag_type(flag_positive, "--tolerance"),
                     default=0.30, help="relative (default 0.30)")
    var.add_argument("--allow-falls", action="store_true", help="similar may fall")
    _parameterized_budget(var)
    var.set_defaults(func=cmd_variations, cancellable=True)

    f = sub.add_parser("family", help="the blend of a motion family that reaches a value")
    f.add_argument("recipe", help="family recipe (examples/*_family.toml) or derived recipe")
    f.add_argument("--value", type=flag_type(flag_value, "--value"),
                   help="requested value (m/s, m), or 'mid' (default: recipe's)")
    f.add_argument("--measure", choices=sorted(MEASURES),
                   help="the family's value (default: the recipe's)")
    f.add_argument("--tolerance", type=flag_type(flag_positive, "--tolerance"),
                   help="absolute tolerance on the value")
    f.add_argument("--closest", action="store_true",
                   help="out of range: return the closest blend instead of refusing "
                   "(exit code 4)")
    f.add_argument("--out", help="folder for nominal/optimized/controller.json, summary.json")
    f.add_argument("--schedule", metavar="T:V,...", type=flag_type(flag_schedule, "--schedule"),
                   help="a value changing over time, e.g. 0:0.4,2.5:0.6 (s:value): one motion "
                   "whose states take the controller for the value when they are entered "
                   "(with --out: trajectory.npz); out of range: refused, or clipped and "
                   "flagged with --closest")
    f.add_argument("--ramp", action="store_true",
                   help="with --schedule: ramp linearly between keys (default: steps)")
    f.add_argument("--horizon", type=horizon,
                   help="with --schedule: seconds simulated (default: the recipe's horizon)")
    _parameterized_budget(f)
    f.set_defaults(func=cmd_family)

    g = sub.add_parser("figure12", help="Figure 12: controller vs kinematic interpolation")
    g.add_argument("recipe", help="e.g. examples/luxo_figure12.toml")
    g.add_argument("--out", help="folder for A/B/C/E controllers, summary.json and "
                   "figure12.png (A-E as strobes over the ground)")
    _parameterized_budget(g)
    g.set_defaults(func=cmd_figure12)

    for command in (run, sim, var, f, g):
        command.add_argument("--force", action="store_true", help=FORCE_HELP)
    for configure in extensions:
        configure(sub)
    for command in sub.choices.values():
        # After the subcommand too; SUPPRESS keeps a --debug given before it.
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                             help=DEBUG_HELP)
        command.epilog = command.epilog or EXIT_CODES
        command.formatter_class = argparse.RawDescriptionHelpFormatter
    return parser


@contextlib.contextmanager
def interruptible(cancellable: bool):
    """Ctrl-C as a cancel: for a command whose search can stop (``cancellable``) the first
    one sets the event it polls, so the best result so far is written; a second one, or one
    during a command that cannot stop early, raises KeyboardInterrupt at once."""
    cancel = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield cancel
        return

    def on_sigint(signum, frame):
        if not cancellable or cancel.is_set():
            raise KeyboardInterrupt
        cancel.set()

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield cancel
    finally:
        # None: a handler installed from C (a Blender binary's), which Python cannot put back;
        # the default is what it does for a command line, end the process.
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)


INPUT_ERRORS = (recipes.RecipeError, ValueError, OSError)  # the user's input, not our bug


def main(argv: list[str] | None = None, *, extensions: Iterable[Extension] = ()) -> int:
    try:
        args = build_parser(extensions).parse_args(argv)
    except SystemExit as exc:  # argparse has printed the usage and the refused flag
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    try:
        with interruptible(getattr(args, "cancellable", False)) as cancel:
            args.cancel = cancel
            return args.func(args)
    except KeyboardInterrupt:
        print("posecontrol: cancelled; nothing was written", file=sys.stderr)
        return EXIT_CANCELLED
    except Refused as exc:
        print(f"posecontrol: error: {exc}", file=sys.stderr)
        return exc.code
    except INPUT_ERRORS as exc:
        if args.debug:
            traceback.print_exc()
        print(f"posecontrol: error: {_describe(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # noqa: BLE001 (the last resort: one line, not a traceback)
        if args.debug:
            traceback.print_exc()
        print(f"posecontrol: error: {type(exc).__name__}: {_describe(exc)}"
              + ("" if args.debug else " (run again with --debug for the traceback)"),
              file=sys.stderr)
        return EXIT_FAILED


def _describe(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc) or type(exc).__name__
