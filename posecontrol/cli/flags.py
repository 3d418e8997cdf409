"""Flags checked when parsed, so nothing non-finite or out of range reaches the core; the
exit codes and the search-budget options every command shares (the one place they are
defined, so a new one, such as a backend, reaches every command that takes a budget)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from ..core import validation as v
from ..core.validation import FieldError, FlagError

Extension = Callable[[argparse._SubParsersAction], None]  # configure(subparsers)

EXIT_FAILED, EXIT_INPUT, EXIT_DIVERGED, EXIT_OUT_OF_RANGE, EXIT_CANCELLED = 1, 2, 3, 4, 130
EXIT_CODES = """exit codes:
  0    done
  1    an unexpected failure (run again with --debug for the traceback)
  2    bad input: a flag, a file, an --out that is refused, work past the cost limits
  3    the simulation diverged (the result is written, with "diverged": true)
  4    family: the value lies outside what the family reaches (see --closest)
  130  cancelled with Ctrl-C (the best result so far is written, "cancelled": true)"""


class Refused(Exception):
    """Work the command line will not do, with the exit code that says why."""

    def __init__(self, message: str, code: int = EXIT_INPUT):
        self.code = code
        super().__init__(message)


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
    from ..core.scheduled import parse_keys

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
    """The search-budget options ``--seed``, ``--trials``, ``--threads``, ``--backend`` (those
    in ``names``, in that order) on ``parser``; ``help`` overrides a name's help text."""
    for name in names:
        kw = {"type": flag_type(BUDGET_CHECKS[name], f"--{name}"),
              "help": help.get(name, BUDGET_HELP[name])}
        if name == "threads" and threads_default is not None:
            kw["default"] = threads_default
        if name == "backend":
            kw["default"] = "mujoco"
        parser.add_argument(f"--{name}", **kw)


