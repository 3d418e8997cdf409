"""Creatures in Blender: a core creature built as an armature (bones, gains, skin), a bundled
one added with a stage (ground, following camera) and its recipe's graph, and any rig exported
as MJCF for MuJoCo. (Reading an armature back into a creature is ``rig``.)"""

from __future__ import annotations

import math
from pathlib import Path

import bmesh
import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper
from mathutils import Matrix

from ..core import recipes
from ..core.creature import Creature, to_mjcf
from ..core.creatures import bundled
from ..core.recipes import Recipe
from .rig import NORMAL, RigError, armature_poll, read_rig, store_fall_rules
from .synthesis import store_recipe


class CreatureSettings:
    """The creature's side of ``ob.posecontrol`` (assembled in ``props``)."""

    creature_name: StringProperty(name="Creature", description="Name stored with results; "
                                  "empty: the object's name")
    description: StringProperty(name="Description")
    timestep: FloatProperty(name="Timestep", default=0.004, min=1e-4, max=0.02,
                            precision=4, unit="TIME_ABSOLUTE")
    friction: FloatProperty(name="Friction", default=1.0, min=0.0)
    # the fall rules are rig.FallRuleSettings


# The recipe each bundled creature comes with from the Add menu: its graph (poses as pose
# assets, timing), objective and search, so Synthesize Motion at once does what `run` does.
# ``examples`` ships in the extension beside the package.
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BUNDLED_RECIPES = {"walker": "walker_walk.toml", "luxo": "luxo_hop.toml",
                   "cheetah": "cheetah_bound.toml"}


def bundled_recipe(creature: str) -> Recipe:
    return recipes.load(EXAMPLES / BUNDLED_RECIPES[creature])


def build_armature(creature: Creature, *, name: str | None = None, collection=None,
                   skin: bool = True):
    """A new armature object for ``creature``, with its sizes and gains on the bones."""
    context = bpy.context
    collection = collection or context.scene.collection
    arm = bpy.data.armatures.new(name or creature.name)
    ob = bpy.data.objects.new(name or creature.name, arm)
    collection.objects.link(ob)
    arm.display_type = "STICK"
    ob.show_in_front = True
    previous = context.view_layer.objects.active
    context.view_layer.objects.active = ob
    mode = ob.mode
    bpy.ops.object.mode_set(mode="EDIT")
    edit = {}
    for link in creature.links:
        eb = arm.edit_bones.new(link.name)
        eb.head = (link.head[0], 0.0, link.head[1])
        eb.tail = (link.tail[0], 0.0, link.tail[1])
        eb.align_roll(NORMAL)  # local Z = +y: the hinge is the Z Euler channel, same sign
        edit[link.name] = eb
    for link in creature.links:
        if link.parent is not None:
            edit[link.name].parent = edit[link.parent]
            edit[link.name].use_connect = False
    bpy.ops.object.mode_set(mode=mode if mode != "EDIT" else "OBJECT")

    for link in creature.links:
        bone, pbone = arm.bones[link.name], ob.pose.bones[link.name]
        s = bone.posecontrol
        s.radius, s.mass = link.radius, link.mass
        s.ground_contact = "YES" if link.ground_contact_allowed else "NO"
        pbone.rotation_mode = "XYZ"
        pbone.lock_rotation = (True, True, False)
        if link.parent is None:
            pbone.lock_location = (False, True, False)
        else:
            pbone.lock_location = (True, True, True)
            s.use_gains = True
            s.kp, s.kd, s.torque_limit = link.kp, link.kd, link.torque_limit
            s.rotor_inertia = link.armature
            pbone.use_ik_limit_z = True
            pbone.ik_min_z, pbone.ik_max_z = link.joint_range
    settings = ob.posecontrol
    settings.creature_name = creature.name
    settings.description = creature.description
    settings.timestep = creature.timestep
    settings.friction = creature.friction
    store_fall_rules(settings, creature)
    if skin:
        add_skin(ob, creature, collection)
    context.view_layer.objects.active = previous if previous is not None else ob
    return ob


def _capsule_mesh(name: str, length: float, radius: float):
    """A capsule along +y from 0 to ``length`` (bone space), as one mesh."""
    bm = bmesh.new()
    bmesh.ops.create_cone(bm, cap_ends=False, segments=16, radius1=radius, radius2=radius,
                          depth=length, matrix=Matrix.Translation((0, length / 2, 0))
                          @ Matrix.Rotation(math.pi / 2, 4, "X"))
    for y in (0.0, length):
        bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=radius,
                                  matrix=Matrix.Translation((0, y, 0)))
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    return mesh


def add_skin(ob, creature: Creature, collection) -> list:
    """One capsule per link, parented to its bone, so renders show the creature."""
    material = bpy.data.materials.get("posecontrol skin") or bpy.data.materials.new(
        "posecontrol skin")
    material.diffuse_color = (0.8, 0.6, 0.4, 1.0)
    foot = bpy.data.materials.get("posecontrol foot") or bpy.data.materials.new(
        "posecontrol foot")
    foot.diffuse_color = (0.35, 0.45, 0.6, 1.0)
    made = []
    for link in creature.links:
        bone = ob.data.bones[link.name]
        mesh = _capsule_mesh(f"{ob.name}.{link.name}", bone.length, link.radius)
        mesh.materials.append(foot if link.ground_contact_allowed else material)
        part = bpy.data.objects.new(f"{ob.name}.{link.name}", mesh)
        collection.objects.link(part)
        part.parent = ob
        part.parent_type = "BONE"
        part.parent_bone = link.name
        # A bone child sits at the bone's tail; put the capsule back on the bone.
        part.matrix_parent_inverse = Matrix.Translation((0.0, -bone.length, 0.0))
        made.append(part)
    return made


def add_stage(ob, *, follow: bool = True):
    """A ground plane at z = 0, a side camera that follows the root bone, and a sun."""
    scene = bpy.context.scene
    collection = scene.collection
    if "posecontrol ground" not in bpy.data.objects:
        bm = bmesh.new()
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=1.0)
        mesh = bpy.data.meshes.new("posecontrol ground")
        bm.to_mesh(mesh)
        bm.free()
        ground_mat = bpy.data.materials.new("posecontrol ground")
        ground_mat.diffuse_color = (0.55, 0.6, 0.55, 1.0)
        mesh.materials.append(ground_mat)
        ground = bpy.data.objects.new("posecontrol ground", mesh)
        ground.scale = (200.0, 3.0, 1.0)
        collection.objects.link(ground)
    bones = ob.data.bones
    height = max(max(b.head_local.z, b.tail_local.z) for b in bones)
    span = max(b.head_local.x for b in bones) - min(b.head_local.x for b in bones)
    distance = 3.0 * max(height, span, 0.3) + 1.0
    cam_data = bpy.data.cameras.new(f"{ob.name} camera")
    cam = bpy.data.objects.new(f"{ob.name} camera", cam_data)
    cam.location = (0.0, -distance, 0.55 * height)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # looking along +y at the x/z plane
    collection.objects.link(cam)
    if follow:
        root = next(b for b in bones if b.parent is None)
        con = cam.constraints.new("COPY_LOCATION")
        con.name = "follow root"
        con.target, con.subtarget = ob, root.name
        con.use_y = con.use_z = False
        con.use_offset = True  # camera x = its own x (0) + the root's x
    scene.camera = cam
    if not any(o.type == "LIGHT" for o in scene.objects):
        sun = bpy.data.objects.new("posecontrol sun", bpy.data.lights.new("sun", "SUN"))
        sun.rotation_euler = (0.6, 0.2, 0.3)
        collection.objects.link(sun)
    return cam


# -- operators -----------------------------------------------------------------------------

class POSECONTROL_OT_add_creature(bpy.types.Operator):
    """Add one of the paper's creatures with a skin, a ground plane, a following camera and
    its recipe's graph, objective and search"""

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
        store_recipe(ob, bundled_recipe(self.creature))
        for other in context.view_layer.objects:
            other.select_set(False)
        ob.select_set(True)
        context.view_layer.objects.active = ob
        return {"FINISHED"}


class POSECONTROL_OT_export_mjcf(bpy.types.Operator, ExportHelper):
    """Export the active creature as an MJCF model for MuJoCo"""

    bl_idname = "posecontrol.export_mjcf"
    bl_label = "Export Creature (MJCF)"

    filename_ext = ".xml"
    filter_glob: StringProperty(default="*.xml", options={"HIDDEN"})

    poll = classmethod(armature_poll)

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


classes = (POSECONTROL_OT_add_creature, POSECONTROL_OT_export_mjcf)
register, unregister = bpy.utils.register_classes_factory(classes)
