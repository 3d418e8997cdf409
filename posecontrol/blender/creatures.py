"""Creatures in Blender: a core creature built as an armature (bones, gains, skin), a bundled
one added with a stage (ground, following camera) and its recipe's graph, and any rig exported
as MJCF for MuJoCo. (Reading an armature back into a creature is ``rig``.)"""

from __future__ import annotations

import math
from pathlib import Path

import bmesh
import bpy
from bpy.props import EnumProperty, FloatVectorProperty, StringProperty
from bpy_extras.io_utils import ExportHelper
from mathutils import Vector

from ..core import recipes
from ..core.creature import Creature
from ..core.creatures import bundled
from ..core.mjcf import to_mjcf
from ..core.recipes import Recipe
from .channels import NORMAL
from .creature import store_fall_rules
from .recipes import store_recipe
from .rig import RigError, armature_poll, read_rig
from .skins import add_skin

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


GROUND = "posecontrol ground"
GROUND_MATCH = 1e-3  # m: an existing ground plane this close to the rig's floor is its ground


def add_stage(ob, *, follow: bool = True):
    """A ground plane under a bundled creature (made once, where the first one stands), a
    side camera that follows the root bone, and a sun. The plane lies at the armature's
    z = 0, the core creature's ground, so the rig simulates as `run` does; a creature standing
    at another height keeps its own rest floor as its ground."""
    scene = bpy.context.scene
    collection = scene.collection
    bpy.context.view_layer.update()
    floor = ob.matrix_world.translation.z
    if GROUND not in bpy.data.objects:
        bm = bmesh.new()
        bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=1.0)
        mesh = bpy.data.meshes.new(GROUND)
        bm.to_mesh(mesh)
        bm.free()
        ground_mat = bpy.data.materials.new(GROUND)
        ground_mat.diffuse_color = (0.7, 0.72, 0.68, 1.0)
        mesh.materials.append(ground_mat)
        ground = bpy.data.objects.new(GROUND, mesh)
        ground.scale = (200.0, 30.0, 1.0)  # 400 m of track, deep enough for the camera
        ground.location = (ob.location.x, ob.location.y, floor)
        collection.objects.link(ground)
        bpy.context.view_layer.update()
    ground = bpy.data.objects[GROUND]
    if abs(ground.matrix_world.translation.z - floor) < GROUND_MATCH:
        ob.posecontrol.ground_object = ground
    bones = ob.data.bones
    root = next(b for b in bones if b.parent is None)
    lo, hi = _box([c for c in ob.children if c.type in SOLID] or [ob])
    height, width = hi.z - floor, hi.x - lo.x
    # 50 mm lens, 16:9: the frame is 0.72 x 0.405 of the distance; the creature fills about
    # 60 % of its height or half its width, with room to move.
    distance = max(height / (0.405 * 0.6), width / (0.72 * 0.5), 1.5)
    cam_data = bpy.data.cameras.new(f"{ob.name} camera")
    cam = bpy.data.objects.new(f"{ob.name} camera", cam_data)
    centre_x = 0.5 * (lo.x + hi.x)
    # following, the camera's x is an offset from the root's: the creature's centre
    x = centre_x - (ob.matrix_world @ root.head_local).x if follow else centre_x
    cam.location = (x, ob.location.y - distance, floor + 0.5 * height)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)  # looking along +y at the x/z plane
    collection.objects.link(cam)
    if follow:
        con = cam.constraints.new("COPY_LOCATION")
        con.name = "follow root"
        con.target, con.subtarget = ob, root.name
        con.use_y = con.use_z = False
        con.use_offset = True  # camera x = its own x + the root's x
    scene.camera = cam
    if not any(o.type == "LIGHT" for o in scene.objects):
        light = bpy.data.lights.new("sun", "SUN")
        light.energy = 1.5  # W/m^2 (new lights get 10, which burns out EEVEE and Cycles)
        sun = bpy.data.objects.new("posecontrol sun", light)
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

    location: FloatVectorProperty(
        name="Location", subtype="TRANSLATION",
        description="Where the creature stands: the ground under its feet (by default the "
        "3D cursor, moved out in front of anything standing there)")

    def execute(self, context):
        if context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        creature = bundled(self.creature)
        ob = build_armature(creature, collection=context.collection)
        chosen = self.properties.is_property_set("location")
        # The creature's ground (the armature's z = 0) on the spot: its feet stand there.
        spot = Vector(self.location) if chosen else context.scene.cursor.location.copy()
        ob.location = spot
        blocker = None if chosen else clear_of_others(context, ob)
        self.location = ob.location
        add_stage(ob)
        store_recipe(ob, bundled_recipe(self.creature))
        for other in context.view_layer.objects:
            other.select_set(False)
        ob.select_set(True)
        context.view_layer.objects.active = ob
        if blocker is not None:
            moved = spot.y - self.location.y
            self.report({"INFO"}, f"{ob.name} stands {moved:.2f} m in front of the 3D cursor "
                        f"(towards -Y), clear of {blocker!r}; set Location in Adjust Last "
                        "Operation to put it elsewhere")
        return {"FINISHED"}


SOLID = {"MESH", "CURVE", "SURFACE", "META", "FONT"}
CLEARANCE = 0.25  # m between the creature and what it is moved out in front of


def _box(objects):
    """World axis-aligned bounding box (lo, hi) of ``objects``."""
    points = [o.matrix_world @ Vector(c) for o in objects for c in o.bound_box]
    return (Vector([min(p[i] for p in points) for i in range(3)]),
            Vector([max(p[i] for p in points) for i in range(3)]))


def clear_of_others(context, ob) -> str | None:
    """Move ``ob`` (and its skin) towards -y, the side camera's side, until it overlaps no
    visible object of the scene (the startup file's cube stands on the 3D cursor); returns
    the name of the last object it was moved clear of, or None when it stood clear."""
    context.view_layer.update()
    ours = [c for c in ob.children if c.type in SOLID]
    if not ours:
        return None
    others = [o for o in context.scene.objects if o.type in SOLID and o.visible_get()
              and o.parent is not ob and o.name != GROUND]
    moved_clear_of = None
    for _ in range(len(others)):
        lo, hi = _box(ours)
        hit = None
        for other in others:
            olo, ohi = _box([other])
            if all(lo[i] < ohi[i] and olo[i] < hi[i] for i in range(3)):
                hit = other if hit is None or olo.y < _box([hit])[0].y else hit
        if hit is None:
            break
        ob.location.y -= hi.y - _box([hit])[0].y + CLEARANCE
        context.view_layer.update()
        moved_clear_of = hit.name
    return moved_clear_of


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
