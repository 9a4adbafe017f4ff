"""Labelled example faces: which person and which expression each mesh shows.

A set of meshes in correspondence, each labelled ``(person, expression)`` where the
expression ``neutral`` marks a person's neutral face, becomes the thesis's two model
inputs (appendix B.4.4): the neutrals train the identity model, every other face minus
its person's neutral trains the expression model (section 2.1.1).
"""

import numpy as np

from ..files.meshes import without_registered_suffix
from ..words import listed_names
from .expression_names import standard_name
from .shape_import import model_from_examples

NEUTRAL = "neutral"


def label_from_name(name):
    """``(person, expression)`` from a name like ``<person>_<expression>``.

    A trailing ``_registered`` (the name registration gives its results) is ignored;
    a name without ``_`` is that person's neutral.
    """
    person, _, expression = without_registered_suffix(name).partition("_")
    return person, expression or NEUTRAL


def group_examples(labels, names=None):
    """Indices of the neutrals and of the expressions of labelled examples.

    Parameters
    ----------
    labels : sequence of (str, str)
        ``(person, expression)`` of each example.
    names : sequence of str, optional
        Names of the examples (objects or files), used in error messages.

    Returns
    -------
    persons : list of str
        Each person once, in order of first appearance.
    neutral_indices : ndarray of int, shape (p,)
        The example holding each person's neutral face.
    expression_indices : ndarray of int, shape (q,)
        The examples that show an expression.
    expression_persons : ndarray of int, shape (q,)
        Index into ``persons`` of each expression's person.

    Raises
    ------
    ValueError
        A person with no neutral or with two, or no example at all.
    """
    names = list(names) if names is not None else [f"example {i}" for i in range(len(labels))]
    if not labels:
        raise ValueError("no examples to build a model from")
    persons = list(dict.fromkeys(person for person, _ in labels))
    neutrals = {}
    for index, (person, expression) in enumerate(labels):
        if expression == NEUTRAL:
            if person in neutrals:
                raise ValueError(f"person '{person}' has two neutral faces: "
                                 f"{names[neutrals[person]]} and {names[index]}")
            neutrals[person] = index
    lacking = [person for person in persons if person not in neutrals]
    if lacking:
        examples = [names[i] for i, (person, _) in enumerate(labels) if person in lacking]
        who = f"person {lacking[0]} has" if len(lacking) == 1 else f"persons {listed_names(lacking)} have"
        raise ValueError(f"{who} no neutral face (expression '{NEUTRAL}'); "
                         f"their examples: {listed_names(examples)}")
    expression_indices = np.array([i for i, (_, e) in enumerate(labels) if e != NEUTRAL], dtype=np.int64)
    expression_persons = np.array([persons.index(labels[i][0]) for i in expression_indices], dtype=np.int64)
    return persons, np.array([neutrals[p] for p in persons], dtype=np.int64), expression_indices, expression_persons


def model_from_labelled(shapes, labels, faces, n_identity=None, units="", names=None, standard_names=False,
                        **topology):
    """Build a FaceModel from labelled example faces.

    Parameters
    ----------
    shapes : array_like, shape (m, n, 3)
        Example faces in correspondence, in ``units``.
    labels : sequence of (str, str)
        ``(person, expression)`` of each example; see :func:`group_examples`.
    faces : array_like, shape (f, 3) or (f, 4)
    n_identity : int, float or None
        Identity components (count, variance fraction, or None for all).
    units : str
    names : sequence of str, optional
        Names of the examples, for error messages.
    standard_names : bool
        Name the expressions (the sliders) by their ARKit or FACS names
        (:func:`~.expression_names.standard_name`); labels that spell one ARKit name
        differently make one named expression.
    **topology
        ``uv``, ``uv_faces``, ``landmarks``, ``region_masks``.

    Returns
    -------
    FaceModel
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    persons, neutral_indices, expression_indices, expression_persons = group_examples(labels, names)
    expressions = shapes[expression_indices] if len(expression_indices) else None
    return model_from_examples(
        shapes[neutral_indices], faces, expression_shapes=expressions,
        expression_persons=expression_persons if expressions is not None else None,
        n_identity=n_identity, units=units, person_names=persons,
        expression_names=[standard_name(labels[i][1]) if standard_names else labels[i][1]
                          for i in expression_indices], **topology)
