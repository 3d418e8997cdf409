"""Long work off the main thread: Synthesize, Variations, Family and the scheduled bake.

An operator reads the scene once into plain data (``prepare``), a ``Work`` runs a plain
function on it in a worker thread (or blocking in background mode, where timers never fire)
and never touches ``bpy``; the operator applies the outcome on the main thread (``apply``).
One registry (``WORK``) holds what is running, and loading, undoing or redoing cancels it.
"""

from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable, MutableMapping
from contextlib import contextmanager

import bpy
from bpy.app.handlers import persistent


class Work:
    """``fn(cancel, progress)`` in a worker; ``progress(fraction, text)`` from any thread."""

    def __init__(self, key: str, label: str, fn: Callable, payload=None):
        self.key, self.label, self.fn, self.payload = key, label, fn, payload
        self.cancel = threading.Event()
        self.fraction = 0.0
        self.text = "starting"
        self.result = None
        self.error: str | None = None
        self.thread: threading.Thread | None = None

    def progress(self, fraction: float, text: str) -> None:
        self.fraction, self.text = float(fraction), text

    def run(self) -> None:
        try:
            self.result = self.fn(self.cancel, self.progress)
        except Exception as exc:  # reaches the user as a report from the main thread
            self.error = f"{type(exc).__name__}: {exc}"
            traceback.print_exc(file=sys.stderr)

    def start(self) -> None:
        # daemon: quitting Blender mid-run must not hang on the worker
        self.thread = threading.Thread(target=self.run, name=f"posecontrol {self.label}",
                                       daemon=True)
        self.thread.start()

    @property
    def running(self) -> bool:
        return self.thread is not None and self.thread.is_alive()

    def status(self) -> str:
        return f"Pose Control: {self.label}: {self.text}"

    def cancelled_message(self) -> str:
        return f"{self.label} cancelled; nothing changed"


WORK: dict[tuple[str, str], Work] = {}  # (object name, label) -> the work running for it


def running(object_name: str, label: str) -> Work | None:
    return WORK.get((object_name, label))


class Running(MutableMapping):
    """``WORK``'s entries of one label, by object name (``synthesis.JOBS["Walker"]``)."""

    def __init__(self, label: str):
        self.label = label

    def __getitem__(self, object_name: str) -> Work:
        return WORK[(object_name, self.label)]

    def __setitem__(self, object_name: str, work: Work) -> None:
        WORK[(object_name, self.label)] = work

    def __delitem__(self, object_name: str) -> None:
        del WORK[(object_name, self.label)]

    def __iter__(self):
        return iter([name for name, label in WORK if label == self.label])

    def __len__(self) -> int:
        return sum(1 for _, label in WORK if label == self.label)


def poll_idle(cls, context, label: str, message: str) -> bool:
    """An operator's poll: False, with ``message``, while ``label`` runs for the active
    object."""
    if running(context.active_object.name, label) is not None:
        cls.poll_message_set(message)
        return False
    return True


JOIN_S = 10.0  # s: how long a cancelled worker may take to notice (it checks every batch)


def cancel_all(join: float = JOIN_S) -> None:
    for work in list(WORK.values()):
        work.cancel.set()
    for work in list(WORK.values()):
        if work.thread is not None:
            work.thread.join(join)
    WORK.clear()


@persistent
def _cancel_on_file_change(*_args):
    # Loading, reloading or undoing replaces the data the work would write into.
    cancel_all()


class BackgroundOperator:
    """Mixin: ``prepare(context) -> Work | None`` (report and return None on bad input) and
    ``apply(context, work) -> (status, level, message)``, both on the main thread."""

    _work: Work | None = None
    _timer = None

    def prepare(self, context) -> Work | None:
        raise NotImplementedError

    def apply(self, context, work: Work) -> tuple[str, str, str]:
        raise NotImplementedError

    def run_blocking(self, work: Work) -> None:
        """The work on the calling thread (override to show progress without a UI)."""
        work.run()

    def _finish(self, context, work: Work):
        status, level, message = finish(context, work, self.apply)
        self.report({level}, message)
        return {status}

    def execute(self, context):
        # Background mode (blender -b, the bpy module): no timers fire, so run blocking.
        work = self.prepare(context)
        if work is None:
            return {"CANCELLED"}
        self.run_blocking(work)
        return self._finish(context, work)

    def invoke(self, context, event):
        if bpy.app.background:
            return self.execute(context)
        return self._start_modal(context)

    def _start_modal(self, context):
        """Start the worker and poll it from timer events (the UI's path)."""
        work = self.prepare(context)
        if work is None:
            return {"CANCELLED"}
        self._work = work
        WORK[(work.key, work.label)] = work
        work.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 1000)
        return {"RUNNING_MODAL"}

    def _cleanup(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        WORK.pop((self._work.key, self._work.label), None)
        redraw(context)

    def cancel(self, context):
        """Blender ends the run itself (its window closes, a file is loaded): the worker
        is stopped and nothing is applied."""
        work = self._work
        if work is None:
            return
        work.cancel.set()
        if work.thread is not None:
            work.thread.join(JOIN_S)
        self._cleanup(context)

    def modal(self, context, event):
        work = self._work
        if event.type == "ESC" and event.value == "PRESS":
            work.cancel.set()
            work.thread.join()
            self._cleanup(context)
            self.report({"INFO"}, work.cancelled_message())
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}  # the viewport stays usable meanwhile
        if work.running:
            context.window_manager.progress_update(int(1000 * work.fraction))
            if context.workspace is not None:
                context.workspace.status_text_set(work.status() + "  (Esc to cancel)")
            redraw(context)
            return {"PASS_THROUGH"}
        self._cleanup(context)
        return self._finish(context, work)


# What writing a result may add, in the order to delete it (users before what they use).
WRITTEN_DATA = ("objects", "collections", "texts", "actions", "meshes", "armatures",
                "cameras", "materials")


@contextmanager
def nothing_left_on_failure(ob, scene):
    """Where the block raises, undo what it wrote: new data-blocks, ``ob``'s action and
    NLA tracks, its result entries and the scene's frame range go back as they were, and
    the exception goes on."""
    before = {kind: {d.session_uid for d in getattr(bpy.data, kind)} for kind in WRITTEN_DATA}
    ad = ob.animation_data
    had_animation = ad is not None
    action, slot = (ad.action, ad.action_slot) if had_animation else (None, None)
    tracks = {t.as_pointer() for t in ad.nla_tracks} if had_animation else set()
    results = ob.posecontrol.results
    count, active = len(results), ob.posecontrol.active_result
    frames = scene.frame_start, scene.frame_end
    try:
        yield
    except BaseException:
        ad = ob.animation_data
        if ad is not None and not had_animation:
            ob.animation_data_clear()
        elif ad is not None:
            for track in [t for t in ad.nla_tracks if t.as_pointer() not in tracks]:
                ad.nla_tracks.remove(track)
            ad.action = action
            if action is not None:
                ad.action_slot = slot
        while len(results) > count:
            results.remove(len(results) - 1)
        ob.posecontrol.active_result = active
        scene.frame_start, scene.frame_end = frames
        for kind in WRITTEN_DATA:
            data = getattr(bpy.data, kind)
            for block in [d for d in data if d.session_uid not in before[kind]]:
                data.remove(block)
        raise


def finish(context, work: Work, apply) -> tuple[str, str, str]:
    """(operator status, report level, message) for a finished work: ``apply(context, work)``
    unless it failed or was cancelled, which change nothing."""
    if work.error is not None:
        return "CANCELLED", "ERROR", f"{work.label} failed: {work.error}"
    if work.cancel.is_set():
        return "CANCELLED", "INFO", work.cancelled_message()
    return apply(context, work)


def redraw(context) -> None:
    screen = context.screen
    if screen is None:
        return
    for area in screen.areas:
        if area.type == "VIEW_3D":
            area.tag_redraw()


HANDLERS = (bpy.app.handlers.load_pre, bpy.app.handlers.undo_pre, bpy.app.handlers.redo_pre)


def register():
    for handlers in HANDLERS:
        handlers.append(_cancel_on_file_change)


def unregister():
    cancel_all()
    for handlers in HANDLERS:
        if _cancel_on_file_change in handlers:
            handlers.remove(_cancel_on_file_change)
