"""Design through selection (Figure 11): sliders that blend the main creature's controller
toward palette members, Keep, and the Speed / Leap-size family sliders.

A slider's update callback blends (``DesignSpace``), re-simulates one trial and rewrites the
keys of one action, ``<creature> design``, in place: dragging a slider replaces its keys
instead of piling up actions, and every change is one ordinary undo step. That is ~10 ms for
a 5-s clip, so it runs synchronously on the main thread. The design space (which owns a
simulator) is cached per creature and palette, and rebuilt from the stored controllers after
the file is reloaded.

The Speed / Leap Size slider can be keyframed (it is an ordinary animatable property).
"Bake Along Animated Value" samples its F-curve at every simulation frame on the main thread,
hands the plain arrays to ``core.scheduled.schedule`` in a worker (a clone of the family with a
simulator of its own) and bakes the result into the same design action: each state takes the
controller for the value when it is entered. The F-curve is copied into the design action when
it lived in another one, so the slider keeps following its keys after the bake.
"""

from __future__ import annotations

import json
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy.props import FloatProperty
from bpy_extras import anim_utils

from ..core.blend import BlendError, DesignSpace
from ..core.families import Family, FamilyRangeError
from ..core.objectives import Objective
from ..core.synthesis import Controller, Synthesis, summarize
from . import bake, operators
from .background import BackgroundOperator, Work, poll_idle
from .poselib import new_fcurve
from .rig import Rig, RigError, read_rig

FAMILY_MEASURES = {"GAIT": "speed", "LEAP": "leap"}
FAMILY_SEARCH_OBJECTIVES = {"GAIT": "speed", "LEAP": "distance"}

# -- caches (plain data + a simulator; rebuilt on demand) ----------------------------------

_SPACES: dict[str, tuple[str, DesignSpace, Rig]] = {}  # object name -> (token, space, rig)
_FAMILIES: dict[str, tuple[str, Family]] = {}  # object name -> (token, family)
_suspended = 0


def clear_caches() -> None:
    for _, space, _ in _SPACES.values():
        space.close()
    for _, family in _FAMILIES.values():
        family.close()
    _SPACES.clear()
    _FAMILIES.clear()
    _SCHEDULE_CACHES.clear()


@persistent
def _clear_on_load(*_args):
    clear_caches()


@contextmanager
def suspended():
    """Set slider values without each one re-baking (palette reset, Keep)."""
    global _suspended
    _suspended += 1
    try:
        yield
    finally:
        _suspended -= 1


def new_token() -> str:
    return uuid.uuid4().hex


def controller_from_json(text: str) -> Controller:
    return Controller.from_dict(json.loads(text))


def _checked_rig(ob, controller: Controller) -> Rig:
    rig = read_rig(ob)
    if rig.creature.joint_names != controller.creature.joint_names:
        raise RigError(f"the rig's joints {list(rig.creature.joint_names)} no longer match "
                       f"the controller's {list(controller.creature.joint_names)}")
    return rig


def design_space(ob) -> tuple[DesignSpace, Rig]:
    d = ob.posecontrol.design
    if not d.nominal_json or not len(d.variations):
        raise ValueError("generate a palette of variations first")
    cached = _SPACES.get(ob.name)
    if cached is not None and cached[0] == d.token:
        return cached[1], cached[2]
    if cached is not None:
        cached[1].close()
    nominal = controller_from_json(d.nominal_json)
    axes = [controller_from_json(v.controller_json) for v in d.variations]
    space = DesignSpace(nominal, axes, threads=1)
    rig = _checked_rig(ob, nominal)
    _SPACES[ob.name] = (d.token, space, rig)
    return space, rig


def weights(ob) -> list[float]:
    return [float(v.weight) for v in ob.posecontrol.design.variations]


def current_controller(ob) -> Controller:
    """The blend the sliders show now (the palette's centre with every slider at 0)."""
    space, _ = design_space(ob)
    w = weights(ob)
    combination = space.combination(w)
    if not any(w):
        return combination.controller
    label = ", ".join(f"{x:.3g} v{i + 1}" for i, x in enumerate(w) if x)
    return _renamed(combination.controller, f"{space.nominal.recipe} + blend({label})")


def _renamed(controller: Controller, recipe: str) -> Controller:
    from dataclasses import replace

    return replace(controller, recipe=recipe)


# -- writing a motion into the one design action -------------------------------------------

def write_motion(ob, rig: Rig, times, qpos, *, scene, horizon: float):
    """Bake ``qpos`` into ``ob``'s design action, replacing its keys in place (created the
    first time, or again if it was deleted); the action is assigned to ``ob``."""
    d = ob.posecontrol.design
    action = d.action
    if action is None:
        action = bake.bake(ob, rig, times, qpos, scene=scene, name=f"{ob.name} design",
                           horizon=horizon)
        action.use_fake_user = True  # survives Keep assigning another action
        d.action = action
        return action
    fps = bake.scene_fps(scene)
    at = bake.frame_times(horizon, fps)
    sampled = bake.sample(times, qpos, at)
    frames = scene.frame_start + np.arange(len(at), dtype=float)
    slot = action.slots[0] if len(action.slots) else action.slots.new("OBJECT", ob.name)
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    if bag is None:
        layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
        strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
        bag = strip.channelbag(slot, ensure=True)
    co = np.empty(2 * len(frames))
    co[0::2] = frames
    for (path, index), values in bake.channel_curves(rig, sampled).items():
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


def rebake_blend(context, ob) -> float:
    """Blend by the sliders, re-simulate, rewrite the design action; returns the ms taken."""
    started = time.perf_counter()
    space, rig = design_space(ob)
    controller = space.controller(weights(ob))
    trials = space.space.simulate([controller])
    write_motion(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                 horizon=controller.horizon)
    ms = 1e3 * (time.perf_counter() - started)
    d = ob.posecontrol.design
    d.last_rebake_ms = ms
    d.blend_speed = float(np.asarray(_speed(trials))[0])
    return ms


def _speed(trials):
    from ..core.objectives import speed

    return speed(trials)


def on_weight(item, context) -> None:
    """Update callback of a variation's slider."""
    if _suspended:
        return
    ob = item.id_data
    try:
        rebake_blend(context, ob)
    except (RigError, BlendError, ValueError) as exc:
        ob.posecontrol.design.message = f"Re-bake failed: {exc}"
        print(f"posecontrol: {ob.name}: re-bake failed: {exc}")
    else:
        ob.posecontrol.design.message = ""


# -- Keep ----------------------------------------------------------------------------------

def keep(context, ob):
    """Store the blend as a new result (text block, pose assets, bake), like a synthesis."""
    controller = current_controller(ob)
    space, rig = design_space(ob)
    trials = space.space.simulate([controller])
    cm = space.space.problem.cm
    summary = summarize(trials, controller.objective, cm.ground_allowed)
    summary.update(trials=1, seed=controller.seed)
    synthesis = Synthesis(controller, trials, search=None, summary=summary)
    return operators.apply_result(context, ob, rig, synthesis), summary


# -- families ------------------------------------------------------------------------------

def family(ob) -> Family:
    d = ob.posecontrol.design
    if not d.family_token:
        raise ValueError("build a family first")
    if d.family_built_kind != d.family_kind:
        raise ValueError(f"the family was built as a {d.family_built_kind.lower()} family: "
                         "press Build Family again")
    cached = _FAMILIES.get(ob.name)
    if cached is not None and cached[0] == d.family_token:
        return cached[1]
    if cached is not None:
        cached[1].close()
    fam = Family(f"{ob.name} {d.family_kind.lower()}",
                 controller_from_json(d.family_nominal_json),
                 controller_from_json(d.family_optimized_json),
                 FAMILY_MEASURES[d.family_kind], threads=1)
    _FAMILIES[ob.name] = (d.family_token, fam)
    return fam


def apply_family(context, ob, value: float) -> tuple[bool, str]:
    """Solve the family for ``value``, bake the motion into the design action on success;
    (ok, message) and the outcome shown in the panel either way."""
    d = ob.posecontrol.design
    try:
        fam = family(ob)
        solution = fam.solve(value, tolerance=d.family_accuracy or None)
        rig = _checked_rig(ob, solution.controller)
    except FamilyRangeError as exc:
        d.family_message = str(exc)
        return False, str(exc)
    except (RigError, BlendError, ValueError) as exc:
        d.family_message = f"Family failed: {exc}"
        return False, d.family_message
    trials = solution.trials
    write_motion(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                 horizon=solution.controller.horizon)
    d.family_schedule_json = ""  # one controller now, no schedule
    d.family_reached = solution.value
    d.family_t = solution.t
    d.family_tolerance = solution.tolerance
    unit = fam.unit
    note = "" if solution.within_tolerance else f" (not within {solution.tolerance:.3g} {unit})"
    d.family_message = (f"reached {solution.value:.3f} {unit} for {value:.3f} {unit} "
                        f"(blend t = {solution.t:.3f}){note}"
                        + (", falls" if solution.fell else ""))
    return solution.within_tolerance and not solution.fell, d.family_message


def on_family_value(settings, context) -> None:
    """Update callback of the Speed and Leap Size sliders."""
    if _suspended:
        return
    ob = settings.id_data
    value = settings.family_speed if settings.family_kind == "GAIT" else settings.family_leap
    apply_family(context, ob, value)


# -- a keyframed family value: the bake follows it state by state --------------------------

FAMILY_VALUE_PROPS = {"GAIT": "family_speed", "LEAP": "family_leap"}
_SCHEDULE_CACHES: dict[str, tuple[str, dict]] = {}  # object name -> (family token, solutions)


def family_value_path(kind: str) -> str:
    """The data path, from the object, of the kind's family slider (what its keys animate)."""
    return f"posecontrol.design.{FAMILY_VALUE_PROPS[kind]}"


def _bag_fcurve(action, path: str, slot=None):
    if action is None:
        return None
    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type == "OBJECT"), None)
    if slot is None:
        return None
    bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return None if bag is None else bag.fcurves.find(path)


def family_value_fcurve(ob, kind: str):
    """The F-curve animating the family slider: in the object's current action (where a key
    typed over the slider goes), else in the design action; None when it is not animated."""
    path = family_value_path(kind)
    ad = ob.animation_data
    fc = None
    if ad is not None and ad.action is not None:
        fc = _bag_fcurve(ad.action, path, ad.action_slot)
    if fc is None:
        fc = _bag_fcurve(ob.posecontrol.design.action, path)
    return fc if fc is not None and len(fc.keyframe_points) else None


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
        slot = action.slots[0] if len(action.slots) else action.slots.new("OBJECT", ob.name)
        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
        if bag is None:
            layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
            strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
            bag = strip.channelbag(slot, ensure=True)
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
    frames = scene.frame_start + np.asarray(times, dtype=float) * bake.scene_fps(scene)
    return np.array([fc.evaluate(float(f)) for f in frames])


def simulation_clock(controller: Controller) -> np.ndarray:
    """Times (s) of the simulation frames of ``controller``'s horizon (Simulator.controls)."""
    dt = controller.timestep
    return np.arange(int(round(controller.horizon / dt)) + 1) * dt


def schedule_cache(ob) -> dict:
    """Solutions of this object's family by rounded value, kept while the family lasts."""
    token = ob.posecontrol.design.family_token
    cached = _SCHEDULE_CACHES.get(ob.name)
    if cached is None or cached[0] != token:
        cached = (token, {})
        _SCHEDULE_CACHES[ob.name] = cached
    return cached[1]


def schedule_message(summary: dict, measure: str) -> str:
    unit = summary["unit"]
    (r0, r1), (q0, q1) = summary["reached"], summary["requested"]
    changes = summary["changes_at"]
    text = (f"followed the animated {measure}: {summary['visits']} states, "
            f"{summary['controllers']} controllers, reached {r0:.3f}..{r1:.3f} {unit} for "
            f"{q0:.3f}..{q1:.3f} {unit}")
    if changes:
        text += ", changes at " + ", ".join(f"{t:.2f}" for t in changes[:6]) + (
            " ..." if len(changes) > 6 else "") + " s"
    if summary["clipped"]:
        text += f"; {summary['clipped']} states clipped to the reachable range"
    if summary["fell"]:
        text += "; falls"
    return text


def apply_schedule(context, ob, scheduled, keys: ValueKeys | None) -> str:
    """Bake a scheduled motion into the design action (main thread); the message shown."""
    d = ob.posecontrol.design
    fam = family(ob)
    rig = _checked_rig(ob, fam.nominal)
    trials = scheduled.trials
    action = write_motion(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                          horizon=fam.nominal.horizon)
    if keys is not None and _bag_fcurve(action, keys.path) is None:
        keys.write(action, ob)
    summary = scheduled.summary()
    d.family_schedule_json = json.dumps(summary)
    d.family_tolerance = scheduled.tolerance
    d.family_message = schedule_message(summary, fam.measure)
    return d.family_message


# -- operators -----------------------------------------------------------------------------

result_poll = operators.armature_poll_with(
    lambda s: s.results, "Synthesize a motion first: variations start from its controller")
_palette_poll = operators.armature_poll_with(
    lambda s: s.design.variations, "Generate a palette of variations first")


def _family_poll(cls, context) -> bool:
    ob = context.active_object
    if ob is None or ob.type != "ARMATURE" or not ob.posecontrol.design.family_token:
        cls.poll_message_set("Build a family first")
        return False
    return True


class POSECONTROL_OT_design_keep(bpy.types.Operator):
    """Store the blended controller as a new result, with its pose-library entries"""

    bl_idname = "posecontrol.design_keep"
    bl_label = "Keep Blend"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(_palette_poll)

    def execute(self, context):
        ob = context.active_object
        try:
            result, s = keep(context, ob)
        except (RigError, BlendError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Kept as {result.name}: {s['distance_m']:.2f} m in "
                              f"{s['sim_s']:.1f} s{' (fell)' if s['fell'] else ''}")
        return {"FINISHED"}


class POSECONTROL_OT_design_reset(bpy.types.Operator):
    """Set every variation slider back to 0 (the palette's centre) and re-bake"""

    bl_idname = "posecontrol.design_reset"
    bl_label = "Reset Sliders"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(_palette_poll)

    def execute(self, context):
        ob = context.active_object
        with suspended():
            for item in ob.posecontrol.design.variations:
                item.weight = 0.0
        try:
            rebake_blend(context, ob)
        except (RigError, BlendError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class POSECONTROL_OT_family_build(BackgroundOperator, bpy.types.Operator):
    """Build a Speed (gait) or Leap Size family from the active result: its other end is
    found by a search from it, or is another result of the same graph"""

    bl_idname = "posecontrol.family_build"
    bl_label = "Build Family"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(result_poll)

    def prepare(self, context):
        ob = context.active_object
        s = ob.posecontrol
        d = s.design
        try:
            nominal = operators.stored_controller(s.results[s.active_result])
            if d.family_end == "RESULT":
                index = d.family_result - 1
                if not 0 <= index < len(s.results) or index == s.active_result:
                    raise ValueError(f"pick another result (1..{len(s.results)}) as the "
                                     "family's other end")
                other = operators.stored_controller(s.results[index])
            else:
                other = None
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return None
        kind, measure = d.family_kind, FAMILY_MEASURES[d.family_kind]
        objective = Objective(kind=FAMILY_SEARCH_OBJECTIVES[kind], falls="reject")
        directions, local_trials, seed = d.family_directions, d.family_local_trials, d.seed
        threads = s.threads or None

        def fn(cancel, progress):
            from ..core.parameterized import optimize_from

            optimized = other
            if optimized is None:
                progress(0.1, f"searching a {objective.kind} end")
                optimized = optimize_from(nominal, objective, seed=seed, directions=directions,
                                          local_trials=local_trials, threads=threads,
                                          name=f"{nominal.recipe}+{objective.kind}")
            if cancel.is_set():
                return None
            progress(0.8, "sampling the family")
            fam = Family(f"{ob.name} {kind.lower()}", nominal, optimized, measure, threads=1)
            try:
                fam.reachable()  # samples the curve once; raises if every blend falls
            except ValueError:
                fam.close()
                raise
            return fam

        return Work(ob.name, "Family", fn, payload=kind)

    def apply(self, context, work):
        fam: Family = work.result
        ob = bpy.data.objects.get(work.key)
        if fam is None or ob is None:
            return "CANCELLED", "INFO", "Family cancelled; nothing changed"
        d = ob.posecontrol.design
        old = _FAMILIES.pop(ob.name, None)
        if old is not None:
            old[1].close()
        d.family_token = new_token()
        d.family_built_kind = work.payload
        d.family_nominal_json = json.dumps(fam.nominal.to_dict())
        d.family_optimized_json = json.dumps(fam.optimized.to_dict())
        lo, hi = fam.reachable()
        d.family_low, d.family_high = lo, hi
        d.family_monotone = fam.curve().monotonicity()["monotone_fraction"]
        _FAMILIES[ob.name] = (d.family_token, fam)
        c = fam.curve()
        with suspended():
            if work.payload == "GAIT":
                d.family_speed = float(c.values[0])
            else:
                d.family_leap = float(c.values[0])
        d.family_message = ""
        return "FINISHED", "INFO", (
            f"{fam.name}: {fam.measure} {lo:.3f}..{hi:.3f} {fam.unit} reachable, "
            f"monotone fraction {d.family_monotone:.2f}")


class POSECONTROL_OT_family_set(bpy.types.Operator):
    """Re-bake the motion with the family's controller for a value (m/s or m)"""

    bl_idname = "posecontrol.family_set"
    bl_label = "Set Family Value"
    bl_options = {"REGISTER", "UNDO"}

    value: FloatProperty(name="Value", description="Speed (m/s) or leap size (m)")

    poll = classmethod(_family_poll)

    def execute(self, context):
        ob = context.active_object
        d = ob.posecontrol.design
        ok, message = apply_family(context, ob, self.value)
        if not ok and not d.family_message.startswith("reached"):
            self.report({"ERROR"}, message)
            return {"CANCELLED"}
        with suspended():
            if d.family_kind == "GAIT":
                d.family_speed = self.value
            else:
                d.family_leap = self.value
        self.report({"INFO"} if ok else {"WARNING"}, message)
        return {"FINISHED"}


class POSECONTROL_OT_family_bake_animated(BackgroundOperator, bpy.types.Operator):
    """Re-bake following the keyframed Speed / Leap Size: each state takes its pose and
    duration from the family's controller for the value when it is entered (not animated:
    a plain re-bake at the slider's value)"""

    bl_idname = "posecontrol.family_bake_animated"
    bl_label = "Bake Along Animated Value"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _family_poll(cls, context) and poll_idle(
            cls, context, "Scheduled bake", "Already baking along the animated value")

    def prepare(self, context):
        ob = context.active_object
        d = ob.posecontrol.design
        try:
            fam = family(ob)
            _checked_rig(ob, fam.nominal)
        except (RigError, BlendError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return None
        kind = d.family_kind
        fc = family_value_fcurve(ob, kind)
        if fc is None:
            value = float(getattr(d, FAMILY_VALUE_PROPS[kind]))
            return Work(ob.name, "Scheduled bake", lambda cancel, progress: None,
                        payload=("CONSTANT", value))
        # Plain data for the worker: the F-curve sampled at every simulation frame (the core
        # reads it where states begin), a clone of the family (own simulator), the cache.
        times = simulation_clock(fam.nominal)
        values = sample_value(fc, context.scene, times)
        keys = ValueKeys.read(fc)
        worker = fam.clone()
        cache = schedule_cache(ob)
        tolerance = d.family_accuracy or None

        def fn(cancel, progress):
            from ..core.scheduled import schedule

            progress(0.1, "solving the family along the animated value")
            try:
                return schedule(worker, (times, values), tolerance=tolerance, cache=cache)
            finally:
                worker.close()

        return Work(ob.name, "Scheduled bake", fn, payload=("ANIMATED", (keys, d.family_token)))

    def apply(self, context, work):
        ob = bpy.data.objects.get(work.key)
        if ob is None:
            return "CANCELLED", "INFO", "The creature is gone; nothing changed"
        mode, data = work.payload
        if mode == "CONSTANT":
            ok, message = apply_family(context, ob, data)
            if not ok and not ob.posecontrol.design.family_message.startswith("reached"):
                return "CANCELLED", "ERROR", message
            return "FINISHED", "INFO" if ok else "WARNING", f"not animated: {message}"
        if work.result is None:
            return "CANCELLED", "INFO", "Scheduled bake cancelled; nothing changed"
        keys, token = data
        if ob.posecontrol.design.family_token != token:
            return "CANCELLED", "INFO", "The family was rebuilt meanwhile; nothing changed"
        try:
            message = apply_schedule(context, ob, work.result, keys)
        except (RigError, BlendError, ValueError) as exc:
            return "CANCELLED", "ERROR", str(exc)
        s = work.result.summary()
        level = "WARNING" if s["clipped"] or s["fell"] else "INFO"
        return "FINISHED", level, f"{message} ({1e3 * work.result.wall_s:.0f} ms)"


classes = (POSECONTROL_OT_design_keep, POSECONTROL_OT_design_reset,
           POSECONTROL_OT_family_build, POSECONTROL_OT_family_set,
           POSECONTROL_OT_family_bake_animated)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.app.handlers.load_pre.append(_clear_on_load)


def unregister():
    if _clear_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_clear_on_load)
    clear_caches()
    _unregister()
