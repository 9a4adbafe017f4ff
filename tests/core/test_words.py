"""Lists of names in messages read as words, never as a Python list."""

import pytest

from facemorph_addon.models.example_sets import group_examples
from facemorph_addon.words import listed_names


def test_listed_names_joins_with_commas_and_cuts_after_ten():
    assert listed_names(["anna", "ben"]) == "anna, ben"
    assert listed_names(f"p{i}" for i in range(13)) == "p0, p1, p2, p3, p4, p5, p6, p7, p8, p9 and 3 more"
    assert listed_names([]) == ""


def test_persons_without_a_neutral_face_are_named_in_words():
    labels = [("anna", "smile"), ("ben", "frown"), ("cleo", "neutral")]
    names = ["'anna_smile_registered'", "'ben_frown'", "'cleo_neutral'"]
    with pytest.raises(ValueError) as raised:
        group_examples(labels, names)
    assert str(raised.value) == ("persons anna, ben have no neutral face (expression 'neutral'); "
                                 "their examples: 'anna_smile_registered', 'ben_frown'")
