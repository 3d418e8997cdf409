"""Design through selection (Figure 11): sliders that blend the main creature's controller
toward palette members, and Keep. (The Speed / Leap Size sliders are ``families``.)

A slider's update callback blends (``DesignSpace``), re-simulates one trial and rewrites the
keys of one action, ``<creature> design``, in place: dragging a slider replaces its keys
instead of piling up actions, and every change is one ordinary undo step. That is ~10 ms for
a 5-s clip, so it runs synchronously on the main thread. The design space (which owns a
simulator) is cached per creature and palette, and rebuilt from the stored controllers after
the file is reloaded.
"""

from __future__ import annotations

import json
import time
import uuid
from contextlib import contextmanager

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy.props import FloatProperty, PointerProperty, StringProperty

from ..core.blend import BlendError, DesignSpace
from ..core.controller import Controller
from ..core.objectives import speed
from .bake import rewrite
from .rig import Rig, RigError, armature_poll_with, checked_rig
from .synthesis import apply_result


class BlendSettings:
    """The sliders' side of ``ob.posecontrol.design`` (assembled in ``props``)."""

    action: PointerProperty(name="Design Action", type=bpy.types.Action,
                            description="The one action the sliders re-bake into")
    last_rebake_ms: FloatProperty(name="Re-bake ms")
    blend_speed: FloatProperty(name="Blend Speed")
    message: StringProperty()


# -- caches (plain data + a simulator; rebuilt on demand) ----------------------------------

_SPACES: dict[str, tuple[str, DesignSpace, Rig]] = {}  # object name -> (token, space, rig)
_suspended = 0


def clear_caches() -> None:
    for _, space, _ in _SPACES.values():
        space.close()
    _SPACES.clear()


@persistent
def _clear_on_load(*_args):
    clear_caches()


@contextmanager
def suspended():
    """Set slider values without each one re-baking (palette reset, Keep, family sliders)."""
    global _suspended
    _suspended += 1
    try:
        yield
    finally:
        _suspended -= 1


def is_suspended() -> bool:
    return _suspended > 0


def new_token() -> str:
    return uuid.uuid4().hex


def controller_from_json(text: str) -> Controller:
    return Controller.from_dict(json.loads(text))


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
    rig = checked_rig(ob, nominal)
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


def rebake_blend(context, ob) -> float:
    """Blend by the sliders, re-simulate, rewrite the design action; returns the ms taken."""
    started = time.perf_counter()
    space, rig = design_space(ob)
    controller = space.controller(weights(ob))
    trials = space.space.simulate([controller])
    rewrite(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                 horizon=controller.horizon)
    ms = 1e3 * (time.perf_counter() - started)
    d = ob.posecontrol.design
    d.last_rebake_ms = ms
    d.blend_speed = float(np.asarray(speed(trials))[0])
    return ms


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
    synthesis = space.kept(controller)
    return apply_result(context, ob, rig, synthesis), synthesis.summary


# -- operators -----------------------------------------------------------------------------

_palette_poll = armature_poll_with(
    lambda s: s.design.variations, "Generate a palette of variations first")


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


classes = (POSECONTROL_OT_design_keep, POSECONTROL_OT_design_reset)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.app.handlers.load_pre.append(_clear_on_load)


def unregister():
    if _clear_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_clear_on_load)
    clear_caches()
    _unregister()
