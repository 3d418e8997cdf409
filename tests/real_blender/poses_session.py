"""Runs inside a real Blender (background mode, started by test_real_blender.py): a pose made
with Blender's own Create Pose Asset as a state's pose (read, and shown with Show Pose), then
Synthesize Motion on a fresh Walker from the Add menu.

    blender -b --python poses_session.py -- REPORT.json TRIALS

Writes REPORT.json (what it saw) and quits; the pytest side asserts on the report.
"""

import json
import sys
import traceback
from pathlib import Path

import bpy
from mathutils import Quaternion

argv = sys.argv[sys.argv.index("--") + 1:]
REPORT, TRIALS = Path(argv[0]), int(argv[1])
ANGLES = (-0.4, 0.7, -0.3, 0.2, 0.5, -0.25)  # rad, the walker's joints in order
report = {"errors": []}


def extension_module(name):
    for module_name, module in sys.modules.items():
        if module_name.startswith("bl_ext.") and module_name.endswith(f".blender.{name}"):
            return module
    raise RuntimeError(f"the extension's {name} module is not loaded")


def session():
    poselib, rig_module = extension_module("poselib"), extension_module("rig")
    bpy.ops.posecontrol.add_creature(creature="walker")
    ob = bpy.context.active_object
    rig = rig_module.read_rig(ob)
    bpy.ops.object.mode_set(mode="POSE")
    for channel, angle in zip(rig.joint_channels, ANGLES):
        pbone = ob.pose.bones[channel.bone]
        pbone.rotation_mode = "QUATERNION"
        pbone.rotation_quaternion = Quaternion(channel.hinge, angle)
    for pbone in ob.pose.bones:
        pbone.select = True
    report["create"] = sorted(bpy.ops.poselib.create_pose_asset(
        pose_name="my pose", asset_library_reference="LOCAL"))
    bpy.ops.object.mode_set(mode="OBJECT")
    asset = bpy.data.actions["my pose"]
    report["asset"] = asset.asset_data is not None
    report["read"] = list(poselib.read_pose(ob, rig, asset))
    settings = ob.posecontrol
    settings.states[0].pose, settings.active_state = asset, 0
    for pbone in ob.pose.bones:
        pbone.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
    report["rest"] = list(poselib.current_pose(ob, rig))
    report["show"] = sorted(bpy.ops.posecontrol.state_apply())
    report["shown"] = list(poselib.current_pose(ob, rig))

    bpy.ops.posecontrol.add_creature(creature="walker")
    fresh = bpy.context.active_object
    fresh.posecontrol.threads = 1
    report["synthesize"] = sorted(bpy.ops.posecontrol.synthesize(trials=TRIALS))
    result = fresh.posecontrol.results[0]
    report["fresh"] = {"score": result.score, "distance": result.distance,
                       "fell": result.fell, "trials": result.trials}


try:
    session()
except Exception:
    report["errors"].append(traceback.format_exc())
REPORT.parent.mkdir(parents=True, exist_ok=True)
REPORT.write_text(json.dumps(report, indent=1))
