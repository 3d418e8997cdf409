"""Command-line subcommands for parameterized motions (section 4): ``variations``, ``family``
and ``figure12``. Each prints its measured values as one JSON object on the last line."""

from __future__ import annotations

import json
from pathlib import Path

from .core import parameterized, recipes
from .core.synthesis import Controller, run_recipe


def _nominal(source: str, *, seed, trials, threads) -> Controller:
    """A controller.json as is, or a recipe synthesized."""
    if Path(source).suffix == ".json":
        return Controller.load(source)
    if parameterized.is_experiment(source):
        recipe = parameterized.load(source).recipe
    else:
        recipe = recipes.load(source)
    return run_recipe(recipe, seed=seed, trials=trials, threads=threads).controller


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


def cmd_family(args) -> int:
    if parameterized.is_experiment(args.recipe):
        exp = parameterized.load(args.recipe)
    else:  # a synthesis recipe: derived ones give both ends, plain ones get a speed family
        recipe = recipes.load(args.recipe)
        exp = parameterized.Experiment(
            f"{recipe.name}_family", Path(args.recipe), "family", recipe,
            args.measure or ("distance" if recipe.base is not None else "speed"),
            optimize={} if recipe.base is not None else {"objective": "speed"})
    if args.measure:
        from dataclasses import replace

        exp = replace(exp, measure=args.measure)
    if args.schedule:
        return _family_schedule(args, exp)
    value = exp.value if args.value is None else args.value
    try:
        fam, solution, summary = parameterized.run_family(
            exp, value if value == "mid" else float(value), tolerance=args.tolerance,
            strict=not args.closest, threads=args.threads, trials=args.trials)
    except parameterized.FamilyRangeError as exc:
        print(json.dumps({"family": exp.name, "error": str(exc), "target": exc.target,
                          "reachable": list(exc.reachable)}))
        return 3
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        fam.nominal.save(out / "nominal.json")
        fam.optimized.save(out / "optimized.json")
        solution.controller.save(out / "controller.json")
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        summary["out"] = str(out)
    print(json.dumps(summary))
    return 0


def _family_schedule(args, exp) -> int:
    """``family RECIPE --schedule 0:V1,2.5:V2``: one motion following the keyed value, each
    state taking the controller solved for the value when it is entered."""
    from .core.scheduled import keyed, parse_keys, schedule

    times, values = parse_keys(args.schedule)
    fn = keyed(times, values, interpolation="linear" if args.ramp else "step")
    fam, _ = parameterized.family(exp, threads=args.threads, trials=args.trials)
    try:
        run = schedule(fam, fn, horizon=args.horizon, tolerance=args.tolerance,
                       strict=not args.closest)
    except parameterized.FamilyRangeError as exc:
        print(json.dumps({"family": exp.name, "error": str(exc), "target": exc.target,
                          "reachable": list(exc.reachable)}))
        return 3
    else:
        summary = {"family": exp.name, "recipe": exp.recipe.name, "measure": fam.measure,
                   "reachable": [round(v, 4) for v in fam.reachable()],
                   "keys": [list(k) for k in zip(times, values)],
                   "interpolation": "linear" if args.ramp else "step", **run.summary()}
        if args.out:
            from .cli import write_trajectory

            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            fam.nominal.save(out / "nominal.json")
            fam.optimized.save(out / "optimized.json")
            write_trajectory(out / "trajectory.npz", run.trials, fam.nominal)
            (out / "summary.json").write_text(json.dumps(summary, indent=1))
            summary["out"] = str(out)
        print(json.dumps(summary))
        return 0
    finally:
        fam.close()


def cmd_figure12(args) -> int:
    exp = parameterized.load(args.recipe)
    result = parameterized.figure12(exp, threads=args.threads, trials=args.trials)
    summary = result["summary"]
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        for name, controller in result["controllers"].items():
            controller.save(out / f"{name}.json")
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        summary["out"] = str(out)
    print(json.dumps(summary))
    return 0


def configure(sub) -> None:
    """Add the subcommands to ``posecontrol``'s argparse subparsers."""
    common = dict(threads=dict(type=int, default=1, help="simulation threads (default 1)"),
                  trials=dict(type=int, help="trial budget of the synthesis recipe"))

    v = sub.add_parser("variations", help="a palette of similar variations of a gait")
    v.add_argument("recipe", help="recipe (TOML) to synthesize, or a controller.json")
    v.add_argument("--out", required=True, help="folder for controllers, palette.json, PNG")
    v.add_argument("--count", type=int, default=9)
    v.add_argument("--seed", type=int, help="override the synthesis recipe's seed")
    v.add_argument("--palette-seed", type=int, default=0, help="seed of the random directions")
    v.add_argument("--metric", default="speed", help="similarity metric (default speed)")
    v.add_argument("--tolerance", type=float, default=0.30, help="relative (default 0.30)")
    v.add_argument("--allow-falls", action="store_true", help="similar may fall")
    for name, kw in common.items():
        v.add_argument(f"--{name}", **kw)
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
    for name, kw in common.items():
        f.add_argument(f"--{name}", **kw)
    f.set_defaults(func=cmd_family)

    g = sub.add_parser("figure12", help="Figure 12: controller vs kinematic interpolation")
    g.add_argument("recipe", help="e.g. examples/luxo_figure12.toml")
    g.add_argument("--out", help="folder for A/B/C/E controllers and summary.json")
    for name, kw in common.items():
        g.add_argument(f"--{name}", **kw)
    g.set_defaults(func=cmd_figure12)
