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
import signal
import sys
import threading
import traceback
from collections.abc import Iterable

from ..core import recipes
from ..core import validation as v
from ..core.objectives import MEASURES
from . import bakeall, sweep
from .commands import (
    cmd_family,
    cmd_figure12,
    cmd_mjcf,
    cmd_plot,
    cmd_run,
    cmd_simulate,
    cmd_variations,
)
from .flags import (
    BUDGET_CHECKS,
    BUDGET_HELP,
    EXIT_CANCELLED,
    EXIT_CODES,
    EXIT_DIVERGED,
    EXIT_FAILED,
    EXIT_INPUT,
    EXIT_OUT_OF_RANGE,
    Extension,
    Refused,
    add_budget_options,
    flag_count,
    flag_positive,
    flag_schedule,
    flag_type,
    flag_value,
)
from .results import (
    RESULT_FILES,
    check_out,
    dumps,
    finish,
    mujoco_warnings,
    relocated,
    result_folder,
    strict,
    write_result,
    write_trajectory,
)

# What other modules (Blender's command-line entry, tests, tools) use from the command line.
__all__ = [
    "BUDGET_CHECKS", "BUDGET_HELP", "EXIT_CANCELLED", "EXIT_CODES", "EXIT_DIVERGED",
    "EXIT_FAILED", "EXIT_INPUT", "EXIT_OUT_OF_RANGE", "RESULT_FILES", "Extension", "Refused",
    "add_budget_options", "build_parser", "check_out", "dumps", "finish", "flag_count",
    "flag_positive", "flag_schedule", "flag_type", "flag_value", "interruptible", "main",
    "mujoco_warnings", "relocated", "result_folder", "strict", "write_result",
    "write_trajectory",
]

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
                     help="simulate at this timestep (s), the ground contact sized to it as "
                          "for a creature of that step (what a sink warning suggests)")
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
    add_budget_options(var, "backend", backend="where the recipe is synthesized: its search's "
                       "trials on this backend, as run's (the variations run on mujoco)")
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
    add_budget_options(f, "backend")
    f.set_defaults(func=cmd_family)

    g = sub.add_parser("figure12", help="Figure 12: controller vs kinematic interpolation")
    g.add_argument("recipe", help="e.g. examples/luxo_figure12.toml")
    g.add_argument("--out", help="folder for A/B/C/E controllers, summary.json and "
                   "figure12.png (A-E as strobes over the ground)")
    _parameterized_budget(g)
    add_budget_options(g, "backend", backend="the nominal's search on this backend, as run's "
                       "(the variations, blends and fast gait run on mujoco)")
    g.set_defaults(func=cmd_figure12)

    sweep.configure(sub)
    bakeall.configure(sub)
    for command in (run, sim, var, f, g, sub.choices["sweep"]):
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
