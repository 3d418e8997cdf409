"""What a result's summary reports of its motion: how deep the links sink and how far they
skid in contact, the creature's size, the centre of mass's advance over each cycle, and
every flight. Batch-first like the objectives' measures, but for reporting: only the leap's
shortfall (``objectives.leap_shortfall``) scores from the cycles and flights.
"""

from __future__ import annotations

import numpy as np

from .graph import SWITCH_SLACK
from .trials import Trials


def lowest_points(trials: Trials, radii: np.ndarray) -> np.ndarray:
    """(nbatch, nframe, nlinks) height (m) of each capsule's lowest surface point.

    The links move in the x/z plane, so a capsule's lowest point lies straight below the
    lower of its two end centres, one radius down.
    """
    ends_z = trials.endpoints[..., 2]
    return np.minimum(ends_z[..., 0], ends_z[..., 1]) - radii


def penetration(trials: Trials, radii: np.ndarray) -> np.ndarray:
    """Deepest any capsule went below the ground (z = 0), in m, over all frames and links;
    0 for a trial that never went below it."""
    return np.maximum(0.0, -lowest_points(trials, radii).min(axis=(1, 2)))


def contact_slip(trials: Trials, radii: np.ndarray) -> np.ndarray:
    """Horizontal slip (m) of the links while they touch the ground, summed over links.

    For each step that a link touches the ground at both of its frames (``trials.touching``),
    the slip is the horizontal travel of the material point at the bottom of its lower end
    (the lower one at the step's first frame): the end centre's travel minus what rolling
    accounts for, ``|dx - r dtheta|`` with ``theta`` the link's pitch about +y. A capsule
    that rolls or pivots about its end without skidding slips 0; a planted foot dragged
    sideways slips the whole distance. Unlike ``foot_slide`` it counts every link, not only
    the feet, and is meant for reporting, not for scoring.
    """
    ends = trials.endpoints  # (nbatch, nframe, nlinks, 2, 3)
    z = ends[..., 2]
    lower = (z[..., 1] < z[..., 0])[:, :-1]  # (nbatch, nframe - 1, nlinks): which end is lower
    x = ends[..., 0]
    dx_ends = np.diff(x, axis=1)  # (nbatch, nframe - 1, nlinks, 2)
    dx = np.where(lower, dx_ends[..., 1], dx_ends[..., 0])
    axis = ends[..., 1, :] - ends[..., 0, :]
    theta = np.unwrap(np.arctan2(-axis[..., 2], axis[..., 0]), axis=1)
    skid = np.abs(dx - radii * np.diff(theta, axis=1))
    planted = trials.touching[:, 1:] & trials.touching[:, :-1]
    return np.where(planted, skid, 0.0).sum(axis=(1, 2))


def body_length(creature) -> float:
    """The creature's horizontal extent (m) in its rest pose (every joint at 0): from the
    rearmost to the foremost capsule surface, radii included."""
    lo = min(min(link.head[0], link.tail[0]) - link.radius for link in creature.links)
    hi = max(max(link.head[0], link.tail[0]) + link.radius for link in creature.links)
    return hi - lo


def cycle_frames(graph, times: np.ndarray) -> np.ndarray:
    """Frames at which the graph's schedule (re-)enters its start state, or a copy of it
    made by ``unwind`` (``STATE@k``): the starts of its cycles (each hop of a hop graph)."""
    starts, visited = graph.segments(float(times[-1]) + 2 * SWITCH_SLACK)
    home = graph.start.split("@")[0]
    dt = times[1] - times[0] if len(times) > 1 else 1.0
    entries = [t for t, name in zip(starts, visited, strict=True) if name.split("@")[0] == home]
    # The first frame on or after each entry, as PoseGraph.targets switches.
    return np.ceil((np.asarray(entries, dtype=float) - SWITCH_SLACK) / dt).astype(int)


def cycle_advance(trials: Trials, graph) -> list[list[float]]:
    """Per trial, the centre of mass's forward advance (m) over each complete cycle of the
    graph (from one entry into its start state to the next, see ``cycle_frames``). A graph
    that never comes back to its start (a linear chain) has one entry: the whole trial."""
    frames = cycle_frames(graph, trials.times)
    x = trials.com[..., 0]
    if len(frames) < 2:
        frames = np.array([0, x.shape[1] - 1])
    return np.diff(x[:, frames], axis=1).tolist()


def flights(trials: Trials) -> list[list[dict]]:
    """Per trial, every phase with no link touching the ground: ``start_s``, ``duration_s``
    and ``length_m``, from its first airborne frame to the first frame back on the ground
    (the centre of mass's horizontal travel over that time). A phase still airborne at the
    last frame ends there."""
    airborne = ~trials.touching.any(axis=-1)  # (nbatch, nframe)
    nbatch, nframe = airborne.shape
    padded = np.zeros((nbatch, nframe + 2), dtype=np.int8)
    padded[:, 1:-1] = airborne
    edges = np.diff(padded, axis=1)  # +1 where a flight begins, -1 one past where it ends
    x, times = trials.com[..., 0], trials.times
    out = []
    for b in range(nbatch):
        begins, ends = np.flatnonzero(edges[b] == 1), np.flatnonzero(edges[b] == -1)
        ends = np.minimum(ends, nframe - 1)
        out.append([
            {"start_s": round(float(times[i]), 4),
             "duration_s": round(float(times[j] - times[i]), 4),
             "length_m": round(float(x[b, j] - x[b, i]), 4)}
            for i, j in zip(begins, ends, strict=True)
        ])
    return out
