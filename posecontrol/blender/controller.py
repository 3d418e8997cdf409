"""A synthesized result on the armature (``core.controller`` in Blender): the controller as a
Text block, its action and its outcome (measures, gait check, warnings, in the rig's bone
names), and re-baking it: the stored controller re-simulated bit for bit.
"""

from __future__ import annotations

import json
import re

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.controller import Controller, simulate_controller
from ..core.mjcf import build_model
from ..core.problem import blend_check_text, gait_check_text
from ..core.trials import STABLE_STIFFNESS, diagnose_divergence
from . import bake
from .rig import Rig, RigError, armature_poll_with, checked_rig

GAIT_CHECKS = [("NONE", "Not Checked", "The graph does not cycle: a one-off motion"),
               ("PASSED", "Passed", "Stays up for twice the horizon, keeping its pace, and at "
                "half the timestep"),
               ("FAILED", "Failed", "Falls within twice the horizon or at half the timestep, "
                "goes another distance at half the timestep, or slows to under half its pace "
                "past the horizon"),
               ("DIVERGED", "Diverged", "The gait check's simulation blew up")]


class POSECONTROL_PG_result(bpy.types.PropertyGroup):
    controller: PointerProperty(name="Controller", type=bpy.types.Text,
                                description="The synthesized controller (JSON)")
    action: PointerProperty(name="Baked Action", type=bpy.types.Action)
    score: FloatProperty(name="Score")
    distance: FloatProperty(name="Distance", unit="LENGTH")
    fell: BoolProperty(name="Fell")
    trials: IntProperty(name="Trials")
    seed: IntProperty(name="Seed")
    # A diverged simulation measured nothing: score and distance are 0 and never shown.
    diverged: BoolProperty(name="Diverged", description="The simulation blew up")
    divergence: StringProperty(name="Divergence", description="When the simulation blew "
                               "up and the likely cause (the bone or actuator)")
    gait_outcome: EnumProperty(name="Gait Check", items=GAIT_CHECKS, default="NONE")
    gait_fell_at: FloatProperty(name="Falls At", unit="TIME_ABSOLUTE", description="When "
                                "the gait check's run fell (0: it did not)")
    gait_text: StringProperty(name="Gait Check", description="The gait check's outcome")
    blend_text: StringProperty(name="Blend Check", description="The blend check's outcome "
                               "(empty: not checked)")
    blend_passed: BoolProperty(name="Blend Check Passed")
    neighbours_text: StringProperty(name="Neighbours", description="How many of the "
                                    "result's neighbours (its search's Neighbours) fall "
                                    "(empty: searched without them)")
    schedule_text: StringProperty(name="Searched States", description="When an unwound "
                                  "chain's searched states begin, after its run-up, of the "
                                  "horizon (empty: not unwound)")
    warnings: StringProperty(name="Warnings", description="What to distrust about this "
                             "result, one per line")
    suggested_timestep: FloatProperty(name="Suggested Timestep", unit="TIME_ABSOLUTE",
                                      precision=4, description="The creature's timestep "
                                      "that should keep this result's contacts within 5 mm "
                                      "of the ground surface (0: they are within it)")

    @property
    def trusted(self) -> bool:
        """Whether nothing warns against this result (it did not diverge, nor fail the
        gait check)."""
        return not self.diverged and self.gait_outcome in ("NONE", "PASSED")


class ResultSettings:
    """The results on ``ob.posecontrol`` (assembled in ``props``)."""

    results: CollectionProperty(type=POSECONTROL_PG_result)
    active_result: IntProperty(name="Active Result")


result_poll = armature_poll_with(
    lambda s: s.results, "Synthesize a motion first: variations start from its controller")


def bake_span(trials, horizon: float, divergence: dict | None):
    """(times, qpos, horizon) to bake: past a blow-up the trajectory is NaN or MuJoCo's
    reset, so a diverged motion is baked up to the frame before it went wrong."""
    times, qpos = trials.times, trials.qpos[0]
    if divergence is None or divergence.get("frame") is None:
        return times, qpos, horizon
    end = max(int(divergence["frame"]), 1)
    return times[:end], qpos[:end], float(times[end - 1])


def bone_terms(text: str, rig: Rig) -> str:
    """Core text in the rig's own bone names ("joint shin.L", not its link "shin_L")."""
    renamed = {c.link: c.bone for c in rig.channels if c.link != c.bone}
    if not renamed:
        return text
    names = "|".join(re.escape(name) for name in sorted(renamed, key=len, reverse=True))
    return re.sub(rf"\b(?:{names})\b", lambda m: renamed[m.group(0)], text)


def divergence_text(cause: dict) -> str:
    """When and where it blew up, and the gains that likely did it when they are others:
    a stiff joint often throws its parent first."""
    text = f"at {cause['at_s']} s: {cause['what']}"
    stiff, ratio = cause.get("stiffest_actuator"), cause.get("kp_dt2_over_inertia") or 0.0
    if stiff and stiff != cause.get("joint") and ratio > STABLE_STIFFNESS:
        text += (f"; likely cause: {stiff}'s stiffness (kp dt^2 / inertia {ratio:.3g}, "
                 f"stable below about {STABLE_STIFFNESS:g})")
    return text


def store_outcome(result, summary: dict, rig: Rig) -> None:
    """The run's measures, gait check and warnings on its result entry (in bone names)."""
    result.diverged = bool(summary.get("diverged"))
    cause = summary.get("divergence")
    result.divergence = bone_terms(divergence_text(cause), rig) if cause else ""
    result.score = 0.0 if result.diverged else summary["score"]
    result.distance = 0.0 if result.diverged else summary["distance_m"]
    result.fell = bool(summary.get("fell", False))
    result.trials = int(summary.get("trials", 0))
    result.seed = int(summary.get("seed", 0))
    check = summary.get("gait_check")
    if check is None:
        result.gait_outcome, result.gait_fell_at = "NONE", 0.0
    elif check["passed"]:
        result.gait_outcome, result.gait_fell_at = "PASSED", 0.0
    elif check["diverged"]:
        result.gait_outcome = "DIVERGED"
        result.gait_fell_at = check["divergence"]["at_s"] or 0.0
    else:
        result.gait_outcome = "FAILED"
        result.gait_fell_at = check["fell_at_s"] or check["fell_half_step_at_s"] or 0.0
    result.gait_text = bone_terms(gait_check_text(check), rig)
    blends = summary.get("blend_check")
    result.blend_text = blend_check_text(blends) if blends else ""
    result.blend_passed = bool(blends and blends["passed"])
    near = summary.get("neighbours")
    result.neighbours_text = "" if near is None else (
        f"{near['fell']} of {near['copies']} fall, each parameter moved "
        f"{100 * near['noise']:g} % of its range")
    begins = summary.get("modifiable_begins_s")
    result.schedule_text = ("" if begins is None else
                            f"{begins:.2f} s of {summary['sim_s']:.2f} s")
    result.warnings = "\n".join(bone_terms(w, rig) for w in summary.get("warnings", ()))
    result.suggested_timestep = float(summary.get("suggested_timestep_s") or 0.0)


def outcome_line(result, summary: dict) -> str:
    """The result in one line for the operator's report and the command line."""
    if result.diverged:
        measures = f"diverged {result.divergence}"
    else:
        measures = (f"score {result.score:.3f}, {result.distance:.2f} m in "
                    f"{summary['sim_s']:.1f} s{' (fell)' if result.fell else ''}")
    gait = f", gait check: {result.gait_text}" if result.gait_outcome != "NONE" else ""
    gait += f", blend check: {result.blend_text}" if result.blend_text else ""
    warn = "" if result.trusted else " (do not trust it)"
    trials = f"{result.trials} trial{'' if result.trials == 1 else 's'}"
    return f"{result.name}{warn}: {measures}{gait}, {trials}"


def stored_controller(result) -> Controller:
    if result.controller is None:
        raise ValueError(f"{result.name} has no controller text")
    return Controller.from_dict(json.loads(result.controller.as_string()))


def rebake(context, ob, result):
    """Re-simulate a stored controller (bit-identical) and bake it into a new action."""
    controller = stored_controller(result)
    rig = checked_rig(ob, controller)
    trials = simulate_controller(controller)
    cause = diagnose_divergence(trials, build_model(controller.creature)) if (
        trials.diverged[0]) else None
    times, qpos, horizon = bake_span(trials, controller.horizon, cause)
    action = bake.bake(ob, rig, times, qpos, scene=context.scene,
                       name=f"{ob.name} {result.name} rebake", horizon=horizon,
                       options=bake.BakeOptions.read(ob.posecontrol, controller.graph))
    result.action = action
    return action


class POSECONTROL_OT_rebake(bpy.types.Operator):
    """Re-simulate the active result's stored controller and bake it into a new action"""

    bl_idname = "posecontrol.rebake"
    bl_label = "Re-bake Result"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(armature_poll_with(lambda s: s.results, "No synthesized result yet"))

    def execute(self, context):
        ob = context.active_object
        s = ob.posecontrol
        try:
            action = rebake(context, ob, s.results[s.active_result])
        except (RigError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Baked to {action.name!r}")
        return {"FINISHED"}


class POSECONTROL_OT_use_suggested_timestep(bpy.types.Operator):
    """Set the creature's timestep to the one the active result suggests, so that the next
    synthesis keeps its contacts within 5 mm of the ground (it costs that much more time)"""

    bl_idname = "posecontrol.use_suggested_timestep"
    bl_label = "Use Suggested Timestep"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(armature_poll_with(
        lambda s: [r for i, r in enumerate(s.results)
                   if i == s.active_result and r.suggested_timestep > 0.0],
        "The active result's contacts stay within 5 mm of the ground"))

    def execute(self, context):
        s = context.active_object.posecontrol
        before, s.timestep = s.timestep, s.results[s.active_result].suggested_timestep
        self.report({"INFO"}, f"Timestep {1000 * s.timestep:g} ms (was {1000 * before:g} ms): "
                              "synthesize again for a result that does not sink")
        return {"FINISHED"}


classes = (POSECONTROL_OT_rebake, POSECONTROL_OT_use_suggested_timestep)
register, unregister = bpy.utils.register_classes_factory(classes)
