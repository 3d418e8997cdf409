"""The "Pose Control" tab of the 3D view's sidebar, the Bone panel, and the menu entries."""

from __future__ import annotations

import bpy

from . import bake
from .background import Work, running
from .creature import describe_bone
from .rig import RigError, read_rig
from .synthesis import JOBS


class POSECONTROL_UL_states(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_prop, index=0):
        row = layout.row(align=True)
        row.alert = item.pose is None  # synthesis refuses a state without its pose asset
        row.prop(item, "name", text="", emboss=False, icon="POSE_HLT")
        row.prop(item, "pose", text="")
        row.prop(item, "duration", text="")


class POSECONTROL_UL_results(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_prop, index=0):
        split = layout.split(factor=0.45)  # room for "Result 12" beside the measures
        split.label(text=item.name, icon="ACTION" if item.gait_outcome == "NONE" else
                    GAIT_ICONS[item.gait_outcome] if item.trusted else "ERROR")
        row = split.row()
        if item.diverged:  # a blown-up simulation measured nothing
            row.label(text="diverged")
            return
        row.label(text=f"{item.score:.3f}")
        row.label(text=f"{item.distance:.2f} m" + (" fell" if item.fell else ""))


RESULT_WIDTH = 34  # characters per line of the result box, beside its icons
GAIT_ICONS = {"NONE": "INFO", "PASSED": "CHECKMARK", "FAILED": "ERROR", "DIVERGED": "ERROR"}


def result_lines(result) -> list[tuple[str, str]]:
    """(text, icon) lines the result box shows: the measures (or the divergence), the gait
    check, and any other warning."""
    if result.diverged:
        lines = [(f"Diverged {result.divergence}", "ERROR")]
    else:
        lines = [(f"Score {result.score:.3f}, {result.distance:.2f} m"
                  + (", fell" if result.fell else ""), "ACTION")]
    if result.gait_outcome == "NONE":
        lines.append(("No gait check: a one-off motion", "INFO"))
    else:
        lines.append((f"Gait check: {result.gait_text}", GAIT_ICONS[result.gait_outcome]))
    if result.schedule_text:
        lines.append((f"Searched states begin at {result.schedule_text}", "TIME"))
    if result.blend_text:
        lines.append((f"Blend check: {result.blend_text}",
                      "CHECKMARK" if result.blend_passed else "ERROR"))
    if result.neighbours_text:
        lines.append((f"Neighbours: {result.neighbours_text}", "INFO"))
    # The core's warnings say the divergence and the failed checks again: show the others.
    said = [result.gait_text] + ([result.divergence.split("; likely cause")[0]]
                                 if result.diverged else [])
    if result.blend_text:
        said.append("fails the blend check")
    for warning in filter(None, result.warnings.split("\n")):
        if not any(s in warning for s in said):
            lines.append((warning[0].upper() + warning[1:], "ERROR"))
    return lines


class _Tab:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Pose Control"

    @classmethod
    def poll(cls, context):
        ob = context.active_object
        return ob is not None and ob.type == "ARMATURE"


class VIEW3D_PT_posecontrol(_Tab, bpy.types.Panel):
    bl_label = "Pose Control"

    def draw(self, context):
        layout = self.layout
        ob = context.active_object
        try:
            rig = read_rig(ob)
        except RigError as exc:
            box = layout.box()
            box.label(text="Not a creature:", icon="ERROR")
            for line in _wrap(str(exc)):
                box.label(text=line)
            return
        creature = rig.creature
        layout.label(text=f"{creature.name}: {len(creature.links)} links, "
                          f"{len(creature.joint_names)} joints, {creature.total_mass:.1f} kg",
                     icon="ARMATURE_DATA")
        s = ob.posecontrol
        col = layout.column(align=True)
        col.prop(s, "timestep")
        col.prop(s, "friction")
        _draw_fall_rules(layout, ob, rig)


def _draw_fall_rules(layout, ob, rig) -> None:
    """The rules that make a trial a fall: root tilt, height and turn, and which bones may
    touch the ground (each bone's setting, with what "At Rest" came to)."""
    s = ob.posecontrol
    col = layout.column(align=True)
    for rule in ("fall_pitch", "fall_height", "fall_turn"):
        row = col.row(align=True)
        row.prop(s, f"use_{rule}", text="")
        sub = row.row(align=True)
        sub.active = getattr(s, f"use_{rule}")
        sub.prop(s, rule)
    allowed = {c.bone: rig.creature.link(c.link).ground_contact_allowed for c in rig.channels}
    feet = [bone for bone, yes in allowed.items() if yes]
    header, body = layout.panel("posecontrol_ground_contact", default_closed=True)
    header.label(text="May touch ground: " + (", ".join(feet) if feet else "none"))
    if body is None:
        return
    col = body.column(align=True)
    for bone in ob.data.bones:
        row = col.row(align=True)
        row.label(text=bone.name, icon="CHECKMARK" if allowed[bone.name] else "BLANK1")
        row.prop(bone.posecontrol, "ground_contact", text="")


class VIEW3D_PT_posecontrol_graph(_Tab, bpy.types.Panel):
    bl_label = "Graph"
    bl_parent_id = "VIEW3D_PT_posecontrol"

    def draw(self, context):
        layout = self.layout
        s = context.active_object.posecontrol
        layout.prop(s, "topology", expand=True)
        row = layout.row()
        row.template_list("POSECONTROL_UL_states", "", s, "states", s, "active_state", rows=4)
        col = row.column(align=True)
        col.operator("posecontrol.state_add", icon="ADD", text="")
        col.operator("posecontrol.state_remove", icon="REMOVE", text="")
        col.separator()
        col.operator("posecontrol.state_move", icon="TRIA_UP", text="").direction = "UP"
        col.operator("posecontrol.state_move", icon="TRIA_DOWN", text="").direction = "DOWN"
        if len(s.states):
            item = s.states[s.active_state]
            box = layout.box()
            box.prop(item, "pose")
            row = box.row()
            row.prop(item, "modifiable")
            row.prop(item, "duration_modifiable")
            box.operator("posecontrol.state_apply", icon="ARMATURE_DATA")
        row = layout.row(align=True)
        row.prop(s, "unwind_cycles")
        sub = row.row()
        sub.enabled = s.unwind_cycles > 0
        sub.prop(s, "unwind_then", text="")
        sub = layout.row()
        sub.enabled = s.unwind_cycles > 0
        sub.prop(s, "unwind_searched")
        sub = layout.row()
        sub.enabled = s.unwind_cycles > 0
        sub.prop(s, "unwind_run_up")
        sub = layout.row()
        sub.enabled = s.unwind_cycles > 0
        sub.prop(s, "unwind_fallback")
        layout.prop(s, "start_pitch")
        layout.prop(s, "start_pose")


class VIEW3D_PT_posecontrol_objective(_Tab, bpy.types.Panel):
    bl_label = "Objective and Search"
    bl_parent_id = "VIEW3D_PT_posecontrol"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        s = context.active_object.posecontrol
        for name in ("objective", "falls", "fall_penalty", "energy_weight", "slide_weight",
                     "airborne_weight", "strike_weight", "strike_limit", "lift_weight",
                     "lift_target", "flight_weight", "flight_from"):
            layout.prop(s, name)
        row = layout.row()
        row.enabled = s.flight_from == "states"
        row.prop(s, "flight_states")
        row = layout.row()
        row.enabled = s.flight_from != "anywhere"
        row.prop(s, "leap_weight")
        row.prop(s, "leap_ratio")
        row = layout.row()
        row.enabled = s.flight_from != "anywhere" and s.leap_weight > 0
        row.prop(s, "leap_penalty")
        for name in ("settle_weight", "settle_after", "pitch_margin", "horizon", "gait_check",
                     "blend_check"):
            layout.prop(s, name)
        row = layout.row()
        row.enabled = s.blend_check != "none"
        row.prop(s, "blend_guard")
        layout.separator()
        for name in ("random_trials", "keep", "local_trials", "method", "batch", "seed",
                     "threads", "cma_sigma", "popsize", "restarts", "restart_sigma", "count_falls",
                     "count_falls_fallback", "neighbours", "neighbour_noise", "neighbour_penalty",
                     "random_spread", "temperature", "cooling", "paper_exact",
                     "start_samples", "start_pitch_jitter"):
            row = layout.row()
            # Searching again with falls counted only means something when they were not.
            row.enabled = ((name != "count_falls_fallback" or not s.count_falls)
                           and (name not in ("neighbour_noise", "neighbour_penalty")
                                or s.neighbours > 0))
            row.prop(s, name)


class VIEW3D_PT_posecontrol_synthesize(_Tab, bpy.types.Panel):
    bl_label = "Synthesize"
    bl_parent_id = "VIEW3D_PT_posecontrol"

    def draw(self, context):
        layout = self.layout
        ob = context.active_object
        job = JOBS.get(ob.name)
        if job is not None:
            _draw_running(layout, job)
        else:
            layout.operator("posecontrol.synthesize", icon="PLAY")
        s = ob.posecontrol
        if len(s.results):
            layout.template_list("POSECONTROL_UL_results", "", s, "results", s,
                                 "active_result", rows=2)
            result = s.results[s.active_result]
            box = layout.box()
            for text, icon in result_lines(result):
                for i, line in enumerate(_wrap(text, RESULT_WIDTH)):
                    box.label(text=line, icon=icon if i == 0 else "BLANK1")
            col = layout.column()
            col.prop(result, "action")
            col.prop(result, "controller")
            col.operator("posecontrol.rebake", icon="FILE_REFRESH")
            if result.suggested_timestep:
                col.operator("posecontrol.use_suggested_timestep", icon="TIME",
                             text=f"Use {1000 * result.suggested_timestep:g}-ms Timestep")


class VIEW3D_PT_posecontrol_bake(_Tab, bpy.types.Panel):
    """Where the creature stands and how results are baked."""

    bl_label = "Bake"
    bl_parent_id = "VIEW3D_PT_posecontrol"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        s = context.active_object.posecontrol
        layout.prop(s, "ground_object")
        bake.draw_settings(layout, s)


class VIEW3D_PT_posecontrol_variations(_Tab, bpy.types.Panel):
    """Design through selection (Figure 11): a palette of similar variations and one slider
    per member blending the creature's controller toward it."""

    bl_label = "Variations"
    bl_parent_id = "VIEW3D_PT_posecontrol"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        ob = context.active_object
        d = ob.posecontrol.design
        work = running(ob.name, "Variations")
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(d, "count")
        row.prop(d, "seed")
        row = col.row(align=True)
        row.prop(d, "tolerance")
        row.prop(d, "upright", text="Upright")
        row = col.row(align=True)
        row.prop(d, "directions_per_round")
        row.prop(d, "rounds")
        col.prop(d, "copy_scale")
        if work is not None:
            _draw_running(layout, work)
            return
        layout.operator("posecontrol.variations_generate", icon="LIGHTPROBE_GRID")
        if not len(d.variations):
            return
        box = layout.box()
        box.label(text=f"Centre {d.metric} {d.nominal_value:.3f} {d.unit}, band "
                       f"{d.band_low:.3f}..{d.band_high:.3f}", icon="ARMATURE_DATA")
        col = box.column(align=True)
        for i, item in enumerate(d.variations):
            col.prop(item, "weight", slider=True,
                     text=f"{i + 1}: {item.value:.3f} {d.unit}")
        box.label(text=f"Blend: {d.blend_speed:.3f} {d.unit}, re-baked in "
                       f"{d.last_rebake_ms:.0f} ms")
        if d.message:
            for line in _wrap(d.message):
                box.label(text=line, icon="ERROR")
        row = layout.row(align=True)
        row.operator("posecontrol.design_keep", icon="CHECKMARK")
        row.operator("posecontrol.design_reset", icon="LOOP_BACK", text="Reset")
        row = layout.row(align=True)
        row.operator("posecontrol.variations_generate", text="Replace Palette",
                     icon="FILE_REFRESH").source = "BLEND"
        row.operator("posecontrol.variations_clear", icon="TRASH", text="")
        if d.collection is not None:
            layout.prop(d.collection, "hide_viewport", text="Hide Copies")


class VIEW3D_PT_posecontrol_family(_Tab, bpy.types.Panel):
    """Speed and leap-size sliders: the family's blend that reaches the value."""

    bl_label = "Family"
    bl_parent_id = "VIEW3D_PT_posecontrol"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        ob = context.active_object
        d = ob.posecontrol.design
        layout.prop(d, "family_kind", expand=True)
        layout.prop(d, "family_end", expand=True)
        col = layout.column(align=True)
        if d.family_end == "RESULT":
            col.prop(d, "family_result")
        else:
            row = col.row(align=True)
            row.prop(d, "family_directions")
            row.prop(d, "family_local_trials")
        work = running(ob.name, "Family")
        if work is not None:
            _draw_running(layout, work, esc=False)
            return
        layout.operator("posecontrol.family_build", icon="DRIVER_DISTANCE")
        if not d.family_token:
            return
        if d.family_built_kind != d.family_kind:
            layout.label(text="Built for another kind: build again", icon="ERROR")
            return
        unit = "m/s" if d.family_kind == "GAIT" else "m"
        box = layout.box()
        box.label(text=f"Reachable {d.family_low:.3f}..{d.family_high:.3f} {unit}, "
                       f"monotone {d.family_monotone:.0%}")
        row = box.row(align=True)
        row.prop(d, "family_speed" if d.family_kind == "GAIT" else "family_leap")
        work = running(ob.name, "Scheduled bake")
        if work is not None:
            row.label(text="baking", icon="TIME")
        else:  # key the slider (I over it) across the timeline, then bake along it
            row.operator("posecontrol.family_bake_animated", text="Bake Animated",
                         icon="ACTION")
        box.prop(d, "family_accuracy")
        for line in _wrap(d.family_message):
            box.label(text=line)
        _draw_schedule(box, d.family_schedule_json)


class BONE_PT_posecontrol(bpy.types.Panel):
    bl_label = "Pose Control Link"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "bone"

    @classmethod
    def poll(cls, context):
        return context.bone is not None and context.object is not None and (
            context.object.type == "ARMATURE")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        s = context.bone.posecontrol
        layout.prop(s, "mass")
        layout.prop(s, "radius")
        layout.prop(s, "ground_contact")
        col = layout.column(align=True)
        for icon, line in describe_bone(context.object, context.bone.name):
            for i, part in enumerate(_wrap(line, 34)):  # the Properties editor is narrow
                col.label(text=part, icon=icon if i == 0 else "BLANK1")
        if context.bone.parent is None:
            return
        layout.prop(s, "use_gains")
        col = layout.column()
        col.enabled = s.use_gains
        for name in ("kp", "kd", "torque_limit", "rotor_inertia"):
            col.prop(s, name)


class VIEW3D_MT_posecontrol_creature_add(bpy.types.Menu):
    bl_idname = "VIEW3D_MT_posecontrol_creature_add"
    bl_label = "Pose-Control Creature"

    def draw(self, context):
        for key, label in (("walker", "Walker"), ("luxo", "Luxo"), ("cheetah", "Cheetah")):
            self.layout.operator("posecontrol.add_creature", text=label).creature = key


def _menu_add(self, context):
    self.layout.menu(VIEW3D_MT_posecontrol_creature_add.bl_idname, icon="ARMATURE_DATA")


def _menu_export(self, context):
    self.layout.operator("posecontrol.export_mjcf", text="Pose-Control Creature (MJCF .xml)")


def _draw_running(layout, work: Work, *, esc: bool = True) -> None:
    layout.label(text=work.status(), icon="TIME")
    layout.progress(factor=work.fraction, text=work.text)
    if esc:
        layout.label(text="Esc cancels")


def _draw_schedule(layout, text: str, rows: int = 8) -> None:
    """Where the animated value changed the controller: time, state, value asked, reached."""
    if not text:
        return
    import json

    visits = json.loads(text).get("schedule", [])
    shown = [v for i, v in enumerate(visits) if i == 0 or v["target"] != visits[i - 1]["target"]]
    col = layout.column(align=True)
    for v in shown[:rows]:
        col.label(text=f"{v['time']:.2f} s {v['state']}: {v['requested']:.3f} -> "
                       f"{v['reached']:.3f}" + (" (clipped)" if v["clipped"] else ""),
                  icon="KEYFRAME" if not v["clipped"] else "ERROR")
    if len(shown) > rows:
        col.label(text=f"... {len(shown) - rows} more changes")


def _wrap(text: str, width: int = 42) -> list[str]:
    lines, line = [], ""
    for word in text.split():
        if len(line) + len(word) + 1 > width and line:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + ([line] if line else [])


classes = (POSECONTROL_UL_states, POSECONTROL_UL_results, VIEW3D_PT_posecontrol,
           VIEW3D_PT_posecontrol_graph, VIEW3D_PT_posecontrol_objective,
           VIEW3D_PT_posecontrol_synthesize, VIEW3D_PT_posecontrol_bake,
           VIEW3D_PT_posecontrol_variations,
           VIEW3D_PT_posecontrol_family, BONE_PT_posecontrol,
           VIEW3D_MT_posecontrol_creature_add)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.VIEW3D_MT_armature_add.append(_menu_add)
    bpy.types.TOPBAR_MT_file_export.append(_menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(_menu_export)
    bpy.types.VIEW3D_MT_armature_add.remove(_menu_add)
    _unregister()
