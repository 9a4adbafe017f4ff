"""A registration stops at the next stage when its caller cancels it."""

import pytest

from facemorph_addon.registration.pipeline import Reference, RegistrationCancelled, register
from facemorph_addon.synthetic import reference_head, synthetic_head, virtual_scan


def test_cancelled_registration_stops_after_the_current_stage():
    head = reference_head()
    scan = virtual_scan(synthetic_head(), head.faces, landmarks=head.landmarks, seed=3)
    reference = Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"])
    stages = []

    def cancelled():
        stages.append(len(stages))
        return True

    with pytest.raises(RegistrationCancelled, match="cancelled after alignment"):
        register(scan.vertices, scan.faces, scan.landmarks, reference, cancelled=cancelled)
    assert stages == [0]
