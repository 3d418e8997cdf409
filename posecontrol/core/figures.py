"""Stroboscopic stick figures like the paper's, and score-vs-trial curves (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .creature import Creature
from .trials import Trials

STROBE_INTERVAL = 0.1  # s between drawn poses


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")  # headless: never open a window
    import matplotlib.pyplot as plt

    return plt


def draw_pose(ax, link_ends: np.ndarray, colour, widths) -> None:
    """One pose: each link (head, tail) of ``link_ends`` (nlinks, 2, 3) as a segment in x/z."""
    widths = np.broadcast_to(widths, link_ends.shape[:1])
    for ((x0, _, z0), (x1, _, z1)), lw in zip(link_ends, widths):
        ax.plot([x0, x1], [z0, z1], color=colour, lw=lw, solid_capstyle="round", alpha=0.9)


def save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    _pyplot().close(fig)
    return path


def filmstrip(trials: Trials, creature: Creature, path: str | Path, *, title: str = "",
              interval: float = STROBE_INTERVAL, index: int = 0,
              mark_falls: bool = True) -> Path:
    """Every link as a segment, one pose per ``interval``, darker as time goes on; with
    ``mark_falls`` (off for recoveries, which start fallen) the frames after a fall are red."""
    plt = _pyplot()
    ends = trials.endpoints[index]  # (nframe, nlinks, 2, 3)
    dt = trials.times[1] - trials.times[0]
    stride = max(1, int(round(interval / dt)))
    frames = np.arange(0, ends.shape[0], stride)
    fall = int(trials.fall_frame[index]) if mark_falls else ends.shape[0]
    xs = ends[..., 0]
    span = float(np.nanmax(xs) - np.nanmin(xs)) + 0.5
    height = float(np.nanmax(ends[..., 2])) + 0.2
    fig, ax = plt.subplots(figsize=(min(24, max(6, 2.0 * span / height * 2.5)), 2.8), dpi=110)
    ax.axhline(0.0, color="0.3", lw=1.0)
    cmap = plt.get_cmap("Blues")
    widths = np.where(creature.ground_allowed, 2.2, 1.6)
    for n, k in enumerate(frames):
        shade = 0.35 + 0.65 * n / max(1, len(frames) - 1)
        draw_pose(ax, ends[k], "tab:red" if k >= fall else cmap(shade), widths)
    ax.set_aspect("equal")
    ax.set_xlim(np.nanmin(xs) - 0.25, np.nanmax(xs) + 0.25)
    ax.set_ylim(-0.05, height)
    ax.set_xlabel("x (m)")
    fell = " (fell)" if mark_falls and trials.fell[index] else ""
    ax.set_title(f"{title or creature.name}: {trials.times[-1]:.1f} s, one pose every "
                 f"{stride * dt:.2f} s{fell}", fontsize=9)
    return save(fig, path)


def score_curve(history: np.ndarray, path: str | Path, *, title: str = "") -> Path:
    """Each trial's score (dots) and the best so far (line)."""
    plt = _pyplot()
    history = np.asarray(history)
    fig, ax = plt.subplots(figsize=(6, 3), dpi=110)
    trial = np.arange(1, len(history) + 1)
    ax.plot(trial, history[:, 0], ".", ms=2, color="0.6", label="trial")
    ax.plot(trial, history[:, 1], color="tab:blue", label="best so far")
    low = np.percentile(history[:, 0], 5)
    ax.set_ylim(low, history[:, 1].max() + 0.05 * (abs(history[:, 1].max() - low) + 1e-3))
    ax.set_xlabel("trial")
    ax.set_ylabel("score")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    return save(fig, path)
