"""Kinematic interpolation, for comparison with controller interpolation (Figure 12D).

Blending two baked motions frame by frame (root x, z, pitch and every joint angle) ignores
physics: feet sink into the ground or slide along it. Here the blend is evaluated with forward
kinematics on the creature's MuJoCo model (``mj_kinematics``), and the same ground measures are
taken on any simulated motion, so the two can be compared as numbers:

- ``penetration_max_m``: the deepest any capsule goes below the ground;
- ``penetration_mean_m``: the mean over frames of the deepest penetration in that frame;
- ``foot_slide_m``: horizontal travel of ground-allowed link ends (feet, Luxo's base) while they
  stay on the ground in consecutive frames;
- ``flight_gravity_error_mps2``: while nothing touches the ground the centre of mass can only
  fall at g; the mean |a_z + g| of the COM over such frames (away from touch-down and take-off)
  measures how far a motion is from ballistic, i.e. floating or being pulled down.

"Appropriate frames" (the paper) are matched by *phase* of the two graphs' schedules: the
blended clip runs on the blended durations, and each of its frames takes A and B at the same
state and the same fraction of the way through it, so motions with different timings still
line up state by state.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .creature import CreatureModel
from .graph import SWITCH_SLACK, PoseGraph, segment_at
from .trials import CONTACT_TOLERANCE, Trials


@dataclass
class KinematicMotion:
    times: np.ndarray  # (nframe,) s
    qpos: np.ndarray  # (nframe, nq) root x, z, pitch, then joints
    endpoints: np.ndarray  # (nframe, nlinks, 2, 3) from forward kinematics
    com: np.ndarray  # (nframe, 3) centre of mass, m


def phase(graph: PoseGraph, times: np.ndarray) -> np.ndarray:
    """Segment index + fraction of the way through it, at each time (s)."""
    horizon = float(np.max(times)) + 2 * SWITCH_SLACK
    starts, visited = graph.segments(horizon)
    durations = [graph.arc_from(n).duration if graph.arc_from(n) else np.inf for n in visited]
    which = segment_at(starts, times)
    d = np.asarray(durations)[which]
    frac = np.where(np.isfinite(d), (times - starts[which]) / d, 0.0)
    return which + np.clip(frac, 0.0, 1.0)


def _resample(qpos: np.ndarray, times: np.ndarray, at: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(at, times, qpos[:, j]) for j in range(qpos.shape[1])], axis=1)


def forward_kinematics(cm: CreatureModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link end points (nframe, nlinks, 2, 3) and COM (nframe, 3) for (nframe, nq) positions."""
    m = cm.model
    data = mujoco.MjData(m)
    out = np.empty((len(qpos),) + cm.endpoint_sensor.shape)
    com = np.empty((len(qpos), 3))
    for k, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(m, data)  # positions only: what the ground measures need
        mujoco.mj_comPos(m, data)
        mujoco.mj_sensorPos(m, data)
        out[k] = data.sensordata[cm.endpoint_sensor]
        com[k] = data.sensordata[cm.com_sensor]
    return out, com


def interpolate(cm: CreatureModel, a: Trials, graph_a: PoseGraph, b: Trials,
                graph_b: PoseGraph, k: float, *, index_a: int = 0, index_b: int = 0
                ) -> KinematicMotion:
    """The frame-by-frame blend ``k A + (1 - k) B``, phase matched, through kinematics."""
    times = a.times
    pa, pb = phase(graph_a, a.times), phase(graph_b, b.times)
    # The blended clip's own schedule: blended durations, visited in the same order.
    blended = _blend_schedule(graph_a, graph_b, k)
    pc = phase(blended, times)
    ta = np.interp(pc, pa, a.times)  # the time in A at the same phase
    tb = np.interp(pc, pb, b.times)
    qa = _resample(a.qpos[index_a], a.times, ta)
    qb = _resample(b.qpos[index_b], b.times, tb)
    qpos = k * qa + (1.0 - k) * qb
    return KinematicMotion(times, qpos, *forward_kinematics(cm, qpos))


def _blend_schedule(a: PoseGraph, b: PoseGraph, k: float) -> PoseGraph:
    from dataclasses import replace

    arcs = tuple(replace(x, duration=k * x.duration + (1.0 - k) * y.duration)
                 for x, y in zip(a.arcs, b.arcs))
    return replace(a, arcs=arcs)


FLIGHT_MARGIN = 3  # frames: skip this many either side of a touch-down or take-off
G = 9.81  # m/s^2


def flight_acceleration(endpoints: np.ndarray, com: np.ndarray, cm: CreatureModel,
                        dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The COM's vertical acceleration a_z (m/s^2) per frame, and which frames are clear of
    the ground by ``FLIGHT_MARGIN`` frames on either side (there a_z can only be -g)."""
    bottom = endpoints[..., 2] - cm.radii[None, :, None]
    air = (bottom > CONTACT_TOLERANCE).all(axis=(1, 2))
    clear = air.copy()
    for s in range(1, FLIGHT_MARGIN + 1):
        clear[s:] &= air[:-s]
        clear[:-s] &= air[s:]
    az = np.zeros(len(com))
    az[1:-1] = (com[2:, 2] - 2 * com[1:-1, 2] + com[:-2, 2]) / dt**2
    clear[[0, -1]] = False
    return az, clear


def flight_gravity_error(endpoints: np.ndarray, com: np.ndarray, cm: CreatureModel,
                         dt: float) -> tuple[float, int]:
    """Mean |a_z + g| (m/s^2) of the COM over frames clear of the ground, and their count."""
    az, clear = flight_acceleration(endpoints, com, cm, dt)
    if not clear.any():
        return 0.0, 0
    return float(np.abs(az[clear] + G).mean()), int(clear.sum())


def ground_measures(endpoints: np.ndarray, cm: CreatureModel, dt: float,
                    com: np.ndarray | None = None) -> dict:
    """Penetration (m), foot slide (m) and, given the COM, the flight gravity error of one
    motion's (nframe, nlinks, 2, 3) end points."""
    radii = cm.radii[None, :, None]
    bottom = endpoints[..., 2] - radii  # (nframe, nlinks, 2): lowest point of each capsule end
    depth = np.maximum(0.0, -bottom).max(axis=(1, 2))  # (nframe,)
    allowed = cm.ground_allowed
    feet = bottom[:, allowed]  # (nframe, nfeet, 2)
    x = endpoints[..., 0][:, allowed]  # (nframe, nfeet, 2)
    on = feet < CONTACT_TOLERANCE
    stays = on[1:] & on[:-1]
    slide = float(np.sum(np.abs(np.diff(x, axis=0)) * stays))
    duration = dt * (len(endpoints) - 1)
    return {
        "penetration_max_m": round(float(depth.max()), 5),
        "penetration_mean_m": round(float(depth.mean()), 6),
        "penetrating_frames": round(float(np.mean(depth > CONTACT_TOLERANCE)), 4),
        "foot_slide_m": round(slide, 4),
        "foot_slide_mps": round(slide / duration, 4) if duration else 0.0,
        **_flight(endpoints, com, cm, dt),
    }


def _flight(endpoints, com, cm, dt) -> dict:
    if com is None:
        return {}
    error, frames = flight_gravity_error(endpoints, com, cm, dt)
    return {"flight_gravity_error_mps2": round(error, 3), "flight_frames": frames}


def compare(cm: CreatureModel, controller_blend: Trials, kinematic: KinematicMotion) -> dict:
    """Ground measures of the simulated controller blend vs the kinematic blend."""
    dt = float(kinematic.times[1] - kinematic.times[0])
    return {"controller_blend": ground_measures(controller_blend.endpoints[0], cm, dt,
                                                controller_blend.com[0]),
            "kinematic_blend": ground_measures(kinematic.endpoints, cm, dt, kinematic.com)}
