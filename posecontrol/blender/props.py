"""Properties stored in the .blend: per-bone link settings, and per-armature the creature's
settings, the pose-control graph, objective, search settings and synthesized results."""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       IntProperty, PointerProperty, StringProperty)


class POSECONTROL_PG_bone(bpy.types.PropertyGroup):
    mass: FloatProperty(name="Mass", description="Link mass; 0: from the capsule's volume "
                        "at the density of water", min=0.0, soft_max=100.0, unit="MASS")
    radius: FloatProperty(name="Radius", description="Collision capsule radius; 0: a tenth "
                          "of the bone's length", min=0.0, soft_max=1.0, unit="LENGTH")
    ground_contact: EnumProperty(
        name="Ground Contact",
        description="Whether this link touching the ground counts as a fall",
        items=[("AUTO", "Automatic", "Allowed for links that touch the ground at rest"),
               ("YES", "Allowed", "A foot or base: touching the ground is fine"),
               ("NO", "Fall", "Touching the ground means the creature fell")],
        default="AUTO")
    use_gains: BoolProperty(name="Custom Gains", description="Use these PD gains instead "
                            "of defaults scaled by the carried mass and lever")
    kp: FloatProperty(name="Stiffness (kp)", description="N m / rad", min=1e-6, default=100.0)
    kd: FloatProperty(name="Damping (kd)", description="N m s / rad", min=0.0, default=5.0)
    torque_limit: FloatProperty(name="Torque Limit", description="N m", min=1e-6,
                                default=100.0)
    rotor_inertia: FloatProperty(name="Rotor Inertia", description="kg m^2: armature "
                                 "inertia that steadies stiff gains on light links",
                                 min=0.0, default=0.0, precision=4)


class POSECONTROL_PG_state(bpy.types.PropertyGroup):
    # ``name`` (inherited) is the state's name in the graph
    pose: PointerProperty(name="Pose", type=bpy.types.Action,
                          description="Pose asset holding the state's desired pose; none: "
                          "the rest pose")
    duration: FloatProperty(name="Duration", description="Time in this state before the "
                            "next one", min=0.01, default=0.3, unit="TIME_ABSOLUTE")
    modifiable: BoolProperty(name="Search Pose", default=True,
                             description="Let synthesis change this state's pose")
    duration_modifiable: BoolProperty(name="Search Duration", default=True,
                                      description="Let synthesis change this duration")


class POSECONTROL_PG_result(bpy.types.PropertyGroup):
    controller: PointerProperty(name="Controller", type=bpy.types.Text,
                                description="The synthesized controller (JSON)")
    action: PointerProperty(name="Baked Action", type=bpy.types.Action)
    score: FloatProperty(name="Score")
    distance: FloatProperty(name="Distance", unit="LENGTH")
    fell: BoolProperty(name="Fell")
    trials: IntProperty(name="Trials")
    seed: IntProperty(name="Seed")


def _on_weight(self, context):
    from . import design

    design.on_weight(self, context)


def _on_family_value(self, context):
    from . import design

    design.on_family_value(self, context)


class POSECONTROL_PG_variation(bpy.types.PropertyGroup):
    # ``name`` (inherited): "Variation i"
    controller_json: StringProperty(name="Controller", options={"HIDDEN"},
                                    description="The member's controller (JSON)")
    value: FloatProperty(name="Speed", description="The similarity metric (m/s for speed)")
    object: PointerProperty(name="Copy", type=bpy.types.Object,
                            description="The small copy of the creature playing this member")
    label: PointerProperty(name="Label", type=bpy.types.Object)
    weight: FloatProperty(name="Blend", min=0.0, max=1.0, default=0.0, update=_on_weight,
                          description="Blend the main creature's controller toward this "
                          "variation; re-simulates and re-bakes at once")


class POSECONTROL_PG_design(bpy.types.PropertyGroup):
    # the palette (design through selection, Figure 11)
    count: IntProperty(name="Variations", default=9, min=1, max=9)
    seed: IntProperty(name="Seed", default=0, min=0, description="Seed of the random "
                      "directions explored")
    tolerance: FloatProperty(name="Similarity", default=0.30, min=0.01, max=1.0,
                             subtype="FACTOR", description="Members keep their speed within "
                             "this fraction of the centre's")
    upright: BoolProperty(name="Must Not Fall", default=True)
    directions_per_round: IntProperty(name="Directions", default=12, min=1, max=64,
                                      description="Random directions explored per round")
    rounds: IntProperty(name="Rounds", default=4, min=1, max=16)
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
    action: PointerProperty(name="Design Action", type=bpy.types.Action,
                            description="The one action the sliders re-bake into")
    last_rebake_ms: FloatProperty(name="Re-bake ms")
    blend_speed: FloatProperty(name="Blend Speed")
    message: StringProperty()
    # families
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
                                update=_on_family_value,
                                description="Re-bake with the family's gait at this speed")
    family_leap: FloatProperty(name="Leap Size", unit="LENGTH", soft_min=0.0, soft_max=3.0,
                               update=_on_family_value,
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
