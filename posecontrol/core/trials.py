"""Trials: simulate many controllers at once with ``mujoco.rollout``.

Timed transitions make the desired pose a function of time alone, so a controller is an
open-loop control sequence and a batch of them runs in MuJoCo's C++ threads without the
GIL. Shapes follow ``mujoco.rollout``: (nbatch, nframe, ...).

Frame k is the creature at time k * dt: frame 0 is the initial state, frame k the state after
k steps, and ctrl[k] the desired pose during the step that starts there.
"""

from __future__ import annotations

import os
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from . import cost
from .creature import CreatureModel
from .graph import PoseGraph

# m: a capsule this close to the ground is touching it. The stiff contact (mjcf.py) holds
# a resting link within 0.2 mm of z = 0, so 2 mm is touching, while a foot swinging 4 mm
# above the ground is not planted.
CONTACT_TOLERANCE = 0.002
GOT_UP_S = 0.5  # s: a creature that starts down has got up once it stays up this long
DIVERGED_SPEED = 200.0  # m/s or rad/s: no creature moves this fast unless the solver blew up
MAX_WARNINGS = 20  # MuJoCo warnings a simulator keeps (the first ones; all are counted)


class MujocoWarnings:
    """MuJoCo's warnings ("Nan, Inf or huge value in QACC ... Time = 1.2340."), collected.

    MuJoCo's default handler prints them and appends them to MUJOCO_LOG.TXT in the working
    directory; this one, installed for the whole process, keeps them in memory so that each
    ``Simulator`` can hand the ones its rollouts raised to the summary. Rollout threads call
    it without the GIL held by us, hence the lock. Two simulators running at the same time
    in one process may see each other's warnings.
    """

    def __init__(self, keep: int = 1_000):
        self._lock = threading.Lock()
        self._recent: deque[str] = deque(maxlen=keep)
        self.count = 0

    def __call__(self, message: str) -> None:
        with self._lock:
            self._recent.append(str(message).strip())
            self.count += 1

    def since(self, mark: int) -> list[str]:
        """The warnings raised after ``count`` was ``mark`` (those still kept)."""
        with self._lock:
            new = min(self.count - mark, len(self._recent))
            return list(self._recent)[len(self._recent) - new:] if new > 0 else []


WARNINGS = MujocoWarnings()


def _collect_warnings() -> int:
    """Make ``WARNINGS`` MuJoCo's handler and return its count. Installed before every
    rollout, not once: another copy of this module (Blender's installed extension beside a
    checkout) installs its own."""
    mujoco.set_mju_user_warning(WARNINGS)
    return WARNINGS.count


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
    # (nbatch,) bool: NaN, reset by MuJoCo's instability guard, or absurd speed
    diverged: np.ndarray
    energy: np.ndarray  # (nbatch,) J: actuator work, sum of |torque * joint speed| dt
    clock: np.ndarray | None = None  # (nbatch, nframe) s, MuJoCo's time: it jumps on a reset
    down: np.ndarray | None = None  # (nbatch, nframe) bool: the fall rules say it is down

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
            keep = name == "times" or value is None
            fields[name] = value if keep else value[index : index + 1]
        return Trials(**fields)


def broken_fall_rules(creature, pitch: np.ndarray, forbidden_contact: np.ndarray,
                      root_height: np.ndarray) -> dict[str, np.ndarray]:
    """(nbatch, nframe) bool per fall rule of ``creature`` that is on, by name ("contact",
    "turn", "pitch", "height", in that order): the frames in which it says the creature is
    down. ``pitch`` is the root's (unwrapped) pitch, rad; ``forbidden_contact`` (nbatch,
    nframe, nlinks) the links on the ground that may not touch it; ``root_height`` the
    root's head, m."""
    broken = {"contact": forbidden_contact.any(axis=-1)}
    if creature.fall_turn is not None:
        # From the start pitch, unwrapped: a cartwheel turns 2 pi and ends upright.
        broken["turn"] = np.abs(pitch - pitch[:, :1]) > creature.fall_turn
    if creature.fall_pitch is not None:
        # An orientation: a root that flipped all the way round is upright again (the turn
        # rule is what calls the flip a fall).
        broken["pitch"] = np.abs(np.remainder(pitch + np.pi, 2.0 * np.pi) - np.pi) > (
            creature.fall_pitch)
    if creature.fall_height is not None:
        broken["height"] = root_height < creature.fall_height
    return broken


def fallen_frames(creature, pitch: np.ndarray, forbidden_contact: np.ndarray,
                  root_height: np.ndarray) -> np.ndarray:
    """(nbatch, nframe) bool: the frames in which any of the creature's fall rules says it
    is down (``broken_fall_rules``, the same arguments)."""
    rules = iter(broken_fall_rules(creature, pitch, forbidden_contact, root_height).values())
    fallen = next(rules)  # the contact rule's own array, fresh: safe to OR into
    for broken in rules:
        fallen |= broken
    return fallen


def fall_cause(creature, trials: Trials, index: int = 0) -> str | None:
    """Which of ``creature``'s fall rules trial ``index`` broke where it fell, for a person:
    "body touched the ground (only tail may)", "the root turned more than 90° from its
    start"; None where it did not fall or diverged (``diagnose_divergence`` says why)
    or where none of these rules holds there (the trials were judged by other rules).
    ``creature`` is the one the trials were judged by (a problem's, whose rules an objective
    may have changed). A rig whose resting contacts are not what its animator thinks (a tail
    that rests on the ground, a foot that does not) falls on its first step: the cause says
    which link to look at, and which rule to edit."""
    if not trials.fell[index] or trials.diverged[index]:
        return None
    frame = min(int(trials.fall_frame[index]), len(trials.times) - 1)
    one = slice(index, index + 1)
    allowed = creature.ground_allowed
    forbidden = trials.touching[one] & ~allowed
    root = [link.parent for link in creature.links].index(None)
    broken = broken_fall_rules(creature, trials.qpos[one, :, 2], forbidden,
                               trials.endpoints[one, :, root, 0, 2])
    rule = next((rule for rule, down in broken.items() if down[0, frame]), None)
    # The first frame down is the first past a limit: "more than" the limit says it all.
    if rule == "contact":
        names = [link.name for link in creature.links]
        touching = [n for n, on in zip(names, forbidden[0, frame], strict=True) if on]
        may = [n for n, ok in zip(names, allowed, strict=True) if ok]
        return (f"{', '.join(touching)} touched the ground "
                f"({'only ' + ', '.join(may) + ' may' if may else 'no link may'})")
    if rule == "turn":
        return f"the root turned more than {_degrees(creature.fall_turn)} from its start"
    if rule == "pitch":
        return f"the root tilted more than {_degrees(creature.fall_pitch)}"
    if rule == "height":
        return f"the root's head dropped below {creature.fall_height:g} m"
    return None  # judged by other rules than ``creature``'s


def _degrees(rad: float) -> str:
    """90°, 69°; a limit under a degree with its figures (0.057°), not as 0°."""
    deg = float(np.degrees(rad))
    return f"{deg:.0f}°" if deg >= 1.0 else f"{deg:.2g}°"


def first_fall(fallen: np.ndarray, hold_frames: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(fell, fall_frame) per trial from (nbatch, nframe) fallen frames.

    A trial that starts down (lying, for a recovery) has not fallen for lying there: it
    has got up once it stays up for ``hold_frames`` frames, and falls when it goes down
    again after that; one that never gets up has fallen from the start. The hold keeps a
    get-up that passes upright for a moment, then crouches low on its way up, from counting
    as a fall, and it must fit inside the trial: a creature flung upright in the last moments
    of the horizon has not shown that it stays up (search found such throws when the hold
    could run past the end). ``fall_frame`` is nframe for a trial that did not fall.
    """
    nbatch, nframe = fallen.shape
    counted = fallen
    if fallen[:, 0].any():
        down_so_far = np.zeros((nbatch, nframe + 1), dtype=np.int32)
        np.cumsum(fallen, axis=1, out=down_so_far[:, 1:])
        frames = np.arange(nframe)
        hold = min(max(1, hold_frames), nframe)
        starts = frames[: nframe - hold + 1]
        stays_up = np.zeros((nbatch, nframe), dtype=bool)
        stays_up[:, starts] = down_so_far[:, starts + hold] == down_so_far[:, starts]
        up_frame = np.where(stays_up.any(axis=1), np.argmax(stays_up, axis=1), nframe)
        counted = fallen & (frames[None, :] >= up_frame[:, None])
        counted[up_frame == nframe, 0] = True
    fell = counted.any(axis=1)
    fall_frame = np.where(fell, np.argmax(counted, axis=1), nframe)
    return fell, fall_frame


def default_threads() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else
               (os.cpu_count() or 1))


class Simulator:
    """Runs batches of pose-control graphs on one creature; owns a persistent thread pool."""

    backend = "mujoco"

    def __init__(self, creature_model: CreatureModel, *, threads: int | None = None,
                 initial_state: np.ndarray | None = None):
        self.cm = creature_model
        self.model = creature_model.model
        if threads is not None and (isinstance(threads, bool) or threads < 1
                                    or not isinstance(threads, (int, np.integer))):
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        self.threads = threads or default_threads()
        self.initial_state = (
            creature_model.initial_state() if initial_state is None else np.asarray(initial_state)
        )
        self._pool = rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
        self._datas = [mujoco.MjData(self.model) for _ in range(max(1, self.threads))]
        self._buffers: dict = {}
        self.trials_run = 0
        self.steps_run = 0
        self.warnings: list[str] = []  # MuJoCo's, the first MAX_WARNINGS of this simulator's
        self.warning_count = 0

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
        cost.check_rollout(self.cm, len(graphs), nstep, dt)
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

    def _checked(self, ctrl: np.ndarray, initial_state: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``ctrl`` as contiguous float64 (nbatch, nstep, nu) and the start state(s), once
        the cost of simulating them has been checked; shared by every backend's ``run``."""
        ctrl = np.ascontiguousarray(ctrl, dtype=np.float64)
        if ctrl.ndim != 3 or ctrl.shape[2] != self.model.nu:
            raise ValueError(f"ctrl must be (nbatch, nstep, {self.model.nu}), got {ctrl.shape}")
        init = self.initial_state if initial_state is None else np.asarray(initial_state)
        cost.check_rollout(self.cm, ctrl.shape[0], ctrl.shape[1], self.dt)
        return ctrl, init

    def run(self, ctrl: np.ndarray, initial_state: np.ndarray | None = None, *,
            scratch: bool = False) -> Trials:
        """Simulate each row of ``ctrl`` from the initial state (one for all, or one per row).

        With ``scratch=True`` the outputs live in buffers this simulator reuses for the next
        scratch run of the same shape (fresh pages cost as much as the trial analysis):
        for callers that only score the trials, such as search.
        """
        ctrl, init = self._checked(ctrl, initial_state)
        nbatch, nstep, _ = ctrl.shape
        buffers = self._scratch(nbatch, nstep) if scratch else {}
        mark = _collect_warnings()
        state, sensordata = self._pool.rollout(
            [self.model], self._datas, init if init.ndim == 2 else init[None, :], ctrl,
            state=buffers.get("state"), sensordata=buffers.get("sensordata"),
        )
        self._warned(mark)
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
        cost.check_rollout(self.cm, ctrl.shape[0], ctrl.shape[1], self.dt)
        mark = _collect_warnings()
        state, sensordata = self._pool.rollout(list(models), self._datas, init[None, :], ctrl)
        self._warned(mark)
        self.trials_run += len(models)
        self.steps_run += ctrl.shape[0] * ctrl.shape[1]
        return [
            self._collect(init, ctrl[i : i + 1], state[i : i + 1], sensordata[i : i + 1],
                          float(model.opt.timestep))
            for i, model in enumerate(models)
        ]

    def _warned(self, mark: int) -> None:
        new = WARNINGS.since(mark)
        self.warning_count += WARNINGS.count - mark
        self.warnings += new[: MAX_WARNINGS - len(self.warnings)]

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
            fallen = fallen_frames(cm.creature, qpos[..., 2], touching & ~cm.ground_allowed,
                                   endpoints[..., cm.root_index, 0, 2])
        fell, fall_frame = first_fall(fallen, round(GOT_UP_S / dt))
        fell |= diverged
        fall_frame[diverged] = 0

        joint_speed = qvel[..., 3:]
        power = torque * joint_speed
        np.abs(power, out=power)
        energy = power.sum(axis=(1, 2)) * dt
        energy[diverged] = 0.0

        return Trials(times=times, qpos=qpos, qvel=qvel, ctrl=ctrl, endpoints=endpoints,
                      com=com, torque=torque, touching=touching, fell=fell,
                      fall_frame=fall_frame, diverged=diverged, energy=energy,
                      clock=states[..., 0], down=fallen)


def diagnose_divergence(trials: Trials, creature_model: CreatureModel,
                        index: int = 0) -> dict | None:
    """Where trial ``index`` blew up and the likely cause, as plain data; None if it did not.

    The cause is the first thing to go wrong, in frame order: a desired angle that is not
    a number (an actuator), a joint or root coordinate that is NaN or moves faster than
    ``DIVERGED_SPEED``, or MuJoCo resetting the state after unstable accelerations (it
    puts every coordinate back at the model's reference and every speed to zero). ``what``
    names it for a person: "joint shin_l speed 1.2e+05 rad/s".
    """
    if not trials.diverged[index]:
        return None
    m = creature_model.model
    dof_names = [m.joint(int(m.dof_jntid[i])).name for i in range(m.nv)]
    actuator_names = [m.actuator(i).name for i in range(m.nu)]
    root = creature_model.creature.root.name
    times = trials.times
    qpos, qvel, ctrl = trials.qpos[index], trials.qvel[index], trials.ctrl[index]
    with np.errstate(invalid="ignore"):
        bad_ctrl = ~np.isfinite(ctrl)
        speed = np.where(np.isfinite(qvel), np.abs(qvel), np.inf)
        speed = np.where(np.isfinite(qpos), speed, np.inf)  # qpos and qvel share indices
        wild = speed >= DIVERGED_SPEED
    reset = np.zeros(len(times), dtype=bool)
    if trials.clock is not None:
        clock = trials.clock[index]
        reset = ~(np.abs(clock - (clock[0] + times)) < 0.5 * (times[1] - times[0]))
    candidates = {
        "ctrl": np.flatnonzero(bad_ctrl.any(axis=1)),
        "speed": np.flatnonzero(wild.any(axis=1)),
        "reset": np.flatnonzero(reset),
    }
    firsts = {kind: int(frames[0]) for kind, frames in candidates.items() if frames.size}
    stiff_name, stiffness = stiffest_actuator(creature_model)
    stiff = {"stiffest_actuator": stiff_name, "kp_dt2_over_inertia": round(stiffness, 3)}
    if not firsts:
        return {"at_s": None, "frame": None, "kind": "unknown", "joint": stiff_name,
                "value": None, **stiff,
                "what": f"unknown; the stiffest actuator is {stiff_name} "
                        f"(kp dt^2 / inertia {stiffness:.3g})"}
    kind = min(firsts, key=lambda k: (firsts[k], ("ctrl", "speed", "reset").index(k)))
    frame = firsts[kind]

    def label(dof: int) -> str:
        name = dof_names[dof]
        if name == "root_pitch":
            return f"root {root} pitch"
        if name in ("root_x", "root_z"):
            return f"root {root} {name[-1]}"
        return f"joint {name}"

    def unit(dof: int) -> str:
        return "m/s" if dof_names[dof] in ("root_x", "root_z") else "rad/s"

    if kind == "ctrl":
        actuator = int(np.flatnonzero(bad_ctrl[frame])[0])
        joint, value = actuator_names[actuator], None
        what = f"actuator {joint} desired angle {ctrl[frame, actuator]}"
    elif kind == "speed":
        dof = int(np.argmax(speed[frame]))
        joint = dof_names[dof]
        raw = float(qvel[frame, dof])
        value = raw if np.isfinite(raw) and np.isfinite(qpos[frame, dof]) else None
        what = (f"{label(dof)} speed {abs(raw):.3g} {unit(dof)}" if value is not None
                else f"{label(dof)} is NaN")
    else:
        # The step before this frame blew up and MuJoCo started over; its speeds were still
        # sane, so the likely cause is a gain too stiff for its joint's inertia.
        frame = max(frame - 1, 0)
        joint, value = stiff_name, None
        what = (f"MuJoCo reset the simulation after unstable accelerations; the stiffest "
                f"actuator is {stiff_name} (kp dt^2 / inertia {stiffness:.3g}, stable "
                f"below about {STABLE_STIFFNESS:g})")
    return {"at_s": round(float(times[frame]), 4), "frame": frame, "kind": kind,
            "joint": joint, "value": value, **stiff, "what": what}


STABLE_STIFFNESS = 1.0  # kp dt^2 / inertia: above about this, explicit PD springs blow up


def stiffest_actuator(creature_model: CreatureModel) -> tuple[str, float]:
    """The actuator whose kp is largest for its joint's inertia, and kp dt^2 / inertia.

    MuJoCo's implicitfast integrator takes the damping kv implicitly but the spring kp
    explicitly, which is stable only while kp dt^2 is small against the joint's inertia
    (its diagonal of the mass matrix at rest, rotor armature included).
    """
    m = creature_model.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    dense = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, dense)
    inertia = np.diag(dense)
    ratios = []
    for i in range(m.nu):
        dof = m.jnt_dofadr[m.actuator_trnid[i, 0]]
        ratios.append(m.actuator_gainprm[i, 0] * m.opt.timestep**2 / max(inertia[dof], 1e-12))
    best = int(np.argmax(ratios))
    return m.actuator(best).name, float(ratios[best])
