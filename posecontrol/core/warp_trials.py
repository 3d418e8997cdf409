"""Trials on MuJoCo Warp: the ``Simulator`` interface, one Warp world per controller.

MJWarp (``mujoco_warp``, on ``warp-lang``) steps many copies of one model at once, in
float32, on a CUDA GPU or on Warp's CPU device. A batch of controllers becomes a batch of
worlds; the controls for every step are uploaded once, and each step (set the controls,
``mujoco_warp.step``, record the state and sensors) is captured as a CUDA graph where a GPU
exists, so the host only launches the graph once per step. The output has the layout of
``mujoco.rollout``'s, so the trial analysis is the reference simulator's own.

float32 is not C MuJoCo's float64, and contacts that sit at the edge of touching (a foot
resting flat on the ground) open and close differently, so trajectories part over time:
this backend ranks candidates in a search, and the result is always re-simulated on the CPU
reference (``problem.Problem``). The gait checks (``run_variants``) run there too.

Needs the extras (``requirements-extras.txt``); without them this module still imports and
``WarpSimulator`` raises ImportError saying what to install.
"""

from __future__ import annotations

import functools

import numpy as np

from .creature import CreatureModel
from .trials import Simulator, Trials, _collect_warnings

try:
    import mujoco_warp as mjw
    import warp as wp
except ImportError as exc:  # the module still imports: the core's never need the extras
    mjw = wp = None
    MISSING = (f"the warp backend needs the packages mujoco-warp and warp-lang ({exc}); "
               f"install them with 'pip install -r requirements-extras.txt' "
               f"(make venv-extras)")
else:
    MISSING = None
    # Warp's greeting and its "Module ... load" lines go to stdout, whose last line is the
    # command's JSON summary; warnings still reach stderr.
    wp.config.log_level = wp.LOG_WARNING


def capacity_overflow() -> int:
    """The overflow bits that mean a world's physics is wrong: contacts or constraint rows
    dropped for want of room. The solver's iteration limits are no error: float32 never
    meets C MuJoCo's 1e-8 tolerance, so the solver runs its full iterations, as C MuJoCo's
    does on a hard step."""
    bits = mjw.OverflowType
    return int(bits.ALL & ~(bits.ITERATIONS | bits.LS_ITERATIONS))


@functools.cache
def _kernels():
    """The kernels of the step loop, defined once warp is known to be there."""

    @wp.kernel
    def set_ctrl(schedule: wp.array3d(dtype=wp.float32), step: wp.array(dtype=wp.int32),
                 ctrl: wp.array2d(dtype=wp.float32)):
        world, actuator = wp.tid()
        ctrl[world, actuator] = schedule[world, step[0], actuator]

    @wp.kernel
    def record(step: wp.array(dtype=wp.int32), qpos: wp.array2d(dtype=wp.float32),
               qvel: wp.array2d(dtype=wp.float32), sensordata: wp.array2d(dtype=wp.float32),
               qpos_out: wp.array3d(dtype=wp.float32), qvel_out: wp.array3d(dtype=wp.float32),
               sensor_out: wp.array3d(dtype=wp.float32)):
        world = wp.tid()
        k = step[0]
        for i in range(qpos.shape[1]):
            qpos_out[world, k, i] = qpos[world, i]
        for i in range(qvel.shape[1]):
            qvel_out[world, k, i] = qvel[world, i]
        for i in range(sensordata.shape[1]):
            sensor_out[world, k, i] = sensordata[world, i]

    @wp.kernel
    def advance(step: wp.array(dtype=wp.int32)):
        step[0] = step[0] + 1

    return set_ctrl, record, advance


def default_device() -> str:
    """The first CUDA GPU when Warp sees one, else Warp's CPU device."""
    wp.init()
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def contact_capacity(model) -> tuple[int, int]:
    """(contacts, constraint rows) one world can need: a capsule on a plane touches it at
    two points at most, each a pyramid of 2 (condim - 1) rows (one row if frictionless),
    and each limited joint adds a row; sized so that no world can overflow."""
    colliding = int(np.count_nonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0)))
    contacts = 2 * colliding
    per_contact = max(1, 2 * (int(model.geom_condim.max()) - 1))
    rows = contacts * per_contact + int(model.jnt_limited.sum())
    return contacts, rows


class _Worlds:
    """One batch shape's device buffers: the worlds, their controls, their records, and the
    captured step."""

    def __init__(self, wmodel, model, nworld: int, nstep: int, device):
        self.nworld, self.nstep = nworld, nstep
        nconmax, njmax = contact_capacity(model)
        self.data = mjw.make_data(model, nworld=nworld, nconmax=nconmax, njmax=njmax)
        self.schedule = wp.zeros((nworld, nstep, model.nu), dtype=wp.float32)
        self.step = wp.zeros(1, dtype=wp.int32)
        self.qpos = wp.zeros((nworld, nstep, model.nq), dtype=wp.float32)
        self.qvel = wp.zeros((nworld, nstep, model.nv), dtype=wp.float32)
        self.sensordata = wp.zeros((nworld, nstep, model.nsensordata), dtype=wp.float32)
        self._wmodel, self._model = wmodel, model
        self.graph = None
        if device.is_cuda:
            self.one_step()  # compiles every kernel: nothing may compile inside a capture
            with wp.ScopedCapture(device) as capture:
                self.one_step()
            self.graph = capture.graph

    def one_step(self) -> None:
        d, m = self.data, self._model
        set_ctrl, record, advance = _kernels()
        wp.launch(set_ctrl, dim=(self.nworld, m.nu), inputs=[self.schedule, self.step],
                  outputs=[d.ctrl])
        mjw.step(self._wmodel, d)
        # The state after step k and the sensors step k evaluated before it moved, as
        # mujoco.rollout lays them out.
        wp.launch(record, dim=self.nworld, inputs=[self.step, d.qpos, d.qvel, d.sensordata],
                  outputs=[self.qpos, self.qvel, self.sensordata])
        wp.launch(advance, dim=1, inputs=[self.step])


class WarpSimulator(Simulator):
    """``Simulator`` whose ``run`` steps the batch on MuJoCo Warp.

    ``run_variants`` (the gait checks, other timesteps) stays on the C MuJoCo reference.
    ``device`` is a Warp device name ("cuda:0", "cpu"); by default the GPU when there is one.
    """

    backend = "warp"

    def __init__(self, creature_model: CreatureModel, *, threads: int | None = None,
                 initial_state: np.ndarray | None = None, device: str | None = None):
        if MISSING is not None:
            raise ImportError(MISSING)
        super().__init__(creature_model, threads=threads, initial_state=initial_state)
        self.device = wp.get_device(device or default_device())
        with wp.ScopedDevice(self.device):
            self._wmodel = mjw.put_model(self.model)
        self._worlds: _Worlds | None = None

    @property
    def device_name(self) -> str:
        """The Warp device, for people: "cpu" or "cuda:0 (NVIDIA H100 80GB HBM3)"."""
        d = self.device
        return f"{d.alias} ({d.name})" if d.is_cuda else d.alias

    def _worlds_for(self, nworld: int, nstep: int) -> _Worlds:
        w = self._worlds
        if w is None or (w.nworld, w.nstep) != (nworld, nstep):
            self._worlds = None  # one shape at a time, as the reference's scratch buffers
            self._worlds = _Worlds(self._wmodel, self.model, nworld, nstep, self.device)
        return self._worlds

    def run(self, ctrl: np.ndarray, initial_state: np.ndarray | None = None, *,
            scratch: bool = False) -> Trials:
        ctrl, init = self._checked(ctrl, initial_state)
        nbatch, nstep, _ = ctrl.shape
        starts = np.ascontiguousarray(np.broadcast_to(init, (nbatch, self.cm.nstate)))
        # The first step is C MuJoCo's: a start rests its lowest point exactly on z = 0,
        # where float64 rounding decides which links touch in that step (the walker's none,
        # Luxo's one end of its base). A float32 copy of the start decides otherwise and
        # parts from the reference by 0.2 mm at once, centimetres over a gait; one step
        # later every link is clearly on or off the ground.
        mark = _collect_warnings()
        first, first_sensors = self._pool.rollout([self.model], self._datas, starts,
                                                  ctrl[:, :1])
        self._warned(mark)
        state = np.empty((nbatch, nstep, self.cm.nstate))
        sensordata = np.empty((nbatch, nstep, self.model.nsensordata))
        state[:, :1], sensordata[:, :1] = first, first_sensors
        if nstep > 1:
            self._run_worlds(first[:, 0], ctrl[:, 1:], state[:, 1:], sensordata[:, 1:])
        self.trials_run += nbatch
        self.steps_run += nbatch * nstep
        return self._collect(init, ctrl, state, sensordata, self.dt)

    def _run_worlds(self, starts: np.ndarray, ctrl: np.ndarray, state: np.ndarray,
                    sensordata: np.ndarray) -> None:
        """Step one world per row of ``ctrl`` from ``starts``; fill ``state`` and
        ``sensordata`` (nbatch, nstep, ...) as ``mujoco.rollout`` would."""
        nbatch, nstep, _ = ctrl.shape
        with wp.ScopedDevice(self.device):
            w = self._worlds_for(nbatch, nstep)
            mjw.reset_data(self._wmodel, w.data)
            w.data.qpos.assign(starts[:, self.cm.qpos_slice].astype(np.float32))
            w.data.qvel.assign(starts[:, self.cm.qvel_slice].astype(np.float32))
            w.schedule.assign(ctrl.astype(np.float32))
            w.step.zero_()
            for _ in range(nstep):
                if w.graph is not None:
                    wp.capture_launch(w.graph)
                else:
                    w.one_step()
            overflow = w.data.overflow.numpy() & capacity_overflow()
            if overflow.any():
                raise RuntimeError(
                    f"MuJoCo Warp ran out of contact or constraint capacity in "
                    f"{np.count_nonzero(overflow)} of {nbatch} worlds "
                    f"({mjw.OverflowType(int(np.bitwise_or.reduce(overflow))).name})")
            qpos, qvel = w.qpos.numpy(), w.qvel.numpy()
            sensordata[:] = w.sensordata.numpy()
        # FULLPHYSICS states as rollout gives them: the clock in float64, added up step by
        # step as C MuJoCo does (a float32 clock drifts by steps over a long horizon, and
        # MJWarp never resets a blown-up world, whose NaN the speed check catches), qpos and
        # qvel from the worlds, the rest (no activations, mocap or plugins) from the start.
        state[:] = starts[:, None, :]
        clock = np.full((nbatch, nstep + 1), self.dt)
        clock[:, 0] = starts[:, 0]
        state[..., 0] = np.cumsum(clock, axis=1)[:, 1:]  # C's time += dt, step by step
        state[..., self.cm.qpos_slice] = qpos
        state[..., self.cm.qvel_slice] = qvel
