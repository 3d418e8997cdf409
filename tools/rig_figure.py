"""Render docs/rig-your-own.png: a hand-drawn rig with each joint's hinge axis and range.

    .venv/bin/python tools/rig_figure.py [OUT.png]

The rig is drawn the way the README's "Rig your own creature" section says (bones in the x/z
plane, rolled so a bone axis is the hinge, Local-Space Limit Rotation constraints); the
picture is what ``read_rig`` makes of it: capsules (blue where the link may touch the
ground), a wedge per joint spanning its range, and a label naming the hinge axis.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import bpy
from mathutils import Matrix, Vector

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bmesh  # noqa: E402 (the bpy module puts bmesh on the path)

import posecontrol.blender as extension  # noqa: E402
from posecontrol.blender.creature import describe_bone  # noqa: E402
from posecontrol.blender.creatures import add_skin  # noqa: E402
from posecontrol.blender.rig import read_rig  # noqa: E402

BONES = [  # name, parent, head, tail, Z axis to roll to, Limit Rotation range (deg) or None
    ("body", None, (0.0, 0, 0.55), (0.5, 0, 0.6), (0, -1, 0), None),
    ("thigh", "body", (0.05, 0, 0.55), (0.0, 0, 0.3), (0, -1, 0), (-40, 70)),
    ("shin", "thigh", (0.0, 0, 0.3), (0.08, 0, 0.06), (0, -1, 0), (-120, 0)),
    ("foot", "shin", (0.08, 0, 0.06), (0.2, 0, 0.04), (0, 0, -1), (-30, 30)),
    ("arm", "body", (0.45, 0, 0.58), (0.5, 0, 0.33), (0, -1, 0), (-80, 80)),
    ("paw", "arm", (0.5, 0, 0.33), (0.52, 0, 0.05), (1, 0, 0), (-20, 90)),
]


def draw(name="hopper"):
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for bone, parent, head, tail, z_axis, _ in BONES:
        eb = arm.edit_bones.new(bone)
        eb.head, eb.tail = head, tail
        eb.align_roll(z_axis)
        if parent:
            eb.parent = made[parent]
        made[bone] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    rig = read_rig(ob)  # rolled: every joint has a bone axis to limit
    for bone, _, _, _, _, limits in BONES:
        if limits is None:
            continue
        axis = rig.channel(bone).hinge_axis.lower()
        sign = rig.channel(bone).sign
        con = ob.pose.bones[bone].constraints.new("LIMIT_ROTATION")
        con.owner_space = "LOCAL"
        lo, hi = sorted(sign * math.radians(v) for v in limits)
        setattr(con, f"use_limit_{axis}", True)
        setattr(con, f"min_{axis}", lo)
        setattr(con, f"max_{axis}", hi)
    return ob


def material(name, rgba):
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.diffuse_color = rgba
    return mat


def wedge(name, centre, direction, lo, hi, radius, mat):
    """A fan in the x/z plane from angle lo to hi (rad, about +y) of ``direction``."""
    bm = bmesh.new()
    c = bm.verts.new(centre)
    steps = max(4, int(abs(hi - lo) / math.radians(5)))
    ring = [bm.verts.new(Vector(centre) + radius * (Matrix.Rotation(lo + (hi - lo) * i / steps,
                                                                    3, "Y") @ direction))
            for i in range(steps + 1)]
    for a, b in zip(ring, ring[1:]):
        bm.faces.new((c, a, b))
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(mat)
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    ob.location.y = -0.05  # in front of the capsules
    return ob


def label(text, location, size=0.028, mat=None):
    curve = bpy.data.curves.new(text[:20], "FONT")
    curve.body, curve.size = text, size
    ob = bpy.data.objects.new(text[:20], curve)
    ob.location = location
    ob.rotation_euler = (math.pi / 2, 0, 0)  # facing the front camera
    if mat:
        curve.materials.append(mat)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def main(out: Path) -> None:
    bpy.ops.wm.read_homefile(use_empty=True)
    extension.register()
    ob = draw()
    rig = read_rig(ob)
    add_skin(ob, rig.creature, bpy.context.scene.collection)
    wedge_mat = material("range", (1.0, 0.8, 0.3, 1.0))
    ink = material("ink", (0.1, 0.1, 0.1, 1.0))
    for link in rig.creature.links:
        if link.parent is None:
            continue
        bone = ob.data.bones[link.name]
        head = Vector((link.head[0], 0.0, link.head[1]))
        tail = Vector((link.tail[0], 0.0, link.tail[1]))
        lo, hi = link.joint_range
        wedge(f"{link.name} range", head, (tail - head).normalized(), lo, hi,
              0.35 * bone.length, wedge_mat)
        dot = wedge(f"{link.name} hinge", head, Vector((1, 0, 0)), 0, 2 * math.pi, 0.012, ink)
        dot.location.y = -0.06  # the hinge axis, seen end on
        channel = rig.channel(link.name)
        lines = [line for _, line in describe_bone(ob, link.name)]
        text = (f"{link.name}: hinge = bone {channel.hinge_axis}"
                f"{'' if channel.sign > 0 else ' (negated)'}\n"
                f"{lines[1].replace('Range: ', 'range ')}")
        if "May touch" in lines[2]:
            text += "\nmay touch the ground"
        right = link.name in ("arm", "paw")
        label(text, (head.x + (0.07 if right else -0.42), -0.1, head.z - 0.02), mat=ink)
    ground = bpy.data.meshes.new("ground")
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=1.0)
    bm.to_mesh(ground)
    bm.free()
    ground.materials.append(material("ground", (0.55, 0.6, 0.55, 1.0)))
    g = bpy.data.objects.new("ground", ground)
    g.location.z = rig.ground
    g.rotation_euler.x = math.pi / 2 - 0.05  # nearly edge-on: a strip under the feet
    g.scale = (2.0, 0.02, 1.0)
    bpy.context.scene.collection.objects.link(g)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.type, cam.data.ortho_scale = "ORTHO", 1.5
    cam.location, cam.rotation_euler = (0.27, -3.0, 0.3), (math.pi / 2, 0, 0)
    bpy.context.scene.collection.objects.link(cam)
    scene = bpy.context.scene
    scene.camera = cam
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "MATERIAL"
    scene.render.resolution_x, scene.render.resolution_y = 900, 520
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"  # flat colours as picked
    scene.world = bpy.data.worlds.new("white")
    scene.display.shading.background_type = "WORLD"
    scene.world.color = (1, 1, 1)
    scene.render.filepath = str(out)
    bpy.ops.render.render(write_still=True)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/rig-your-own.png").resolve())
