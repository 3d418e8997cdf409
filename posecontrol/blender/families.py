"""Motion families (section 4): the Speed (gait) and Leap Size sliders, built from two results
of one graph, solved for a value and baked into the design action.

The Speed / Leap Size slider can be keyframed (it is an ordinary animatable property).
"Bake Along Animated Value" samples its F-curve at every simulation frame on the main thread,
hands the plain arrays to ``core.scheduled.schedule`` in a worker (a clone of the family with a
simulator of its own) and bakes the result into the same design action: each state takes the
controller for the value when it is entered. The F-curve is copied into the design action when
it lived in another one, so the slider keeps following its keys after the bake.
"""

from __future__ import annotations

import json

import bpy
from bpy.app.handlers import persistent
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.blend import BlendError
from ..core.families import Family, FamilyRangeError, optimize_from
from ..core.objectives import Objective
from ..core.scheduled import schedule
from .background import BackgroundOperator, Work, poll_idle
from .bake import ValueKeys, fcurve_in, rewrite, sample_value
from .blend import controller_from_json, is_suspended, new_token, suspended
from .controller import result_poll, stored_controller
from .rig import RigError, armature_poll_with, checked_rig

FAMILY_MEASURES = {"GAIT": "speed", "LEAP": "leap"}
FAMILY_SEARCH_OBJECTIVES = {"GAIT": "speed", "LEAP": "distance"}

_FAMILIES: dict[str, tuple[str, Family]] = {}  # object name -> (token, family)


def clear_caches() -> None:
    for _, family in _FAMILIES.values():
        family.close()
    _FAMILIES.clear()
    _SCHEDULE_CACHES.clear()


@persistent
def _clear_on_load(*_args):
    clear_caches()


def on_family_value(settings, context) -> None:
    """Update callback of the Speed and Leap Size sliders."""
    if is_suspended():
        return
    ob = settings.id_data
    value = settings.family_speed if settings.family_kind == "GAIT" else settings.family_leap
    apply_family(context, ob, value)


class FamilySettings:
    """The families' side of ``ob.posecontrol.design`` (assembled in ``props``)."""

    family_kind: EnumProperty(name="Family", items=[
        ("GAIT", "Speed", "A gait family: speed in m/s"),
        ("LEAP", "Leap Size", "A leap family: the longest flight in m")], default="GAIT")
    family_end: EnumProperty(name="Other End", items=[
        ("SEARCH", "Search", "Search from the active result (faster gait / further travel)"),
        ("RESULT", "Result", "Another result of the same graph")], default="SEARCH")
    family_result: IntProperty(name="Result", default=1, min=1,
                               description="The family's other end (result number)")
    family_directions: IntProperty(name="Directions", default=24, min=1)
    family_local_trials: IntProperty(name="Local Trials", default=100, min=0)
    family_token: StringProperty(options={"HIDDEN"})
    family_built_kind: StringProperty(options={"HIDDEN"})  # family_kind when it was built
    family_nominal_json: StringProperty(options={"HIDDEN"})
    family_optimized_json: StringProperty(options={"HIDDEN"})
    family_low: FloatProperty()
    family_high: FloatProperty()
    family_monotone: FloatProperty()
    family_speed: FloatProperty(name="Speed", unit="VELOCITY", soft_min=0.0, soft_max=3.0,
                                update=on_family_value,
                                description="Re-bake with the family's gait at this speed")
    family_leap: FloatProperty(name="Leap Size", unit="LENGTH", soft_min=0.0, soft_max=3.0,
                               update=on_family_value,
                               description="Re-bake with the family's leap of this length")
    family_accuracy: FloatProperty(name="Tolerance", default=0.0, min=0.0, precision=4,
                                   description="How close to the value the solver must get "
                                   "(m/s or m); 0: 2 % of the family's range")
    family_reached: FloatProperty(name="Reached")
    family_t: FloatProperty(name="Blend t")
    family_tolerance: FloatProperty()
    family_message: StringProperty()
    family_schedule_json: StringProperty(options={"HIDDEN"},
                                         description="The last bake along the animated "
                                         "value: per state visit, the value asked and reached")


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
        rig = checked_rig(ob, solution.controller)
    except FamilyRangeError as exc:
        d.family_message = str(exc)
        return False, str(exc)
    except (RigError, BlendError, ValueError) as exc:
        d.family_message = f"Family failed: {exc}"
        return False, d.family_message
    trials = solution.trials
    rewrite(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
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


# -- a keyframed family value: the bake follows it state by state --------------------------

FAMILY_VALUE_PROPS = {"GAIT": "family_speed", "LEAP": "family_leap"}
_SCHEDULE_CACHES: dict[str, tuple[str, dict]] = {}  # object name -> (family token, solutions)


def family_value_path(kind: str) -> str:
    """The data path, from the object, of the kind's family slider (what its keys animate)."""
    return f"posecontrol.design.{FAMILY_VALUE_PROPS[kind]}"


def family_value_fcurve(ob, kind: str):
    """The F-curve animating the family slider: in the object's current action (where a key
    typed over the slider goes), else in the design action; None when it is not animated."""
    path = family_value_path(kind)
    ad = ob.animation_data
    fc = None
    if ad is not None and ad.action is not None:
        fc = fcurve_in(ad.action, path, ad.action_slot)
    if fc is None:
        fc = fcurve_in(ob.posecontrol.design.action, path)
    return fc if fc is not None and len(fc.keyframe_points) else None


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
    rig = checked_rig(ob, fam.nominal)
    trials = scheduled.trials
    action = rewrite(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                          horizon=fam.nominal.horizon)
    if keys is not None and fcurve_in(action, keys.path) is None:
        keys.write(action, ob)
    summary = scheduled.summary()
    d.family_schedule_json = json.dumps(summary)
    d.family_tolerance = scheduled.tolerance
    d.family_message = schedule_message(summary, fam.measure)
    return d.family_message


# -- operators -----------------------------------------------------------------------------

_family_poll = armature_poll_with(lambda s: s.design.family_token, "Build a family first")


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
            nominal = stored_controller(s.results[s.active_result])
            if d.family_end == "RESULT":
                index = d.family_result - 1
                if not 0 <= index < len(s.results) or index == s.active_result:
                    raise ValueError(f"pick another result (1..{len(s.results)}) as the "
                                     "family's other end")
                other = stored_controller(s.results[index])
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
            checked_rig(ob, fam.nominal)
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
        times = fam.space.frame_times(fam.nominal.horizon)
        values = sample_value(fc, context.scene, times)
        keys = ValueKeys.read(fc)
        worker = fam.clone()
        cache = schedule_cache(ob)
        tolerance = d.family_accuracy or None

        def fn(cancel, progress):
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


classes = (POSECONTROL_OT_family_build, POSECONTROL_OT_family_set,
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
