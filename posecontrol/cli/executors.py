"""Where the tasks of a sweep or a batch bake run: one seam, three executors.

``executor.run(fn, items)`` yields ``Done(index, value, where)`` or ``Failed(index, error,
details, where)`` as each task ends, in the order they end; a task that raises fails alone.
Leaving the loop early (Ctrl-C, an error in the caller) stops every task still running.

- ``Serial``: in this process, one after another (the reference the others must match).
- ``LocalPool``: worker processes on this machine (spawned, never forked: the simulator's
  threads do not survive a fork).
- ``RayPool``: tasks on a Ray cluster (``ray.init(address=...)``) or a local one.

``fn`` and the items are pickled to the workers, so ``fn`` is a module-level function and an
item holds plain data; what ``fn`` returns comes back the same way (result files as bytes, so
a Ray node needs no file system shared with this one).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import socket
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path

from .flags import Refused

# The math libraries' own thread pools: a task's parallelism is its simulation threads, so
# N workers of T threads each use N x T cores and no more.
SINGLE_THREADED_MATH = {name: "1" for name in (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS")}


@dataclass(frozen=True)
class Done:
    index: int
    value: object
    where: str  # the host (or Ray node id) the task ran on


@dataclass(frozen=True)
class Failed:
    index: int
    error: str  # one line: "ValueError: ..."
    details: str  # the traceback, where there is one
    where: str


def _failure(index: int, exc: BaseException, where: str) -> Failed:
    text = str(exc).strip().splitlines()
    return Failed(index, f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": "),
                  "".join(traceback.format_exception(exc)), where)


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


class Serial:
    """In this process, one task after another."""

    name = "serial"
    workers = 1

    def run(self, fn: Callable, items: Iterable) -> Iterator[Done | Failed]:
        where = socket.gethostname()
        for index, item in enumerate(items):
            try:
                value = fn(item)
            except Exception as exc:  # noqa: BLE001 (a failing task fails alone)
                yield _failure(index, exc, where)
            else:
                yield Done(index, value, where)

    def close(self) -> None:
        """Nothing to release: every executor has ``close``, so callers need not ask."""


def _exit(signum, frame):
    raise SystemExit(128 + signum)


def _worker(conn, env: dict) -> None:
    """A pool worker's body: run what the pool sends until it sends None."""
    # Ctrl-C in a terminal reaches the whole process group: the pool decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Terminated by the pool: unwind, so a child process a task started (a Blender bake)
    # is killed by its `with` block rather than left running.
    signal.signal(signal.SIGTERM, _exit)
    os.environ.update(env)
    where = socket.gethostname()
    while (job := conn.recv()) is not None:
        index, fn, item = job
        try:
            conn.send(Done(index, fn(item), where))
        except Exception as exc:  # noqa: BLE001 (a failing task fails alone)
            conn.send(_failure(index, exc, where))


class LocalPool:
    """``workers`` processes on this machine, each running one task at a time. A worker
    that dies (killed, out of memory) fails its task only; a new one takes its place."""

    name = "pool"

    def __init__(self, workers: int, *, env: dict | None = None):
        self.workers = workers
        self.env = {**SINGLE_THREADED_MATH, **(env or {})}
        self._context = multiprocessing.get_context("spawn")

    def close(self) -> None:
        """Nothing to release: ``run`` stops its workers before it returns or unwinds."""

    def _start(self):
        ours, theirs = self._context.Pipe()
        process = self._context.Process(target=_worker, args=(theirs, self.env), daemon=True)
        with _environment(self.env):  # before the child imports numpy
            process.start()
        theirs.close()
        return process, ours

    def run(self, fn: Callable, items: Iterable) -> Iterator[Done | Failed]:
        todo = list(enumerate(items))
        todo.reverse()
        idle, busy = [], {}  # busy: connection -> (process, index)
        where = socket.gethostname()
        try:
            while todo or busy:
                while todo and len(busy) < self.workers:
                    process, conn = idle.pop() if idle else self._start()
                    index, item = todo.pop()
                    try:
                        conn.send((index, fn, item))
                    except Exception as exc:  # noqa: BLE001 (an item that cannot be pickled)
                        idle.append((process, conn))
                        yield _failure(index, exc, where)
                        continue
                    busy[conn] = (process, index)
                sentinels = {p.sentinel: c for c, (p, _) in busy.items()}
                for ready in wait([*busy, *sentinels]):
                    conn = sentinels.get(ready, ready)
                    if conn not in busy:
                        continue  # its message and its sentinel came in the same wait
                    process, index = busy.pop(conn)
                    try:
                        outcome = conn.recv()
                    except (EOFError, OSError):
                        process.join()
                        yield Failed(index, f"the worker process died (exit code "
                                            f"{process.exitcode})", "", where)
                        continue
                    idle.append((process, conn))
                    yield outcome
        finally:
            for _, conn in idle:
                with contextlib.suppress(OSError):
                    conn.send(None)
            for process, _ in busy.values():
                process.terminate()
            for process, _ in [*idle, *busy.values()]:
                process.join(timeout=10)
                if process.is_alive():
                    process.kill()
                    process.join()


@contextlib.contextmanager
def _environment(env: dict):
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _on_ray(index: int, fn: Callable, item) -> Done | Failed:
    """A task on a Ray worker; its error comes back as text, as from a pool worker (an
    exception class with its own constructor arguments does not survive Ray's pickling)."""
    import ray

    node = ray.get_runtime_context().get_node_id()
    try:
        return Done(index, fn(item), node)
    except Exception as exc:  # noqa: BLE001 (a failing task fails alone)
        return _failure(index, exc, node)


class RayPool:
    """Tasks on a Ray cluster: ``address`` names a running one (``auto``, ``ray://...``,
    ``HOST:PORT``); None starts a local one for this command. Each task asks for ``cpus``
    CPUs (its simulation threads) and tasks spread over the nodes; ``max_calls=1`` gives
    each task a fresh worker process. The posecontrol package itself is shipped to the
    cluster, so every node runs this very code."""

    name = "ray"

    def __init__(self, address: str | None = None, *, cpus: int = 1, max_calls: int = 0,
                 env: dict | None = None):
        try:
            import ray
        except ImportError:
            raise Refused("--ray needs Ray: pip install 'posecontrol[ray]' (or "
                          "ray==2.60.0)") from None
        self.ray, self.address, self.cpus = ray, address, cpus
        self.env = {**SINGLE_THREADED_MATH, **(env or {})}
        self._started = not ray.is_initialized()
        if self._started:
            package = Path(__file__).resolve().parents[1]
            # "local": a cluster of this command's own. With no address Ray joins the latest
            # cluster started on this machine, which may be someone else's (a test's, say).
            ray.init(address=address or "local", log_to_driver=False, runtime_env={
                "py_modules": [str(package)], "env_vars": self.env,
                "excludes": ["__pycache__"]})
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus))
        self._remote = ray.remote(max_calls=max_calls)(_on_ray)

    def run(self, fn: Callable, items: Iterable) -> Iterator[Done | Failed]:
        ray = self.ray
        options = {"num_cpus": self.cpus, "max_retries": 0, "scheduling_strategy": "SPREAD"}
        pending = {self._remote.options(**options).remote(index, fn, item): index
                   for index, item in enumerate(items)}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                index = pending.pop(ready[0])
                try:
                    yield ray.get(ready[0])
                except ray.exceptions.RayError as exc:  # the worker or its node died
                    yield _failure(index, exc, "ray")
        finally:
            for ref in pending:  # a KeyboardInterrupt in each task still running
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=False)

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
