"""Search progress as text: what the command line and Blender's background mode print."""

from __future__ import annotations

import sys
import time

from .search import Progress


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
