"""``posecontrol bake-all SHOT.blend... [--out DIR]``: many .blend files baked, each in a
fresh Python process that imports bpy (``posecontrol.blender.batch``), so that no Blender
state carries from one shot to the next and this module imports no Blender module.

Each file is saved beside its target under a hidden name and renamed into place: into
``--out`` (never over an input), or over the input itself, whose previous version is kept
as ``SHOT.blend1`` as Blender keeps it when it saves. With ``--ray`` the files and ``--out``
must lie where every node sees them (a shared file system).
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ..core.validation import FlagError, InputError
from .executors import Done, LocalPool, RayPool, Serial, cores
from .flags import EXIT_CANCELLED, EXIT_FAILED, Refused, add_budget_options, flag_count, flag_type
from .results import dumps, sigint_held

PACKAGE = __name__.rsplit(".", 2)[0]  # "posecontrol", or the extension's bl_ext.*.posecontrol


def _staged(target: Path, owner: int) -> Path:
    return target.with_name(f".{target.stem}.{owner}.partial.blend")


def bake_task(job: tuple[str, str, int, list[str]]) -> dict:
    """Bake one file in a child process; the baked file is left at its staged path."""
    source, target, owner, options = job
    staged = _staged(Path(target), owner)
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        filter(None, [root, os.environ.get("PYTHONPATH")])))
    started = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-m", f"{PACKAGE}.blender.batch", source,
                               str(staged), *options], capture_output=True, text=True,
                              env=env, stdin=subprocess.DEVNULL)
    except BaseException:
        staged.unlink(missing_ok=True)
        raise
    if proc.returncode != 0:
        staged.unlink(missing_ok=True)
        errors = [line for line in proc.stderr.splitlines() if "error" in line.lower()]
        last = (errors or proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        if proc.returncode < 0:  # a crash: the last thing it said is all there is
            raise RuntimeError(f"the bake process ended on signal {-proc.returncode}; its "
                               f"last words: {last}")
        raise RuntimeError(f"{last.removeprefix('posecontrol: error: ')} (exit code "
                           f"{proc.returncode})")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    return {**summary, "task_s": round(time.perf_counter() - started, 2), "pid": os.getpid()}


def _targets(blends: list[str], out: str | None, force: bool) -> list[Path]:
    """Where each file is saved, checked before any work."""
    sources = []
    for name in blends:
        path = Path(name)
        if not path.is_file():
            problem = "is a folder, not a .blend file" if path.is_dir() else "no such .blend file"
            raise InputError(path, "file", problem)
        if path.suffix != ".blend":
            raise InputError(path, "file", "is not a .blend file")
        sources.append(path)
    seen = {}
    for path in sources:
        if path.resolve() in seen:
            raise FlagError("SHOT.blend", f"{path} is named twice")
        seen[path.resolve()] = path
    if out is None:
        return sources
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise FlagError("--out", f"{folder} is a file; name a folder for the baked files")
    targets = [folder / path.name for path in sources]
    names = {}
    for path, target in zip(sources, targets):
        if target.name in names:
            raise FlagError("--out", f"{names[target.name]} and {path} would both be saved as "
                                     f"{target}; bake them into different folders")
        names[target.name] = path
        if target.resolve() in seen:
            raise FlagError("--out", f"{target} is an input; --out never overwrites one")
        if target.exists() and not force:
            raise FlagError("--out", f"{target} exists; pass --force to replace it")
    folder.mkdir(parents=True, exist_ok=True)
    return targets


def _place(staged: Path, target: Path, in_place: bool) -> None:
    with sigint_held():
        if in_place:  # the previous version stays, as Blender keeps it on save
            shutil.copy2(target, target.with_name(target.name + "1"))
        os.replace(staged, target)


def _table_text(rows: list[dict]) -> str:
    width = max(len(r["file"]) for r in rows)
    lines = [f"{'file':<{width}}  status     what was baked"]
    for r in rows:
        what = r.get("error") or "; ".join(r.get("baked", [])) or ""
        lines.append(f"{r['file']:<{width}}  {r['status']:<9}  {what}")
    return "\n".join(lines)


def _write_tables(folder: Path, head: dict, rows: list[dict]) -> None:
    columns = ["file", "saved", "status", "armatures", "baked", "task_s", "where", "error"]
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({**row, "armatures": " ".join(row.get("armatures", [])),
                         "baked": "; ".join(row.get("baked", []))})
    with sigint_held():
        for name, data in (("bake-all.json", dumps({**head, "files": rows}, indent=1)),
                           ("bake-all.csv", text.getvalue())):
            (folder / f".{name}.partial").write_text(data)
            os.replace(folder / f".{name}.partial", folder / name)


def cmd_bake_all(args) -> int:
    if PACKAGE != "posecontrol":
        raise Refused("bake-all starts a Python process that imports bpy per file: run it "
                      "from `python -m posecontrol` (or `posecontrol`), not inside Blender")
    if args.ray is not None and args.workers:
        raise Refused("--workers sizes the local pool; Ray sizes its own: give one of "
                      "--workers, --ray")
    if args.ray is None and importlib.util.find_spec("bpy") is None:
        raise Refused("bake-all needs the bpy module in this Python: pip install "
                      "'posecontrol[blender]' (bpy 5.3 on Python 3.13, 4.5 on 3.11)")
    targets = _targets(args.blends, args.out, args.force)
    if args.ray is not None:
        threads = args.threads or 1
        executor = RayPool(None if args.ray == "local" else args.ray, cpus=threads,
                           max_calls=1)
    else:
        workers = args.workers or max(1, min(len(targets), cores() // (args.threads or 1)))
        threads = args.threads or max(1, cores() // workers)
        executor = Serial() if workers == 1 else LocalPool(workers)
    options = [f"--threads={threads}"]
    for name in ("trials", "seed", "fps"):
        if getattr(args, name) is not None:
            options.append(f"--{name}={getattr(args, name)}")
    owner = os.getpid()
    jobs = [(str(Path(s).resolve()), str(t.resolve()), owner, options)
            for s, t in zip(args.blends, targets)]
    rows = [{"file": s, "saved": str(t), "status": "pending"} for s, t in zip(args.blends, targets)]
    head = {"command": "bake-all", "executor": executor.name, "workers": executor.workers,
            "threads": threads}
    cancelled, started = False, time.perf_counter()
    try:
        for outcome in executor.run(bake_task, jobs):
            row, target = rows[outcome.index], Path(jobs[outcome.index][1])
            if isinstance(outcome, Done):
                _place(_staged(target, owner), target, in_place=args.out is None)
                baked = outcome.value["armatures"]
                row.update(status="baked", armatures=[b["armature"] for b in baked],
                           baked=[f"{b['armature']}: {b['outcome']}" for b in baked],
                           details=baked, task_s=outcome.value["task_s"], where=outcome.where)
                print(f"posecontrol: baked {row['file']} -> {target}", file=sys.stderr)
            else:
                row.update(status="failed", error=outcome.error, where=outcome.where)
                print(f"posecontrol: error: {row['file']}: {outcome.error}", file=sys.stderr)
    except KeyboardInterrupt:
        cancelled = True
    finally:
        executor.close()
        for _, target, _, _ in jobs:  # a bake that ended after the cancel is not kept
            _staged(Path(target), owner).unlink(missing_ok=True)
    with sigint_held():
        for row in rows:
            if row["status"] == "pending":
                row["status"] = "cancelled"
        failed = sum(r["status"] == "failed" for r in rows)
        head.update(files=len(rows), baked=sum(r["status"] == "baked" for r in rows),
                    failed=failed, cancelled=cancelled,
                    wall_s=round(time.perf_counter() - started, 2))
        if args.out is not None:
            _write_tables(Path(args.out), head, rows)
            head["table"] = str(Path(args.out) / "bake-all.json")
        print(_table_text(rows), file=sys.stderr)
        print(dumps({**head, "results": rows}), flush=True)
    if cancelled:
        print("posecontrol: cancelled; the files baked before are saved, the others were "
              "left as they were", file=sys.stderr)
        return EXIT_CANCELLED
    return EXIT_FAILED if failed else 0


def configure(sub) -> None:
    """The ``bake-all`` subcommand on the command line's subparsers."""
    p = sub.add_parser("bake-all", help="bake many .blend files, each in a fresh Python "
                       "process with bpy, on a local process pool or a Ray cluster")
    p.add_argument("blends", nargs="+", metavar="SHOT.blend",
                   help="files whose armatures hold a graph (states) to synthesize and bake")
    p.add_argument("--out", help="folder to save the baked files (and bake-all.csv, .json) "
                   "in; by default each file is saved over itself, the previous version "
                   "kept as SHOT.blend1")
    p.add_argument("--workers", type=flag_type(flag_count, "--workers"),
                   help="files baked at once here (default: the cores over --threads)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="bake on Ray (one fresh worker per file): a running cluster's "
                   "address, or none to start a local one; files must be on storage every "
                   "node sees")
    p.add_argument("--fps", type=flag_type(flag_count, "--fps"),
                   help="set each scene's frame rate for the bake (default: the scene's)")
    add_budget_options(p, "trials", "seed", "threads",
                       seed="override the seed stored on each armature",
                       threads="simulation threads per file (default: the cores shared out)")
    p.add_argument("--force", action="store_true",
                   help="replace files already in --out (otherwise refused)")
    p.set_defaults(func=cmd_bake_all)
