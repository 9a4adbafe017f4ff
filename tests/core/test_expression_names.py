"""Standard expression names: ARKit blendshapes and the FACS prototypes of the six basic expressions."""

import numpy as np
import pytest

from facemorph_addon.models import ARKIT_BLENDSHAPES, BASIC_EXPRESSION_UNITS, model_from_labelled, standard_name
from facemorph_addon.synthetic import EXPRESSIONS


def test_the_tables_hold_arkits_52_names_and_every_basic_expression_of_the_project():
    assert len(ARKIT_BLENDSHAPES) == len(set(ARKIT_BLENDSHAPES)) == 52
    assert set(BASIC_EXPRESSION_UNITS) == set(EXPRESSIONS)


@pytest.mark.parametrize("label, name", [
    ("jawOpen", "jawOpen"), ("jawopen", "jawOpen"), ("mouthSmile_L", "mouthSmileLeft"),
    ("eyeBlink_R", "eyeBlinkRight"), ("smile", "AU6+AU12"), ("Surprise", "AU1+AU2+AU5+AU26"),
    ("fear", "AU1+AU2+AU4+AU5+AU7+AU20+AU26"), ("grin", "grin"), ("browInnerUp_L", "browInnerUp_L")])
def test_a_label_gets_its_arkit_name_else_its_facs_prototype_else_itself(label, name):
    assert standard_name(label) == name


def test_a_model_built_with_standard_names_names_its_sliders_by_them():
    rng = np.random.default_rng(0)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    labels = [("anna", "neutral"), ("anna", "smile"), ("anna", "mouthSmile_L"), ("ben", "neutral"),
              ("ben", "mouthSmileLeft"), ("ben", "jawopen"), ("ben", "grin")]
    shapes = rng.normal(size=(len(labels), 4, 3))
    plain = model_from_labelled(shapes, labels, faces)
    standard = model_from_labelled(shapes, labels, faces, standard_names=True)
    assert list(plain.named_expressions) == ["smile", "mouthSmile_L", "mouthSmileLeft", "jawopen", "grin"]
    assert list(standard.named_expressions) == ["AU6+AU12", "mouthSmileLeft", "jawOpen", "grin"]
    smile_left = [shapes[2] - shapes[0], shapes[4] - shapes[3]]
    np.testing.assert_allclose(standard.named_expressions["mouthSmileLeft"], np.mean(smile_left, axis=0).ravel(),
                               atol=1e-12)
