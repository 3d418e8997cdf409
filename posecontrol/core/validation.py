"""One place that checks what users hand us: recipe fields, controller files, numeric flags.

Every check takes the value and the key it came from and returns the value in its plain
Python form (a float, an int, a tuple) or raises ``FieldError(key, problem)``. A reader that
knows the file (the recipe reader, ``Controller.load``) turns that into an ``InputError``
whose message is ``file: [key] problem``, so one check serves every caller. Booleans are not
numbers, strings are not lists, and nothing non-finite gets through.

The bounds are named here so the command line, the recipe reader and the simulator refuse
the same things with the same words.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

# Sane maximums: far above any experiment of the paper, well below what hangs or exhausts
# the machine. The cost estimate (``cost.py``) is the real bound on work; these catch typos.
MAX_TRIALS = 10_000_000  # per search phase
MAX_KEEP = 10_000  # controllers kept from generate-and-test
MAX_BATCH = 4_096  # proposals per modify-and-test step
MAX_SEED = 2**63 - 1
MAX_THREADS = 1_024
MAX_CYCLES = 1_000  # turns of a cycle unwound into a chain
MAX_HORIZON = 3_600.0  # s of simulated time per trial
MIN_TIMESTEP = 1.0e-5  # s; below this a trial is millions of steps per simulated second
MAX_TIMESTEP = 0.05  # s; above this the PD servos of every creature are unstable
MAX_WEIGHT = 1.0e6  # score units (per kJ, per m, for a fall)
MAX_PITCH = math.pi  # rad, start pitch either way


class FieldError(ValueError):
    """A value that fails its check; ``key`` names where it came from ("search.cooling")."""

    def __init__(self, key: str, problem: str):
        self.key, self.problem = key, problem
        super().__init__(f"[{key}] {problem}")

    def within(self, prefix: str) -> FieldError:
        """The same problem with its key under ``prefix`` ("creature" + "links.foot.kp")."""
        return FieldError(f"{prefix}.{self.key}" if prefix else self.key, self.problem)


class InputError(ValueError):
    """A file the user gave that cannot be used: ``file: [key] problem``."""

    def __init__(self, path, key: str, problem: str):
        self.path, self.key, self.problem = path, key, problem
        super().__init__(f"{path}: [{key}] {problem}")


class ControllerError(InputError):
    """A controller file (controller.json) that cannot be loaded."""


class FlagError(ValueError):
    """A command-line flag with a value that cannot be used: ``--flag: problem``."""

    def __init__(self, flag: str, problem: str):
        self.flag, self.problem = flag, problem
        super().__init__(f"{flag}: {problem}")


def read_file(path: Path, parse: Callable[[bytes], object], *, error: type[InputError],
              kind: str, language: str, decode_errors: tuple[type[Exception], ...],
              max_bytes: int, folder_hint: str, size_hint: str):
    """``parse`` of the file's bytes, every way of failing to read it turned into ``error``
    with key ``file``: missing, a folder, too big, not UTF-8, not valid ``language``."""
    if path.is_dir():
        raise error(path, "file", f"is a folder; {folder_hint}")
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise error(path, "file", f"is {size / 1e6:.1f} MB; {size_hint}")
        return parse(path.read_bytes())
    except FileNotFoundError:
        raise error(path, "file", f"no such {kind} file") from None
    except UnicodeDecodeError:
        raise error(path, "file", f"not a text file (not UTF-8 {language})") from None
    except decode_errors as exc:
        raise error(path, "file", f"not valid {language}: {exc}") from None
    except OSError as exc:
        raise error(path, "file", f"cannot be read: {exc.strerror or exc}") from None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def number(value, key: str, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False, unit: str = "") -> float:
    """A finite real number within [low, high] (or open at either end) as a float."""
    if not _is_number(value):
        raise FieldError(key, f"must be a number{_unit(unit)}, got {value!r}")
    if isinstance(value, int) and abs(value) > 2**53:
        raise FieldError(key, f"{value} is too large")
    given, value = value, float(value)  # the message quotes the value as the user gave it
    if not math.isfinite(value):
        raise FieldError(key, f"must be a finite number{_unit(unit)}, got {given!r}")
    below = low is not None and (value <= low if low_open else value < low)
    above = high is not None and (value >= high if high_open else value > high)
    if below or above:
        raise FieldError(key, f"must be {_interval(low, high, low_open, high_open)}"
                              f"{_unit(unit)}, got {given!r}")
    return value


def positive(value, key: str, *, high: float | None = None, unit: str = "") -> float:
    return number(value, key, low=0.0, low_open=True, high=high, unit=unit)


def optional_number(value, key: str, **bounds) -> float | None:
    return None if value is None else number(value, key, **bounds)


def integer(value, key: str, *, low: int = 0, high: int | None = None) -> int:
    """An int (not a bool, not 3.0) within [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise FieldError(key, f"must be an integer, got {value!r}")
    if value < low or (high is not None and value > high):
        bounds = f"between {low} and {high}" if high is not None else f"at least {low}"
        raise FieldError(key, f"must be an integer {bounds}, got {value!r}")
    return int(value)


def boolean(value, key: str) -> bool:
    if not isinstance(value, bool):
        raise FieldError(key, f"must be true or false, got {value!r}")
    return value


def string(value, key: str, *, choices: Iterable[str] | None = None) -> str:
    if not isinstance(value, str):
        raise FieldError(key, f"must be a string, got {value!r}")
    if choices is not None and value not in tuple(choices):
        raise FieldError(key, f"must be one of {list(choices)}, got {value!r}")
    return value


def string_list(value, key: str, *, nonempty: bool = False, unique: bool = False) -> list[str]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise FieldError(key, f"must be a list of names, got {value!r}")
    if nonempty and not value:
        raise FieldError(key, "must not be empty")
    if unique and len(set(value)) != len(value):
        repeated = sorted({v for v in value if value.count(v) > 1})
        raise FieldError(key, f"names must be unique; repeated: {repeated}")
    return list(value)


def number_list(value, key: str, *, length: int | None = None, **bounds) -> tuple[float, ...]:
    """A list of numbers, each checked as ``number``; ``length`` if it must have one."""
    if not isinstance(value, (list, tuple)):
        raise FieldError(key, f"must be a list of numbers, got {value!r}")
    if length is not None and len(value) != length:
        raise FieldError(key, f"must have {length} numbers, got {len(value)}")
    return tuple(number(v, f"{key}[{i}]", **bounds) for i, v in enumerate(value))


def table(value, key: str) -> dict:
    if not isinstance(value, Mapping):
        kind = "a JSON object" if key == "file" else "a table of keys and values"
        raise FieldError(key, f"must be {kind}, got {type(value).__name__}")
    return dict(value)


def known_keys(data: Mapping, allowed: Iterable[str], key: str) -> None:
    allowed = set(allowed)
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise FieldError(key, f"unknown keys {unknown}; allowed: {sorted(allowed)}")


def required(data: Mapping, name: str, key: str = ""):
    if name not in data:
        raise FieldError(f"{key}.{name}" if key else name, "missing")
    return data[name]


def _unit(unit: str) -> str:
    return f" ({unit})" if unit else ""


def _interval(low, high, low_open, high_open) -> str:
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {low:g}"
    return f"{'<' if high_open else '<='} {high:g}"


# -- command-line flags ---------------------------------------------------------------------
# Each takes the value as typed (a string) or already parsed, and returns it checked.

def _flag(check, flag: str, value, parse):
    if isinstance(value, str):
        try:
            value = parse(value.strip())
        except ValueError:
            kind = "an integer" if parse is int else "a number"
            raise FlagError(flag, f"must be {kind}, got {value!r}") from None
    try:
        return check(value)
    except FieldError as exc:
        raise FlagError(flag, exc.problem) from None


def flag_horizon(value, flag: str = "--horizon") -> float:
    """Seconds of simulated time per trial: finite, > 0, at most ``MAX_HORIZON``."""
    return _flag(lambda v: positive(v, flag, high=MAX_HORIZON, unit="s"), flag, value, float)


def flag_timestep(value, flag: str = "--timestep") -> float:
    return _flag(lambda v: number(v, flag, low=MIN_TIMESTEP, high=MAX_TIMESTEP, unit="s"),
                 flag, value, float)


def flag_threads(value, flag: str = "--threads") -> int:
    """Simulation threads, 1 .. ``MAX_THREADS``; this machine has ``os.cpu_count()``."""
    return _flag(lambda v: integer(v, flag, low=1, high=MAX_THREADS), flag, value, int)


def flag_trials(value, flag: str = "--trials") -> int:
    """A total trial budget: at least 1, at most ``MAX_TRIALS``."""
    return _flag(lambda v: integer(v, flag, low=1, high=MAX_TRIALS), flag, value, int)


def flag_seed(value, flag: str = "--seed") -> int:
    return _flag(lambda v: integer(v, flag, low=0, high=MAX_SEED), flag, value, int)


TRIAL_BACKENDS = {"mujoco": (), "warp": ("mujoco_warp", "warp")}  # name: modules it needs
EXTRAS_INSTALL = "pip install -r requirements-extras.txt (make venv-extras)"


def flag_backend(value, flag: str = "--backend") -> str:
    """A trial backend by name, refused before any work when its packages are missing."""
    import importlib.util

    name = str(value).strip()
    if name not in TRIAL_BACKENDS:
        raise FlagError(flag, f"must be one of {', '.join(TRIAL_BACKENDS)}, got {value!r}")
    missing = [m for m in TRIAL_BACKENDS[name] if importlib.util.find_spec(m) is None]
    if missing:
        raise FlagError(flag, f"{name} needs the packages mujoco-warp and warp-lang, which are "
                              f"not installed here (no module {', '.join(missing)}): "
                              f"{EXTRAS_INSTALL}")
    return name
