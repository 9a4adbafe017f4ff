"""A scan's landmark names against its reference's: a typo or a missing name is never
dropped without a word (a warning, or an error naming the file when too few match)."""

import re
from dataclasses import replace

import numpy as np
import pytest

from facemorph_addon.geometry.alignment import align_landmarks
from facemorph_addon.registration.landmarks import match_landmark_names
from facemorph_addon.registration.pipeline import Reference, RegistrationError, RegistrationOptions, prepare, register
from facemorph_addon.synthetic.reference_head import reference_head

FAST = RegistrationOptions(fit=RegistrationOptions().fit.__class__(iterations=8))


@pytest.fixture(scope="module")
def reference():
    head = reference_head()
    return Reference.from_mesh(head.vertices, head.faces, head.landmarks, head.regions["face"], units="mm")


@pytest.fixture(scope="module")
def setup(reference):
    return prepare(reference, options=FAST)


def scan_landmarks(reference, renamed=None, kept=None):
    """The reference's own landmark positions, ``renamed`` (old -> new), only the ``kept`` names if given."""
    landmarks = {name: reference.vertices[index] for name, index in reference.landmarks.items()
                 if kept is None or name in kept}
    return {(renamed or {}).get(name, name): xyz for name, xyz in landmarks.items()}


def test_names_are_sorted_into_common_unknown_with_a_suggestion_and_missing():
    names = match_landmark_names(["chin", "nose_tpi", "zzz"], ["nose_tip", "chin", "nasion"])
    assert (names.common, names.unknown, names.missing) == (["chin"], ["nose_tpi", "zzz"], ["nose_tip", "nasion"])
    assert names.unknown_text() == "nose_tpi (did you mean nose_tip?), zzz"
    assert names.warning() == ("landmarks the reference does not have, ignored: nose_tpi (did you mean nose_tip?), "
                               "zzz; the reference's required landmarks it lacks: nose_tip")
    assert match_landmark_names(["chin", "nasion"], ["nasion", "chin"]).warning() is None


def test_a_long_list_of_names_is_cut_and_optional_landmarks_a_scan_lacks_are_no_warning():
    names = match_landmark_names([f"n{index}" for index in range(30)], ["nose_tip", "chin", "nasion"])
    assert "unknown: n0, n1, n2, n3, n4, n5, n6, n7, n8, n9 and 20 more; missing: nose_tip, chin, nasion" \
        in names.too_few_text()
    required = ["eye_outer_right", "eye_outer_left", "nose_tip", "mouth_corner_right", "mouth_corner_left"]
    assert match_landmark_names(required, [*required, "nasion", "chin"]).warning() is None
    assert match_landmark_names(required[1:], [*required, "nasion"]).warning() == \
        "the reference's required landmarks it lacks: eye_outer_right"


def test_a_misspelled_landmark_registers_with_a_warning_naming_it_and_its_file(reference, setup):
    landmarks = scan_landmarks(reference, renamed={"nose_tip": "nose_tpi"})
    result = register(reference.vertices, reference.faces, landmarks, reference, setup=setup, options=FAST,
                      name="scan 'anna'", landmark_source="landmarks from 'anna.landmarks.json'")
    assert result.warnings == [
        "scan 'anna' (landmarks from 'anna.landmarks.json'): landmarks the reference does not have, ignored: "
        "nose_tpi (did you mean nose_tip?); the reference's required landmarks it lacks: nose_tip"]
    assert "nose_tip" not in result.alignment.names


def test_matching_names_give_no_warning(reference, setup):
    result = register(reference.vertices, reference.faces, scan_landmarks(reference), reference, setup=setup,
                      options=FAST)
    assert result.warnings == []


def test_too_few_matching_landmarks_are_an_error_in_words_naming_the_file(reference, setup):
    landmarks = scan_landmarks(reference, renamed={"nose_tip": "nose_tpi"}, kept={"nose_tip", "chin", "nasion"})
    with pytest.raises(RegistrationError) as raised:
        register(reference.vertices, reference.faces, landmarks, reference, setup=setup, options=FAST,
                 name="scan 'anna'", landmark_source="landmarks from 'anna.landmarks.json'")
    message = str(raised.value)
    assert message.startswith("scan 'anna' (landmarks from 'anna.landmarks.json'): only 2 of its landmarks are "
                              "the reference's (nasion, chin); at least 3 are needed; unknown: nose_tpi (did you "
                              "mean nose_tip?); missing: ")
    assert "source" not in message and "target" not in message


def cm_scan_with_the_chin_off_its_surface(reference):
    """A scan in cm (the reference scaled by 0.1) and its landmarks, the chin's 4 cm in front of it."""
    landmarks = {name: 0.1 * xyz for name, xyz in scan_landmarks(reference).items()}
    landmarks["chin"] = landmarks["chin"] + np.array([0.0, -4.0, 0.0])
    return 0.1 * reference.vertices, landmarks


def surface_error(reference, units):
    """The chin's distance from the scan surface and its unit, as the error of its registration says."""
    scan, landmarks = cm_scan_with_the_chin_off_its_surface(reference)
    with pytest.raises(RegistrationError) as raised:
        register(scan, reference.faces, landmarks, replace(reference, units=units), options=FAST)
    found = re.search(r"landmark 'chin' is ([\d.]+) (mm|scan units) from the scan surface \(tolerance [\d.]+ \2\)",
                      str(raised.value))
    assert found, str(raised.value)
    return float(found.group(1)), found.group(2)


def test_a_landmark_off_the_surface_is_measured_in_the_reference_s_units_when_known(reference):
    scan, landmarks = cm_scan_with_the_chin_off_its_surface(reference)
    scale = align_landmarks(landmarks, {name: reference.vertices[index]
                                        for name, index in reference.landmarks.items()}).transform.scale
    in_mm, in_scan_units = surface_error(reference, "mm"), surface_error(reference, "")
    assert (in_mm[1], in_scan_units[1]) == ("mm", "scan units")
    assert in_mm[0] == pytest.approx(in_scan_units[0] * scale, rel=0.01)
