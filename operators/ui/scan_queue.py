"""Register Scan over several selected scans: which scans, the stages and the progress shown."""

import threading
import time

from ..data import model_head, reference

STAGES = ("alignment", "model fit", "correspondence and energy", "surface fit", "measures and texture")
"""The stages of one registration, in order: the core reports the end of each of the first four."""
RESULT_SCAN_PROPERTY = "facemorph_scan"
"""Object property of a registered result: the name of its scan."""


def not_a_scan(obj, context):
    """What the mesh object ``obj`` is instead of a scan (``"the reference"``, ...), or None for a scan."""
    if obj == context.scene.facemorph.reference:
        return "the reference"
    if reference.is_reference(obj):
        return "a reference"
    if RESULT_SCAN_PROPERTY in obj:
        return "a registered result"
    if model_head.is_model_head(obj):
        return "a model head"
    return None


def is_scan(obj, context):
    """Whether ``obj`` can be registered: a mesh that is no reference, result or model head."""
    return obj is not None and obj.type == "MESH" and not_a_scan(obj, context) is None


def selected_scans(context):
    """Names of the scans to register: the active one first, then the other selected scans."""
    names = []
    for obj in (context.active_object, *context.selected_objects):
        if is_scan(obj, context) and obj.name not in names:
            names.append(obj.name)
    return names


def stage_name(stages_done):
    """The stage running after ``stages_done`` finished ones."""
    return STAGES[min(stages_done, len(STAGES) - 1)]


def queue_percent(index, count, stages_done):
    """Progress (0-100) over a queue of ``count`` scans, in scan ``index`` (from 0)."""
    return 100.0 * (index + min(stages_done, len(STAGES)) / len(STAGES)) / count


def status_text(name, index, count, stages_done, seconds):
    """The status bar line while scan ``name`` registers."""
    return (f"facemorph: registering '{name}' ({index + 1} of {count}): {stage_name(stages_done)}, "
            f"{queue_percent(index, count, stages_done):.0f}%, {seconds:.0f} s - Esc to cancel")


class QueueRun:
    """Registers queued scans one after another, each in a thread; the modal operator's timer
    calls :meth:`step`, and Esc calls :meth:`stop`.

    ``prepare(name)`` returns a started-able job (``run``, ``cancel``, ``removed``,
    ``stages_done``, ``started``, ``scan_name``) or None after reporting why not;
    ``complete(job)`` creates and reports the job's result and returns 1, or 0 after
    reporting its error.
    """

    def __init__(self, names, prepare, complete):
        self.queue, self.count, self.finished = list(names), len(names), 0
        self.prepare, self.complete = prepare, complete
        self.index, self.job, self.thread = 0, None, None

    def start_next(self):
        """Start the next queued scan that can be prepared; False when none is left."""
        while self.queue:
            self.index = self.count - len(self.queue)
            self.job = self.prepare(self.queue.pop(0))
            if self.job is not None:
                self.thread = threading.Thread(target=self.job.run, daemon=True)
                self.thread.start()
                return True
        return False

    def step(self):
        """One timer tick: None while registering, else why it ended ('' when the queue is done)."""
        removed = self.job.removed()
        if removed is not None:
            return self.stop(removed)
        if self.thread.is_alive():
            return None
        self.finished += self.complete(self.job)
        return None if self.start_next() else ""

    def stop(self, message):
        """Cancel the running scan (at its next safe point) and drop the queue; earlier results stay."""
        self.job.cancel.set()
        skipped = f"; {len(self.queue)} queued scans not registered" if self.queue else ""
        self.queue = []
        return f"{message}{skipped}"

    def status(self):
        """The status bar line and the progress (0-100) now."""
        job = self.job
        return (status_text(job.scan_name, self.index, self.count, job.stages_done, time.perf_counter() - job.started),
                queue_percent(self.index, self.count, job.stages_done))
