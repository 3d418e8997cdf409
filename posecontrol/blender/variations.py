"""The palette of variations (Figures 10-11) in the scene: a 3 x 3 grid of small copies of the
creature beside it, each playing its variation's baked motion and labelled with its speed, in
a collection of their own ("<creature> variations": hide or delete it as one).

``posecontrol.variations_generate`` reads the centre controller (the active result's, or the
current blend for "Replace Palette") and the settings on the main thread, explores in a
worker (``core.variations.explore`` plus one batched rollout of the members' motions), and
builds the copies, stores the members' controllers and bakes the centre on the main thread.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core.blend import BlendError, ControllerSpace
from ..core.controller import Controller
from ..core.objectives import MEASURES
from ..core.trials import Trials
from ..core.variations import Palette, Similarity, explore
from . import bake, blend
from .background import BackgroundOperator, Work, poll_idle
from .controller import result_poll, stored_controller
from .creatures import build_armature
from .rig import Rig, RigError, armature_poll_with, read_rig, rig_changes

GRID_COLUMNS = 3
CELL_MARGIN = 0.3  # of the creature's size, between neighbouring cells


class POSECONTROL_PG_variation(bpy.types.PropertyGroup):
    # ``name`` (inherited): "Variation i"
    controller_json: StringProperty(name="Controller", options={"HIDDEN"},
                                    description="The member's controller (JSON)")
    value: FloatProperty(name="Speed", description="The similarity metric (m/s for speed)")
    object: PointerProperty(name="Copy", type=bpy.types.Object,
                            description="The small copy of the creature playing this member")
    label: PointerProperty(name="Label", type=bpy.types.Object)
    weight: FloatProperty(name="Blend", min=0.0, max=1.0, default=0.0, update=blend.on_weight,
                          description="Blend the main creature's controller toward this "
                          "variation; re-simulates and re-bakes at once")


class PaletteSettings:
    """The palette's side of ``ob.posecontrol.design`` (assembled in ``props``)."""

    count: IntProperty(name="Variations", default=9, min=1, max=9)
    seed: IntProperty(name="Seed", default=0, min=0, description="Seed of the random "
                      "directions explored")
    tolerance: FloatProperty(name="Similarity", default=0.30, min=0.01, max=1.0,
                             subtype="FACTOR", description="Members keep their speed within "
                             "this fraction of the centre's")
    upright: BoolProperty(name="Must Not Fall", default=True,
                          description="Members must not fall; a gait's must also pass the "
                          "gait check (up for twice the horizon, and at half the timestep)")
    directions_per_round: IntProperty(name="Directions", default=12, min=1, max=64,
                                      description="Random directions explored per round")
    rounds: IntProperty(name="Rounds", default=8, min=1, max=16,
                        description="Rounds of directions at most: exploring stops once "
                        "the palette has members on both sides of the centre's speed")
    copy_scale: FloatProperty(name="Copy Size", default=0.33, min=0.05, max=1.0)
    variations: CollectionProperty(type=POSECONTROL_PG_variation)
    collection: PointerProperty(name="Collection", type=bpy.types.Collection)
    nominal_json: StringProperty(options={"HIDDEN"}, description="The palette's centre")
    nominal_value: FloatProperty(name="Centre Speed")
    band_low: FloatProperty()
    band_high: FloatProperty()
    metric: StringProperty(default="speed")
    unit: StringProperty(default="m/s")
    token: StringProperty(options={"HIDDEN"})  # changes with every palette (cache key)


@dataclass(frozen=True)
class PaletteRequest:
    object_name: str
    nominal: Controller
    count: int
    seed: int
    similarity: Similarity
    directions_per_round: int
    rounds: int
    threads: int | None
    rig: Rig | None = None  # the armature as read: an edit meanwhile cancels the palette


@dataclass
class PaletteOutcome:
    palette: Palette
    trials: Trials  # batch 0: the nominal, 1..n: the members


def generate(request: PaletteRequest, cancel, progress) -> PaletteOutcome | None:
    """The worker's body: plain data in, plain data out (no bpy)."""
    def explored(found, count, simulations):
        progress(0.9 * min(found, count) / count,
                 f"{found} of {count} variations, {simulations} trials")

    palette = explore(request.nominal, count=request.count, seed=request.seed,
                      similarity=request.similarity, threads=request.threads,
                      directions_per_round=request.directions_per_round,
                      rounds=request.rounds, cancel=cancel, progress=explored)
    if cancel.is_set():
        return None
    progress(0.95, "simulating the palette")
    with ControllerSpace(request.nominal, threads=request.threads) as cs:
        trials = cs.simulate([request.nominal, *palette.controllers()])
    return PaletteOutcome(palette, trials)


# -- the scene side (main thread) ----------------------------------------------------------

def remove_palette(ob) -> None:
    """Delete the palette's collection with its copies and their data."""
    d = ob.posecontrol.design
    coll = d.collection
    if coll is not None:
        for child in list(coll.objects):
            data = child.data
            action = child.animation_data.action if child.animation_data else None
            bpy.data.objects.remove(child)
            if action is not None and action.users == 0:
                bpy.data.actions.remove(action)
            if data is not None and data.users == 0:
                _remove_data(data)
        bpy.data.collections.remove(coll)
    d.collection = None
    with blend.suspended():
        d.variations.clear()


def _remove_data(data) -> None:
    for collection in (bpy.data.armatures, bpy.data.meshes, bpy.data.curves):
        if data.name in collection and collection[data.name] == data:
            collection.remove(data)
            return


def _cells(creature, trials: Trials, scale: float):
    """(cell width, cell height, creature width, height) in scene units at ``scale``."""
    xs = [v for link in creature.links for v in (link.head[0], link.tail[0])]
    zs = [v for link in creature.links for v in (link.head[1], link.tail[1])]
    width, height = max(xs) - min(xs), max(zs)
    travel = float(np.nanmax(np.abs(trials.root[:, :, 0] - trials.root[:, :1, 0])))
    size = max(width, height, 0.1)
    return (scale * (width + travel + CELL_MARGIN * size),
            scale * (height + CELL_MARGIN * size + 0.25 * size), width, height)


def build_palette(context, ob, request: PaletteRequest, outcome: PaletteOutcome) -> None:
    """Copies, labels and stored members of a new palette; the old one is removed first."""
    scene = context.scene
    d = ob.posecontrol.design
    remove_palette(ob)
    palette, trials = outcome.palette, outcome.trials
    unit = MEASURES[palette.similarity.metric][1]
    coll = bpy.data.collections.new(f"{ob.name} variations")
    scene.collection.children.link(coll)
    d.collection = coll
    creature = request.nominal.creature
    scale = d.copy_scale
    cell_w, cell_h, width, _ = _cells(creature, trials, scale)
    count = len(palette.variations)
    rows = int(np.ceil(count / GRID_COLUMNS))
    # Left of the main creature (it walks towards +x) and a little behind it, top row first.
    left = ob.location.x - GRID_COLUMNS * cell_w - scale * CELL_MARGIN * max(width, 0.1)
    depth = ob.location.y + 0.5 * cell_w
    base_z = ob.location.z
    metric = palette.similarity.metric
    with blend.suspended():
        for i, variation in enumerate(palette.variations):
            row, col = divmod(i, GRID_COLUMNS)
            label = f"{i + 1}: {metric} {variation.value:.3f} {unit}"
            name = f"{ob.name} variation {i + 1} ({variation.value:.3f} {unit})"
            copy = build_armature(creature, name=name, collection=coll)
            copy.location = (left + col * cell_w, depth, base_z + (rows - 1 - row) * cell_h)
            copy.scale = (scale, scale, scale)
            copy.posecontrol.horizon = request.nominal.horizon
            rig = read_rig(copy)
            bake.bake(copy, rig, trials.times, trials.qpos[i + 1], scene=scene,
                      name=f"{name} motion", horizon=request.nominal.horizon)
            text = bpy.data.curves.new(f"{name} label", "FONT")
            text.body = label
            text.size = 0.12 * cell_h
            tob = bpy.data.objects.new(f"{name} label", text)
            tob.location = (copy.location.x, depth, copy.location.z - 0.18 * cell_h)
            tob.rotation_euler = (np.pi / 2, 0.0, 0.0)  # face the side camera (looking +y)
            coll.objects.link(tob)
            item = d.variations.add()
            item.name = f"Variation {i + 1}"
            item.controller_json = json.dumps(variation.controller.to_dict())
            item.value = variation.value
            item.object = copy
            item.label = tob
            item.weight = 0.0
    d.nominal_json = json.dumps(request.nominal.to_dict())
    d.nominal_value = palette.nominal_value
    d.metric, d.unit = metric, unit
    lo, hi = palette.similarity.band(palette.nominal_value)
    d.band_low, d.band_high = lo, hi
    d.token = blend.new_token()
    blend.rebake_blend(context, ob)  # the main creature plays the palette's centre


class POSECONTROL_OT_variations_generate(BackgroundOperator, bpy.types.Operator):
    """Explore random directions around the controller for a palette of varied but similar
    motions, shown as small copies of the creature beside it (Esc cancels)"""

    bl_idname = "posecontrol.variations_generate"
    bl_label = "Generate Variations"
    bl_options = {"REGISTER", "UNDO"}

    source: EnumProperty(name="Centre", items=[
        ("RESULT", "Active Result", "Variations of the active result's controller"),
        ("BLEND", "Current Blend", "Re-centre the palette on the blend the sliders show")],
        default="RESULT")

    @classmethod
    def poll(cls, context):
        return result_poll(cls, context) and poll_idle(
            cls, context, "Variations", "Variations are already being generated for this "
            "creature")

    def prepare(self, context):
        ob = context.active_object
        s = ob.posecontrol
        d = s.design
        try:
            if self.source == "BLEND":
                nominal = blend.current_controller(ob)
            else:
                nominal = stored_controller(s.results[s.active_result])
            rig = read_rig(ob)
            if rig.creature.joint_names != nominal.creature.joint_names:
                raise RigError("the rig's joints no longer match the controller's")
        except (RigError, BlendError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return None
        request = PaletteRequest(
            ob.name, nominal, d.count, d.seed,
            Similarity("speed", d.tolerance, upright=d.upright),
            d.directions_per_round, d.rounds, s.threads or None, rig)
        return Work(ob.name, "Variations", lambda cancel, progress: generate(
            request, cancel, progress), payload=request)

    def apply(self, context, work):
        outcome: PaletteOutcome | None = work.result
        ob = bpy.data.objects.get(work.key)
        if outcome is None:
            return "CANCELLED", "INFO", "Variations cancelled; nothing changed"
        changed = (f"the armature {work.key!r} was deleted" if ob is None
                   else rig_changes(work.payload.rig, ob))
        if changed is not None:
            return "CANCELLED", "ERROR", (f"Variations cancelled: {changed} during the run; "
                                          "nothing was written")
        try:
            build_palette(context, ob, work.payload, outcome)
        except (RigError, BlendError, ValueError) as exc:
            return "CANCELLED", "ERROR", str(exc)
        p = outcome.palette
        lo, hi = p.similarity.band(p.nominal_value)
        unit = MEASURES[p.similarity.metric][1]
        short = "" if len(p.variations) == work.payload.count else (
            f" (only {len(p.variations)} of {work.payload.count} found)")
        warnings = p.warnings()
        return "FINISHED", "WARNING" if warnings else "INFO", (
            f"{len(p.variations)} variations{short}, {p.similarity.metric} "
            f"{min(v.value for v in p.variations):.3f}..{max(v.value for v in p.variations):.3f} "
            f"{unit} (nominal {p.nominal_value:.3f}, band {lo:.3f}..{hi:.3f}), "
            f"{p.simulations} trials" + "".join(f"; {w}" for w in warnings))


class POSECONTROL_OT_variations_clear(bpy.types.Operator):
    """Delete the palette: its collection of copies and the sliders"""

    bl_idname = "posecontrol.variations_clear"
    bl_label = "Delete Palette"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(armature_poll_with(lambda s: s.design.variations,
                                          "No palette to delete"))

    def execute(self, context):
        remove_palette(context.active_object)
        return {"FINISHED"}


classes = (POSECONTROL_OT_variations_generate, POSECONTROL_OT_variations_clear)
register, unregister = bpy.utils.register_classes_factory(classes)
