"""The pose-control graph (section 2) on an armature: its states (each a pose asset and the
duration before the next), read into a core ``PoseGraph``, and the operators that edit it."""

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

from ..core.graph import Arc, GraphError, PoseGraph, State, unwind, unwinding
from . import poselib
from .rig import (
    Rig,
    RigError,
    armature_poll,
    armature_poll_with,
    read_rig,
    typed,  # float32 properties and keys as the decimals typed
)


class POSECONTROL_PG_state(bpy.types.PropertyGroup):
    # ``name`` (inherited) is the state's name in the graph
    pose: PointerProperty(name="Pose", type=bpy.types.Action,
                          description="Pose asset (a pose-library entry) holding the state's "
                          "desired pose")
    duration: FloatProperty(name="Duration", description="Time in this state before the "
                            "next one", min=0.01, default=0.3, unit="TIME_ABSOLUTE")
    modifiable: BoolProperty(name="Search Pose", default=True,
                             description="Let synthesis change this state's pose")
    duration_modifiable: BoolProperty(name="Search Duration", default=True,
                                      description="Let synthesis change this duration")


class GraphSettings:
    """The graph's side of ``ob.posecontrol`` (assembled in ``props``)."""

    topology: EnumProperty(name="Topology", items=[
        ("cyclic", "Cyclic", "The last state leads back to the first (gaits)"),
        ("linear", "Linear", "A chain; the last pose is held (one-off motions)")],
        default="cyclic")
    states: CollectionProperty(type=POSECONTROL_PG_state)
    active_state: IntProperty(name="Active State")
    # Up to 64: a stop's run-up over a short cycle unwinds ten or more (soft_max: the slider).
    unwind_cycles: IntProperty(name="Unwind Cycles", min=0, max=64, soft_max=8, default=0,
                               description="Unroll this many turns of the cycle into a chain "
                               "(0: no unwinding)")
    unwind_then: EnumProperty(name="Then", items=[
        ("cycle", "Cycle", "Go back into the original cycle"),
        ("hold", "Hold", "Hold the chain's last pose")], default="cycle")
    # A leap changes one hop and the last states of the hop before it, a stop only the last
    # turn: which copies those are is the motion's design, not every turn of a state.
    unwind_searched: StringProperty(name="Searched Copies",
                                    description="The chain's states search changes, as "
                                    "STATE@TURN separated by spaces (\"A@4 B@4 C@4\": the "
                                    "fourth turn only); empty: every turn of each state whose "
                                    "pose is searched")
    # A fast hop can come down too hard for a stop's one searched turn to absorb.
    unwind_fallback: StringProperty(name="If None Stands",
                                    description="Where no trial of the search stays up, "
                                    "search again with these copies, as STATE@TURN separated "
                                    "by spaces (\"C@3 A@4 B@4 C@4\": the landing before the "
                                    "stop too), every searched copy among them; empty: no "
                                    "second search")
    # A stop after three turns of a 0.23-s cycle stops a gait still getting under way.
    unwind_run_up: FloatProperty(name="Run-Up", default=0.0, min=0.0, soft_max=10.0,
                                 unit="TIME_ABSOLUTE",
                                 description="Seconds the cycle runs before the first searched "
                                 "copy: where the cycle is short, more turns are unwound in "
                                 "front (the searched copies renumbered) and the horizon grows "
                                 "by their time (0: the chain as Unwind Cycles makes it)")
    start_pitch: FloatProperty(name="Start Pitch", unit="ROTATION",
                               description="Root pitch at t = 0 (lying down for get-up)")
    start_pose: PointerProperty(name="Start Pose", type=bpy.types.Action,
                                description="Pose asset the joints hold at t = 0 (none: the "
                                "rest pose)")


def read_state_pose(ob, rig: Rig, item) -> tuple[float, ...]:
    """A state's pose from its pose asset; ``GraphError`` naming the state where the asset
    is gone or is not a pose of this rig's hinges."""
    if item.pose is None:
        raise GraphError(f"state {item.name!r} has no pose asset (was it deleted?); pick a "
                         "pose-library entry for it, or remove the state")
    try:
        return tuple(typed(a) for a in poselib.read_pose(ob, rig, item.pose))
    except poselib.PoseError as exc:
        raise GraphError(f"state {item.name!r}: {exc}") from None


def read_start_joints(ob, rig: Rig) -> dict[str, float]:
    """{joint: rad} of the start pose asset (empty: the rest pose); ``GraphError`` for an
    asset that is not a pose of this rig's hinges."""
    action = ob.posecontrol.start_pose
    if action is None:
        return {}
    try:
        angles = poselib.read_pose(ob, rig, action)
    except poselib.PoseError as exc:
        raise GraphError(f"start pose: {exc}") from None
    return dict(zip(rig.creature.joint_names, (typed(a) for a in angles)))


def state_poses(settings) -> tuple[tuple[str, str | None], ...]:
    """(state, pose asset name) of each state: what ``state_changes`` compares against."""
    return tuple((item.name, item.pose.name if item.pose else None) for item in settings.states)


def state_changes(settings, before) -> str | None:
    """The first state of ``before`` (``state_poses``) that was removed or lost its pose
    asset since, in words; None when every one is still there."""
    now = {item.name: item.pose for item in settings.states}
    for name, pose in before:
        if name not in now:
            return f"state {name!r} was removed"
        if now[name] is None:
            return f"state {name!r}'s pose asset {pose!r} was deleted"
    return None


def state_names(text: str) -> list[str]:
    """The state names (STATE or STATE@TURN) typed in a text field, split at commas or
    spaces."""
    return text.replace(",", " ").split()


def graph_from_settings(settings, rig: Rig, *, unwound: bool = True) -> PoseGraph:
    """The states as a core graph, unwound as Unwind Cycles says (``unwound=False``: the
    cycle itself)."""
    joints = rig.creature.joint_names
    if not len(settings.states):
        raise GraphError("the graph has no states; add one from the current pose")
    ob = settings.id_data
    states, names = [], [s.name for s in settings.states]
    for item in settings.states:
        states.append(State(item.name, read_state_pose(ob, rig, item),
                            modifiable=item.modifiable))
    count = len(names) if settings.topology == "cyclic" else len(names) - 1
    arcs = tuple(
        Arc(names[i], names[(i + 1) % len(names)], typed(settings.states[i].duration),
            modifiable=settings.states[i].duration_modifiable)
        for i in range(count)
    )
    graph = PoseGraph(joints, tuple(states), arcs, names[0], topology=settings.topology)
    if unwound and settings.unwind_cycles > 0:
        if settings.topology != "cyclic":
            raise GraphError("only a cyclic graph can be unwound")
        mod = state_names(settings.unwind_searched) or [
            f"{s.name}@{k}" for k in range(1, settings.unwind_cycles + 1)
            for s in settings.states if s.modifiable]
        graph = unwind(graph, settings.unwind_cycles, mod, then=settings.unwind_then)
    return graph


def store_graph(ob, rig: Rig, graph: PoseGraph, unwound: PoseGraph | None = None) -> None:
    """A core graph (cyclic or linear) as ``ob``'s states, replacing any it had: each
    state's pose becomes a new pose asset "<object> <state>", linked to the state. With
    ``unwound``, a chain made of the cyclic ``graph``, the unwinding is stored too."""
    if graph.topology not in ("cyclic", "linear"):
        raise GraphError(f"a {graph.topology} graph cannot be stored as states; store the "
                         "cyclic graph it unwinds and set Unwind Cycles")
    settings = ob.posecontrol
    settings.topology = graph.topology
    settings.unwind_cycles, settings.unwind_then, settings.unwind_searched = 0, "cycle", ""
    settings.unwind_run_up, settings.unwind_fallback = 0.0, ""
    if unwound is not None:
        cycles, searched, then = unwinding(unwound)
        unwind(graph, cycles, searched, then=then)  # refused here if not made of ``graph``
        settings.unwind_cycles, settings.unwind_then = cycles, then
        if settings.unwind_cycles != cycles:  # Blender clamps to the property's range
            raise GraphError(f"{cycles} unwound cycles: Unwind Cycles goes up to "
                             f"{settings.unwind_cycles}")
        settings.unwind_searched = " ".join(searched)
    settings.states.clear()
    for state in graph.states:
        item = settings.states.add()
        item.name, item.modifiable = state.name, state.modifiable
        item.pose = poselib.write_pose(ob, rig, poselib.unique_action_name(
            f"{ob.name} {state.name}"), state.pose)
        arc = graph.arc_from(state.name)
        if arc is not None:
            item.duration, item.duration_modifiable = arc.duration, arc.modifiable
    settings.active_state = 0


# -- operators -----------------------------------------------------------------------------

class POSECONTROL_OT_state_add(bpy.types.Operator):
    """Add a graph state whose pose is a new pose asset of the current pose"""

    bl_idname = "posecontrol.state_add"
    bl_label = "Add State from Pose"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Name", description="State name; empty: the next letter")

    poll = classmethod(armature_poll)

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
        try:
            angles = poselib.current_pose(ob, rig)
        except poselib.PoseError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        pose = poselib.write_pose(ob, rig, poselib.unique_action_name(f"{ob.name} {name}"),
                                  angles)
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

    poll = classmethod(armature_poll)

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

    poll = classmethod(armature_poll)

    def execute(self, context):
        ob = context.active_object
        s = ob.posecontrol
        if not len(s.states):
            self.report({"WARNING"}, "the graph has no states")
            return {"CANCELLED"}
        try:
            rig = read_rig(ob)
            angles = read_state_pose(ob, rig, s.states[s.active_state])
        except (RigError, GraphError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        poselib.apply_pose(ob, rig, angles)
        return {"FINISHED"}


classes = (POSECONTROL_OT_state_add, POSECONTROL_OT_state_remove, POSECONTROL_OT_state_move,
           POSECONTROL_OT_state_apply)
register, unregister = bpy.utils.register_classes_factory(classes)
