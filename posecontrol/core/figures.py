"""Stroboscopic stick figures like the paper's, and score-vs-trial curves (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .creature import Creature
from .objectives import MEASURES
from .trials import CONTACT_TOLERANCE, Trials
from .variations import Palette, passes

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


SOIL = "#e8dcc8"  # below the ground line: a pose dipping into it is penetrating
SLIDE_SPEED = 0.05  # m/s: a ground-allowed end moving faster than this while down slides
NOT_BALLISTIC = 2.0  # m/s^2: |a_z + g| of the COM in flight beyond this is floating or pulled


def strobe_rows(rows, cm, dt: float, path: str | Path, *, title: str = "",
                interval: float = STROBE_INTERVAL) -> Path:
    """Motions one above the other as strobes over the same stretch of ground, so that what
    breaks physics shows: each ``(label, endpoints (nframe, nlinks, 2, 3), com (nframe, 3))``
    row is drawn over soil, with capsule ends below the ground marked red, ground-allowed
    ends that slide while down traced orange along the ground, and the centre of mass's path
    drawn with magenta dots where, in flight, it does not fall at g (a kinematic blend
    floats or is pulled down through the air). Each row is titled with its ground measures
    (``kinematic.ground_measures``)."""
    from .kinematic import G, flight_acceleration, ground_measures

    plt = _pyplot()
    stride = max(1, round(interval / dt))
    every = np.concatenate([ends[..., 0].ravel() for _, ends, _ in rows])
    xlo, xhi = float(np.nanmin(every)) - 0.15, float(np.nanmax(every)) + 0.15
    top = max(float(np.nanmax(ends[..., 2])) for _, ends, _ in rows) + 0.05
    deep = 0.15 * top
    row_height = 1.9  # inches
    width = min(22.0, max(10.0, 0.6 + row_height * (xhi - xlo) / (top + deep)))
    fig, axes = plt.subplots(len(rows), 1, figsize=(width, row_height * len(rows) + 0.6),
                             dpi=110, squeeze=False)
    cmap = plt.get_cmap("Blues")
    radii = cm.radii[None, :, None]
    for ax, (label, ends, com) in zip(axes[:, 0], rows):
        ax.axhspan(-deep, 0.0, color=SOIL, lw=0)
        ax.axhline(0.0, color="0.3", lw=1.0)
        frames = np.arange(0, len(ends), stride)
        for n, k in enumerate(frames):
            draw_pose(ax, ends[k], cmap(0.35 + 0.65 * n / max(1, len(frames) - 1)), 1.4)
        bottom = ends[..., 2] - radii  # (nframe, nlinks, 2): lowest point of each end
        below = bottom[frames] < -CONTACT_TOLERANCE
        ax.plot(ends[frames][..., 0][below], bottom[frames][below], "v", color="tab:red",
                ms=3, ls="none")
        feet = ends[:, cm.ground_allowed][..., 0]  # (nframe, nfeet, 2) x, m
        down = bottom[:, cm.ground_allowed] < CONTACT_TOLERANCE
        moving = np.abs(np.diff(feet, axis=0)) > SLIDE_SPEED * dt
        for k, f, e in zip(*np.nonzero(down[1:] & down[:-1] & moving)):
            ax.plot(feet[k:k + 2, f, e], [0.0, 0.0], color="tab:orange", lw=3.5,
                    solid_capstyle="butt")
        ax.plot(com[:, 0], com[:, 2], color="tab:purple", lw=0.8, alpha=0.6)
        az, clear = flight_acceleration(ends, com, cm, dt)
        off = clear & (np.abs(az + G) > NOT_BALLISTIC)
        ax.plot(com[off, 0], com[off, 2], ".", color="magenta", ms=3, ls="none")
        g = ground_measures(ends, cm, dt, com)
        ax.set_title(f"{label}: deepest {100 * g['penetration_max_m']:.1f} cm below ground "
                     f"({100 * g['penetrating_frames']:.0f} % of frames), feet slide "
                     f"{g['foot_slide_m']:.2f} m, in flight |a + g| "
                     f"{g['flight_gravity_error_mps2']:.1f} m/s²", fontsize=8, loc="left")
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(-deep, top)
        ax.set_aspect("equal")
        ax.set_yticks([])
    axes[-1, 0].set_xlabel("x (m)")
    fig.suptitle(f"{title}{': ' if title else ''}red: below the ground; orange: a "
                 "ground-allowed end sliding;\npurple: the centre of mass, magenta where in "
                 f"flight it is not falling at g (|a + g| > {NOT_BALLISTIC:g} m/s²)", fontsize=9)
    return save(fig, path)


EDGE_WORDS = {"band": "leaves the band beyond", "fell": "falls beyond",
              "gait": "fails the gait check beyond",
              "range": "similar to the range ends"}


def contact_sheet(palette: Palette, path: str | Path, *, interval: float = 0.2,
                  threads: int | None = 1) -> Path:
    """A 3 x 3 (or smaller) grid, slow to fast: each variation's motion as a strobe of stick
    figures over the same time span and the same stretch of ground, the nominal's in grey
    behind it, and under the ground a bar for the distance each travelled. Each cell is
    titled with its speed relative to the nominal's; slower ones are blue, faster ones red."""
    from .blend import ControllerSpace

    plt = _pyplot()
    with ControllerSpace(palette.nominal, threads=threads) as cs:
        trials = cs.simulate([palette.nominal, *palette.controllers()])
    n = len(palette.variations)
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    dt = float(trials.times[1] - trials.times[0])
    stride = max(1, round(interval / dt))
    ends = trials.endpoints[:, ::stride]  # (nbatch, nframe', nlinks, 2, 3)
    travel = trials.com[:, [0, -1], 0]  # (nbatch, 2): where each starts and ends, m
    xlo = min(float(np.nanmin(ends[..., 0])), float(travel.min())) - 0.1
    xhi = max(float(np.nanmax(ends[..., 0])), float(travel.max())) + 0.1
    top = float(np.nanmax(ends[..., 2])) + 0.05
    # spacing of the distance bars under the ground, m: with equal axes a long, low strip
    # (the cheetah's) shrinks the height, so keep the bars apart in proportion to the width
    bar = max(0.06 * top, 0.022 * (xhi - xlo))
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 2.0 * rows + 0.4), dpi=100,
                             squeeze=False)
    unit = MEASURES[palette.similarity.metric][1]
    v0 = palette.nominal_value
    tol = palette.similarity.tolerance
    cmap = plt.get_cmap("coolwarm")
    for i, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if i >= n:
            continue
        v = palette.variations[i]
        ratio = v.value / v0 if v0 else np.nan
        # Never the pale middle of the map: even a variation close to the nominal's speed
        # must stand out from the grey nominal behind it.
        shift = np.clip((ratio - 1.0) / tol, -1.0, 1.0)
        colour = cmap(0.5 + np.copysign(0.25 + 0.25 * abs(shift), shift))
        for b, c in ((0, "0.82"), (i + 1, "k" if trials.fell[i + 1] else colour)):
            for frame in ends[b]:
                draw_pose(ax, frame, c, 1.1)
        ax.axhline(0.0, color="0.3", lw=0.8)
        for row, (b, c) in enumerate(((0, "0.6"), (i + 1, colour))):
            y = -(row + 1) * 1.4 * bar
            ax.plot(travel[b], [y, y], color=c, lw=4, solid_capstyle="butt")
        ax.set_xlim(xlo, xhi)
        ax.set_ylim(-3.2 * bar, top)
        ax.set_aspect("equal")
        ax.set_title(f"{i + 1}: {ratio:.2f}× nominal ({v.value:.2f} {unit})\nreach "
                     f"{v.reach:.2f}, {EDGE_WORDS.get(v.edge, v.edge)}"
                     f"{'' if passes(v) else '; fails the gait check'}", fontsize=8,
                     color="k" if passes(v) else "tab:red")
    metric = palette.similarity.metric
    fig.suptitle(f"{palette.nominal.recipe}: {n} variations, slow to fast ({metric}; nominal "
                 f"{v0:.3f} {unit} in grey, band +-{tol:.0%}; bars: distance in "
                 f"{trials.times[-1]:.1f} s), seed {palette.seed}", fontsize=9)
    return save(fig, path)
