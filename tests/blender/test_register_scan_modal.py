"""The Register Scan modal under events: TIMER ticks show the progress, Esc cancels within
the bound and leaves the scene as it was (installed extension).

Headless Blender has no window to run a modal handler in, so the test calls the operator's
own ``invoke`` and ``modal`` with event-like objects, as Blender's event loop does, on a
stand-in for the operator instance and the window manager.
"""

import hashlib
import time

import bpy
import numpy as np

TICK_SECONDS = 0.2
"""The operator's timer step, as Blender would send TIMER events."""
MAX_CPU_AFTER_ESC = 1.0
"""CPU seconds the registration thread may still work after Esc (the safe-point bound)."""
MAX_SECONDS_AFTER_ESC = 30.0
"""Wall-clock seconds for the thread to end after Esc on a loaded machine (a hang fails)."""


class Event:
    """What Blender passes to ``modal``: an event type and value."""

    def __init__(self, type, value="NOTHING"):
        self.type, self.value = type, value


class WindowManager:
    """Records the timer, progress and modal-handler calls the operator makes."""

    def __init__(self):
        self.timers, self.progress, self.handlers, self.progress_ended = [], [], [], False

    def event_timer_add(self, step, window=None):
        self.timers.append(step)
        return "timer"

    def event_timer_remove(self, timer):
        self.timers.remove(TICK_SECONDS)

    def progress_begin(self, low, high):
        self.progress.append(low)

    def progress_update(self, value):
        self.progress.append(value)

    def progress_end(self):
        self.progress_ended = True

    def modal_handler_add(self, operator):
        self.handlers.append(operator)


class Workspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class Context:
    """``bpy.context`` with the window manager and workspace recorded."""

    def __init__(self):
        self.window_manager, self.workspace, self.window = WindowManager(), Workspace(), None

    def __getattr__(self, name):
        return getattr(bpy.context, name)


def stand_in(operator_class):
    """An object with the operator's methods and ``report``, as Blender's operator instance."""
    methods = {name: getattr(operator_class, name)
               for name in ("invoke", "modal", "end", "prepare", "complete", "reference_ready")}

    def report(self, kind, message):
        self.reports.append((next(iter(kind)), message))

    instance = type("RegisterScan", (), {**methods, "report": report, "morph_target": True})()
    instance.reports = []
    return instance


def vertex_hash(obj):
    values = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", values)
    return hashlib.sha256(values.tobytes()).hexdigest()


def cpu_until_end(thread, clock_id, since):
    """Wait for ``thread`` to end; its CPU seconds from the reading ``since`` of its clock
    ``clock_id`` to its end (read until the thread is gone), and the wall seconds waited."""
    last, started = since, time.perf_counter()
    while thread.is_alive() and time.perf_counter() - started < MAX_SECONDS_AFTER_ESC:
        try:
            last = time.clock_gettime(clock_id)
        except OSError:
            break
        time.sleep(0.005)
    thread.join(MAX_SECONDS_AFTER_ESC)
    return last - since, time.perf_counter() - started


def test_esc_during_register_scan_stops_within_the_bound_and_leaves_the_scene_clean(facemorph, core, load_sample):
    reference, scan, _ = load_sample("anna_smile")
    objects, scan_hash = set(bpy.data.objects.keys()), vertex_hash(scan)
    operator, context = stand_in(facemorph.operators.ops.registration.FACEMORPH_OT_register_scan), Context()
    assert operator.invoke(context, Event("LEFTMOUSE", "PRESS")) == {"RUNNING_MODAL"}
    assert context.window_manager.handlers == [operator] and context.window_manager.timers == [TICK_SECONDS]
    assert operator.modal(context, Event("MOUSEMOVE")) == {"PASS_THROUGH"}
    for _ in range(3):
        time.sleep(TICK_SECONDS)
        assert operator.modal(context, Event("TIMER")) == {"RUNNING_MODAL"}
    assert "registering 'anna_smile' (1 of 1)" in context.workspace.status[-1]
    thread = operator.run.thread
    assert thread.is_alive(), "the registration ended before Esc: nothing was cancelled"
    clock_id = time.pthread_getcpuclockid(thread.ident)
    at_esc = time.clock_gettime(clock_id)
    assert operator.modal(context, Event("ESC", "PRESS")) == {"CANCELLED"}
    cpu, seconds = cpu_until_end(thread, clock_id, at_esc)
    print(f"after Esc the registration thread worked {cpu:.3f} CPU s and ended in {seconds:.2f} s")
    assert not thread.is_alive() and cpu < MAX_CPU_AFTER_ESC
    assert isinstance(operator.run.job.error, core("registration.cancellation").RegistrationCancelled)
    assert operator.reports == [("WARNING", "registration of 'anna_smile' cancelled; it changed nothing")]
    assert context.window_manager.timers == [] and context.window_manager.progress_ended
    assert context.workspace.status[-1] is None
    assert set(bpy.data.objects.keys()) == objects and vertex_hash(scan) == scan_hash
    assert reference.data.shape_keys is None or "anna_smile" not in reference.data.shape_keys.key_blocks


def test_timer_events_run_register_scan_to_its_result(facemorph, load_sample):
    load_sample("anna_smile")
    operator, context = stand_in(facemorph.operators.ops.registration.FACEMORPH_OT_register_scan), Context()
    operator.morph_target = False
    assert operator.invoke(context, Event("LEFTMOUSE", "PRESS")) == {"RUNNING_MODAL"}
    started = time.perf_counter()
    while (state := operator.modal(context, Event("TIMER"))) == {"RUNNING_MODAL"}:
        assert time.perf_counter() - started < 300
        time.sleep(TICK_SECONDS)
    assert state == {"FINISHED"} and "anna_smile_registered" in bpy.data.objects
    progress = context.window_manager.progress
    assert progress == sorted(progress) and progress[-1] > 0.0
    assert any(": model fit, " in text for text in context.workspace.status if text)
    assert [kind for kind, _ in operator.reports] == ["INFO"]
    assert context.window_manager.timers == [] and context.workspace.status[-1] is None
