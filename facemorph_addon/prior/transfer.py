"""Transfer a face prior onto any reference topology.

:func:`transfer_prior` gives a user's own base mesh a morphable model:

1. the prior's mean head is registered onto the reference mesh with the
   project's registration (:func:`~facemorph_addon.registration.register`),
   the reference treated as a scan with its landmarks; when the landmark
   similarity already puts every prior vertex on the reference's surface
   (the reference is the prior's own surface, perhaps remeshed) that
   similarity is the answer and nothing is registered (``detect_coincident``);
2. every reference vertex close to the registered prior surface (and facing
   the same way) takes its closest point there as triangle and barycentric
   coordinates (:func:`~facemorph_addon.texture.warp.closest_points`);
3. every identity mode, expression component and named expression is
   interpolated at those points, turned into the reference's frame and units;
4. the other vertices (scalp, neck, ears, mouth interior, eyes) get the
   harmonic extension of those displacements that fades to zero
   :attr:`TransferOptions.fade_distance` away from the matched ones
   (:class:`~facemorph_addon.holes.reconstruction.HoleFiller` on the reference's
   mesh); loose parts with no matched vertex (eyeballs, teeth) keep zero and
   are reported.

The result is a :class:`~facemorph_addon.models.model_file.FaceModel` whose mean is
the reference mesh itself. :attr:`PriorTransfer.extrapolated_share` says per
mode how much of its displacement lies on extrapolated vertices.
"""

import re
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..geometry.alignment import fit_similarity
from ..holes.reconstruction import HoleFiller
from ..geometry.laplacian import mesh_laplacian
from ..geometry.mesh import (bounding_box_diagonal, median_edge_length, triangulate, unique_edges,
                             vertex_normals)
from ..models.model_file import FaceModel, check_face_model
from ..models.ppca import ppca_from_components
from ..registration import RegistrationError, RegistrationOptions, register
from ..words import listed_names
from ..geometry.closest_points import closest_points
from .bundled import prior_reference

MIN_COMMON_LANDMARKS = 5
"""Landmarks the reference and the prior must share (after the mapping)."""

MILLIMETRES_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
"""Unit labels whose size the transfer can check against a prior in mm."""

COINCIDENT_TOLERANCE = 1e-6
"""Largest distance of a prior vertex from the reference surface, as a fraction of the
prior's bounding-box diagonal, for the two surfaces to count as the same one."""

MAX_SCALE_MISMATCH = 3.0
"""A reference in known units may be this much larger or smaller than the prior's head."""


class TransferError(ValueError):
    """A prior cannot be transferred onto a reference; the message says why."""


@dataclass(frozen=True)
class TransferOptions:
    """Options of :func:`transfer_prior`.

    Attributes
    ----------
    landmark_map : dict of str to str
        Reference landmark name -> prior landmark name, for references that
        name their landmarks differently; unmapped names are used as they are.
    max_distance : float
        A reference vertex is matched when the registered prior surface is
        at most this many reference edge lengths (median) away.
    normal_cos : float
        ... and the prior triangle faces the same way (cosine of normals).
    fade_distance : float
        Extrapolated displacements reach zero this far from the matched
        vertices, as a fraction of the prior's bounding-box diagonal.
    registration : RegistrationOptions
        Of the prior's registration onto the reference.
    detect_coincident : bool
        Skip the registration when the landmark similarity puts every prior
        vertex within :data:`COINCIDENT_TOLERANCE` of the reference's surface.
    """

    landmark_map: dict = field(default_factory=dict)
    max_distance: float = 1.5
    normal_cos: float = 0.3
    fade_distance: float = 0.15
    registration: RegistrationOptions = RegistrationOptions(use_expression=False)
    detect_coincident: bool = True


@dataclass(frozen=True)
class PriorTransfer:
    """A prior transferred onto a reference.

    Attributes
    ----------
    model : FaceModel
        In the reference's topology, frame and units; its mean is the reference.
    matched : ndarray, shape (n,), bool
        Reference vertices interpolated on the prior's surface.
    extrapolated_share : dict of str to float
        Per mode (``identity_00`` ..., the expression names; named expressions
        prefixed ``named:``), the share of its squared displacement on
        vertices that are not matched (0: all interpolated).
    unmatched_parts : list of int
        Vertex counts of the reference's loose parts with no matched vertex
        (their displacements are zero).
    ignored_landmarks : list of str
        Reference landmarks the prior has no counterpart for.
    registration : RegistrationResult or None
        The prior's mean registered onto the reference (None when the
        surfaces coincide and the landmark similarity placed it).
    seconds : float
    """

    model: FaceModel
    matched: np.ndarray
    extrapolated_share: dict
    unmatched_parts: list
    ignored_landmarks: list
    registration: object
    seconds: float


def prior_landmarks(reference, prior, landmark_map):
    """Reference landmark positions under the prior's names, and the names the prior lacks.

    Raises
    ------
    TransferError
        Fewer than :data:`MIN_COMMON_LANDMARKS` landmarks in common.
    """
    renamed = {landmark_map.get(name, name): index for name, index in reference.landmarks.items()}
    common = {name: reference.vertices[index] for name, index in renamed.items()
              if name in prior.landmarks}
    ignored = sorted(name for name in reference.landmarks
                     if landmark_map.get(name, name) not in prior.landmarks)
    if len(common) < MIN_COMMON_LANDMARKS:
        raise TransferError(
            f"{reference.name}: only {len(common)} of its landmarks match the prior's names "
            f"(at least {MIN_COMMON_LANDMARKS} needed); no counterpart for {listed_names(ignored)}; the prior's "
            f"landmarks are {listed_names(sorted(prior.landmarks))}; give a mapping (reference name -> prior "
            f"name) for the others")
    return common, ignored


def check_scale(fit_scale, units, prior_units, name):
    """Raise :class:`TransferError` if a reference in ``units`` is far from the prior's size.

    ``fit_scale`` is reference units per prior unit (the registration's similarity).
    """
    if units not in MILLIMETRES_PER_UNIT or prior_units not in MILLIMETRES_PER_UNIT:
        return
    ratio = fit_scale * MILLIMETRES_PER_UNIT[units] / MILLIMETRES_PER_UNIT[prior_units]
    if not 1.0 / MAX_SCALE_MISMATCH <= ratio <= MAX_SCALE_MISMATCH:
        raise TransferError(
            f"{name}: its head is {ratio:.3g} times the prior's size although it says it is in "
            f"{units}: check its units or its landmarks")


def surface_matches(vertices, faces, registered, prior_triangles, options):
    """Closest points of the reference vertices on the registered prior.

    Returns
    -------
    weights : scipy.sparse.csr_matrix, shape (n, n_prior)
        Barycentric interpolation rows (empty rows for vertices not matched).
    matched : ndarray, shape (n,), bool
    """
    reach = options.max_distance * median_edge_length(vertices, faces)
    triangle, barycentric, _ = closest_points(
        vertices, registered, prior_triangles, max_distance=reach,
        normals=vertex_normals(vertices, faces), normal_cos=options.normal_cos)
    matched = triangle >= 0
    rows = np.repeat(np.flatnonzero(matched), 3)
    weights = sp.csr_matrix((barycentric[matched].reshape(-1), (rows, prior_triangles[
        triangle[matched]].reshape(-1))), shape=(len(vertices), len(registered)))
    return weights, matched


def faded_extension(vertices, faces, matched, fade_distance):
    """A :class:`HoleFiller` extending values from the matched vertices, zero far from them.

    Vertices farther than ``fade_distance`` from every matched vertex are
    known zeros; the others not matched are solved harmonically (inverse
    edge-length weights); parts that reach neither are left at zero.
    """
    distance, _ = cKDTree(vertices[matched]).query(vertices[~matched])
    known_zero = np.zeros(len(vertices), dtype=bool)
    known_zero[np.flatnonzero(~matched)[distance > fade_distance]] = True
    laplacian = mesh_laplacian(faces, len(vertices), "inverse_length", vertices)
    return HoleFiller(laplacian, ~matched & ~known_zero, unreachable="guide")


def loose_parts_without_match(faces, n_vertices, matched):
    """Vertex counts of the connected parts of a mesh that contain no matched vertex."""
    edges = unique_edges(faces)
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])),
                          shape=(n_vertices, n_vertices))
    _, labels = connected_components(graph, directed=False)
    with_match = np.unique(labels[matched])
    return [int(count) for label, count in enumerate(np.bincount(labels))
            if label not in with_match]


def _prior_modes(prior):
    """Every displacement field of the prior: names and an (m, n_prior, 3) stack."""
    n = prior.n_vertices
    fields = [(f"identity_{i:02d}", column) for i, column in enumerate(prior.identity.components.T)]
    if prior.expression is not None:
        names = (prior.expression_names if len(prior.expression_names)
                 == prior.expression.n_components else
                 [f"expression_{i:02d}" for i in range(prior.expression.n_components)])
        fields += list(zip(names, prior.expression.components.T))
    fields += [(f"named:{name}", delta) for name, delta in prior.named_expressions.items()]
    return [name for name, _ in fields], np.stack([np.asarray(value, dtype=np.float64).reshape(n, 3)
                                                   for _, value in fields])


def carried_regions(prior, correspondence, regions):
    """The reference's own regions, plus the prior's regions it lacks.

    A matched reference vertex is in a prior region when most of its closest
    point's barycentric weight is.

    Parameters
    ----------
    prior : FaceModel
    correspondence : PriorCorrespondence
        From :func:`prior_correspondence`.
    regions : dict of str to ndarray of bool (n,)
        The reference's own regions (kept as they are).

    Returns
    -------
    dict of str to ndarray of bool (n,)
    """
    result = {name: np.asarray(mask, dtype=bool) for name, mask in regions.items()}
    for name, mask in prior.region_masks.items():
        if name not in result:
            result[name] = correspondence.matched & (
                correspondence.weights @ mask.astype(np.float64) > 0.5)
    return result


def coincident_placement(prior_head, reference, landmarks):
    """The landmark similarity prior -> reference if it puts the prior on the reference's surface.

    Returns
    -------
    Similarity or None
        None unless every prior vertex ends within :data:`COINCIDENT_TOLERANCE`
        (of the prior's size) of the reference's surface.
    """
    names = sorted(landmarks)
    source = prior_head.vertices[[prior_head.landmarks[name] for name in names]]
    similarity = fit_similarity(source, np.stack([landmarks[name] for name in names])).transform
    placed = similarity.apply(prior_head.vertices)
    _, _, distance = closest_points(placed, reference.vertices, triangulate(reference.faces))
    tolerance = COINCIDENT_TOLERANCE * bounding_box_diagonal(placed)
    return similarity if np.all(distance <= tolerance) else None


def _place_prior(prior, prior_head, reference, landmarks, options):
    """The prior's mean on the reference: ``(vertices (n_prior, 3), Similarity, registration)``."""
    if options.detect_coincident:
        similarity = coincident_placement(prior_head, reference, landmarks)
        if similarity is not None:
            return similarity.apply(prior_head.vertices), similarity, None
    try:
        fitted = register(reference.vertices, reference.faces, landmarks, prior_head, prior,
                          options=options.registration, name=reference.name)
    except RegistrationError as error:
        raise TransferError(f"the prior does not fit {reference.name}: "
                            f"{in_transfer_terms(str(error), reference.name)}") from error
    return fitted.vertices, fit_similarity(fitted.model_vertices, fitted.vertices).transform, fitted


REGISTRATION_ROLES = {"scan": "reference", "reference": "prior"}
"""What the registration's words mean in the transfer: its scan is the user's reference, its
reference the prior's mean head."""


def in_transfer_terms(message, reference_name):
    """A registration's refusal of the user's reference, said in the transfer's terms.

    The transfer registers the prior's mean (as the registration's reference) onto the user's
    reference (as its scan), so ``the scan is not a face like the reference`` means "the
    reference is not a face like the prior": every whole word of :data:`REGISTRATION_ROLES`
    takes the transfer's word, and the leading ``"<reference_name>: "`` (the caller names the
    reference already) goes.

    Parameters
    ----------
    message : str
        A :class:`~facemorph_addon.registration.RegistrationError`'s text, for the registration
        of the prior onto the reference named ``reference_name``.
    reference_name : str

    Returns
    -------
    str
    """
    prefix = f"{reference_name}: "
    if message.startswith(prefix):
        message = message[len(prefix):]
    return re.sub(r"\b(scan|reference)\b", lambda word: REGISTRATION_ROLES[word.group(1)], message)


@dataclass(frozen=True)
class PriorCorrespondence:
    """Where the reference's vertices lie on the prior's surface (steps 1-2 of the module docstring).

    Attributes
    ----------
    weights : scipy.sparse.csr_matrix, shape (n, n_prior)
        Barycentric rows on the prior's vertices (empty rows for vertices not matched).
    matched : ndarray, shape (n,), bool
    similarity : Similarity
        Prior frame and units -> the reference's.
    ignored_landmarks : list of str
    registration : RegistrationResult or None
        The prior's mean registered onto the reference (None: the surfaces coincide).
    """

    weights: object
    matched: np.ndarray
    similarity: object
    ignored_landmarks: list
    registration: object


def prior_correspondence(prior, reference, units="", options=TransferOptions()):
    """Register the prior's mean onto ``reference`` and locate each reference vertex on it.

    Parameters are those of :func:`transfer_prior`.

    Returns
    -------
    PriorCorrespondence

    Raises
    ------
    TransferError
        Landmarks that do not match, a fit that fails, a size that contradicts
        ``units``, or no reference vertex near the prior's surface.
    """
    landmarks, ignored = prior_landmarks(reference, prior, options.landmark_map)
    prior_head = prior_reference(prior, name="prior")
    placed, similarity, fitted = _place_prior(prior, prior_head, reference, landmarks, options)
    check_scale(similarity.scale, units, prior.units, reference.name)
    weights, matched = surface_matches(reference.vertices, reference.faces, placed,
                                       triangulate(prior.faces), options)
    if not matched.any():
        raise TransferError(f"the prior's surface does not meet {reference.name} anywhere")
    return PriorCorrespondence(weights, matched, similarity, ignored, fitted)


def transfer_prior(prior, reference, units="", regions=None, options=TransferOptions()):
    """Transfer ``prior`` onto ``reference`` (see the module docstring).

    Parameters
    ----------
    prior : FaceModel
        A model with landmarks, e.g. :func:`~facemorph_addon.prior.load_prior` ``("ict")``.
    reference : Reference
        The user's reference head: its ``face_mask`` is not used, every
        vertex gets displacements.
    units : str
        The reference's length unit label (checked against the prior's size
        when it is mm, cm or m).
    regions : dict of str to ndarray of bool (n,), optional
        The reference's regions, kept in the result; the prior's regions it
        lacks are transferred.
    options : TransferOptions

    Returns
    -------
    PriorTransfer

    Raises
    ------
    TransferError
        Landmarks that do not match, a fit that fails (not a face, wildly
        off in scale) or a result that is not a valid model.
    """
    started = time.perf_counter()
    correspondence = prior_correspondence(prior, reference, units, options)
    similarity, matched = correspondence.similarity, correspondence.matched
    names, modes = _prior_modes(prior)
    turned = similarity.scale * modes @ similarity.rotation.T
    filler = faded_extension(reference.vertices, reference.faces, matched,
                             options.fade_distance * similarity.scale
                             * bounding_box_diagonal(prior.identity.mean.reshape(-1, 3)))
    n = len(reference.vertices)
    zeros = np.zeros((n, 3))
    transferred = np.empty((len(names), n, 3))
    for index, mode in enumerate(turned):
        known = np.zeros((n, 3))
        known[matched] = correspondence.weights[matched] @ mode
        transferred[index] = filler.poisson(known, zeros)
    squares = np.sum(transferred ** 2, axis=2)
    total = np.maximum(squares.sum(axis=1), np.finfo(float).tiny)
    share = dict(zip(names, (squares[:, ~matched].sum(axis=1) / total).tolist()))
    model = _model_from_fields(prior, reference, units, names, transferred,
                               carried_regions(prior, correspondence, regions or {}))
    return PriorTransfer(model, matched, share, loose_parts_without_match(reference.faces, n, matched),
                         correspondence.ignored_landmarks, correspondence.registration,
                         time.perf_counter() - started)


def _model_from_fields(prior, reference, units, names, fields, regions):
    """The transferred :class:`FaceModel` from the stacked fields (m, n, 3) of :func:`_prior_modes`."""
    n = len(reference.vertices)
    k_id = prior.identity.n_components
    k_xp = prior.expression.n_components if prior.expression is not None else 0
    flat = fields.reshape(len(fields), -1)
    expression = (ppca_from_components(np.zeros(3 * n), flat[k_id:k_id + k_xp].T)
                  if k_xp else None)
    named = {name[len("named:"):]: flat[i] for i, name in enumerate(names) if i >= k_id + k_xp}
    model = FaceModel(identity=ppca_from_components(reference.vertices.reshape(-1), flat[:k_id].T),
                      faces=reference.faces, expression=expression, uv=reference.uv,
                      uv_faces=reference.uv_faces, landmarks=dict(reference.landmarks),
                      units=units, expression_names=list(prior.expression_names),
                      named_expressions=named, region_masks=regions)
    try:
        check_face_model(model, f"prior transferred onto {reference.name}")
    except ValueError as error:
        raise TransferError(str(error)) from error
    return model
