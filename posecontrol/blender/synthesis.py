"""Operators: add creatures, edit the graph's states, synthesize, re-bake, export MJCF.

A synthesis request follows one path: ``read_request`` reads the armature once into plain
settings (a core ``Recipe``) on the main thread; ``Job.run`` searches on plain data (in a
worker thread in the UI, blocking in background mode; the machinery is ``background.py``'s)
and never touches ``bpy``; ``apply_result`` writes the new pose assets, the controller and
the bake on the main thread.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..core.creature import to_mjcf
from ..core.creatures import bundled
from ..core.graph import Arc, GraphError, PoseGraph, State, unwind
from ..core.objectives import Objective
from ..core.recipes import Recipe, Start
from ..core.search import Progress, SearchSettings
from ..core.synthesis import Controller, Synthesis, run_recipe, simulate_controller
from . import bake, poselib
from .background import BackgroundOperator, Running, Work, poll_idle
from .background import finish as finish_work
from .rig import Rig, RigError, add_stage, build_armature, read_rig

# Default graphs for the bundled creatures: (topology, states, seconds per state).
BUNDLED_GRAPHS = {
    "walker": ("cyclic", ("A", "B", "C", "D"), 0.3, 5.0),
    "luxo": ("cyclic", ("A", "B", "C"), 0.2, 4.0),
    "cheetah": ("cyclic", ("A", "B", "C", "D"), 0.15, 4.0),
}


# -- reading the scene into plain settings (main thread) -----------------------------------

@dataclass(frozen=True)
class Request:
    object_name: str
    rig: Rig
    recipe: Recipe
    trials: int | None = None  # total budget override
    threads: int | None = None


def graph_from_settings(settings, rig: Rig) -> PoseGraph:
    joints = rig.creature.joint_names
    if not len(settings.states):
        raise GraphError("the graph has no states; add one from the current pose")
    states, names = [], [s.name for s in settings.states]
    for item in settings.states:
        pose = poselib.read_pose(item.pose, rig) if item.pose else (0.0,) * len(joints)
        states.append(State(item.name, pose, modifiable=item.modifiable))
    count = len(names) if settings.topology == "cyclic" else len(names) - 1
    arcs = tuple(
        Arc(names[i], names[(i + 1) % len(names)], settings.states[i].duration,
            modifiable=settings.states[i].duration_modifiable)
        for i in range(count)
    )
    graph = PoseGraph(joints, tuple(states), arcs, names[0], topology=settings.topology)
    if settings.unwind_cycles > 0:
        if settings.topology != "cyclic":
            raise GraphError("only a cyclic graph can be unwound")
        mod = [f"{s.name}@{k}" for k in range(1, settings.unwind_cycles + 1)
               for s in settings.states if s.modifiable]
        graph = unwind(graph, settings.unwind_cycles, mod, then=settings.unwind_then)
    return graph


def read_request(ob, *, trials: int | None = None) -> Request:
    """Everything synthesis needs from ``ob``, as plain data; raises RigError/GraphError."""
    rig = read_rig(ob)
    s = ob.posecontrol
    recipe = Recipe(
        name=ob.name,
        path=None,
        creature=rig.creature,
        graph=graph_from_settings(s, rig),
        objective=Objective(kind=s.objective, energy_weight=s.energy_weight, falls=s.falls,
                            fall_penalty=s.fall_penalty),
        search=SearchSettings(random_trials=s.random_trials, keep=s.keep,
                              local_trials=s.local_trials, method=s.method, batch=s.batch,
                              seed=s.seed),
        horizon=s.horizon,
        start=Start(pitch=s.start_pitch),
    )
    return Request(ob.name, rig, recipe, trials or None, s.threads or None)


# -- the work (any thread; no bpy) ----------------------------------------------------------

class Job(Work):
    """One synthesis run; ``run`` is the worker's body and never touches bpy. ``echo(p)``
    also gets every core ``Progress`` (stderr lines where there is no UI)."""

    label = "Synthesis"

    def __init__(self, request: Request, echo=None):
        super().__init__(request.object_name, self.label, self._search)
        self.request = request
        self.echo = echo

    def _search(self, cancel, progress) -> Synthesis:
        def searched(p: Progress) -> None:
            progress(p.trials / p.total if p.total else 0.0,
                     f"{p.phase} trial {p.trials} of {p.total}, best {p.best_score:.3f}")
            if self.echo is not None:
                self.echo(p)

        return run_recipe(self.request.recipe, trials=self.request.trials,
                          threads=self.request.threads, progress=searched, cancel=cancel)

    @property
    def synthesis(self) -> Synthesis | None:
        return self.result

    def cancelled_message(self) -> str:
        return "Synthesis cancelled; nothing was changed"


JOBS = Running(Job.label)  # object name -> the synthesis running for it


# -- writing the result (main thread) --------------------------------------------------------

def apply_result(context, ob, rig: Rig, synthesis: Synthesis):
    """New pose assets for the synthesized states, the controller as a text block, and the
    bake; the user's pose assets and action are left as they were. Returns the result."""
    settings = ob.posecontrol
    number = len(settings.results) + 1
    controller = synthesis.controller
    text = bpy.data.texts.new(f"{ob.name} controller {number}.json")
    text.from_string(json.dumps(controller.to_dict(), indent=1))
    text.use_fake_user = True
    for state in controller.graph.states:
        poselib.write_pose(ob, rig, poselib.unique_action_name(
            f"{ob.name} {state.name} (synthesized {number})"), state.pose)
    action = bake.bake(ob, rig, synthesis.trials.times, synthesis.trials.qpos[0],
                       scene=context.scene, name=f"{ob.name} posecontrol {number}",
                       horizon=controller.horizon)
    result = settings.results.add()
    result.name = f"Result {number}"
    result.controller, result.action = text, action
    summary = synthesis.summary
    result.score = summary.get("score", 0.0)
    result.distance = summary.get("distance_m", 0.0)
    result.fell = bool(summary.get("fell", False))
    result.trials = int(summary.get("trials", 0))
    result.seed = int(summary.get("seed", 0))
    settings.active_result = len(settings.results) - 1
    return result


def stored_controller(result) -> Controller:
    if result.controller is None:
        raise ValueError(f"{result.name} has no controller text")
    return Controller.from_dict(json.loads(result.controller.as_string()))


def rebake(context, ob, result):
    """Re-simulate a stored controller (bit-identical) and bake it into a new action."""
    controller = stored_controller(result)
    rig = read_rig(ob)
    if rig.creature.joint_names != controller.creature.joint_names:
        raise RigError(f"the rig's joints {list(rig.creature.joint_names)} no longer match "
                       f"the controller's {list(controller.creature.joint_names)}")
    trials = simulate_controller(controller)
    action = bake.bake(ob, rig, trials.times, trials.qpos[0], scene=context.scene,
                       name=f"{ob.name} {result.name} rebake", horizon=controller.horizon)
    result.action = action
    return action


def finish(context, job: Job) -> tuple[str, str, str]:
    """Apply a finished job on the main thread: (operator status, report level, message).
    A cancelled or failed job changes nothing."""
    return finish_work(context, job, _apply_job)


def _apply_job(context, job: Job) -> tuple[str, str, str]:
    ob = bpy.data.objects.get(job.request.object_name)
    if job.synthesis is None or ob is None:
        return "CANCELLED", "INFO", job.cancelled_message()
    result = apply_result(context, ob, job.request.rig, job.synthesis)
    s = job.synthesis.summary
    return "FINISHED", "INFO", (
        f"{result.name}: score {s['score']:.3f}, {s['distance_m']:.2f} m in "
        f"{s['sim_s']:.1f} s{' (fell)' if s['fell'] else ''}, {s['trials']} trials, "
        f"baked to {result.action.name!r}")


# -- operators -------------------------------------------------------------------------------

def _armature_poll(cls, context) -> bool:
    ob = context.active_object
    if ob is None or ob.type != "ARMATURE":
        cls.poll_message_set("Select an armature (a creature drawn in front view)")
        return False
    return True


def armature_poll_with(items, message: str):
    """A poll: an armature whose ``items(ob.posecontrol)`` is not empty, else ``message``."""
    def poll(cls, context) -> bool:
        if not _armature_poll(cls, context):
            return False
        if not len(items(context.active_object.posecontrol)):
            cls.poll_message_set(message)
            return False
        return True

    return poll


class POSECONTROL_OT_add_creature(bpy.types.Operator):
    """Add one of the paper's creatures with a skin, a ground plane and a following camera"""

    bl_idname = "posecontrol.add_creature"
    bl_label = "Add Pose-Control Creature"
    bl_options = {"REGISTER", "UNDO"}

    creature: EnumProperty(name="Creature", items=[
        ("walker", "Walker", "Planar biped, 7 links"),
        ("luxo", "Luxo", "Hopping lamp, 4 links"),
        ("cheetah", "Cheetah", "Planar quadruped, 7 links")])

    def execute(self, context):
        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        creature = bundled(self.creature)
        ob = build_armature(creature, collection=context.collection)
        add_stage(ob)
        topology, states, duration, horizon = BUNDLED_GRAPHS[self.creature]
        s = ob.posecontrol
        s.topology, s.horizon = topology, horizon
        for name in states:
            item = s.states.add()
            item.name, item.duration = name, duration
        for other in context.view_layer.objects:
            other.select_set(False)
        ob.select_set(True)
        context.view_layer.objects.active = ob
        return {"FINISHED"}


class POSECONTROL_OT_state_add(bpy.types.Operator):
    """Add a graph state whose pose is a new pose asset of the current pose"""

    bl_idname = "posecontrol.state_add"
    bl_label = "Add State from Pose"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", description="State name; empty: the next letter")

    poll = classmethod(_armature_poll)

    def execute(self, context):
        ob = context.active_object
        try:
            rig = read_rig(ob)
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        s = ob.posecontrol
        taken = {item.name for item in s.states}
        name = self.name or next(chr(c) for c in range(ord("A"), ord("Z") + 1)
                                 if chr(c) not in taken)
        if name in taken:
            self.report({"ERROR"}, f"the graph already has a state {name!r}")
            return {"CANCELLED"}
        pose = poselib.write_pose(ob, rig, poselib.unique_action_name(f"{ob.name} {name}"),
                                  poselib.current_pose(ob, rig))
        item = s.states.add()
        item.name, item.pose = name, pose
        if len(s.states) > 1:
            item.duration = s.states[len(s.states) - 2].duration
        s.active_state = len(s.states) - 1
        return {"FINISHED"}


class POSECONTROL_OT_state_remove(bpy.types.Operator):
    """Remove the active state from the graph (its pose asset stays in the file)"""

    bl_idname = "posecontrol.state_remove"
    bl_label = "Remove State"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(armature_poll_with(lambda s: s.states, "The graph has no states"))

    def execute(self, context):
        s = context.active_object.posecontrol
        s.states.remove(s.active_state)
        s.active_state = max(0, min(s.active_state, len(s.states) - 1))
        return {"FINISHED"}


class POSECONTROL_OT_state_move(bpy.types.Operator):
    """Move the active state up or down the graph's order"""

    bl_idname = "posecontrol.state_move"
    bl_label = "Move State"
    bl_options = {"REGISTER", "UNDO"}

    direction: EnumProperty(items=[("UP", "Up", ""), ("DOWN", "Down", "")])

    poll = classmethod(_armature_poll)

    def execute(self, context):
        s = context.active_object.posecontrol
        i = s.active_state
        j = i - 1 if self.direction == "UP" else i + 1
        if not 0 <= j < len(s.states):
            return {"CANCELLED"}
        s.states.move(i, j)
        s.active_state = j
        return {"FINISHED"}


class POSECONTROL_OT_state_apply(bpy.types.Operator):
    """Show the active state's pose on the armature"""

    bl_idname = "posecontrol.state_apply"
    bl_label = "Show Pose"
    bl_options = {"REGISTER", "UNDO"}

    poll = classmethod(_armature_poll)

    def execute(self, context):
        ob = context.active_object
        s = ob.posecontrol
        if not len(s.states) or s.states[s.active_state].pose is None:
            self.report({"WARNING"}, "the active state has no pose asset")
            return {"CANCELLED"}
        rig = read_rig(ob)
        poselib.apply_pose(ob, rig, poselib.read_pose(s.states[s.active_state].pose, rig))
        return {"FINISHED"}


class Synthesize(BackgroundOperator):
    """The synthesize operator's work, plain Python: ``trials`` is the operator's property."""

    trials: int

    def prepare(self, context) -> Job | None:
        try:
            request = read_request(context.active_object, trials=self.trials or None)
        except (RigError, GraphError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return None
        return Job(request)

    def run_blocking(self, work: Job) -> None:
        from ..cli import ProgressPrinter

        work.echo = ProgressPrinter(work.key)  # without a UI, progress goes to stderr
        work.run()

    def apply(self, context, work: Job) -> tuple[str, str, str]:
        return _apply_job(context, work)


class POSECONTROL_OT_synthesize(Synthesize, bpy.types.Operator):
    """Search for the graph's poses and timings that best meet the objective, then bake"""

    bl_idname = "posecontrol.synthesize"
    bl_label = "Synthesize Motion"
    bl_options = {"REGISTER", "UNDO"}

    trials: IntProperty(name="Trials", min=0, default=0,
                        description="Total trial budget (0: the panel's settings)")

    @classmethod
    def poll(cls, context):
        return _armature_poll(cls, context) and poll_idle(
            cls, context, Job.label, "A synthesis is already running for this creature")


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


class POSECONTROL_OT_export_mjcf(bpy.types.Operator, ExportHelper):
    """Export the active creature as an MJCF model for MuJoCo"""

    bl_idname = "posecontrol.export_mjcf"
    bl_label = "Export Creature (MJCF)"

    filename_ext = ".xml"
    filter_glob: StringProperty(default="*.xml", options={"HIDDEN"})

    poll = classmethod(_armature_poll)

    def execute(self, context):
        try:
            creature = read_rig(context.active_object).creature
        except RigError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        with open(self.filepath, "w", encoding="utf-8") as f:
            f.write(to_mjcf(creature))
        self.report({"INFO"}, f"Wrote {self.filepath}")
        return {"FINISHED"}


classes = (POSECONTROL_OT_add_creature, POSECONTROL_OT_state_add, POSECONTROL_OT_state_remove,
           POSECONTROL_OT_state_move, POSECONTROL_OT_state_apply, POSECONTROL_OT_synthesize,
           POSECONTROL_OT_rebake, POSECONTROL_OT_export_mjcf)
register, unregister = bpy.utils.register_classes_factory(classes)
