"""The Add menu's creatures: where they stand, and skins that read as what they are."""

import math

import bpy
import pytest
from mathutils import Vector

from posecontrol.blender.creatures import GROUND
from posecontrol.blender.rig import read_rig
from posecontrol.core.creatures import BUNDLED


def _box(objects):
    points = [o.matrix_world @ Vector(c) for o in objects for c in o.bound_box]
    return (Vector([min(p[i] for p in points) for i in range(3)]),
            Vector([max(p[i] for p in points) for i in range(3)]))


def _overlap(a, b) -> bool:
    (alo, ahi), (blo, bhi) = a, b
    return all(alo[i] < bhi[i] and blo[i] < ahi[i] for i in range(3))


def _skin(ob):
    return {o.parent_bone: o for o in ob.children if o.type == "MESH"}


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_a_new_creature_stands_on_the_cursor_in_front_of_the_startup_cube(blank, name):
    cube = bpy.data.objects["Cube"]  # the factory startup file's, on the 3D cursor
    assert bpy.ops.posecontrol.add_creature(creature=name) == {"FINISHED"}
    ob = bpy.context.active_object
    blank.view_layer.update()
    assert not _overlap(_box(_skin(ob).values()), _box([cube]))
    assert ob.location.y < -1.0  # moved towards the side camera and the front view
    assert tuple(ob.location.xz) == pytest.approx((0.0, 0.0))
    # its ground is the stage's plane, at the core creature's ground: it simulates as `run`
    assert ob.posecontrol.ground_object is bpy.data.objects[GROUND]
    assert read_rig(ob).ground == pytest.approx(0.0, abs=1e-6)


def test_a_creature_at_a_free_spot_stands_exactly_on_the_cursor(blank):
    blank.scene.cursor.location = (4.0, 3.0, 1.5)
    assert bpy.ops.posecontrol.add_creature(creature="walker") == {"FINISHED"}
    ob = bpy.context.active_object
    assert tuple(ob.location) == pytest.approx((4.0, 3.0, 1.5))
    # the stage's ground is laid at its feet, so it is the creature's ground
    assert ob.posecontrol.ground_object.location.z == pytest.approx(1.5)
    assert read_rig(ob).ground == pytest.approx(0.0, abs=1e-6)
    camera = blank.scene.camera
    assert camera.location.y < ob.location.y - 3.0  # in front, looking at its side


def test_a_location_asked_for_is_kept_even_inside_another_object(blank):
    assert bpy.ops.posecontrol.add_creature(creature="luxo", location=(0, 0, 0.25)) == {
        "FINISHED"}
    ob = bpy.context.active_object
    assert tuple(ob.location) == pytest.approx((0.0, 0.0, 0.25))


def test_skins_read_as_a_lamp_a_cheetah_and_a_walker(blank):
    # Luxo: a shade much wider than the head's collision capsule, a round base as deep
    # as it is long.
    bpy.ops.posecontrol.add_creature(creature="luxo", location=(0, -5, 0))
    luxo = bpy.context.active_object
    skin, links = _skin(luxo), {link.name: link for link in BUNDLED["luxo"]().links}
    lo, hi = _box([skin["head"]])
    assert hi.z - lo.z > 1.8 * (2 * links["head"].radius)  # the mouth, seen from the side
    lo, hi = _box([skin["base"]])
    assert hi.y - lo.y == pytest.approx(hi.x - lo.x, rel=0.05)
    # Cheetah: a head ahead of the torso bone, a tail behind it.
    bpy.ops.posecontrol.add_creature(creature="cheetah", location=(0, -10, 0))
    cheetah = bpy.context.active_object
    torso = cheetah.data.bones["torso"]
    lo, hi = _box([_skin(cheetah)["torso"]])
    head_x, tail_x = (cheetah.matrix_world @ torso.tail_local).x, (
        cheetah.matrix_world @ torso.head_local).x
    assert hi.x > head_x + 0.3 and lo.x < tail_x - 0.6
    # Walker: a head above the torso.
    bpy.ops.posecontrol.add_creature(creature="walker", location=(0, -15, 0))
    walker = bpy.context.active_object
    top = (walker.matrix_world @ walker.data.bones["torso"].tail_local).z
    assert _box([_skin(walker)["torso"]])[1].z > top + 0.2


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_each_skin_part_moves_with_its_bone(blank, name):
    bpy.ops.posecontrol.add_creature(creature=name, location=(1, -4, 0))
    ob = bpy.context.active_object
    for pbone in ob.pose.bones:
        pbone.rotation_euler.z = 0.4 if pbone.parent else 0.0
    ob.pose.bones[0].location = (0.1, 0.2, 0.0)
    blank.view_layer.update()
    for bone_name, part in _skin(ob).items():
        pbone, bone = ob.pose.bones[bone_name], ob.data.bones[bone_name]
        want = ob.matrix_world @ pbone.matrix @ bone.matrix_local.inverted()
        got = part.matrix_world
        assert all(math.isclose(got[i][j], want[i][j], abs_tol=1e-5)
                   for i in range(4) for j in range(4)), bone_name


@pytest.mark.parametrize("engine", ["workbench", "cycles"])
def test_a_bundled_scene_shows_the_skins_colours_in_workbench_and_cycles(blank, engine,
                                                                          tmp_path):
    from posecontrol.blender import render

    bpy.ops.wm.read_homefile(app_template="", use_empty=True)  # as `run --blend` builds it
    bpy.ops.posecontrol.add_creature(creature="cheetah")
    scene = bpy.context.scene
    render.bundled_look(scene)
    render.setup(scene, engine=engine, resolution=(96, 54))
    if engine == "cycles":
        scene.cycles.samples = 4
    scene.render.filepath = str(tmp_path / "frame.png")
    bpy.ops.render.render(write_still=True)
    rgb = render.read_pixels(tmp_path / "frame.png")[..., :3]
    tan = (rgb[..., 0] - rgb[..., 2] > 0.1) & (rgb.max(axis=-1) < 0.97)
    assert tan.mean() > 0.02  # the cheetah's coat (a few % of the frame), not grey or burnt
    if engine == "cycles":  # a dim sky (the top rows; pixels run bottom-up), not a white glare
        assert rgb[-5:].mean() < 0.8
