"""Runs inside a real Blender GUI (under Xvfb, started by test_real_blender.py): the sidebar's
Pose Control tab, Synthesize with INVOKE_DEFAULT, progress while it runs, Esc cancelling one
run (Blender's event simulation), a second run finishing, a run whose rig is edited (cancelled,
nothing written), a file loaded mid-run (the worker stops); screenshots along the way.

    blender --enable-event-simulate --python gui_session.py -- REPORT.json SHOTS_DIR

Writes REPORT.json (what it saw) and quits; the pytest side asserts on the report.
"""

import json
import subprocess
import sys
import time
import traceback
from pathlib import Path

import bpy

argv = sys.argv[sys.argv.index("--") + 1:]
REPORT, SHOTS = Path(argv[0]), Path(argv[1])
SHOTS.mkdir(parents=True, exist_ok=True)
REPORT.parent.mkdir(parents=True, exist_ok=True)
report = {"steps": [], "errors": []}


def note(step, **values):
    report["steps"].append({"step": step, "t": round(time.monotonic() - START, 2), **values})


def screenshot(name):
    # bpy.ops.screen.screenshot writes a black PNG under Xvfb; the X server's own dump works.
    path = SHOTS / f"{name}.png"
    try:
        subprocess.run(f"xwd -root -silent | xwdtopnm 2>/dev/null | pnmtopng > '{path}'",
                       shell=True, check=True, timeout=30)
        report.setdefault("screenshots", []).append(str(path))
    except Exception as exc:  # a missing screenshot is reported, not fatal
        report["errors"].append(f"screenshot {name}: {exc}")


def extension_module(name="background"):
    for key, module in sys.modules.items():
        if key.endswith(f".blender.{name}") and key.startswith("bl_ext."):
            return module
    raise RuntimeError(f"the extension's {name} module is not loaded")


def background_module():
    return extension_module("background")


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region


def override():
    window, area, region = view3d()
    return bpy.context.temp_override(window=window, area=area, region=region,
                                     screen=window.screen)


def creature():
    return bpy.data.objects["luxo"]


def start_synthesis():
    with override():
        status = bpy.ops.posecontrol.synthesize("INVOKE_DEFAULT")
    return sorted(status)


def running():
    return [w for w in background_module().WORK.values() if w.running]


def steps():
    """The session, one yield per timer tick."""
    with override():
        bpy.ops.posecontrol.add_creature(creature="luxo")
    ob = creature()
    settings = ob.posecontrol
    settings.random_trials, settings.local_trials = 20, 200
    window, area, _ = view3d()
    area.spaces.active.show_region_ui = True
    yield 0.5  # the sidebar's region gets its tabs once it has been drawn
    ui = next(r for r in area.regions if r.type == "UI")
    ui.active_panel_category = "Pose Control"
    note("sidebar", category=ui.active_panel_category)
    yield 1.0
    screenshot("1-panel")

    note("invoke 1", status=start_synthesis())
    deadline = time.monotonic() + 60
    while not running() or running()[0].fraction <= 0.0:
        if time.monotonic() > deadline:
            raise RuntimeError("the first synthesis never showed progress")
        yield 0.1
    work = running()[0]
    note("progress", fraction=work.fraction, status=work.status())
    screenshot("2-running")
    window.event_simulate(type="ESC", value="PRESS")
    yield 0.5
    note("after esc", running=len(running()), results=len(settings.results),
         actions=sorted(a.name for a in bpy.data.actions if "posecontrol" in a.name))

    settings.local_trials = 60
    note("invoke 2", status=start_synthesis())
    deadline = time.monotonic() + 240
    while running() or not len(settings.results):
        if time.monotonic() > deadline:
            raise RuntimeError("the second synthesis did not finish in 240 s")
        yield 0.25
    result = settings.results[0]
    with override():
        bpy.context.scene.frame_set(60)
    note("finished", results=len(settings.results), action=result.action.name,
         animated=ob.animation_data.action.name if ob.animation_data else None,
         distance=result.distance, trials=result.trials,
         fcurves=sum(1 for _ in iter_fcurves(result.action)),
         gait_check=result.gait_outcome, gait_text=result.gait_text,
         result_box=extension_module("panels").result_lines(result))
    yield 0.5
    screenshot("3-result")
    # the result box sits below the fold of a 1000-pixel screen: scroll the sidebar to it
    ui = next(r for r in area.regions if r.type == "UI")
    with bpy.context.temp_override(window=window, area=area, region=ui, screen=window.screen):
        for _ in range(4):
            bpy.ops.view2d.scroll_down(page=True)
    yield 0.5
    screenshot("4-result-box")

    # the graph as drawn (every state the rest pose, no trials): it stands, and passes
    settings.random_trials, settings.local_trials = 0, 0
    note("invoke 3", status=start_synthesis())
    deadline = time.monotonic() + 60
    while running() or len(settings.results) < 2:
        if time.monotonic() > deadline:
            raise RuntimeError("the third synthesis did not finish in 60 s")
        yield 0.25
    result = settings.results[1]
    note("standing", gait_check=result.gait_outcome, gait_text=result.gait_text,
         result_box=extension_module("panels").result_lines(result))
    yield 0.5
    screenshot("5-standing")

    # the Bone properties' Pose Control Link panel: hinge axis, range, ground contact
    ob.data.bones.active = ob.data.bones[1]
    props = next(a for a in window.screen.areas if a.type == "PROPERTIES")
    props.spaces.active.context = "BONE"
    note("bone panel", bone=ob.data.bones.active.name)
    yield 1.0
    screenshot("4-bone")

    # A bone deleted while a run goes on: that run is cancelled and writes nothing.
    outcomes = []
    synthesis = extension_module("synthesis")
    apply_job = synthesis.apply_job

    def recorded(context, job):
        outcomes.append(apply_job(context, job))
        return outcomes[-1]

    synthesis.apply_job = recorded
    settings.random_trials, settings.local_trials = 20, 40
    written = written_data()
    note("invoke 4", status=start_synthesis())
    with override():
        bpy.ops.object.mode_set(mode="EDIT")
        ob.data.edit_bones.remove(ob.data.edit_bones["head"])
        bpy.ops.object.mode_set(mode="OBJECT")
    deadline = time.monotonic() + 120
    while running() or not outcomes:
        if time.monotonic() > deadline:
            raise RuntimeError("the run with a deleted bone did not end in 120 s")
        yield 0.25
    synthesis.apply_job = apply_job
    note("bone deleted during a run", outcome=list(outcomes[0]), results=len(settings.results),
         unchanged=written_data() == written)

    # A file loaded while a run goes on: Blender ends the modal operator (cancel()) and the
    # worker stops; nothing is left running.
    with override():  # a fresh lamp: the first one lost its head
        bpy.ops.posecontrol.add_creature(creature="luxo")
    bpy.context.view_layer.objects.active.posecontrol.local_trials = 40000
    note("invoke 5", status=start_synthesis())
    deadline = time.monotonic() + 60
    while not running() or running()[0].fraction <= 0.0:
        if time.monotonic() > deadline:
            raise RuntimeError("the fifth synthesis never showed progress")
        yield 0.1
    work = running()[0]
    operator = bpy.types.POSECONTROL_OT_synthesize
    cancel, cancelled = operator.cancel, []

    def recording_cancel(self, context):
        cancelled.append(work.thread.is_alive())
        return cancel(self, context)

    operator.cancel = recording_cancel
    with override():
        bpy.ops.wm.read_homefile(app_template="")
    yield 1.0
    operator.cancel = cancel
    note("file loaded during a run", worker_alive=work.thread.is_alive(),
         running=len(background_module().WORK), cancel_calls=len(cancelled))


def written_data():
    return {kind: sorted(d.name for d in getattr(bpy.data, kind))
            for kind in ("actions", "texts", "objects")}


class Stderr:
    """sys.stderr, and every Python traceback Blender prints there goes into the report
    (an exception in an operator callback does not stop the session)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text):
        if "Traceback" in text:
            report["errors"].append(f"stderr: {text.strip()[:500]}")
        return self.stream.write(text)

    def __getattr__(self, name):
        return getattr(self.stream, name)


sys.stderr = Stderr(sys.stderr)


def iter_fcurves(action):
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                yield from bag.fcurves


SESSION = steps()
START = time.monotonic()


def tick():
    try:
        return next(SESSION)
    except StopIteration:
        pass
    except Exception:
        report["errors"].append(traceback.format_exc())
    try:
        REPORT.write_text(json.dumps(report, indent=1))
    finally:
        bpy.ops.wm.quit_blender()  # never leave a GUI running that the test waits on
    return None


bpy.app.timers.register(tick, first_interval=2.0, persistent=True)  # past a file load
