"""Properties stored in the .blend, assembled: each concept's module defines its property
group (``rig``: per-bone link settings, ``graph``: states, ``synthesis``: results,
``variations``, ``blend``, ``families``: their sides of ``design``); here they are put
together per armature with the creature's settings, objective and search settings.

Registered first, so that operators and panels find ``ob.posecontrol``.
"""

from __future__ import annotations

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

from .blend import BlendSettings
from .families import FamilySettings
from .graph import POSECONTROL_PG_state
from .rig import POSECONTROL_PG_bone
from .synthesis import POSECONTROL_PG_result
from .variations import PaletteSettings, POSECONTROL_PG_variation


class POSECONTROL_PG_design(PaletteSettings, BlendSettings, FamilySettings,
                            bpy.types.PropertyGroup):
    """Design through selection (Figure 11): the palette, the sliders and the families."""


OBJECTIVES = [("distance", "Distance", "Travel as far forward as possible"),
              ("speed", "Speed", "Highest mean forward speed"),
              ("stop", "Stop", "Stop as soon as possible"),
              ("uprightness", "Uprightness", "End upright (getting up)")]
FALLS = [("penalize", "Penalize", "A fall scores its progress minus a penalty"),
         ("reject", "Reject", "Local search never accepts a fall"),
         ("ignore", "Ignore", "Falls do not matter")]
METHODS = [("anneal", "Annealing", "Simulated annealing (the paper's choice)"),
           ("greedy", "Greedy", "Accept only improvements"),
           ("cma", "CMA-ES", "Covariance matrix adaptation")]


class POSECONTROL_PG_settings(bpy.types.PropertyGroup):
    # creature
    creature_name: StringProperty(name="Creature", description="Name stored with results; "
                                  "empty: the object's name")
    description: StringProperty(name="Description")
    timestep: FloatProperty(name="Timestep", default=0.004, min=1e-4, max=0.02,
                            precision=4, unit="TIME_ABSOLUTE")
    friction: FloatProperty(name="Friction", default=1.0, min=0.0)
    use_fall_pitch: BoolProperty(name="Fall Pitch", description="The root tilting further "
                                 "than this is a fall")
    fall_pitch: FloatProperty(name="Fall Pitch", default=1.2, min=0.0, unit="ROTATION")
    use_fall_height: BoolProperty(name="Fall Height", description="The root's head lower "
                                  "than this is a fall")
    fall_height: FloatProperty(name="Fall Height", default=0.5, min=0.0, unit="LENGTH")
    # graph
    topology: EnumProperty(name="Topology", items=[
        ("cyclic", "Cyclic", "The last state leads back to the first (gaits)"),
        ("linear", "Linear", "A chain; the last pose is held (one-off motions)")],
        default="cyclic")
    states: CollectionProperty(type=POSECONTROL_PG_state)
    active_state: IntProperty(name="Active State")
    unwind_cycles: IntProperty(name="Unwind Cycles", min=0, max=8, default=0,
                               description="Unroll this many turns of the cycle into a chain "
                               "(0: no unwinding)")
    unwind_then: EnumProperty(name="Then", items=[
        ("cycle", "Cycle", "Go back into the original cycle"),
        ("hold", "Hold", "Hold the chain's last pose")], default="cycle")
    start_pitch: FloatProperty(name="Start Pitch", unit="ROTATION",
                               description="Root pitch at t = 0 (lying down for get-up)")
    # objective
    objective: EnumProperty(name="Objective", items=OBJECTIVES, default="distance")
    falls: EnumProperty(name="Falls", items=FALLS, default="penalize")
    fall_penalty: FloatProperty(name="Fall Penalty", default=1.0, min=0.0)
    energy_weight: FloatProperty(name="Energy Weight", default=0.0, min=0.0,
                                 description="Score units per kJ of actuator work")
    horizon: FloatProperty(name="Horizon", default=5.0, min=0.1, soft_max=30.0,
                           unit="TIME_ABSOLUTE", description="Simulated seconds per trial")
    # search
    random_trials: IntProperty(name="Random Trials", default=100, min=0,
                               description="Generate-and-test: random controllers tried")
    keep: IntProperty(name="Keep", default=10, min=1,
                      description="Best random controllers refined by local search")
    local_trials: IntProperty(name="Local Trials", default=400, min=0,
                              description="Modify-and-test trials")
    method: EnumProperty(name="Method", items=METHODS, default="anneal")
    batch: IntProperty(name="Batch", default=4, min=1, max=64)
    seed: IntProperty(name="Seed", default=0, min=0)
    threads: IntProperty(name="Threads", default=0, min=0, max=64,
                         description="Simulation threads (0: one per core)")
    # results
    results: CollectionProperty(type=POSECONTROL_PG_result)
    active_result: IntProperty(name="Active Result")
    # variations, sliders and families (design through selection)
    design: PointerProperty(type=POSECONTROL_PG_design)


classes = (POSECONTROL_PG_bone, POSECONTROL_PG_state, POSECONTROL_PG_result,
           POSECONTROL_PG_variation, POSECONTROL_PG_design, POSECONTROL_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Bone.posecontrol = PointerProperty(type=POSECONTROL_PG_bone)
    bpy.types.Object.posecontrol = PointerProperty(type=POSECONTROL_PG_settings)


def unregister():
    del bpy.types.Object.posecontrol
    del bpy.types.Bone.posecontrol
    _unregister()
