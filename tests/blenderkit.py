"""Helpers the Blender tests share: hand-drawn rigs, synthesizing one as the operator does,
and reading an action's keys."""

from __future__ import annotations

import bpy
import numpy as np

from posecontrol.blender import bake, poselib, render, synthesis
from posecontrol.blender.poselib import apply_pose
from posecontrol.blender.recipes import read_request
from posecontrol.blender.rig import read_rig


def draw_rig(bones, name="drawn"):
    """A hand-drawn armature: ``bones`` is [(name, parent, head xyz, tail xyz)], default roll
    (so hinge channels are quaternions unless the bone happens to align)."""
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for bone, parent, head, tail in bones:
        eb = arm.edit_bones.new(bone)
        eb.head, eb.tail = head, tail
        if parent:
            eb.parent = made[parent]
        made[bone] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


HOPPER = [  # a little two-legged hopper drawn in front view; names are not identifiers
    ("body", None, (0, 0, 0.5), (0.4, 0, 0.55)),
    ("leg.L", "body", (0.0, 0, 0.5), (-0.05, 0, 0.25)),
    ("shin.L", "leg.L", (-0.05, 0, 0.25), (0.05, 0, 0.02)),
    ("leg.R", "body", (0.35, 0, 0.5), (0.38, 0, 0.25)),
    ("shin.R", "leg.R", (0.38, 0, 0.25), (0.45, 0, 0.02)),
]


def keys(action, prefix: str = "") -> dict:
    """{(data path, index): (nkey, 2) array of (frame, value)} of ``action``'s F-curves whose
    data path starts with ``prefix``."""
    return {(fc.data_path, fc.array_index): np.array([tuple(k.co) for k in fc.keyframe_points])
            for fc in poselib.fcurves(action) if fc.data_path.startswith(prefix)}


def same_keys(ka: dict, kb: dict, atol: float = 1e-6) -> bool:
    return ka.keys() == kb.keys() and all(
        ka[k].shape == kb[k].shape and np.allclose(ka[k], kb[k], atol=atol) for k in ka)


def same(a, b, atol: float = 1e-6, prefix: str = "") -> bool:
    """Whether two actions hold the same keys (within ``atol``)."""
    return same_keys(keys(a, prefix), keys(b, prefix), atol)


def matches_motion(action, ob, trials, horizon: float | None = None, prefix: str = "") -> bool:
    """Whether ``action``'s keys are ``trials``' motion on ``ob`` at the scene's frames."""
    horizon = float(trials.times[-1]) if horizon is None else horizon
    at = bake.frame_times(horizon, bake.scene_fps(bpy.context.scene))
    want = bake.channel_curves(read_rig(ob), bake.sample(trials.times, trials.qpos[0], at))
    got = keys(action, prefix)
    return got.keys() == want.keys() and all(
        np.allclose(got[k][:, 1], want[k], atol=1e-5) for k in want)


# Two kicks that tumble the hopper head over heels (three turns in 3 s, 1.3 in 1.5 s; found
# by trying 300 random two-state graphs with every link allowed on the ground and no turn
# rule, not tuned against these tests; again on 2026-12-24, when the automatic rotor
# inertia grew and the kicks of before turned 1.8 times in 3 s).
TUMBLE = ((-1.14, -0.73, 1.51, 0.65), (0.7, 1.5, -0.99, 1.25))
TUMBLE_S = 0.43  # s per state


def hopper_with_poses(poses, duration=0.3, horizon=1.5):
    """The hand-drawn hopper with a cyclic graph of ``poses`` that synthesis keeps as drawn
    (no trials): what the gait check and the fall rules see is exactly that motion."""
    ob = draw_rig(HOPPER)
    rig = read_rig(ob)
    for pose in poses:
        apply_pose(ob, rig, pose)
        assert bpy.ops.posecontrol.state_add() == {"FINISHED"}
    s = ob.posecontrol
    for state in s.states:
        state.duration = duration
    s.random_trials = s.local_trials = 0
    s.horizon, s.threads = horizon, 1
    return ob


def synthesize_now(ob):
    """Synthesize as the operator does; (result entry, report level, report line)."""
    job = synthesis.Job(read_request(ob))
    job.run()
    assert job.error is None
    status, level, message = synthesis.apply_job(bpy.context, job)
    assert status == "FINISHED"
    return ob.posecontrol.results[-1], level, message


def roll_bone(ob, bone, z_axis):
    """Roll ``bone`` so its local Z axis points along ``z_axis``."""
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    ob.data.edit_bones[bone].align_roll(z_axis)
    bpy.ops.object.mode_set(mode="OBJECT")


def not_empty(path) -> float:
    """Fraction of an image's pixels that differ from its most common colour (0: blank)."""
    rgba = render.read_pixels(path)
    flat = rgba[..., :3].reshape(-1, 3).round(2)
    _, counts = np.unique(flat, axis=0, return_counts=True)
    return float(1.0 - counts.max() / len(flat))
