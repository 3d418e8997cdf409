"""The armature's recipe (``core.recipes`` in Blender): the objective, horizon and search
settings on ``ob.posecontrol``, read with the rig and the graph into a core ``Recipe``
(``read_request``, on the main thread), and a recipe written back onto an armature
(``store_recipe``), so that Synthesize Motion redoes it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.derived import rebase, rebased_horizon, run_up_cycles
from ..core.graph import GraphError
from ..core.objectives import Objective
from ..core.recipes import Recipe, Start, fallback_chain, fixed_period
from ..core.search import MAX_NEIGHBOURS, SearchSettings
from . import poselib
from .graph import (
    graph_from_settings,
    read_start_joints,
    state_names,
    state_poses,
    store_graph,
)
from .rig import Rig, read_rig, typed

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
FLIGHT_FROM = [("anywhere", "Anywhere", "Every flight"),
               ("modifiable", "Searched States",
                "Only flights taking off while a searched state runs (the hop that becomes "
                "a leap)"),
               ("states", "States", "Only flights taking off while one of Flight States runs")]
BLEND_CHECKS = [("none", "None", "No blend check"),
                ("leap", "Leap", "Blends with the cycle all land, their longest flight "
                 "growing with the blend (Figure 6D)"),
                ("stop_distance", "Stop Distance", "Blends with the cycle running on all "
                 "stand, their stopping distance monotone in the blend (Figure 7C)"),
                ("speed", "Speed", "Blends all stay up, their speed monotone in the blend"),
                ("distance", "Distance", "Blends all stay up, their distance monotone in the "
                 "blend")]
METHODS = [("anneal", "Annealing", "Simulated annealing (the paper's choice)"),
           ("greedy", "Greedy", "Accept only improvements"),
           ("cma", "CMA-ES", "Covariance matrix adaptation")]


class RecipeSettings:
    """Objective, horizon and search: the recipe's side of ``ob.posecontrol`` (assembled in
    ``props``; the graph and the start pose and pitch are ``graph``'s)."""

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
    lift_weight: FloatProperty(name="Lift Weight", default=0.0, min=0.0,
                               description="Score units per m by which the lower-stepping "
                               "foot's median lift falls short of Lift Target")
    lift_target: FloatProperty(name="Lift Target", default=0.0, min=0.0, unit="LENGTH",
                               description="How high a stepping foot should lift")
    flight_weight: FloatProperty(name="Flight Weight", default=0.0, min=0.0,
                                 description="Score units per m of the longest flight (a "
                                 "leap's size)")
    flight_from: EnumProperty(name="Flights Counted", items=FLIGHT_FROM, default="anywhere")
    flight_states: StringProperty(name="Flight States",
                                  description="Flights Counted from States: the states a "
                                  "counted flight takes off in, separated by spaces")
    leap_weight: FloatProperty(name="Leap Weight", default=0.0, min=0.0,
                               description="Score units per unit by which the counted "
                               "flight's hop falls short of a leap: its advance short of Leap "
                               "Ratio times the other hops', its flight outdone by another's")
    leap_ratio: FloatProperty(name="Leap Ratio", default=1.5, min=1.0,
                              description="How many times the other hops' median advance "
                              "the leap's hop should advance")
    leap_penalty: FloatProperty(name="Leap Penalty", default=0.0, min=0.0,
                                description="Score units taken from every trial that is not "
                                "yet a leap (or falls): as large as the scores differ, any "
                                "leap outranks every hop that runs further")
    settle_weight: FloatProperty(name="Settle Weight", default=0.0, min=0.0,
                                 description="Score units per s by which the body comes to "
                                 "rest later than Settle After (a stop within one hop)")
    settle_after: FloatProperty(name="Settle After", default=0.0, min=0.0,
                                unit="TIME_ABSOLUTE",
                                description="Rest this long after the first searched state "
                                "begins costs nothing")
    pitch_margin: FloatProperty(name="Pitch Margin", default=0.0, min=0.0, max=1.5,
                                subtype="ANGLE", unit="ROTATION",
                                description="Search calls a fall this much before the tilt "
                                "limit, so the gait keeps room for a leap or a blend")
    # An unwound graph's family with the cycle it was unwound from (Figures 6D and 7C):
    # without the check a leap or stop found here may have blends that fall.
    blend_check: EnumProperty(name="Blend Check", items=BLEND_CHECKS, default="none",
                              description="Unwound graphs: accept only a result whose 17 "
                              "blends with the cycle stay up and whose measure is monotone "
                              "along them, and count a trial as fallen when a guard blend "
                              "falls")
    blend_guard: IntProperty(name="Guard Blends", default=3, min=1, max=15,
                             description="Blends with the cycle each trial also runs, evenly "
                             "spaced (3: t = 1/4, 1/2, 3/4)")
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
    restart_sigma: FloatProperty(name="Restart Step", default=0.0, min=0.0, max=1.0,
                                 description="CMA-ES initial step of every climb after the "
                                 "first (0: the CMA Step)")
    count_falls: BoolProperty(name="Count Falls", default=True,
                              description="Among trials that fall, rank those with fewer "
                              "falls (their own and their guard blends') first")
    count_falls_fallback: BoolProperty(
        name="Count Falls Again", default=False,
        description="With Count Falls off: where the result falls or fails its checks, search "
        "again with falls counted and keep that result if it passes them all")
    neighbours: IntProperty(name="Neighbours", default=0, min=0, max=MAX_NEIGHBOURS,
                            description="Each trial also runs this many copies of itself, "
                            "every parameter moved a little, and each copy that falls counts "
                            "against it (as a fall, or by Neighbour Penalty): a gait with room "
                            "for a leap, blend or variation. Each costs one more rollout a "
                            "trial")
    neighbour_noise: FloatProperty(name="Neighbour Noise", default=0.01, min=1e-6, max=0.5,
                                   description="How far the neighbours move: a normal draw "
                                   "of this fraction of each parameter's range")
    neighbour_penalty: FloatProperty(name="Neighbour Penalty", default=0.0, min=0.0,
                                     description="Score each neighbour that falls costs, "
                                     "then counted as no fall; 0: each counts as a fall, "
                                     "which ranks before any score")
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
    # The scene's cycle, which an unwound chain is made of: what the blend check blends with,
    # the run-up unwinds in front and the fallback searches more copies of.
    cycle = graph_from_settings(s, rig, unwound=False) if graph.topology == "unwound" else None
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
                            pitch_margin=typed(s.pitch_margin),
                            lift_weight=typed(s.lift_weight),
                            lift_target=typed(s.lift_target),
                            flight_weight=typed(s.flight_weight), flight_from=s.flight_from,
                            flight_states=tuple(state_names(s.flight_states)),
                            leap_weight=typed(s.leap_weight), leap_ratio=typed(s.leap_ratio),
                            leap_penalty=typed(s.leap_penalty),
                            settle_weight=typed(s.settle_weight),
                            settle_after=typed(s.settle_after),
                            cycle_s=fixed_period(graph) if s.objective == "cycle_speed" else 0.0),
        search=SearchSettings(random_trials=s.random_trials, keep=s.keep,
                              local_trials=s.local_trials, method=s.method, batch=s.batch,
                              seed=s.seed, cma_sigma=typed(s.cma_sigma), popsize=s.popsize,
                              restarts=s.restarts, restart_sigma=typed(s.restart_sigma),
                              count_falls=s.count_falls,
                              count_falls_fallback=s.count_falls_fallback and not s.count_falls,
                              neighbours=s.neighbours,
                              neighbour_noise=typed(s.neighbour_noise),
                              neighbour_penalty=typed(s.neighbour_penalty),
                              random_spread=typed(s.random_spread),
                              temperature=typed(s.temperature) or None,
                              cooling=typed(s.cooling), paper_exact=s.paper_exact),
        horizon=typed(s.horizon),
        start=Start(pitch=typed(s.start_pitch), joints=read_start_joints(ob, rig),
                    samples=s.start_samples, pitch_jitter=typed(s.start_pitch_jitter)),
        validate_gait=s.gait_check and graph.topology == "cyclic",
        **_blend_check(s, cycle),
        run_up=typed(s.unwind_run_up) if graph.topology == "unwound" else 0.0,
        fallback_graph=_fallback(s, graph, cycle),
    )
    if recipe.run_up:
        # The scene's cycle is what the chain unwinds, as a base's synthesized cycle is for
        # a recipe: the run-up's turns are unwound in front of it here, before the search.
        # The same chain with more copies searched: the first chain's run-up (core's run).
        fallback = None if recipe.fallback_graph is None else rebase(
            replace(recipe, graph=recipe.fallback_graph), cycle, run_up_cycles(recipe, cycle))
        recipe = replace(recipe, graph=rebase(recipe, cycle), fallback_graph=fallback,
                         horizon=rebased_horizon(recipe, cycle), run_up=0.0)
    return Request(ob.name, rig, recipe, trials or None, s.threads or None,
                   object_uid=ob.session_uid, states=state_poses(s))


def _fallback(s, graph, cycle):
    """The chain with If None Stands's copies searched (None: no second search)."""
    searched = state_names(s.unwind_fallback)
    if not searched:
        return None
    if cycle is None:
        raise GraphError(f"If None Stands ({s.unwind_fallback}) searches more copies of an "
                         "unwound chain: set Unwind Cycles, or clear it")
    try:
        return fallback_chain(graph, cycle, searched)
    except GraphError as exc:
        raise GraphError(f"If None Stands: {exc}") from None


def _blend_check(s, cycle) -> dict:
    """The recipe's blend check and the cycle it blends with (the states before unwinding)."""
    if s.blend_check == "none":
        return {}
    if cycle is None:
        raise GraphError(f"Blend Check ({s.blend_check}) blends the searched states with the "
                         "cycle they were unwound from: set Unwind Cycles, or Blend Check to "
                         "None")
    return {"blend_check": s.blend_check, "blend_guard": s.blend_guard, "unwound_from": cycle}


def store_recipe(ob, recipe, base_graph=None) -> None:
    """The recipe's graph (poses as new pose assets), objective and search on the armature,
    so that Synthesize Motion redoes the recipe. An unwound recipe's graph is stored as the
    cyclic ``base_graph`` it unwinds (its base's synthesized cycle) and the unwinding."""
    if recipe.graph.topology == "unwound" and base_graph is None:
        raise GraphError(f"{recipe.name!r} unwinds its base's cycle: store it with the base's "
                         "synthesized graph")
    s = ob.posecontrol
    o, sr = recipe.objective, recipe.search
    s.objective, s.falls, s.fall_penalty = o.kind, o.falls, o.fall_penalty
    s.energy_weight, s.slide_weight = o.energy_weight, o.slide_weight
    s.airborne_weight = o.airborne_weight
    s.strike_weight, s.strike_limit = o.strike_weight, o.strike_limit
    s.pitch_margin = o.pitch_margin
    s.lift_weight, s.lift_target = o.lift_weight, o.lift_target
    s.flight_weight, s.flight_from = o.flight_weight, o.flight_from
    s.flight_states = " ".join(o.flight_states)
    s.leap_weight, s.leap_ratio, s.leap_penalty = o.leap_weight, o.leap_ratio, o.leap_penalty
    s.settle_weight, s.settle_after = o.settle_weight, o.settle_after
    s.horizon, s.start_pitch = recipe.horizon, recipe.start.pitch
    s.gait_check = recipe.validate_gait
    s.blend_check, s.blend_guard = recipe.blend_check or "none", recipe.blend_guard
    s.random_trials, s.keep, s.local_trials = sr.random_trials, sr.keep, sr.local_trials
    s.method, s.batch, s.seed = sr.method, sr.batch, sr.seed
    s.cma_sigma, s.popsize, s.restarts = sr.cma_sigma, sr.popsize, sr.restarts
    s.restart_sigma, s.count_falls = sr.restart_sigma, sr.count_falls
    s.count_falls_fallback = sr.count_falls_fallback
    s.neighbours, s.neighbour_noise = sr.neighbours, sr.neighbour_noise
    s.neighbour_penalty = sr.neighbour_penalty
    s.random_spread, s.cooling, s.paper_exact = sr.random_spread, sr.cooling, sr.paper_exact
    s.temperature = sr.temperature or 0.0
    s.start_samples, s.start_pitch_jitter = recipe.start.samples, recipe.start.pitch_jitter
    rig = read_rig(ob)
    if recipe.graph.topology == "unwound":
        store_graph(ob, rig, base_graph, unwound=recipe.graph)
        # Read back, the run-up unwinds its turns in front of the stored cycle, as the run did.
        s.unwind_run_up = recipe.run_up
        if recipe.fallback_graph is not None:
            s.unwind_fallback = " ".join(
                st.name for st in recipe.fallback_graph.states if st.modifiable)
    else:
        store_graph(ob, rig, recipe.graph)
    start = recipe.start.joint_vector(rig.creature)
    s.start_pose = poselib.write_pose(ob, rig, poselib.unique_action_name(
        f"{ob.name} start"), start) if start.any() else None
