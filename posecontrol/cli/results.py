"""Result folders: checked before the work, written beside, renamed into place; the
summary printed as strict JSON on the last line of stdout."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..core.controller import Controller
from ..core.trials import WARNINGS
from ..core.validation import FlagError
from .flags import EXIT_CANCELLED, EXIT_DIVERGED

RESULT_FILES = ("summary.json", "palette.json")  # a folder holding one is a result


def check_out(out: str | Path, *, force: bool = False, flag: str = "--out",
              markers: tuple[str, ...] = RESULT_FILES) -> Path:
    """``out`` as a folder the command may fill, checked before any work: a new or empty
    folder, or (with ``force``) a folder holding an earlier result (one of the ``markers``
    files), which is replaced whole. A file, or a folder of other things, is refused:
    nothing the user had is overwritten."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FlagError(flag, f"{out} is a file, not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not any((out / name).is_file() for name in markers):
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
        with sigint_held():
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
def sigint_held():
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


def draw_figures(out: Path, trials, controller: Controller, history=None) -> list[str]:
    from ..core import figures

    made = [str(figures.filmstrip(trials, controller.creature, out / "filmstrip.png",
                                  title=controller.recipe,
                                  mark_falls=controller.objective.counts_falls))]
    if history is not None and len(history):
        made.append(str(figures.score_curve(history, out / "score.png", title=controller.recipe)))
    return made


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

