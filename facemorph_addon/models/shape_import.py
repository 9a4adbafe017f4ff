"""Build a :class:`~facemorph_addon.models.model_file.FaceModel` from shapes in correspondence.

Two sources are supported, both as plain arrays (reading OBJ folders is the
Blender layer's job):

- example faces: neutral faces of several persons (identity training set) and
  expression faces of some of them, fit with PPCA (sections 2.1, 2.1.1);
- ready-made linear modes, e.g. ICT-FaceKit's identity modes (displacements
  at +1 standard deviation, used directly as the columns of ``C``) and
  expression blendshapes.

Lengths are in the units of the input; ``units`` only labels them, except in
:func:`model_from_ict`, which converts ICT's centimetres when asked.
"""

import numpy as np

from .expression import expression_deltas, fit_expression_model
from .ict import CENTIMETRES_TO_MILLIMETRES, FACE_VERTEX_COUNT
from .model_file import FaceModel, check_face_model
from .ppca import fit_ppca, ppca_from_components

_UNIT_SCALES = {"cm": 1.0, "mm": CENTIMETRES_TO_MILLIMETRES}
"""Scale from ICT-FaceKit centimetres to each supported unit."""


def _shape_vectors(shapes, n_vertices, name):
    """(count, n, 3) vertex arrays as (count, 3n) float64 shape vectors."""
    shapes = np.asarray(shapes, dtype=np.float64)
    if shapes.ndim != 3 or shapes.shape[1:] != (n_vertices, 3):
        raise ValueError(f"{name} must have shape (count, {n_vertices}, 3), got {shapes.shape}")
    return shapes.reshape(len(shapes), -1)


def named_means(deltas, names):
    """Mean displacement per distinct expression name, in order of first appearance.

    Parameters
    ----------
    deltas : ndarray, shape (q, d)
    names : sequence of str, length q

    Returns
    -------
    dict of str to ndarray, shape (d,)
    """
    names = list(names)
    if len(names) != len(deltas):
        raise ValueError(f"{len(names)} expression names for {len(deltas)} expressions")
    labels = list(dict.fromkeys(names))
    return {label: deltas[[i for i, item in enumerate(names) if item == label]].mean(axis=0)
            for label in labels}


def model_from_examples(identity_shapes, faces, expression_shapes=None, expression_persons=None,
                        n_identity=None, units="", person_names=(), expression_names=(),
                        **topology):
    """Fit identity and expression models from example faces.

    Parameters
    ----------
    identity_shapes : array_like, shape (p, n, 3)
        Neutral faces of ``p`` persons, in correspondence.
    faces : array_like, shape (f, 3) or (f, 4)
    expression_shapes : array_like, shape (q, n, 3), optional
        Expression faces; their displacements from their person's neutral
        train the expression model, whose ``k_xp`` matches the identity
        model's noise variance (section 2.1.1).
    expression_persons : array_like of int, shape (q,), optional
        Index into ``identity_shapes`` of the person of each expression.
    n_identity : int, float or None
        Identity components (see :func:`~facemorph_addon.models.ppca.fit_ppca`).
    units : str
        Label of the input's length unit, e.g. ``"mm"``.
    person_names : sequence of str, length p or empty
    expression_names : sequence of str, length q or empty
        Labels of the expressions; each distinct label becomes a named
        expression, the mean displacement of the expressions so labelled.
    **topology
        ``uv``, ``uv_faces``, ``landmarks``, ``region_masks`` of :class:`FaceModel`.

    Returns
    -------
    FaceModel
    """
    neutrals = np.asarray(identity_shapes, dtype=np.float64)
    if neutrals.ndim != 3:
        raise ValueError(f"identity_shapes must have shape (p, n, 3), got {neutrals.shape}")
    neutral_vectors = _shape_vectors(neutrals, neutrals.shape[1], "identity_shapes")
    identity = fit_ppca(neutral_vectors, n_identity)
    expression, named = None, {}
    if expression_shapes is not None:
        expression_vectors = _shape_vectors(expression_shapes, neutrals.shape[1],
                                            "expression_shapes")
        expression = fit_expression_model(expression_vectors, neutral_vectors,
                                          expression_persons, sigma2=identity.sigma2)
        if len(expression_names):
            named = named_means(expression_deltas(expression_vectors, neutral_vectors,
                                                   expression_persons), expression_names)
    model = FaceModel(identity=identity, expression=expression, faces=np.asarray(faces),
                      units=units, person_names=list(person_names),
                      expression_names=list(expression_names), named_expressions=named,
                      **topology)
    check_face_model(model, "model from examples")
    return model


def model_from_modes(neutral, identity_deltas, faces, expression_deltas=None, units="",
                     expression_names=(), **topology):
    """A model whose components are given displacement modes.

    Parameters
    ----------
    neutral : array_like, shape (n, 3)
        Mean face.
    identity_deltas : array_like, shape (k, n, 3)
        Identity displacements at +1 standard deviation: ``C_id`` columns,
        ``sigma2 = 0``.
    faces : array_like, shape (f, 3) or (f, 4)
    expression_deltas : array_like, shape (q, n, 3), optional
        Expression displacements (blendshapes): ``C_xp`` columns with zero
        mean, so expression coefficients are blendshape weights; each also
        becomes a named expression when ``expression_names`` labels it.
    units : str
    expression_names : sequence of str, length q or empty
    **topology
        ``uv``, ``uv_faces``, ``landmarks``, ``region_masks``, ``person_names``.

    Returns
    -------
    FaceModel
    """
    neutral = np.asarray(neutral, dtype=np.float64)
    if neutral.ndim != 2 or neutral.shape[1] != 3:
        raise ValueError(f"neutral must have shape (n, 3), got {neutral.shape}")
    mean = neutral.reshape(-1)
    identity = ppca_from_components(mean, _shape_vectors(identity_deltas, len(neutral),
                                                         "identity_deltas").T)
    expression, named = None, {}
    if expression_deltas is not None:
        deltas = _shape_vectors(expression_deltas, len(neutral), "expression_deltas")
        expression = ppca_from_components(np.zeros_like(mean), deltas.T)
        if len(expression_names):
            named = named_means(deltas, expression_names)
    model = FaceModel(identity=identity, expression=expression, faces=np.asarray(faces),
                      units=units, expression_names=list(expression_names),
                      named_expressions=named, **topology)
    check_face_model(model, "model from modes")
    return model


def model_from_ict(ict, n_identity=100, face_only=True, units="mm"):
    """A FaceModel from ICT-FaceKit's identity modes and expression blendshapes.

    Parameters
    ----------
    ict : IctFaceKit
        From :func:`~facemorph_addon.models.ict.load_ict_facekit` (centimetres).
    n_identity : int
        Number of identity modes to use (1 .. 100).
    face_only : bool
        Keep only the face sub-mesh (vertices 0 .. 9408); otherwise the
        whole head, with a ``"face"`` region mask.
    units : {"mm", "cm"}
        Output unit (ICT is in cm; "mm" scales by 10).

    Returns
    -------
    FaceModel
        Identity ``C`` columns are ICT's +1 sigma modes (``sigma2 = 0``),
        expression ``C`` columns its 57 blendshapes (coefficients are
        blendshape weights); landmarks are the Multi-PIE 68 inside the kept
        vertices, named ``"multipie_00"`` ...
    """
    if units not in _UNIT_SCALES:
        raise ValueError(f"units must be one of {sorted(_UNIT_SCALES)}, got {units!r}")
    if not 1 <= n_identity <= len(ict.identity_deltas):
        raise ValueError(f"n_identity must be in 1 .. {len(ict.identity_deltas)}, got {n_identity}")
    scale = _UNIT_SCALES[units]
    n = FACE_VERTEX_COUNT if face_only else len(ict.neutral)
    keep = (ict.faces < n).all(axis=1)
    landmarks = {f"multipie_{i:02d}": int(v)
                 for i, v in enumerate(ict.landmarks_multipie68) if v < n}
    regions = {} if face_only else {"face": np.arange(n) < FACE_VERTEX_COUNT}
    return model_from_modes(
        ict.neutral[:n] * scale, ict.identity_deltas[:n_identity, :n] * scale, ict.faces[keep],
        expression_deltas=ict.expression_deltas[:, :n] * scale, units=units,
        expression_names=ict.expression_names, uv=ict.uv, uv_faces=ict.uv_faces[keep],
        landmarks=landmarks, region_masks=regions)
