"""Bake a simulated motion to keyframes, the way Blender's own action tools do: joint angles
and root motion at the scene's frame rate into a new action, keyed in each bone's own
rotation mode; the action it replaces is stashed on a muted NLA track (as the Action
Editor's Stash does). Options: a start frame, the scene's frame range set to the bake, and a
gait baked as a cycle (its last whole period, repeated by Cycles F-modifiers).

The simulation runs at the creature's timestep; frame i of the bake is the trajectory at
t = i / fps, linearly interpolated between the two simulation frames around it (exact when
the frame time lands on a simulation frame, e.g. 25 fps at 2 ms). Keys are written in bulk
(``keyframe_points.add`` + ``foreach_set``): 2 ms for a 6-bone, 300-frame bake instead of
36-62 ms with ``keyframe_insert``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.props import BoolProperty, IntProperty
from bpy_extras import anim_utils

from ..core.graph import GraphError, cycle_order
from .poselib import channelbag, new_channelbag, new_fcurve, unique_action_name
from .rig import Rig

STASH_TRACK = "[Action Stash]"  # Blender's name for the tracks its Stash makes


class BakeSettings:
    """How results are baked (assembled into ``ob.posecontrol`` in ``props``)."""

    use_start_frame: BoolProperty(name="Start Frame", description="Bake from this frame "
                                  "instead of the scene's start frame")
    start_frame: IntProperty(name="Start Frame", default=1,
                             description="The frame the baked motion starts on")
    use_cycle: BoolProperty(name="Bake as Cycle", description="Bake one period of a cyclic "
                            "gait (its last whole one, after the start-up) and repeat it with "
                            "Cycles F-modifiers; the root keeps walking (Repeat with Offset)")
    set_frame_range: BoolProperty(name="Set Frame Range", description="Set the scene's frame "
                                  "range to the bake (else the end is only extended)")


def draw_settings(layout, settings) -> None:
    """The bake options, for the panel that holds the Synthesize button."""
    col = layout.column(heading="Bake")
    row = col.row(align=True)
    row.prop(settings, "use_start_frame", text="")
    sub = row.row(align=True)
    sub.active = settings.use_start_frame
    sub.prop(settings, "start_frame")
    col.prop(settings, "use_cycle")
    col.prop(settings, "set_frame_range")


def cycle_period(graph) -> float | None:
    """The period (s) of a graph that is one cycle through its start, else None."""
    try:
        order = cycle_order(graph)
    except GraphError:
        return None
    return sum(graph.arc_from(name).duration for name in order)


@dataclass(frozen=True)
class BakeOptions:
    start: float | None = None  # first frame; None: the scene's start frame
    period: float | None = None  # s: bake one period as a cycle; None: the whole motion
    set_frame_range: bool = False

    @classmethod
    def read(cls, settings, graph) -> BakeOptions:
        """The options of ``ob.posecontrol``; a cycle only for a cyclic ``graph``."""
        return cls(start=float(settings.start_frame) if settings.use_start_frame else None,
                   period=cycle_period(graph) if settings.use_cycle else None,
                   set_frame_range=settings.set_frame_range)


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def frame_times(horizon: float, fps: float) -> np.ndarray:
    """Times (s) of the frames that cover ``horizon`` seconds: 0, 1/fps, ..."""
    count = int(np.floor(horizon * fps + 1e-9)) + 1
    return np.arange(count) / fps


def cycle_window(horizon: float, period: float) -> tuple[float, float] | None:
    """The last whole period (start, end) (s) within ``horizon``, or None if none fits."""
    if period <= 0.0:
        return None
    turns = math.floor(horizon / period + 1e-9)
    if turns < 1:
        return None
    return ((turns - 1) * period, turns * period)


def cycle_note(settings, graph, horizon: float) -> str:
    """What Bake as Cycle did, for the report: "" when it is off."""
    if not settings.use_cycle:
        return ""
    period = cycle_period(graph)
    if period is None:
        return ("; Bake as Cycle needs a graph that is one cycle through its start: baked "
                "in full")
    if cycle_window(horizon, period) is None:
        return (f"; the horizon is shorter than one period ({period:.2f} s): baked in full, "
                "not as a cycle")
    return f"; baked one {period:.2f} s period as a cycle"


def sample(times: np.ndarray, qpos: np.ndarray, at: np.ndarray) -> np.ndarray:
    """qpos (nframe, nq) at times ``at`` (s), linear between simulation frames."""
    at = np.clip(at, times[0], times[-1])
    return np.stack([np.interp(at, times, qpos[:, j]) for j in range(qpos.shape[1])], axis=1)


def channel_curves(rig: Rig, qpos: np.ndarray) -> dict[tuple[str, int], np.ndarray]:
    """{(data path, index): values per frame} for sampled qpos (root x, z, pitch, joints),
    in each bone's rotation mode."""
    curves: dict[tuple[str, int], list] = {}
    root = rig.root
    for dx, dz in qpos[:, :2]:
        for index, value in enumerate(rig.root_location(float(dx), float(dz))):
            curves.setdefault((root.location_path, index), []).append(value)
    angles = [(root, qpos[:, 2])] + [
        (channel, qpos[:, 3 + j]) for j, channel in enumerate(rig.joint_channels)
    ]
    for channel, series in angles:
        for index, values in channel.rotation_series(series).items():
            curves[(channel.rotation_path, index)] = values
    return {key: np.asarray(values) for key, values in curves.items()}


def _write_keys(fc, frames: np.ndarray, values: np.ndarray) -> None:
    points = fc.keyframe_points
    if len(points) != len(frames):
        points.clear()
        points.add(len(frames))
    co = np.empty(2 * len(frames))
    co[0::2], co[1::2] = frames, values
    points.foreach_set("co", co)
    # Keys sit on every frame; linear keeps sub-frames between them honest too.
    points.foreach_set("interpolation", [1] * len(frames))  # 1: LINEAR
    fc.update()


def _cycle(fc, offset: bool) -> None:
    mod = next((m for m in fc.modifiers if m.type == "CYCLES"), None) or fc.modifiers.new(
        "CYCLES")
    mode = "REPEAT_OFFSET" if offset else "REPEAT"
    mod.mode_before = mod.mode_after = mode


def stash(ob, action) -> None:
    """Keep ``action`` on a muted, locked NLA track of ``ob``, as Blender's Stash does;
    nothing happens when it is already on one of ``ob``'s tracks."""
    ad = ob.animation_data
    for track in ad.nla_tracks:
        if any(strip.action is action for strip in track.strips):
            return
    stashes = [t for t in ad.nla_tracks if t.name.startswith(STASH_TRACK)]
    track = ad.nla_tracks.new(prev=stashes[-1] if stashes else None)
    track.name = STASH_TRACK
    strip = track.strips.new(action.name, int(action.frame_range[0]), action)
    if ad.action_slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = ad.action_slot
    strip.use_sync_length = True
    track.mute = True
    track.lock = True


def assign(ob, action, slot) -> None:
    """Make ``action`` the object's active action; the one it replaces is stashed."""
    ad = ob.animation_data or ob.animation_data_create()
    if ad.action is not None and ad.action is not action:
        stash(ob, ad.action)
    ad.action = action
    ad.action_slot = slot


def bake(ob, rig: Rig, times: np.ndarray, qpos: np.ndarray, *, scene, name: str,
         horizon: float | None = None, options: BakeOptions = BakeOptions()):
    """A new action on ``ob`` holding the trajectory (times (nframe,), qpos (nframe, nq))
    at the scene's frame rate from ``options.start`` (else ``scene.frame_start``); returns
    it, already assigned."""
    rig = rig.in_rotation_modes(ob)  # the user may have changed a mode since the rig was read
    fps = scene_fps(scene)
    horizon = float(times[-1]) if horizon is None else horizon
    first = float(scene.frame_start if options.start is None else options.start)
    window = None if options.period is None else cycle_window(horizon, options.period)
    if window is None:
        at = frame_times(horizon, fps)
        sampled = sample(times, qpos, at)
    else:
        begin, end = window
        at = begin + frame_times(end - begin, fps)
        if end - at[-1] > 1e-9:  # the period ends between frames: a key there closes it
            at = np.append(at, end)
        sampled = sample(times, qpos, at)
        sampled[:, 0] -= sampled[0, 0]  # the cycle starts where the rig stands
        at = at - begin
    frames = first + at * fps

    action = bpy.data.actions.new(unique_action_name(name))
    slot, bag = new_channelbag(action, ob)
    for (path, index), values in channel_curves(rig, sampled).items():
        fc = new_fcurve(bag, path, index, path.split('"')[1])
        _write_keys(fc, frames, values)
        if window is not None:
            _cycle(fc, offset=path == rig.root.location_path)
    assign(ob, action, slot)
    last = math.ceil(frames[-1] - 1e-6)
    if options.set_frame_range:
        scene.frame_start, scene.frame_end = int(first), max(last, int(first) + 1)
    elif scene.frame_end < last:
        scene.frame_end = last
    return action


# -- rewriting the one design action in place (sliders) ------------------------------------

def rewrite(ob, rig: Rig, times, qpos, *, scene, horizon: float):
    """Bake ``qpos`` into ``ob``'s design action, replacing its keys in place (created the
    first time, or again if it was deleted); the action is assigned to ``ob``."""
    rig = rig.in_rotation_modes(ob)
    d = ob.posecontrol.design
    action = d.action
    if action is None:
        action = bake(ob, rig, times, qpos, scene=scene, name=f"{ob.name} design",
                           horizon=horizon)
        action.use_fake_user = True  # survives Keep assigning another action
        d.action = action
        return action
    fps = scene_fps(scene)
    at = frame_times(horizon, fps)
    sampled = sample(times, qpos, at)
    frames = scene.frame_start + np.arange(len(at), dtype=float)
    slot, bag = channelbag(action, ob)
    for (path, index), values in channel_curves(rig, sampled).items():
        fc = bag.fcurves.find(path, index=index) or new_fcurve(bag, path, index,
                                                               path.split('"')[1])
        _write_keys(fc, frames, values)
    ad = ob.animation_data
    if ad is None or ad.action is not action:
        assign(ob, action, slot)
    if scene.frame_end < int(frames[-1]):
        scene.frame_end = int(frames[-1])
    ob.update_tag()
    return action


# -- a keyed value's F-curve, read and carried into another action -------------------------

def fcurve_in(action, path: str, slot=None):
    """``action``'s F-curve of ``path`` in ``slot`` (its first object slot), or None."""
    if action is None:
        return None
    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type == "OBJECT"), None)
    if slot is None:
        return None
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return None if bag is None else bag.fcurves.find(path)


KEY_FIELDS = (("co", 2), ("handle_left", 2), ("handle_right", 2), ("interpolation", 0),
              ("handle_left_type", 0), ("handle_right_type", 0), ("easing", 0))


@dataclass(frozen=True)
class ValueKeys:
    """An F-curve's keys as plain data, to carry it into the design action the bake assigns
    (the slider keeps following its keys after the bake; the original stays where it was)."""

    path: str
    extrapolation: str
    fields: dict  # key field -> flat list, as foreach_get gives it

    @classmethod
    def read(cls, fc) -> ValueKeys:
        n = len(fc.keyframe_points)
        fields = {}
        for name, width in KEY_FIELDS:
            if width:
                buf = [0.0] * (width * n)
            else:  # enums read back as their indices
                buf = [0] * n
            fc.keyframe_points.foreach_get(name, buf)
            fields[name] = buf
        return cls(fc.data_path, fc.extrapolation, fields)

    def write(self, action, ob):
        _, bag = channelbag(action, ob)
        fc = bag.fcurves.find(self.path) or bag.fcurves.new(self.path)
        points = fc.keyframe_points
        points.clear()
        points.add(len(self.fields["co"]) // 2)
        for name, _ in KEY_FIELDS:
            points.foreach_set(name, self.fields[name])
        fc.extrapolation = self.extrapolation
        fc.update()
        return fc


def sample_value(fc, scene, times: np.ndarray) -> np.ndarray:
    """The F-curve at the scene frames of ``times`` (s from the bake's first frame)."""
    frames = scene.frame_start + np.asarray(times, dtype=float) * scene_fps(scene)
    return np.array([fc.evaluate(float(f)) for f in frames])


