"""How a link's joint angle appears on its pose bone: the hinge in the bone's own axes, and
the channels of the bone's rotation mode (quaternion, axis-angle or any Euler order) that
hold the angle when it is posed or keyed.

A link hinges about one axis of its bone, local X or Z, when the bone's roll puts that axis
along the plane normal (``Channel.hinge_axis``); a bone with no axis along it is keyed as a
rotation about the normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from mathutils import Euler, Matrix, Quaternion, Vector

AXIS_TOLERANCE = 1e-4  # |cos| off 1 for a bone axis to count as the hinge axis
NORMAL = Vector((0.0, 1.0, 0.0))  # the hinge axis in armature space
ROTATION_PROPS = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


@dataclass(frozen=True)
class Channel:
    """How one link's joint angle appears on its pose bone, in the bone's own rotation mode."""

    bone: str  # Blender bone name
    link: str  # creature link name (an identifier)
    mode: str  # "EULER": the hinge is the bone's local ``axis``; "QUATERNION": no bone axis is
    axis: int  # local axis index (0 = X, 2 = Z) along the hinge when mode is EULER
    sign: float  # angle = sign * rotation about local ``axis``
    hinge: tuple[float, float, float]  # the hinge axis in bone-local coordinates
    to_local: tuple  # 3x3 rows: armature-space vectors into the pose bone's location space
    rotation_mode: str = "QUATERNION"  # the pose bone's: QUATERNION, AXIS_ANGLE or an order

    @property
    def hinge_axis(self) -> str | None:
        """The bone axis the link hinges about ("X" or "Z"), or None when none is."""
        return "XYZ"[self.axis] if self.mode == "EULER" else None

    @property
    def rotation_path(self) -> str:
        prop = ROTATION_PROPS.get(self.rotation_mode, "rotation_euler")
        return f'pose.bones["{self.bone}"].{prop}'

    @property
    def location_path(self) -> str:
        return f'pose.bones["{self.bone}"].location'

    def quaternion(self, angle: float) -> Quaternion:
        return Quaternion(Vector(self.hinge), angle)

    def rotation_values(self, angle: float, compatible=None) -> list[tuple[int, float]]:
        """(array index, value) pairs that put this bone at ``angle`` (rad) about +y, in
        the bone's rotation mode; ``compatible``: the previous Euler, for continuity."""
        mode = self.rotation_mode
        if mode == "QUATERNION":
            return list(enumerate(self.quaternion(angle)))
        if mode == "AXIS_ANGLE":
            return [(0, angle)] + [(i + 1, self.hinge[i]) for i in range(3)]
        if self.mode == "EULER":
            return [(self.axis, self.sign * angle)]
        euler = self.quaternion(angle).to_euler(mode, *(() if compatible is None
                                                         else (compatible,)))
        return list(enumerate(euler))

    def rotation_series(self, angles) -> dict[int, np.ndarray]:
        """{array index: values} for a series of angles (rad), as ``rotation_values`` gives
        them one at a time; an Euler decomposition follows the previous frame's."""
        a = np.asarray(angles, dtype=float)
        mode = self.rotation_mode
        if mode == "QUATERNION":
            s = np.sin(0.5 * a)
            return {0: np.cos(0.5 * a), **{i + 1: s * self.hinge[i] for i in range(3)}}
        if mode == "AXIS_ANGLE":
            return {0: a, **{i + 1: np.full_like(a, self.hinge[i]) for i in range(3)}}
        if self.mode == "EULER":
            return {self.axis: self.sign * a}
        rows, previous = [], None
        for angle in a:
            values = [v for _, v in self.rotation_values(float(angle), previous)]
            previous = Euler(values, mode)
            rows.append(values)
        return dict(enumerate(np.asarray(rows).T))

    def set_angle(self, pbone, angle: float) -> None:
        """Pose the bone at ``angle`` in its own rotation mode."""
        prop = getattr(pbone, self.rotation_path.rsplit(".", 1)[1])
        for index, value in self.rotation_values(angle):
            prop[index] = value

    def location_values(self, dx: float, dz: float) -> list[float]:
        """Pose-bone location that moves the head by (dx, 0, dz) in armature space."""
        m = Matrix(self.to_local)
        return list(m @ Vector((dx, 0.0, dz)))


def read_channel(pbone, link: str) -> Channel:
    """How ``link``'s angle appears on the pose bone ``pbone``, from its bone's rest matrix."""
    bone = pbone.bone
    m3 = bone.matrix_local.to_3x3()
    hinge = m3.transposed() @ NORMAL  # orthonormal: the inverse is the transpose
    mode, axis, sign = "QUATERNION", -1, 1.0
    for i in (0, 2):
        if abs(abs(hinge[i]) - 1.0) < AXIS_TOLERANCE:
            mode, axis, sign = "EULER", i, math.copysign(1.0, hinge[i])
    to_local = m3.transposed() if bone.use_local_location else Matrix.Identity(3)
    return Channel(bone.name, link, mode, axis, sign, tuple(hinge),
                   tuple(tuple(row) for row in to_local), pbone.rotation_mode)
