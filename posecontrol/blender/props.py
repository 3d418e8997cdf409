"""Properties stored in the .blend, assembled here: each concept's module defines its part
(``creature``: per-bone link settings, the creature's settings, the fall rules and the
ground; ``graph``: the states; ``recipes``: objective and search; ``controller``: the
results; ``bake``: the bake's options; ``variations``, ``blend`` and ``families``: their
sides of ``design``), and ``props`` puts them on ``ob.posecontrol``.

Registered first, so that operators and panels find ``ob.posecontrol``.
"""

from __future__ import annotations

import bpy
from bpy.props import PointerProperty

from .bake import BakeSettings
from .blend import BlendSettings
from .controller import POSECONTROL_PG_result, ResultSettings
from .creature import CreatureSettings, FallRuleSettings, PlacementSettings, POSECONTROL_PG_bone
from .families import FamilySettings
from .graph import GraphSettings, POSECONTROL_PG_state
from .recipes import RecipeSettings
from .variations import PaletteSettings, POSECONTROL_PG_variation


class POSECONTROL_PG_design(PaletteSettings, BlendSettings, FamilySettings,
                            bpy.types.PropertyGroup):
    """Design through selection (Figure 11): the palette, the sliders and the families."""


class POSECONTROL_PG_settings(CreatureSettings, FallRuleSettings, PlacementSettings,
                              GraphSettings, RecipeSettings, ResultSettings, BakeSettings,
                              bpy.types.PropertyGroup):
    """Per armature (``ob.posecontrol``): the creature, its graph, objective and search, the
    results, and design through selection."""

    # variations, sliders and families (design through selection)
    design: PointerProperty(type=POSECONTROL_PG_design)


classes = (POSECONTROL_PG_bone, POSECONTROL_PG_state, POSECONTROL_PG_result,
           POSECONTROL_PG_variation, POSECONTROL_PG_design, POSECONTROL_PG_settings)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()
    bpy.types.Bone.posecontrol = PointerProperty(type=POSECONTROL_PG_bone)
    bpy.types.Object.posecontrol = PointerProperty(type=POSECONTROL_PG_settings)


def unregister():
    del bpy.types.Object.posecontrol
    del bpy.types.Bone.posecontrol
    _unregister()
