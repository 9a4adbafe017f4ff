"""A cancel stops a registration at its next safe point: the stages check for it inside
their loops, often enough on a 50k-vertex scan that Esc stops Register Scan within 1 s."""

import time

import numpy as np
import pytest

from facemorph_addon.registration import BatchScan, RegistrationCancelled, register_batch
from facemorph_addon.registration.pipeline import Reference, prepare, register
from facemorph_addon.synthetic import reference_head, synthetic_head, virtual_scan

STAGES = ("alignment", "model_fit", "correspondence_energy", "surface_fit")
MAX_GAP_SECONDS = 1.0
"""The bound between two safe points, asserted in CPU seconds of the process (on a machine
shared with other jobs wall-clock time measures the load, not the code)."""


@pytest.fixture(scope="module")
def case():
    head = reference_head()
    scan = virtual_scan(synthetic_head(), head.faces, landmarks=head.landmarks, seed=3)
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])
    return scan, reference, prepare(reference)


class Recorder:
    """A ``cancelled`` callable that records the CPU time of every safe point and answers
    True from safe point ``stop_at`` on (never by default), and a ``stage_finished`` that
    records how many safe points each stage had passed."""

    def __init__(self, stop_at=None):
        self.times, self.stop_at, self.stage_ends = [], stop_at, {}

    def __call__(self):
        self.times.append(time.process_time())
        return self.stop_at is not None and len(self.times) > self.stop_at

    def stage_finished(self, stage):
        self.stage_ends[stage] = len(self.times)


def run(case, recorder):
    scan, reference, setup = case
    return register(scan.vertices, scan.faces, scan.landmarks, reference, setup=setup,
                    cancelled=recorder, stage_finished=recorder.stage_finished)


@pytest.fixture(scope="module")
def full_run(case):
    recorder = Recorder()
    started = time.process_time()
    result = run(case, recorder)
    return recorder, [started, *recorder.times, time.process_time()], result


def test_every_stage_has_safe_points_inside_and_the_longest_gap_is_below_a_second(case, full_run):
    recorder, times, result = full_run
    assert len(case[0].vertices) > 50_000
    assert list(recorder.stage_ends) == list(STAGES)
    ends = [0, *recorder.stage_ends.values()]
    inside = np.diff(ends) - 1
    assert (inside[1:] >= 3).all(), dict(zip(STAGES, inside))
    gaps = np.diff(times)
    print(f"safe points {len(recorder.times)}, per stage {dict(zip(STAGES, inside))}, "
          f"longest gap {gaps.max():.3f} CPU s, registration {times[-1] - times[0]:.1f} CPU s")
    assert gaps.max() < MAX_GAP_SECONDS
    assert np.isfinite(result.vertices).all()


@pytest.mark.parametrize("stage", STAGES[1:])
def test_a_cancel_inside_a_stage_stops_at_the_next_safe_point(case, full_run, stage):
    ends = [0, *full_run[0].stage_ends.values()]
    index = STAGES.index(stage)
    stop_at = (ends[index] + ends[index + 1]) // 2
    recorder = Recorder(stop_at)
    with pytest.raises(RegistrationCancelled, match="registration cancelled during"):
        run(case, recorder)
    assert len(recorder.times) == stop_at + 1
    assert list(recorder.stage_ends) == list(STAGES[:index])


def test_a_cancel_stops_the_batch_without_failing_or_recording_the_scan(case):
    scan, reference, setup = case
    scans = [BatchScan.from_arrays(scan.vertices, scan.faces, scan.landmarks, name=name)
             for name in ("first", "second")]
    recorded = []
    with pytest.raises(RegistrationCancelled):
        register_batch(scans, reference, setup=setup, cancelled=Recorder(stop_at=5),
                       progress=lambda outcome, index, count: recorded.append(outcome))
    assert recorded == []
