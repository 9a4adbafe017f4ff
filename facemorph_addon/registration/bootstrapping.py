"""Bootstrapping (thesis 4.2): registered scans join the model that registers the next ones.

A registered neutral face extends the identity model; a registered expression
of a person whose neutral face is registered too extends the expression model
by its displacement from that neutral face (the examples of section 2.1.1).
This module holds the rule (which shapes grow which model, and in which order scans
are registered); :func:`~.batch.register_batch` applies it while it registers a list
of scans.

Shapes are in the reference frame and units (``RegistrationResult.model_vertices``).
A model that has named expressions (a transferred prior's ARKit blendshapes) keeps them and
its expression names as it grows; :func:`grown_prior` is Build Model starting from such a
prior instead of from nothing.
"""

from dataclasses import replace

import numpy as np

from ..geometry.alignment import fit_similarity
from ..models.example_sets import NEUTRAL, group_examples
from ..models.model_file import FaceModel, check_face_model
from ..models.ppca import ppca_from_components
from ..models.shape_import import named_means

PLAUSIBLE_SPREADS = 3.0
"""An example farther (RMS over its vertices) from a prior's mean than this many times the
prior's own spread (RMS per vertex of its identity, expression and noise variance) is not
plausibly a face of the prior in its frame and units."""

PLAUSIBLE_SIZE_FRACTION = 0.25
"""... nor one farther than this fraction of the mean face's size (RMS distance of its vertices
from its centroid), whatever the prior's variance: the allowance of a prior of little variance."""


def extend_model(model, reference, shapes):
    """A model whose identity part also spans registered neutral shapes.

    The identity covariance becomes ``C C^T + (1/m) sum_i d_i d_i^T`` with
    ``d_i`` each shape minus the model mean: the new components are the old
    ones followed by the deviations scaled by ``1 / sqrt(m)``. Without a
    model the mean is the reference.

    Parameters
    ----------
    model : FaceModel or None
    reference : Reference
    shapes : array_like, shape (m, n, 3)
        Registered neutral shapes in the reference frame.

    Returns
    -------
    FaceModel
    """
    if model is None:
        mean, components = reference.vertices.reshape(-1), np.zeros((reference.vertices.size, 0))
        topology = {"landmarks": dict(reference.landmarks)}
        expression = None
    else:
        mean, components = model.identity.mean, model.identity.components
        topology = {"landmarks": model.landmarks, "region_masks": model.region_masks,
                    "units": model.units, "uv": model.uv, "uv_faces": model.uv_faces,
                    "person_names": model.person_names, "expression_names": model.expression_names,
                    "named_expressions": model.named_expressions}
        expression = model.expression
    identity = _spanning(mean.astype(np.float64), components, shapes)
    return FaceModel(identity=identity, faces=reference.faces, expression=expression, **topology)


def extend_expressions(model, displacements):
    """A model whose expression part also spans registered expression displacements.

    The expression covariance becomes ``C_xp C_xp^T + (1/m) sum_i d_i d_i^T``
    with ``d_i`` each displacement (an expression shape minus its person's
    neutral shape) minus the expression mean. The mean is kept, zero without
    an expression model: the neutral face stays the expression model's
    origin, so a neutral scan needs no coefficients to cancel an average
    expression.

    Parameters
    ----------
    model : FaceModel
    displacements : array_like, shape (m, n, 3)

    Returns
    -------
    FaceModel
    """
    displacements = np.asarray(displacements, dtype=np.float64)
    if not len(displacements):
        return model
    if model.expression is None:
        mean = np.zeros(model.identity.mean.shape)
        components = np.zeros((len(mean), 0))
    else:
        mean, components = model.expression.mean, model.expression.components
    return replace(model, expression=_spanning(mean, components, displacements))


def _spanning(mean, components, examples):
    """The PPCA model of ``mean`` with ``components`` followed by the examples' deviations
    from it, scaled by ``1 / sqrt(m)``."""
    examples = np.asarray(examples, dtype=np.float64).reshape(len(examples), len(mean))
    deviations = (examples - mean).T / np.sqrt(max(len(examples), 1))
    return ppca_from_components(mean, np.hstack([components, deviations]))


def grown_prior(prior, shapes, labels, names=None):
    """Build Model from a prior: the prior grown by labelled example faces, not a model from nothing.

    The neutral faces join the identity model and each expression's displacement from its
    person's neutral face the expression model, as in bootstrapping (:func:`extend_model`,
    :func:`extend_expressions`); the prior's components, named expressions (sliders) and
    expression names stay first, each distinct example label adds a named expression (its
    mean displacement; a label the prior has replaces the prior's).

    Parameters
    ----------
    prior : FaceModel
        E.g. a prior transferred onto the reference the examples were registered with.
    shapes : array_like, shape (m, n, 3)
        Example faces in the prior's topology and units.
    labels : sequence of (str, str)
        ``(person, expression)`` of each example (see
        :func:`~facemorph_addon.models.example_sets.group_examples`).
    names : sequence of str, optional
        Names of the examples, for error messages.

    Returns
    -------
    FaceModel

    Raises
    ------
    ValueError
        Examples not in the prior's topology or not plausibly faces of the prior in its frame
        and units (:func:`check_plausible_examples`), a person without (or with two) neutral faces.
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    if shapes.ndim != 3 or shapes.shape[1:] != (prior.n_vertices, 3):
        raise ValueError(f"the examples ({shapes.shape[1] if shapes.ndim == 3 else '?'} vertices) are "
                         f"not in the prior's topology ({prior.n_vertices} vertices)")
    check_plausible_examples(prior, shapes, names)
    persons, neutral_indices, expression_indices, expression_persons = group_examples(labels, names)
    neutrals = shapes[neutral_indices]
    model = replace(prior, identity=_spanning(prior.identity.mean.astype(np.float64),
                                              prior.identity.components, neutrals),
                    person_names=[*prior.person_names, *persons])
    if len(expression_indices):
        displacements = shapes[expression_indices] - neutrals[expression_persons]
        expressions = [labels[i][1] for i in expression_indices]
        model = replace(extend_expressions(model, displacements),
                        expression_names=[*prior.expression_names, *expressions],
                        named_expressions={**prior.named_expressions, **named_means(
                            displacements.reshape(len(displacements), -1), expressions)})
    check_face_model(model, "model grown from the prior")
    return model


def plausible_distance(prior):
    """How far (RMS over the vertices) an example face may be from the prior's mean.

    The larger of :data:`PLAUSIBLE_SPREADS` times the prior's spread, the square root of
    ``trace(C C^T + C_xp C_xp^T + (sigma2 + sigma2_xp) I) / n``, and
    :data:`PLAUSIBLE_SIZE_FRACTION` times the size of its mean face.

    Parameters
    ----------
    prior : FaceModel

    Returns
    -------
    float
        In the prior's units.
    """
    parts = [part for part in (prior.identity, prior.expression) if part is not None]
    variance = sum(float(np.sum(part.components ** 2)) + part.dim * part.sigma2 for part in parts)
    mean = prior.identity.mean.reshape(-1, 3)
    size = np.sqrt(np.mean(np.sum((mean - mean.mean(axis=0)) ** 2, axis=1)))
    return max(PLAUSIBLE_SPREADS * np.sqrt(variance / len(mean)), PLAUSIBLE_SIZE_FRACTION * size)


def check_plausible_examples(prior, shapes, names=None):
    """Refuse example faces that are not plausibly faces of the prior in its frame and units.

    An example is refused when its RMS distance from the prior's mean, without any
    alignment (the examples must be in the prior's frame), exceeds
    :func:`plausible_distance`. When a similarity fit onto the mean brings it within that
    distance, the message says which rotation, scale or shift explains the mismatch.

    Parameters
    ----------
    prior : FaceModel
    shapes : ndarray, shape (m, n, 3)
        Example faces in the prior's topology.
    names : sequence of str, optional
        Names of the examples, for the message; default ``example 1`` etc.

    Raises
    ------
    ValueError
        Naming every refused example and how far it is from the mean.
    """
    mean = prior.identity.mean.reshape(-1, 3).astype(np.float64)
    allowed = plausible_distance(prior)
    names = names or [f"example {i + 1}" for i in range(len(shapes))]
    problems = []
    for name, shape in zip(names, shapes):
        distance = float(np.sqrt(np.mean(np.sum((shape - mean) ** 2, axis=1))))
        if not distance <= allowed:
            problems.append(f"{name} is {distance:.4g} {prior.units} RMS from the prior's mean face "
                            f"(at most {allowed:.4g} {prior.units} is plausible)"
                            + _mismatch_hint(shape, mean, allowed, prior.units))
    if problems:
        raise ValueError("example meshes not in the prior's frame and units: " + "; ".join(problems)
                         + f". Export the meshes in the prior's frame and units ({prior.units}), "
                         "in correspondence with it")


def _mismatch_hint(shape, mean, allowed, units):
    """``: it looks rotated by .. degrees, scaled by ..`` when a similarity fit of ``shape`` (n, 3)
    onto ``mean`` (n, 3) brings it within ``allowed``; else empty."""
    if not np.all(np.isfinite(shape)):
        return " (it has NaN or infinite coordinates)"
    try:
        fit = fit_similarity(shape, mean)
    except ValueError:
        return ""
    if fit.rms > allowed:
        return ""
    transform = fit.transform
    angle = np.degrees(np.arccos(np.clip((np.trace(transform.rotation) - 1.0) / 2.0, -1.0, 1.0)))
    scale = 1.0 / transform.scale
    looks = ([f"rotated by {angle:.0f} degrees"] if angle > 10.0 else []) + \
            ([f"scaled by {scale:.2g}"] if abs(np.log(scale)) > np.log(1.25) else [])
    if not looks:
        shift = np.linalg.norm(transform.apply(shape.mean(axis=0)) - shape.mean(axis=0))
        looks = [f"moved by {shift:.4g} {units}"]
    return ": it looks " + " and ".join(looks)


def is_neutral(expression):
    """Whether an expression label (None or a name) means a neutral face."""
    return expression in (None, NEUTRAL)


def bootstrapped_model(initial, reference, labels, shapes, grow_identity=True):
    """The initial model extended by registered shapes of labelled scans.

    Parameters
    ----------
    initial : FaceModel or None
    reference : Reference
    labels : sequence of (str or None, str or None)
        ``(person, expression)`` of each registered scan, as in :class:`~.batch.BatchScan`.
    shapes : sequence of ndarray, shape (n, 3), or None
        Their registered shapes in the reference frame, in the same order;
        None leaves a scan out. An expression whose person has no neutral
        shape among them is left out.
    grow_identity : bool
        Add the neutral shapes to the identity model; otherwise they only
        pair with their person's expressions.

    Returns
    -------
    FaceModel
    """
    pairs = [(label, shape) for label, shape in zip(labels, shapes) if shape is not None]
    labels, shapes = [label for label, _ in pairs], [shape for _, shape in pairs]
    neutral_of = {person: shape for (person, expression), shape in zip(labels, shapes)
                  if is_neutral(expression) and person is not None}
    neutrals = [shape for (_, expression), shape in zip(labels, shapes)
                if is_neutral(expression) and grow_identity]
    displacements = [shape - neutral_of[person] for (person, expression), shape in zip(labels, shapes)
                     if not is_neutral(expression) and person in neutral_of]
    model = extend_model(initial, reference, neutrals) if neutrals or initial is None else initial
    return extend_expressions(model, displacements)


def other_persons_model(initial, reference, labels, shapes, index, grow_identity=True):
    """The model a later bootstrap pass registers scan ``index`` with.

    The initial model grown (:func:`bootstrapped_model`) by the other
    persons' shapes and, for an expression, by its own person's neutral
    shape; never by the person's own expressions (nor, for a neutral face,
    by itself), which would hold their earlier errors in place.

    Parameters
    ----------
    initial : FaceModel or None
    reference : Reference
    labels : sequence of (str or None, str or None)
        ``(person, expression)`` of every scan; person None is a person of its own.
    shapes : sequence of ndarray, shape (n, 3), or None
        Their shapes registered so far (None: none).
    index : int
    grow_identity : bool

    Returns
    -------
    FaceModel
    """
    person, expression = labels[index]

    def usable(other):
        if other == index:
            return False
        other_person, other_expression = labels[other]
        if person is None or other_person != person:
            return True
        return not is_neutral(expression) and is_neutral(other_expression)

    return bootstrapped_model(initial, reference, labels,
                              [shape if usable(other) else None
                               for other, shape in enumerate(shapes)], grow_identity)


def neutral_first(scans):
    """``scans`` reordered so that every neutral face comes before the expressions, each
    group in its given order (the order bootstrapping needs, thesis 4.2).

    Parameters
    ----------
    scans : sequence
        Items with a ``label`` ``(person, expression)``, e.g. :class:`~.batch.BatchScan`.

    Returns
    -------
    list
    """
    return sorted(scans, key=lambda scan: not is_neutral(scan.label[1]))
