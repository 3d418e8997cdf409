"""``posecontrol sweep SPEC.toml --out DIR``: every task of a sweep (``core/sweeps.py``) on
one executor, each task's result in ``DIR/<task>/`` (written as ``run`` or ``variations``
writes it, renamed into place whole), and ``DIR/sweep.csv`` and ``sweep.json`` gathering
them, rewritten as each task ends. A task that fails is a row with its error; Ctrl-C stops
every task still running and keeps what finished.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ..core import experiments, sweeps
from ..core.synthesis import run_recipe
from ..core.trials import WARNINGS
from .commands import write_family, write_palette, write_run
from .executors import Done, LocalPool, RayPool, Serial, cores
from .flags import (
    EXIT_CANCELLED,
    EXIT_DIVERGED,
    EXIT_FAILED,
    Refused,
    add_budget_options,
    flag_count,
    flag_type,
)
from .results import check_out, dumps, mujoco_warnings, relocated, result_folder, sigint_held

TABLE = "sweep.json"  # what marks a folder as a sweep's


# -- one task, in a worker: its files as bytes, so they can come back from any node ---------

def run_task(job: tuple[sweeps.Task, str, int, str]) -> dict:
    task, out, threads, backend = job
    started, mark = time.perf_counter(), WARNINGS.count
    with tempfile.TemporaryDirectory(prefix="posecontrol-task-") as tmp:
        staging = Path(tmp)
        if task.command == "family":
            return _family(task, staging, out, threads, backend, started, mark)
        result = run_recipe(task.recipe, seed=task.seed, trials=task.trials, threads=threads,
                            backend=backend)
        if task.command == "variations":
            summary = _palette(task, result.controller, staging, out, threads, mark)
        else:
            summary = write_run(staging, result, filmstrip=task.filmstrip)
            summary.update(mujoco_warnings(mark))
            summary = relocated({**summary, "out": out}, staging, Path(out))
            (staging / "summary.json").write_text(dumps(summary, indent=1))
        return _packed(staging, summary, started)


def _packed(staging: Path, summary: dict, started: float) -> dict:
    files = {str(p.relative_to(staging)): p.read_bytes()
             for p in sorted(staging.rglob("*")) if p.is_file()}
    return {"summary": summary, "files": files,
            "task_s": round(time.perf_counter() - started, 2), "pid": os.getpid()}


def _family(task, staging: Path, out: str, threads: int, backend: str, started: float,
            mark: int) -> dict:
    options, exp = task.family, task.experiment
    value = exp.value if options["value"] is None else options["value"]
    fam, solution, summary = experiments.run_family(
        exp, value, tolerance=options["tolerance"], strict=not options["closest"],
        threads=threads, trials=task.trials, backend=backend)
    summary = write_family(staging, Path(out), fam, solution,
                           {**summary, **mujoco_warnings(mark)})
    return _packed(staging, summary, started)


def _palette(task, nominal, staging: Path, out: str, threads: int, mark: int) -> dict:
    from ..core.variations import Similarity, explore

    options = task.variations
    palette = explore(nominal, count=options["count"], seed=options["palette_seed"],
                      threads=threads, similarity=Similarity(
                          options["metric"], options["tolerance"],
                          upright=not options["allow_falls"]))
    return write_palette(staging, Path(out), palette, nominal, threads=threads,
                         extra={**mujoco_warnings(mark), "cancelled": False})


# -- the table ------------------------------------------------------------------------------

def _measures(summary: dict) -> dict:
    """The columns a reader compares across tasks."""
    if "request" in summary:  # a family
        fell = (summary.get("curve") or {}).get("fell") or []
        request, order = summary["request"], summary.get("monotonicity") or {}
        return {"nominal_value": summary["nominal_value"],
                "optimized_value": summary["optimized_value"],
                "reachable": "..".join(f"{x:g}" for x in summary["reachable"]),
                "spearman": order.get("spearman"),
                "samples_fell": f"{sum(fell)} of {len(fell)}",
                "target": request["target"], "reached": request["value"],
                "within_tolerance": request["within_tolerance"]}
    if "nominal_value" in summary:  # a palette
        nominal = summary["nominal_value"]
        ratios = sorted(x / nominal for x in summary["values"]) if nominal else []
        return {"nominal_value": nominal,
                "palette": " ".join(f"{r:.2f}" for r in ratios),
                "off_10pct": sum(abs(r - 1) >= 0.1 for r in ratios),
                "faster_10pct": sum(r >= 1.1 for r in ratios),
                "gait_check_passed": summary.get("gait_check_passed"),
                "all_similar": summary.get("all_similar")}
    check = summary.get("gait_check") or {}
    cycles = summary.get("cycle_advance_m") or []
    return {"score": summary.get("score"), "distance_m": summary.get("distance_m"),
            "speed_mps": summary.get("speed_mps"), "fell": summary.get("fell"),
            "diverged": summary.get("diverged"),
            "gait_check": check.get("passed") if check else None,
            # the first cycle starts from standing: the shortest of the others
            "shortest_cycle_m": min(cycles[1:]) if len(cycles) > 1 else None,
            "body_length_m": summary.get("body_length_m"), "slip_m": summary.get("slip_m"),
            "penetration_max_m": summary.get("penetration_max_m"),
            "trials_run": summary.get("trials"), "wall_s": summary.get("wall_s")}


def _write_table(out: Path, head: dict, rows: list[dict]) -> None:
    """sweep.json and sweep.csv, each replaced whole (never half a table)."""
    columns = list(dict.fromkeys(k for row in rows for k in row if k != "traceback"))
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if row.get(k) is None else row[k] for k in columns} for row in rows)
    with sigint_held():
        for name, data in ((TABLE, dumps({**head, "tasks": rows}, indent=1)),
                           ("sweep.csv", text.getvalue())):
            staged = out / f".{name}.partial"
            staged.write_text(data)
            os.replace(staged, out / name)


# -- the command ----------------------------------------------------------------------------

def _executor(args, tasks: int):
    """The executor and the simulation threads each task gets: by default the cores are
    shared out, so N workers of T threads use about the cores there are."""
    if args.ray is not None:
        threads = args.threads or 1
        return RayPool(None if args.ray == "local" else args.ray, cpus=threads), threads
    workers = args.workers or max(1, min(tasks, cores() // (args.threads or 1)))
    threads = args.threads or max(1, cores() // workers)
    return (Serial() if workers == 1 else LocalPool(workers)), threads


def _prepare(out: Path, force: bool) -> None:
    """``out`` made ready: new, or an earlier sweep (with --force) moved aside and removed."""
    check_out(out, force=force, markers=(TABLE,))
    if out.is_dir() and any(out.iterdir()):
        place = out.resolve()
        old = Path(tempfile.mkdtemp(prefix=f".{place.name}.", suffix=".old", dir=place.parent))
        os.replace(place, old)
        shutil.rmtree(old, ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)


class Progress:
    """One line on stderr over all tasks: rewritten in place on a terminal, one line per
    change otherwise."""

    def __init__(self, label: str, total: int, stream=None):
        self.label, self.total = label, total
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._line = ""

    def __call__(self, done: int, failed: int, running: int, *, last: bool = False) -> None:
        line = (f"{self.label}: {done + failed}/{self.total} tasks ended, {failed} failed, "
                f"{running} running")
        if self.tty:
            print(f"\r\033[K{line}", end="\n" if last else "", file=self.stream, flush=True)
        elif line != self._line:
            print(line, file=self.stream, flush=True)
        self._line = line


def cmd_sweep(args) -> int:
    sweep = sweeps.load(args.spec)
    out = Path(args.out)
    check_out(out, force=args.force, markers=(TABLE,))
    if args.ray is not None and args.workers:
        raise Refused("--workers sizes the local pool; Ray sizes its own: give one of "
                      "--workers, --ray")
    executor, threads = _executor(args, len(sweep.tasks))
    head = {"sweep": sweep.name, "spec": str(sweep.path), "out": str(out),
            "executor": executor.name, "workers": executor.workers, "threads": threads,
            "backend": args.backend}
    rows = [{**task.columns(), "status": "pending"} for task in sweep.tasks]
    progress = Progress(f"sweep {sweep.name}", len(sweep.tasks))
    jobs = [(task, str(out / task.id), threads, args.backend) for task in sweep.tasks]
    counts = {"done": 0, "failed": 0, "diverged": 0}
    cancelled = False
    started = time.perf_counter()
    try:
        _prepare(out, args.force)
        _write_table(out, head, rows)
        progress(0, 0, min(executor.workers, len(jobs)))
        for outcome in executor.run(run_task, jobs):
            task, row = sweep.tasks[outcome.index], rows[outcome.index]
            if isinstance(outcome, Done):
                with result_folder(out / task.id) as staging:
                    for name, data in outcome.value["files"].items():
                        (staging / name).parent.mkdir(parents=True, exist_ok=True)
                        (staging / name).write_bytes(data)
                summary = outcome.value["summary"]
                status = "diverged" if summary.get("diverged") else "done"
                row.update(status=status, **_measures(summary), where=outcome.where,
                           task_s=outcome.value["task_s"], out=str(out / task.id))
            else:
                status = "failed"
                row.update(status=status, where=outcome.where, error=outcome.error,
                           traceback=outcome.details)
                print(f"posecontrol: error: task {task.id} failed: {outcome.error}",
                      file=sys.stderr)
            counts[status] += 1
            ended = sum(counts.values())
            _write_table(out, head, rows)
            progress(ended - counts["failed"], counts["failed"],
                     min(executor.workers, len(jobs) - ended))
    except KeyboardInterrupt:
        cancelled = True
    finally:
        executor.close()
    with sigint_held():
        for row in rows:
            if row["status"] == "pending":
                row["status"] = "cancelled"
        head.update(cancelled=cancelled, wall_s=round(time.perf_counter() - started, 2),
                    **counts, cancelled_tasks=sum(r["status"] == "cancelled" for r in rows))
        if out.is_dir():  # else Ctrl-C came before the sweep's folder was made
            _write_table(out, head, rows)
        ended = counts["done"] + counts["diverged"]
        progress(ended, counts["failed"], 0, last=True)
        print(dumps({**head, "tasks": len(rows), "table": str(out / TABLE)}), flush=True)
    if cancelled:
        print(f"posecontrol: cancelled: {ended + counts['failed']} of {len(rows)} tasks "
              f"ended; their results are in {out}", file=sys.stderr)
        return EXIT_CANCELLED
    if counts["failed"]:
        return EXIT_FAILED
    return EXIT_DIVERGED if counts["diverged"] else 0


def configure(sub) -> None:
    """The ``sweep`` subcommand on the command line's subparsers."""
    p = sub.add_parser("sweep", help="many runs from one sweep file: recipes x seeds x "
                       "overrides, on a local process pool or a Ray cluster")
    p.add_argument("spec", help="sweep file (TOML), e.g. examples/sweeps/cheetah_seeds.toml")
    p.add_argument("--out", required=True, help="folder for each task's result folder and "
                   "the table (sweep.csv, sweep.json)")
    p.add_argument("--workers", type=flag_type(flag_count, "--workers"),
                   help="local worker processes (default: the cores over --threads, at most "
                   "one per task; 1: in this process)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the tasks on Ray: a running cluster's address (auto, "
                   "ray://HOST:PORT), or none to start a local one")
    add_budget_options(p, "threads", "backend", threads="simulation threads per task "
                       "(default: the cores shared out over the workers; on Ray 1, and each "
                       "task asks for that many CPUs)",
                       backend="where each task's search trials run: mujoco (default) or warp "
                       "(MuJoCo Warp, on each worker's GPU); every result is re-simulated on "
                       "mujoco")
    p.set_defaults(func=cmd_sweep)
