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


classes = (POSECONTROL_PG_bone, POSECONTROL_PG_state, POSECONTROL_PG_result,
           POSECONTROL_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Bone.posecontrol = PointerProperty(type=POSECONTROL_PG_bone)
    bpy.types.Object.posecontrol = PointerProperty(type=POSECONTROL_PG_settings)


def unregister():
    del bpy.types.Object.posecontrol
    del bpy.types.Bone.posecontrol
    _unregister()
