"""Synthesis (section 3) from Blender: the request, the search in the background, the
result (pose assets, controller text, bake), and re-baking a stored result.

A synthesis request follows one path: ``read_request`` reads the armature once into plain
settings (a core ``Recipe``) on the main thread; ``Job.run`` searches on plain data (in a
worker thread in the UI, blocking in background mode; the machinery is ``background.py``'s)
and never touches ``bpy``; ``apply_result`` writes the new pose assets, the controller and
the bake on the main thread.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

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
from ..core.graph import GraphError
from ..core.mjcf import build_model
from ..core.objectives import Objective
from ..core.problem import gait_check_text
from ..core.progress import ProgressPrinter
from ..core.recipes import Recipe, Start, fixed_period
from ..core.search import Progress, SearchSettings
from ..core.synthesis import Synthesis, run_recipe
from ..core.trials import STABLE_STIFFNESS, diagnose_divergence
from . import bake, poselib
from .background import BackgroundOperator, Running, Work, nothing_left_on_failure, poll_idle
from .graph import (
    graph_from_settings,
    read_start_joints,
    state_changes,
    state_poses,
    store_graph,
)
from .rig import (
    Rig,
    RigError,
    armature_poll,
    armature_poll_with,
    checked_rig,
    read_rig,
    rig_changes,
    typed,
)

GAIT_CHECKS = [("NONE", "Not Checked", "The graph does not cycle: a one-off motion"),
               ("PASSED", "Passed", "Stays up for twice the horizon, and at half the timestep"),
               ("FAILED", "Failed", "Falls within twice the horizon or at half the timestep, "
                "or goes another distance at half the timestep"),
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
    warnings: StringProperty(name="Warnings", description="What to distrust about this "
                             "result, one per line")

    @property
    def trusted(self) -> bool:
        """Whether nothing warns against this result (it did not diverge, nor fail the
        gait check)."""
        return not self.diverged and self.gait_outcome in ("NONE", "PASSED")


OBJECTIVES = [("distance", "Distance", "Travel as far forward as possible"),
              ("speed", "Speed", "Highest mean forward speed"),
              ("stop", "Stop", "Stop as soon as possible"),
              ("uprightness", "Uprightness", "End upright (getting up)"),
              ("cycle_speed", "Slowest Cycle Speed",
               "Speed of the slowest whole cycle after the first (the durations must be fixed)"),
              # Last, so that the enum values saved in existing .blend files keep their meaning.
              ("getting_up", "Getting Up",
               "Shoulders high through the trial and standing by the fall rules at its end")]
FALLS = [("penalize", "Penalize", "A fall scores its progress minus a penalty"),
         ("reject", "Reject", "Local search never accepts a fall"),
         ("ignore", "Ignore", "Falls do not matter")]
METHODS = [("anneal", "Annealing", "Simulated annealing (the paper's choice)"),
           ("greedy", "Greedy", "Accept only improvements"),
           ("cma", "CMA-ES", "Covariance matrix adaptation")]


class SynthesisSettings:
    """Objective, search and results: the synthesis side of ``ob.posecontrol`` (assembled in
    ``props``)."""

    # objective
    objective: EnumProperty(name="Objective", items=OBJECTIVES, default="distance")
    falls: EnumProperty(name="Falls", items=FALLS, default="penalize")
    fall_penalty: FloatProperty(name="Fall Penalty", default=1.0, min=0.0)
    energy_weight: FloatProperty(name="Energy Weight", default=0.0, min=0.0,
                                 description="Score units per kJ of actuator work")
    slide_weight: FloatProperty(name="Slide Weight", default=0.0, min=0.0,
                                description="Score units per m a planted foot slides on the "
                                "ground (steps beat a shuffle)")
    airborne_weight: FloatProperty(name="Airborne Weight", default=0.0, min=0.0,
                                   description="Score units per s with no foot on the "
                                   "ground (a walk: none; a get-up: feet down soon, a low hop)")
    strike_weight: FloatProperty(name="Strike Weight", default=0.0, min=0.0,
                                 description="Score units per m/s by which the fastest strike "
                                 "on the ground exceeds Strike Limit (a link striking at v "
                                 "sinks up to v times the timestep)")
    strike_limit: FloatProperty(name="Strike Limit", default=0.0, min=0.0, unit="VELOCITY",
                                description="Strikes up to this speed cost nothing")
    gait_check: BoolProperty(name="Gait Check", default=True,
                             description="A cyclic graph's result must also stay upright for "
                             "twice the horizon and travel as far at half the timestep")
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
    # The rest of a recipe's [search] and [start]: without them a saved scene re-synthesized
    # with other settings than the run that made it (walker_recover's CMA step and starts).
    cma_sigma: FloatProperty(name="CMA Step", default=0.1, min=1e-6, max=1.0,
                             description="CMA-ES initial step, as a fraction of each "
                             "parameter's range")
    popsize: IntProperty(name="Population", default=0, min=0, max=4096,
                         description="CMA-ES population (0: twice the batch, at least 4)")
    restarts: IntProperty(name="Restarts", default=1, min=1, max=10000,
                          description="Climbs from the best kept controllers in turn, sharing "
                          "the local trials")
    random_spread: FloatProperty(name="Random Spread", default=1.0, min=1e-6, max=1.0,
                                 description="Random poses span this fraction of each joint "
                                 "range about rest")
    temperature: FloatProperty(name="Temperature", default=0.0, min=0.0,
                               description="Initial annealing temperature in score units "
                               "(0: automatic)")
    cooling: FloatProperty(name="Cooling", default=1.0e-3, min=1e-9, max=1.0, precision=6,
                           description="Final annealing temperature as a fraction of the "
                           "initial one")
    paper_exact: BoolProperty(name="One at a Time", default=False,
                              description="One proposal at a time, as in the paper")
    start_samples: IntProperty(name="Start Samples", default=1, min=1, max=10000,
                               description="Score each controller from this many starts, the "
                               "worst counting (1: the exact start only)")
    start_pitch_jitter: FloatProperty(name="Start Pitch Jitter", default=0.0, min=0.0,
                                      max=3.14159, unit="ROTATION",
                                      description="The starts' pitches spread this far either "
                                      "way of the start pitch")
    threads: IntProperty(name="Threads", default=0, min=0, max=64,
                         description="Simulation threads (0: one per core)")
    # results
    results: CollectionProperty(type=POSECONTROL_PG_result)
    active_result: IntProperty(name="Active Result")


result_poll = armature_poll_with(
    lambda s: s.results, "Synthesize a motion first: variations start from its controller")


# -- reading the scene into plain settings (main thread) -----------------------------------

@dataclass(frozen=True)
class Request:
    object_name: str
    rig: Rig
    recipe: Recipe
    trials: int | None = None  # total budget override
    threads: int | None = None
    object_uid: int = 0  # the armature's session_uid: found again if it is renamed meanwhile
    states: tuple = ()  # graph.state_poses when the request was read


def read_request(ob, *, trials: int | None = None) -> Request:
    """Everything synthesis needs from ``ob``, as plain data; raises RigError/GraphError."""
    rig = read_rig(ob)
    s = ob.posecontrol
    graph = graph_from_settings(s, rig)
    recipe = Recipe(
        name=ob.name,
        path=None,
        creature=rig.creature,
        graph=graph,
        objective=Objective(kind=s.objective, energy_weight=typed(s.energy_weight),
                            slide_weight=typed(s.slide_weight),
                            airborne_weight=typed(s.airborne_weight), falls=s.falls,
                            strike_weight=typed(s.strike_weight),
                            strike_limit=typed(s.strike_limit),
                            fall_penalty=typed(s.fall_penalty),
                            cycle_s=fixed_period(graph) if s.objective == "cycle_speed" else 0.0),
        search=SearchSettings(random_trials=s.random_trials, keep=s.keep,
                              local_trials=s.local_trials, method=s.method, batch=s.batch,
                              seed=s.seed, cma_sigma=typed(s.cma_sigma), popsize=s.popsize,
                              restarts=s.restarts, random_spread=typed(s.random_spread),
                              temperature=typed(s.temperature) or None,
                              cooling=typed(s.cooling), paper_exact=s.paper_exact),
        horizon=typed(s.horizon),
        start=Start(pitch=typed(s.start_pitch), joints=read_start_joints(ob, rig),
                    samples=s.start_samples, pitch_jitter=typed(s.start_pitch_jitter)),
        validate_gait=s.gait_check and graph.topology == "cyclic",
    )
    return Request(ob.name, rig, recipe, trials or None, s.threads or None,
                   object_uid=ob.session_uid, states=state_poses(s))


def store_recipe(ob, recipe) -> None:
    """The recipe's graph (poses as new pose assets), objective and search on the armature,
    so that Synthesize Motion redoes the recipe."""
    s = ob.posecontrol
    o, sr = recipe.objective, recipe.search
    s.objective, s.falls, s.fall_penalty = o.kind, o.falls, o.fall_penalty
    s.energy_weight, s.slide_weight = o.energy_weight, o.slide_weight
    s.airborne_weight = o.airborne_weight
    s.strike_weight, s.strike_limit = o.strike_weight, o.strike_limit
    s.horizon, s.start_pitch = recipe.horizon, recipe.start.pitch
    s.gait_check = recipe.validate_gait
    s.random_trials, s.keep, s.local_trials = sr.random_trials, sr.keep, sr.local_trials
    s.method, s.batch, s.seed = sr.method, sr.batch, sr.seed
    s.cma_sigma, s.popsize, s.restarts = sr.cma_sigma, sr.popsize, sr.restarts
    s.random_spread, s.cooling, s.paper_exact = sr.random_spread, sr.cooling, sr.paper_exact
    s.temperature = sr.temperature or 0.0
    s.start_samples, s.start_pitch_jitter = recipe.start.samples, recipe.start.pitch_jitter
    rig = read_rig(ob)
    store_graph(ob, rig, recipe.graph)
    start = recipe.start.joint_vector(rig.creature)
    s.start_pose = poselib.write_pose(ob, rig, poselib.unique_action_name(
        f"{ob.name} start"), start) if start.any() else None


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
    result.warnings = "\n".join(bone_terms(w, rig) for w in summary.get("warnings", ()))


def outcome_line(result, summary: dict) -> str:
    """The result in one line for the operator's report and the command line."""
    if result.diverged:
        measures = f"diverged {result.divergence}"
    else:
        measures = (f"score {result.score:.3f}, {result.distance:.2f} m in "
                    f"{summary['sim_s']:.1f} s{' (fell)' if result.fell else ''}")
    gait = f", gait check: {result.gait_text}" if result.gait_outcome != "NONE" else ""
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


classes = (POSECONTROL_OT_synthesize, POSECONTROL_OT_rebake)
register, unregister = bpy.utils.register_classes_factory(classes)
