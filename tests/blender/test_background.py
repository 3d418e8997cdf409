"""The modal path of the long operators, without a window: in the bpy module
``bpy.app.background`` is True, so ``invoke`` runs ``execute`` blocking; these tests start the
modal path themselves (``_start_modal``) with stand-ins for the context, the window manager
and the events, and drive it the way Blender's event loop would."""

import re
import threading
import time

import pytest

bpy = pytest.importorskip("bpy")

from posecontrol.blender import background, panels, synthesis  # noqa: E402


class Event:
    def __init__(self, type, value="NOTHING"):
        self.type, self.value = type, value


TIMER, ESC, MOUSE = Event("TIMER"), Event("ESC", "PRESS"), Event("MOUSEMOVE")


class WindowManager:
    """Records what the operator asks of the window manager."""

    def __init__(self):
        self.timers, self.removed, self.handlers = [], [], []
        self.progress = []  # ("begin", lo, hi), ("update", value), ("end",)

    def event_timer_add(self, time_step, window=None):
        timer = object()
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer):
        self.removed.append(timer)

    def modal_handler_add(self, operator):
        self.handlers.append(operator)
        return True

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))


class Workspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class Context:
    def __init__(self, active_object=None, scene=None):
        self.active_object, self.scene = active_object, scene
        self.window_manager, self.workspace = WindowManager(), Workspace()
        self.window = self.screen = None


class Reports:
    def report(self, level, message):
        self.__dict__.setdefault("reports", []).append((set(level), message))


class Probe(Reports, background.BackgroundOperator):
    """A long operator whose worker does what the test says: ``body(cancel, progress)``."""

    def __init__(self, body):
        self.body = body
        self.applied = []

    def prepare(self, context):
        return background.Work("Probe object", "Probe", self.body)

    def apply(self, context, work):
        self.applied.append((work.result, threading.current_thread() is threading.main_thread()))
        return "FINISHED", "INFO", f"applied {work.result}"


class Gate:
    """A worker body that reports half-way, then waits to be released or cancelled."""

    def __init__(self, result="done"):
        self.halfway, self.release, self.result = threading.Event(), threading.Event(), result
        self.saw_cancel = False

    def __call__(self, cancel, progress):
        progress(0.5, "half way")
        self.halfway.set()
        while not self.release.wait(0.01):
            if cancel.is_set():
                self.saw_cancel = True
                return None
        return self.result


def drive(op, context, seconds=60.0):
    """TIMER events until the operator stops passing them through, as Blender's loop would."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        status = op.modal(context, TIMER)
        if status != {"PASS_THROUGH"}:
            return status
        time.sleep(0.02)
    raise AssertionError(f"still running after {seconds} s")


@pytest.fixture
def clean_registry():
    yield
    background.cancel_all()


def test_a_running_worker_shows_progress_then_applies_on_the_main_thread(clean_registry):
    gate = Gate()
    op, context = Probe(gate), Context()
    assert op._start_modal(context) == {"RUNNING_MODAL"}
    wm = context.window_manager
    assert wm.handlers == [op] and len(wm.timers) == 1 and wm.progress == [("begin", 0, 1000)]
    assert background.running("Probe object", "Probe") is op._work
    assert gate.halfway.wait(10)
    assert op.modal(context, MOUSE) == {"PASS_THROUGH"}  # the viewport stays usable
    assert op.modal(context, TIMER) == {"PASS_THROUGH"}
    assert wm.progress[-1] == ("update", 500)
    assert context.workspace.status[-1] == "Pose Control: Probe: half way  (Esc to cancel)"
    assert op.applied == []
    gate.release.set()
    assert drive(op, context) == {"FINISHED"}
    assert op.applied == [("done", True)]
    assert wm.removed == wm.timers and wm.progress[-1] == ("end",)
    assert context.workspace.status[-1] is None
    assert op.reports == [({"INFO"}, "applied done")]
    assert background.running("Probe object", "Probe") is None


def test_esc_cancels_the_worker_and_applies_nothing(clean_registry):
    gate = Gate()
    op, context = Probe(gate), Context()
    op._start_modal(context)
    assert gate.halfway.wait(10)
    assert op.modal(context, ESC) == {"CANCELLED"}
    assert gate.saw_cancel and not op._work.running  # joined before returning
    assert op.applied == []
    assert op.reports == [({"INFO"}, "Probe cancelled; nothing changed")]
    assert context.window_manager.removed == context.window_manager.timers
    assert context.window_manager.progress[-1] == ("end",)
    assert not background.WORK


def test_a_worker_exception_becomes_an_error_report(clean_registry):
    def body(cancel, progress):
        raise ValueError("the horizon must be positive")

    op, context = Probe(body), Context()
    op._start_modal(context)
    assert drive(op, context) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, "Probe failed: ValueError: the horizon must be positive")]
    assert op.applied == [] and not background.WORK
    assert context.window_manager.removed == context.window_manager.timers


def test_bad_input_starts_nothing():
    class Refusing(Probe):
        def prepare(self, context):
            self.report({"ERROR"}, "Select an armature")
            return None

    op, context = Refusing(Gate()), Context()
    assert op._start_modal(context) == {"CANCELLED"}
    assert context.window_manager.timers == [] and context.window_manager.handlers == []
    assert not background.WORK


def test_cancel_all_stops_a_running_worker(clean_registry):
    # What the load_pre / undo_pre / redo_pre handlers call.
    gate = Gate()
    op, context = Probe(gate), Context()
    op._start_modal(context)
    assert gate.halfway.wait(10)
    background.cancel_all()
    assert gate.saw_cancel and not op._work.running and not background.WORK
    # Where the operator outlives the change (undo), its next timer ends it, changing nothing.
    assert op.modal(context, TIMER) == {"CANCELLED"}
    assert op.applied == [] and op.reports == [({"INFO"}, "Probe cancelled; nothing changed")]


def test_reloading_the_file_stops_a_running_worker(registered, clean_registry):
    gate = Gate()
    op, context = Probe(gate), Context()
    op._start_modal(context)
    assert gate.halfway.wait(10)
    bpy.ops.wm.read_homefile(app_template="")
    assert gate.saw_cancel and not op._work.running and not background.WORK


# -- the real synthesize operator on the modal path -------------------------------------------

class Synthesize(Reports, synthesis.Synthesize):
    def __init__(self, trials):
        self.trials = trials


class Layout:
    """Records a panel's labels and progress bars."""

    def __init__(self):
        self.labels, self.bars = [], []

    def label(self, text="", icon="NONE"):
        self.labels.append(text)

    def progress(self, factor=0.0, text=""):
        self.bars.append((factor, text))

    def operator(self, idname, **_kw):
        self.labels.append(idname)


def _luxo():
    assert bpy.ops.posecontrol.add_creature(creature="luxo") == {"FINISHED"}
    ob = bpy.context.active_object
    ob.posecontrol.horizon = 1.0
    return ob


PROGRESS = re.compile(r"(generate|modify) trial (\d+) of (\d+), best -?\d+\.\d{3}")


def test_synthesize_on_the_modal_path_bakes_its_result(blank, clean_registry):
    ob = _luxo()
    op, context = Synthesize(trials=6), Context(ob, blank.scene)
    assert op._start_modal(context) == {"RUNNING_MODAL"}
    assert drive(op, context) == {"FINISHED"}
    assert PROGRESS.fullmatch(op._work.text) and op._work.text.startswith("modify trial 6 of 6")
    [(level, message)] = op.reports
    results = ob.posecontrol.results
    trusted = results[0].trusted  # a 6-trial hop may well fail its gait check: it says so
    assert level == ({"INFO"} if trusted else {"WARNING"})
    assert message.startswith(f"Result 1{'' if trusted else ' (do not trust it)'}: score ")
    assert f"gait check: {results[0].gait_text}" in message
    assert len(results) == 1 and results[0].trials == 6
    assert results[0].action is not None and results[0].controller is not None
    assert context.window_manager.removed == context.window_manager.timers
    assert not synthesis.JOBS


def test_panel_shows_a_running_synthesis_and_esc_changes_nothing(blank, clean_registry):
    ob = _luxo()
    actions = sorted(a.name for a in bpy.data.actions)
    op, context = Synthesize(trials=100000), Context(ob, blank.scene)
    op._start_modal(context)
    deadline = time.monotonic() + 30
    while not PROGRESS.fullmatch(op._work.text) and time.monotonic() < deadline:
        assert op.modal(context, TIMER) == {"PASS_THROUGH"}
        time.sleep(0.02)
    assert PROGRESS.fullmatch(op._work.text)
    layout = Layout()
    panels.VIEW3D_PT_posecontrol_synthesize.draw(type("Panel", (), {"layout": layout}), context)
    status, *_ = layout.labels
    assert PROGRESS.search(status) and status.startswith("Pose Control: Synthesis: ")
    assert "posecontrol.synthesize" not in layout.labels  # no second start while it runs
    assert not bpy.ops.posecontrol.synthesize.poll()
    [(factor, text)] = layout.bars
    trials, total = map(int, PROGRESS.fullmatch(text).groups()[1:])
    assert total == 100000 and 0 < factor == pytest.approx(trials / total, abs=1e-3)
    assert op.modal(context, ESC) == {"CANCELLED"}
    assert op.reports == [({"INFO"}, "Synthesis cancelled; nothing was changed")]
    assert len(ob.posecontrol.results) == 0 and sorted(a.name for a in bpy.data.actions) == actions
    assert not synthesis.JOBS and bpy.ops.posecontrol.synthesize.poll()


# -- the rig edited while the worker runs: the run is cancelled, nothing is written ----------

def _user_data():
    """Names of what a synthesis writes into the file."""
    return {kind: sorted(d.name for d in getattr(bpy.data, kind))
            for kind in ("actions", "texts", "objects")}


def _delete_bone(ob, name):
    bpy.ops.object.mode_set(mode="EDIT")
    ob.data.edit_bones.remove(ob.data.edit_bones[name])
    bpy.ops.object.mode_set(mode="OBJECT")


def _rename_bone(ob, old, new):
    ob.data.bones[old].name = new


def _delete_pose_asset(ob, state):
    bpy.data.actions.remove(next(s for s in ob.posecontrol.states if s.name == state).pose)


EDITS = {
    "bone deleted": (lambda ob: _delete_bone(ob, "head"), "bone 'head' was deleted"),
    "bone renamed": (lambda ob: _rename_bone(ob, "head", "shade"),
                     "bone 'head' was renamed to 'shade'"),
    "armature deleted": (lambda ob: bpy.data.objects.remove(ob),
                         "the armature 'luxo' was deleted"),
    "pose asset deleted": (lambda ob: _delete_pose_asset(ob, "B"),
                           "state 'B''s pose asset 'luxo B' was deleted"),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_a_rig_edited_during_the_run_cancels_it_and_writes_nothing(blank, clean_registry,
                                                                      edit):
    ob = _luxo()
    change, what = EDITS[edit]
    op, context = Synthesize(trials=6), Context(ob, blank.scene)
    assert op._start_modal(context) == {"RUNNING_MODAL"}
    # The worker never touches bpy and its result is applied on a later timer event, so an
    # edit made now is one made while the run is going on.
    change(ob)
    before = _user_data()
    assert drive(op, context) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, f"Synthesis cancelled: {what} during the run; nothing "
                           "was written (synthesize again)")]
    assert _user_data() == before
    if edit != "armature deleted":
        assert len(ob.posecontrol.results) == 0 and ob.animation_data is None
    assert not synthesis.JOBS and context.window_manager.removed == context.window_manager.timers


def test_an_armature_renamed_during_the_run_still_gets_its_result(blank, clean_registry):
    ob = _luxo()
    op, context = Synthesize(trials=6), Context(ob, blank.scene)
    op._start_modal(context)
    ob.name = "Lamp"
    assert drive(op, context) == {"FINISHED"}
    assert len(ob.posecontrol.results) == 1 and ob.animation_data.action.name.startswith("Lamp")
    assert not synthesis.JOBS


def test_a_result_that_fails_half_written_leaves_nothing_behind(blank, clean_registry,
                                                                monkeypatch):
    ob = _luxo()
    mine = bpy.data.actions.new("my own action")
    ob.animation_data_create().action = mine
    original = synthesis.bake.bake

    def bake_then_fail(*args, **kwargs):
        original(*args, **kwargs)  # the action is made, assigned, mine stashed on the NLA
        raise OSError("no space left on device")

    monkeypatch.setattr(synthesis.bake, "bake", bake_then_fail)
    before, frames = _user_data(), (blank.scene.frame_start, blank.scene.frame_end)
    op, context = Synthesize(trials=6), Context(ob, blank.scene)
    op._start_modal(context)
    assert drive(op, context) == {"CANCELLED"}
    assert op.reports == [({"ERROR"}, "Synthesis result could not be written (OSError: no "
                           "space left on device); nothing was written")]
    assert _user_data() == before
    assert ob.animation_data.action == mine and len(ob.animation_data.nla_tracks) == 0
    assert len(ob.posecontrol.results) == 0
    assert (blank.scene.frame_start, blank.scene.frame_end) == frames


def test_blender_ending_the_operator_stops_the_worker_and_applies_nothing(clean_registry):
    # Blender calls cancel() when it ends a modal operator itself: the window closes, a
    # file is loaded.
    gate = Gate()
    op, context = Probe(gate), Context()
    op._start_modal(context)
    assert gate.halfway.wait(10)
    op.cancel(context)
    assert gate.saw_cancel and not op._work.running and not background.WORK
    assert op.applied == [] and not hasattr(op, "reports")
    wm = context.window_manager
    assert wm.removed == wm.timers and wm.progress[-1] == ("end",)
    assert context.workspace.status[-1] is None
