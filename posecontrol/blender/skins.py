"""Skins: cosmetic meshes parented to an armature's bones so that renders show what the
creature is (a lamp's shade and base, a cheetah's body and head, a walker's head), where the
simulation sees only capsules. The physics never reads them.

Each part is drawn in armature space at rest (x forward, z up, y out of the side-view plane)
and parented to its bone with the inverse of the bone's rest frame, so it follows the bone
whatever its roll. A creature whose links are not a bundled one's gets one capsule per link.
"""

from __future__ import annotations

import bmesh
import bpy
from mathutils import Matrix, Vector

from ..core.creature import Creature

# name: (viewport/Workbench colour RGBA, roughness)
MATERIALS = {
    "skin": ((0.8, 0.6, 0.4, 1.0), 0.6),
    "foot": ((0.35, 0.45, 0.6, 1.0), 0.6),
    "lamp": ((0.86, 0.87, 0.84, 1.0), 0.35),
    "lamp metal": ((0.45, 0.47, 0.5, 1.0), 0.25),
    "bulb": ((1.0, 0.92, 0.6, 1.0), 0.1),
    "cheetah": ((0.85, 0.62, 0.3, 1.0), 0.7),
    "cheetah dark": ((0.25, 0.18, 0.12, 1.0), 0.7),
}


def material(name: str):
    """The skin material ``name``, made once per file; its colour is both the viewport
    colour (Workbench) and the node tree's base colour (EEVEE, Cycles)."""
    full = f"posecontrol {name}"
    mat = bpy.data.materials.get(full)
    if mat is not None:
        return mat
    colour, roughness = MATERIALS[name]
    mat = bpy.data.materials.new(full)
    mat.diffuse_color, mat.roughness = colour, roughness
    if getattr(mat, "node_tree", None) is None and hasattr(mat, "use_nodes"):
        mat.use_nodes = True  # 4.x: nodes are opt-in; 5.x always has a tree
    bsdf = next((n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None) if (
        mat.node_tree) else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = colour
        bsdf.inputs["Roughness"].default_value = roughness
    return mat


def _v(x: float, z: float, y: float = 0.0) -> Vector:
    """A side-view point (x forward, z up) in armature space, ``y`` out of the plane."""
    return Vector((x, y, z))


class Part:
    """One bone's mesh, built from primitives in armature space, one material each."""

    def __init__(self):
        self.bm = bmesh.new()
        self.materials: list[str] = []

    def _index(self, name: str) -> int:
        if name not in self.materials:
            self.materials.append(name)
        return self.materials.index(name)

    def _add(self, made: dict, name: str) -> None:
        index = self._index(name)
        for face in {f for v in made["verts"] for f in v.link_faces}:
            face.material_index = index
            face.smooth = True

    def sphere(self, centre: Vector, radii, name: str, segments: int = 24) -> Part:
        radii = (radii,) * 3 if isinstance(radii, (int, float)) else radii
        m = Matrix.Translation(centre) @ Matrix.Diagonal((*radii, 1.0))
        self._add(bmesh.ops.create_uvsphere(self.bm, u_segments=segments,
                                            v_segments=segments // 2, radius=1.0, matrix=m),
                  name)
        return self

    def tube(self, a: Vector, b: Vector, ra: float, rb: float, name: str, *,
             caps: bool = True, segments: int = 20) -> Part:
        """A (truncated) cone from ``a`` (radius ``ra``) to ``b`` (radius ``rb``)."""
        axis = b - a
        up = "X" if abs(axis.normalized().y) > 0.9 else "Y"  # a track along its up is undefined
        m = Matrix.Translation((a + b) / 2) @ axis.to_track_quat("Z", up).to_matrix().to_4x4()
        self._add(bmesh.ops.create_cone(self.bm, cap_ends=caps, segments=segments,
                                        radius1=ra, radius2=rb, depth=axis.length,
                                        matrix=m), name)
        return self

    def capsule(self, a: Vector, b: Vector, r: float, name: str) -> Part:
        self.tube(a, b, r, r, name, caps=False)
        return self.sphere(a, r, name, 16).sphere(b, r, name, 16)

    def mesh(self, name: str):
        mesh = bpy.data.meshes.new(name)
        self.bm.to_mesh(mesh)
        self.bm.free()
        for m in self.materials:
            mesh.materials.append(material(m))
        return mesh


def _link_capsule(link, name: str) -> Part:
    (hx, hz), (tx, tz) = link.head, link.tail
    return Part().capsule(_v(hx, hz), _v(tx, tz), link.radius, name)


def _walker(c: Creature) -> dict[str, Part]:
    parts = {link.name: _link_capsule(link, "foot" if link.ground_contact_allowed else "skin")
             for link in c.links}
    torso = next(link for link in c.links if link.name == "torso")
    tx, tz = torso.tail
    neck = tz + torso.radius
    parts["torso"].capsule(_v(tx, neck - 0.02), _v(tx, neck + 0.06), 0.045, "skin")
    parts["torso"].sphere(_v(tx + 0.01, neck + 0.16), (0.095, 0.09, 0.115), "skin")
    return parts


def _luxo(c: Creature) -> dict[str, Part]:
    links = {link.name: link for link in c.links}
    base, lower, upper, head = (links[n] for n in ("base", "lower_arm", "upper_arm", "head"))
    (bx0, bz), (bx1, _) = base.head, base.tail
    centre, r = (bx0 + bx1) / 2, (bx1 - bx0) / 2
    foot = Part()
    # A weighted round base, seen edge-on from the side camera, with the arm's pivot on it.
    foot.tube(_v(centre, bz - base.radius), _v(centre, bz + 0.6 * base.radius), r, 0.92 * r,
              "lamp", segments=40)
    foot.sphere(_v(*lower.head), (0.03, 0.035, 0.022), "lamp metal", 16)
    parts = {"base": foot}
    for link in (lower, upper):
        arm = Part()
        a, b = _v(*link.head), _v(*link.tail)
        for y in (-0.022, 0.022):  # a Luxo's arms are pairs of rods with a spring
            arm.capsule(a + Vector((0, y, 0)), b + Vector((0, y, 0)), 0.007, "lamp metal")
        arm.tube(a.lerp(b, 0.25), a.lerp(b, 0.7), 0.012, 0.012, "lamp metal", segments=12)
        arm.tube(_v(*link.head) + Vector((0, -0.03, 0)), _v(*link.head) + Vector((0, 0.03, 0)),
                 0.016, 0.016, "lamp metal", segments=12)
        parts[link.name] = arm
    (hx, hz), (tx, tz) = head.head, head.tail
    a, b = _v(hx, hz), _v(tx, tz)
    along = (b - a).normalized()
    shade = Part()
    # The shade: a short neck at the hinge, then a cone opening along the head bone.
    shade.tube(a - 0.02 * along, a + 0.035 * along, 0.022, 0.026, "lamp", segments=24)
    shade.tube(a + 0.035 * along, b + 0.02 * along, 0.03, 0.095, "lamp", caps=False,
               segments=40)
    shade.sphere(a + 0.03 * along, 0.03, "lamp", 24)
    shade.sphere(b - 0.025 * along, 0.04, "bulb", 20)
    parts["head"] = shade
    return parts


def _cheetah(c: Creature) -> dict[str, Part]:
    parts = {link.name: _link_capsule(
        link, "cheetah dark" if link.ground_contact_allowed else "cheetah") for link in c.links}
    torso = next(link for link in c.links if link.name == "torso")
    (x0, z), (x1, _) = torso.head, torso.tail
    mid, half = (x0 + x1) / 2, (x1 - x0) / 2
    body = Part()
    # A deep chest, a narrow waist, haunches: three ellipsoids along the torso bone.
    body.sphere(_v(mid, z + 0.01), (half + 0.05, 0.1, 0.1), "cheetah", 32)
    body.sphere(_v(x1 - 0.12, z - 0.01), (0.26, 0.13, 0.16), "cheetah", 24)
    body.sphere(_v(x0 + 0.1, z + 0.02), (0.2, 0.12, 0.12), "cheetah", 24)
    body.capsule(_v(x1 + 0.02, z + 0.04), _v(x1 + 0.2, z + 0.14), 0.07, "cheetah")  # neck
    head = _v(x1 + 0.27, z + 0.16)
    body.sphere(head, (0.1, 0.08, 0.085), "cheetah", 24)
    body.sphere(head + Vector((0.09, 0.0, -0.025)), (0.06, 0.05, 0.045), "cheetah", 16)
    body.sphere(head + Vector((0.145, 0.0, -0.02)), 0.016, "cheetah dark", 8)  # nose
    for y in (-0.045, 0.045):
        body.tube(head + Vector((-0.03, y, 0.06)), head + Vector((-0.04, y, 0.12)), 0.03,
                  0.004, "cheetah dark", segments=10)  # ears
        body.sphere(head + Vector((0.05, 1.6 * y, 0.02)), 0.012, "cheetah dark", 8)  # eyes
    # A long tail held out level behind, its tip curled up and dark. Held low (0.14 m under
    # the back at 0.7 m) it went 11 cm into the ground when the bound's push pitched the
    # body 37 degrees nose up (cheetah_bound seed 5); level, it clears the ground by 6.5 cm
    # or more through seeds 1-8.
    tail = [_v(x0 - 0.06, z + 0.05), _v(x0 - 0.3, z + 0.03), _v(x0 - 0.52, z + 0.02),
            _v(x0 - 0.7, z + 0.05), _v(x0 - 0.82, z + 0.12)]
    for k, (a, b) in enumerate(zip(tail, tail[1:])):
        body.capsule(a, b, 0.026 - 0.004 * k, "cheetah dark" if k == 3 else "cheetah")
    parts["torso"] = body
    return parts


DESIGNS = {"walker": _walker, "luxo": _luxo, "cheetah": _cheetah}


def design(creature: Creature) -> dict[str, Part]:
    """{link: part} for ``creature``: the bundled creature's design when its links are a
    bundled creature's, else a capsule per link."""
    from ..core.creatures import bundled

    maker = DESIGNS.get(creature.name)
    if maker is not None:
        names = [link.name for link in bundled(creature.name).links]
        if [link.name for link in creature.links] == names:
            return maker(creature)
    return {link.name: _link_capsule(link, "foot" if link.ground_contact_allowed else "skin")
            for link in creature.links}


def add_skin(ob, creature: Creature, collection) -> list:
    """One mesh object per link, parented to its bone, so renders show the creature; the
    creature's metres are armature units here (the armature is built at scale 1)."""
    made = []
    for link_name, part in design(creature).items():
        bone = ob.data.bones[link_name]
        name = f"{ob.name}.{link_name}"
        skin = bpy.data.objects.new(name, part.mesh(name))
        collection.objects.link(skin)
        skin.parent = ob
        skin.parent_type = "BONE"
        skin.parent_bone = bone.name
        # A bone child's frame is the bone's rest frame moved to its tail; the parts are
        # drawn in armature space, so undo that frame.
        skin.matrix_parent_inverse = (bone.matrix_local @ Matrix.Translation(
            (0.0, bone.length, 0.0))).inverted()
        made.append(skin)
    return made
