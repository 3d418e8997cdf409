"""The command line: ``python -m posecontrol ...`` (and ``blender -c posecontrol ...``).

Every subcommand prints its summary as one JSON object on the last line of stdout, and
progress on stderr while it runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .core import recipes
from .core.search import Progress
from .core.synthesis import Controller, Synthesis, run_recipe, simulate_controller, summarize

from .blender.cli import configure as _configure_blender  # imports bpy only when used

EXTENSIONS: list = [("blender", _configure_blender)]  # (name, configure(subparsers)) hooks


class ProgressPrinter:
    """Prints 'trial i/N best s' to stderr at most every ``interval`` seconds."""

    def __init__(self, label: str, interval: float = 0.5, stream=None):
        self.label, self.interval = label, interval
        self.stream = stream or sys.stderr
        self._last = 0.0

    def __call__(self, p: Progress) -> None:
        now = time.perf_counter()
        if now - self._last >= self.interval or p.trials >= p.total:
            self._last = now
            print(f"{self.label}: {p.phase} trial {p.trials}/{p.total} best {p.best_score:.4f}",
                  file=self.stream, flush=True)


def write_result(out: Path, synthesis: Synthesis) -> dict:
    """controller.json, trajectory.npz, history.csv and summary.json in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    synthesis.controller.save(out / "controller.json")
    write_trajectory(out / "trajectory.npz", synthesis.trials, synthesis.controller)
    np.savetxt(out / "history.csv", synthesis.search.history, delimiter=",",
               header="score,best_score", comments="", fmt="%.6g")
    (out / "summary.json").write_text(json.dumps(synthesis.summary, indent=1))
    return synthesis.summary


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


def _figures(out: Path, synthesis_or_trials, controller: Controller, history=None) -> list[str]:
    from .core import figures

    made = [str(figures.filmstrip(synthesis_or_trials, controller.creature,
                                  out / "filmstrip.png", title=controller.recipe,
                                  mark_falls=controller.objective.counts_falls))]
    if history is not None and len(history):
        made.append(str(figures.score_curve(history, out / "score.png", title=controller.recipe)))
    return made


def cmd_run(args) -> int:
    recipe = recipes.load(args.recipe)
    result = run_recipe(recipe, seed=args.seed, trials=args.trials, threads=args.threads,
                        progress=ProgressPrinter(recipe.name))
    out = Path(args.out)
    summary = write_result(out, result)
    if args.filmstrip:
        summary["figures"] = _figures(out, result.trials, result.controller,
                                      result.search.history)
    for hook in args.after_run:
        summary.update(hook(args, result, out))
    summary["out"] = str(out)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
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
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_trajectory(out / "trajectory.npz", trials, controller)
        if args.filmstrip:
            summary["figures"] = _figures(out, trials, controller)
    print(json.dumps(summary))
    return 0


def cmd_plot(args) -> int:
    from .core import figures

    result = Path(args.result)
    controller = Controller.load(result / "controller.json")
    trials = simulate_controller(controller)
    history_path = result / "history.csv"
    history = np.loadtxt(history_path, delimiter=",", skiprows=1, ndmin=2) if (
        history_path.exists()) else None
    made = [str(figures.filmstrip(trials, controller.creature, result / "filmstrip.png",
                                  title=controller.recipe,
                                  mark_falls=controller.objective.counts_falls))]
    if history is not None and len(history):
        made.append(str(figures.score_curve(history, result / "score.png",
                                            title=controller.recipe)))
    print(json.dumps({"figures": made}))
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="posecontrol", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="synthesize a recipe's controller")
    run.add_argument("recipe", help="recipe file (TOML), e.g. examples/walker_walk.toml")
    run.add_argument("--out", required=True, help="folder for the controller and results")
    run.add_argument("--seed", type=int, help="override the recipe's seed")
    run.add_argument("--trials", type=int, help="total trial budget (both phases)")
    run.add_argument("--threads", type=int, help="simulation threads (default: one per core)")
    run.add_argument("--filmstrip", action="store_true",
                     help="draw filmstrip.png and score.png")
    run.set_defaults(func=cmd_run, after_run=[])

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

    from .param_cli import configure as configure_parameterized  # variations, family, figure12

    configure_parameterized(sub)

    for _, configure in EXTENSIONS:
        configure(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (recipes.RecipeError, ValueError, FileNotFoundError) as exc:
        print(f"posecontrol: error: {exc}", file=sys.stderr)
        return 2
