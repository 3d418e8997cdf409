"""Synthesis (section 3) from Blender: the search in the background and its result written
into the scene (pose assets, controller text, bake).

A synthesis request follows one path: ``recipes.read_request`` reads the armature once into
plain settings (a core ``Recipe``) on the main thread; ``Job.run`` searches on plain data (in
a worker thread in the UI, blocking in background mode; the machinery is ``background.py``'s)
and never touches ``bpy``; ``apply_result`` writes the new pose assets, the controller and
the bake on the main thread (the result entry is ``controller``'s).
"""

from __future__ import annotations

import json

import bpy
from bpy.props import IntProperty

from ..core.graph import GraphError
from ..core.progress import ProgressPrinter
from ..core.search import Progress
from ..core.synthesis import Synthesis, run_recipe
from . import bake, poselib
from .background import BackgroundOperator, Running, Work, nothing_left_on_failure, poll_idle
from .controller import bake_span, outcome_line, store_outcome
from .graph import state_changes
from .recipes import Request, read_request
from .rig import Rig, RigError, armature_poll, rig_changes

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
    bake; the user's pose assets are left as they were and the action the bake replaces is
    stashed on a muted NLA track. Returns the result."""
    settings = ob.posecontrol
    number = len(settings.results) + 1
    controller = synthesis.controller
    text = bpy.data.texts.new(f"{ob.name} controller {number}.json")
    text.from_string(json.dumps(controller.to_dict(), indent=1))
    text.use_fake_user = True
    for state in controller.graph.states:
        poselib.write_pose(ob, rig, poselib.unique_action_name(
            f"{ob.name} {state.name} (synthesized {number})"), state.pose)
    times, qpos, horizon = bake_span(synthesis.trials, controller.horizon,
                                     synthesis.summary.get("divergence"))
    action = bake.bake(ob, rig, times, qpos, scene=context.scene,
                       name=f"{ob.name} posecontrol {number}", horizon=horizon,
                       options=bake.BakeOptions.read(settings, controller.graph))
    result = settings.results.add()
    result.name = f"Result {number}"
    result.controller, result.action = text, action
    store_outcome(result, synthesis.summary, rig)
    settings.active_result = len(settings.results) - 1
    return result


def request_object(request: Request):
    """The armature the request was read from (found by its session id if it was renamed
    meanwhile), or None where it was deleted."""
    ob = bpy.data.objects.get(request.object_name)
    if ob is not None and ob.session_uid == request.object_uid:
        return ob
    return next((o for o in bpy.data.objects if o.session_uid == request.object_uid), None)


def edited_since(ob, request: Request) -> str | None:
    """What was edited on the armature since the request was read that the result depends
    on, in words (None: nothing)."""
    if ob is None:
        return f"the armature {request.object_name!r} was deleted"
    return rig_changes(request.rig, ob) or state_changes(ob.posecontrol, request.states)


def apply_job(context, job: Job) -> tuple[str, str, str]:
    """The finished job's result written into the scene, unless the rig was edited while
    it ran: then nothing is written and the report says what changed."""
    if job.synthesis is None:
        return "CANCELLED", "INFO", job.cancelled_message()
    ob = request_object(job.request)
    changed = edited_since(ob, job.request)
    if changed is not None:
        return "CANCELLED", "ERROR", (f"Synthesis cancelled: {changed} during the run; "
                                      "nothing was written (synthesize again)")
    try:
        with nothing_left_on_failure(ob, context.scene):
            result = apply_result(context, ob, job.request.rig, job.synthesis)
    except Exception as exc:  # the result could not be written: say so, leave nothing
        return "CANCELLED", "ERROR", (f"Synthesis result could not be written "
                                      f"({type(exc).__name__}: {exc}); nothing was written")
    return "FINISHED", "INFO" if result.trusted else "WARNING", (
        f"{outcome_line(result, job.synthesis.summary)}, baked to {result.action.name!r}"
        + bake.cycle_note(ob.posecontrol, job.synthesis.controller.graph,
                          job.synthesis.controller.horizon))


# -- operators -------------------------------------------------------------------------------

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
        work.echo = ProgressPrinter(work.key)  # without a UI, progress goes to stderr
        work.run()

    def apply(self, context, work: Job) -> tuple[str, str, str]:
        return apply_job(context, work)


class POSECONTROL_OT_synthesize(Synthesize, bpy.types.Operator):
    """Search for the graph's poses and timings that best meet the objective, then bake"""

    bl_idname = "posecontrol.synthesize"
    bl_label = "Synthesize Motion"
    bl_options = {"REGISTER", "UNDO"}

    trials: IntProperty(name="Trials", min=0, default=0,
                        description="Total trial budget (0: the panel's settings)")

    @classmethod
    def poll(cls, context):
        return armature_poll(cls, context) and poll_idle(
            cls, context, Job.label, "A synthesis is already running for this creature")


classes = (POSECONTROL_OT_synthesize,)
register, unregister = bpy.utils.register_classes_factory(classes)
