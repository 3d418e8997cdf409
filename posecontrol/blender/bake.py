"""Bake a simulated motion to keyframes: joint angles and root motion, at the scene's frame
rate, into a new action (the user's own action is kept, with a fake user).

The simulation runs at its own timestep (4 ms); frame i of the bake is the trajectory at
t = i / fps, linearly interpolated between the two simulation frames around it (exact when
the frame time lands on a simulation frame, e.g. 25 fps at 4 ms). Keys are written in bulk
(``keyframe_points.add`` + ``foreach_set``): 2 ms for a 6-bone, 300-frame bake instead of
36-62 ms with ``keyframe_insert``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from bpy_extras import anim_utils

from .poselib import channelbag, new_channelbag, new_fcurve, unique_action_name
from .rig import Rig


def scene_fps(scene) -> float:
    return scene.render.fps / scene.render.fps_base


def frame_times(horizon: float, fps: float) -> np.ndarray:
    """Times (s) of the frames that cover ``horizon`` seconds: 0, 1/fps, ..."""
    count = int(np.floor(horizon * fps + 1e-9)) + 1
    return np.arange(count) / fps


def sample(times: np.ndarray, qpos: np.ndarray, at: np.ndarray) -> np.ndarray:
    """qpos (nframe, nq) at times ``at`` (s), linear between simulation frames."""
    at = np.clip(at, times[0], times[-1])
    return np.stack([np.interp(at, times, qpos[:, j]) for j in range(qpos.shape[1])], axis=1)


def channel_curves(rig: Rig, qpos: np.ndarray) -> dict[tuple[str, int], np.ndarray]:
    """{(data path, index): values per frame} for sampled qpos (root x, z, pitch, joints)."""
    curves: dict[tuple[str, int], list] = {}
    root = rig.root
    root_xz = qpos[:, :2]
    for dx, dz in root_xz:
        for index, value in enumerate(root.location_values(float(dx), float(dz))):
            curves.setdefault((root.location_path, index), []).append(value)
    angles = [(root, qpos[:, 2])] + [
        (channel, qpos[:, 3 + j]) for j, channel in enumerate(rig.joint_channels)
    ]
    for channel, series in angles:
        for angle in series:
            for index, value in channel.rotation_values(float(angle)):
                curves.setdefault((channel.rotation_path, index), []).append(value)
    return {key: np.asarray(values) for key, values in curves.items()}


def bake(ob, rig: Rig, times: np.ndarray, qpos: np.ndarray, *, scene, name: str,
         horizon: float | None = None):
    """A new action on ``ob`` holding the trajectory (times (nframe,), qpos (nframe, nq))
    at the scene's frame rate from ``scene.frame_start``; returns it, already assigned."""
    fps = scene_fps(scene)
    at = frame_times(float(times[-1]) if horizon is None else horizon, fps)
    sampled = sample(times, qpos, at)
    frames = scene.frame_start + np.arange(len(at), dtype=float)

    action = bpy_actions_new(unique_action_name(name))
    slot, bag = new_channelbag(action, ob)
    for (path, index), values in channel_curves(rig, sampled).items():
        bone = path.split('"')[1]
        fc = new_fcurve(bag, path, index, bone)
        points = fc.keyframe_points
        points.add(len(frames))
        co = np.empty(2 * len(frames))
        co[0::2], co[1::2] = frames, values
        points.foreach_set("co", co)
        # Keys sit on every frame; linear keeps sub-frames between them honest too.
        points.foreach_set("interpolation", [1] * len(frames))  # 1: LINEAR
        fc.update()

    for channel in rig.channels:
        pbone = ob.pose.bones[channel.bone]
        if channel.mode == "EULER" and pbone.rotation_mode in ("QUATERNION", "AXIS_ANGLE"):
            pbone.rotation_mode = "XYZ"
        elif channel.mode == "QUATERNION":
            pbone.rotation_mode = "QUATERNION"
    ad = ob.animation_data or ob.animation_data_create()
    if ad.action is not None and ad.action is not action:
        ad.action.use_fake_user = True  # the user's action stays in the file
    ad.action = action
    ad.action_slot = slot
    last = int(frames[-1])
    if scene.frame_end < last:
        scene.frame_end = last
    return action


# -- rewriting the one design action in place (sliders) ------------------------------------

def rewrite(ob, rig: Rig, times, qpos, *, scene, horizon: float):
    """Bake ``qpos`` into ``ob``'s design action, replacing its keys in place (created the
    first time, or again if it was deleted); the action is assigned to ``ob``."""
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
    co = np.empty(2 * len(frames))
    co[0::2] = frames
    for (path, index), values in channel_curves(rig, sampled).items():
        fc = bag.fcurves.find(path, index=index) or new_fcurve(bag, path, index,
                                                               path.split('"')[1])
        points = fc.keyframe_points
        if len(points) != len(frames):
            points.clear()
            points.add(len(frames))
            points.foreach_set("interpolation", [1] * len(frames))  # 1: LINEAR
        co[1::2] = values
        points.foreach_set("co", co)
        fc.update()
    ad = ob.animation_data or ob.animation_data_create()
    if ad.action is not action:
        if ad.action is not None:
            ad.action.use_fake_user = True  # the user's action stays in the file
        ad.action = action
        ad.action_slot = slot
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


def bpy_actions_new(name: str):
    import bpy

    return bpy.data.actions.new(name)
