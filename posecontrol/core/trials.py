"""Trials: simulate many controllers at once with ``mujoco.rollout``.

Timed transitions make the desired pose a function of time alone, so a controller is an
open-loop control sequence and a batch of them runs in MuJoCo's C++ threads without the
GIL. Shapes follow ``mujoco.rollout``: (nbatch, nframe, ...).

Frame k is the creature at time k * dt: frame 0 is the initial state, frame k the state after
k steps, and ctrl[k] the desired pose during the step that starts there.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from .creature import CreatureModel
from .graph import PoseGraph

CONTACT_TOLERANCE = 0.005  # m: a capsule this close to the ground is touching it
DIVERGED_SPEED = 200.0  # m/s or rad/s: no creature moves this fast unless the solver blew up


@dataclass
class Trials:
    """Outcomes of a batch of trials; every array is (nbatch, nframe, ...) or (nbatch,)."""

    times: np.ndarray  # (nframe,) s
    qpos: np.ndarray  # (nbatch, nframe, nq): root x, z, pitch, then joints
    qvel: np.ndarray  # (nbatch, nframe, nv)
    ctrl: np.ndarray  # (nbatch, nframe, nu) desired joint angles, rad
    endpoints: np.ndarray  # (nbatch, nframe, nlinks, 2, 3) head/tail positions, m
    com: np.ndarray  # (nbatch, nframe, 3) centre of mass, m
    torque: np.ndarray  # (nbatch, nframe, nu) actuator torque, N m
    touching: np.ndarray  # (nbatch, nframe, nlinks) bool: link on the ground
    fell: np.ndarray  # (nbatch,) bool
    fall_frame: np.ndarray  # (nbatch,) first frame of the fall; nframe when it did not fall
    diverged: np.ndarray  # (nbatch,) bool: NaN, reset by MuJoCo's instability guard, or absurd speed
    energy: np.ndarray  # (nbatch,) J: actuator work, sum of |torque * joint speed| dt

    def __len__(self) -> int:
        return self.qpos.shape[0]

    @property
    def root(self) -> np.ndarray:
        """(nbatch, nframe, 3): root x (m), z (m), pitch (rad)."""
        return self.qpos[..., :3]

    @property
    def joints(self) -> np.ndarray:
        return self.qpos[..., 3:]

    def take(self, index: int) -> Trials:
        """One trial, still with a batch axis of one."""
        fields = {}
        for name, value in vars(self).items():
            fields[name] = value if name == "times" else value[index : index + 1]
        return Trials(**fields)


def default_threads() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else
               (os.cpu_count() or 1))


class Simulator:
    """Runs batches of pose-control graphs on one creature; owns a persistent thread pool."""

    def __init__(self, creature_model: CreatureModel, *, threads: int | None = None,
                 initial_state: np.ndarray | None = None):
        self.cm = creature_model
        self.model = creature_model.model
        self.threads = threads or default_threads()
        self.initial_state = (
            creature_model.initial_state() if initial_state is None else np.asarray(initial_state)
        )
        self._pool = rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
        self._datas = [mujoco.MjData(self.model) for _ in range(max(1, self.threads))]
        self._buffers: dict = {}
        self.trials_run = 0
        self.steps_run = 0

    def close(self) -> None:
        self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def dt(self) -> float:
        return float(self.model.opt.timestep)

    def frame_count(self, horizon: float) -> int:
        """Frames from t = 0 to ``horizon`` inclusive, one simulation step apart."""
        return int(round(horizon / self.dt)) + 1

    def controls(self, graphs: Sequence[PoseGraph], horizon: float,
                 dt: float | None = None) -> np.ndarray:
        """(nbatch, nframe, nu) desired angles for each step, from each graph's schedule."""
        dt = dt or self.dt
        nstep = int(round(horizon / dt)) + 1
        times = np.arange(nstep) * dt
        ranges = self.cm.creature.joint_ranges
        out = np.empty((len(graphs), nstep, self.model.nu))
        for i, graph in enumerate(graphs):
            if graph.joints != self.cm.creature.joint_names:
                raise ValueError(
                    f"graph joints {list(graph.joints)} do not match creature "
                    f"{self.cm.creature.name!r} joints {list(self.cm.creature.joint_names)}"
                )
            out[i] = np.clip(graph.targets(times), ranges[:, 0], ranges[:, 1])
        return out

    def run_graphs(self, graphs: Sequence[PoseGraph], horizon: float) -> Trials:
        return self.run(self.controls(graphs, horizon))

    def run(self, ctrl: np.ndarray, initial_state: np.ndarray | None = None, *,
            scratch: bool = False) -> Trials:
        """Simulate each row of ``ctrl`` from the initial state (one for all, or one per row).

        With ``scratch=True`` the outputs live in buffers this simulator reuses for the next
        scratch run of the same shape (fresh pages cost as much as the trial analysis):
        for callers that only score the trials, such as search.
        """
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        if ctrl.ndim != 3 or ctrl.shape[2] != self.model.nu:
            raise ValueError(f"ctrl must be (nbatch, nstep, {self.model.nu}), got {ctrl.shape}")
        nbatch, nstep, _ = ctrl.shape
        init = self.initial_state if initial_state is None else np.asarray(initial_state)
        buffers = self._scratch(nbatch, nstep) if scratch else {}
        state, sensordata = self._pool.rollout(
            [self.model], self._datas, init if init.ndim == 2 else init[None, :], ctrl,
            state=buffers.get("state"), sensordata=buffers.get("sensordata"),
        )
        self.trials_run += nbatch
        self.steps_run += nbatch * nstep
        return self._collect(init, ctrl, state, sensordata, self.dt, buffers.get("frames"))

    def _scratch(self, nbatch: int, nstep: int) -> dict:
        key = (nbatch, nstep)
        if key not in self._buffers:
            self._buffers.clear()  # one shape at a time: search batches repeat their shape
            nstate, nsensor = self.cm.nstate, self.model.nsensordata
            self._buffers[key] = {
                "state": np.empty((nbatch, nstep, nstate)),
                "sensordata": np.empty((nbatch, nstep, nsensor)),
                "frames": np.empty((nbatch, nstep, nstate)),
            }
        return self._buffers[key]

    def run_variants(self, models: Sequence[mujoco.MjModel], ctrl: np.ndarray) -> list[Trials]:
        """One trial per model (same creature, e.g. another timestep), in one rollout call.

        Each model's dt applies to its own row of ``ctrl``; all rows have the same length.
        """
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        init = self.initial_state
        state, sensordata = self._pool.rollout(list(models), self._datas, init[None, :], ctrl)
        self.trials_run += len(models)
        self.steps_run += ctrl.shape[0] * ctrl.shape[1]
        return [
            self._collect(init, ctrl[i : i + 1], state[i : i + 1], sensordata[i : i + 1],
                          float(model.opt.timestep))
            for i, model in enumerate(models)
        ]

    def _collect(self, init, ctrl, state, sensordata, dt, frames=None) -> Trials:
        cm = self.cm
        nbatch, nframe, _ = ctrl.shape
        # One frame per step: frame k's state is the one step k starts from, which is also
        # where rollout evaluated that step's sensors. The state after the last step is
        # dropped, so every frame has sensors of its own.
        states = np.empty_like(state) if frames is None else frames
        states[:, 0] = init
        states[:, 1:] = state[:, :-1]
        sensors = sensordata
        times = np.arange(nframe) * dt
        qpos = states[..., cm.qpos_slice]
        qvel = states[..., cm.qvel_slice]

        # Basic slices and reshapes only: views into rollout's buffer, no copies.
        endpoints = sensors[..., cm.endpoint_block].reshape(nbatch, nframe, -1, 2, 3)
        com = sensors[..., cm.com_block]
        torque = sensors[..., cm.torque_block]

        clock_ok = np.all(np.abs(states[..., 0] - (states[:, :1, 0] + times)) < 0.5 * dt,
                          axis=1)
        with np.errstate(invalid="ignore"):
            # NaN fails every comparison, and a NaN anywhere reaches qvel within a step.
            # Every 4th frame is enough: a blow-up lasts, and NaN never goes away.
            calm = np.all(np.abs(qvel[:, ::4]) < DIVERGED_SPEED, axis=(1, 2))
        diverged = ~(clock_ok & calm)

        with np.errstate(invalid="ignore"):
            # The lower end of each capsule; np.minimum of two views is far cheaper than a
            # reduction over a strided axis of two.
            lowest = np.minimum(endpoints[..., 0, 2], endpoints[..., 1, 2]) - cm.radii
            touching = lowest < CONTACT_TOLERANCE
            forbidden = touching & ~cm.ground_allowed
            fallen = forbidden.any(axis=-1)
            creature = cm.creature
            if creature.fall_pitch is not None:
                fallen |= np.abs(qpos[..., 2]) > creature.fall_pitch
            if creature.fall_height is not None:
                fallen |= endpoints[..., cm.root_index, 0, 2] < creature.fall_height
        fallen |= diverged[:, None]
        fell = fallen.any(axis=1)
        fall_frame = np.where(fell, np.argmax(fallen, axis=1), nframe)

        joint_speed = qvel[..., 3:]
        power = torque * joint_speed
        np.abs(power, out=power)
        energy = power.sum(axis=(1, 2)) * dt
        energy[diverged] = 0.0

        return Trials(times=times, qpos=qpos, qvel=qvel, ctrl=ctrl, endpoints=endpoints,
                      com=com, torque=torque, touching=touching, fell=fell,
                      fall_frame=fall_frame, diverged=diverged, energy=energy)
