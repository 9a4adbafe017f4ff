"""Registration of a novel face scan to a reference head (thesis chapter 4, fig. 4.1).

:func:`register` deforms the reference so that it fits a scan of any
identity and expression, with holes, in any pose and units, while every
reference vertex keeps its meaning:

1. checks the scan (degenerate triangles dropped, non-manifold edges and
   excluded vertices handled) and its landmarks;
2. aligns the scan to the reference with the landmark similarity (4.2.1,
   A.1), which also converts its units;
3. rasterizes it once on the reference's cylinder (4.2.1; later stages place the
   current vertices in that image by the fitted pose) and fits the morphable
   model to it (4.3), unless ``no_rec``; with a texture model and scan
   colours also the texture coefficients and the colour transform;
4. repeats ``iterations`` times (the thesis does it once): optical-flow
   correspondence from the current result (first the approximation) to the
   scan (4.4), robust removal of outlier corrections, residual rigid motion
   (4.5.1), and the adaptive-smoothness energy (4.5.2) relative to the model
   approximation, refit to the correspondences and to the result (known
   correspondence, ``refit_model``); vertices without a correspondence are
   filled from the model fit as in chapter 3, at the end of each round from
   its identity part only (``fill_with_expression``); when the flow matches colours,
   ``color_rounds`` more rounds refine the correspondence from the result;
5. pulls the vertices with data onto the scan surface (:mod:`surface_fit`): along
   their projection rays, and to the nearest scan vertex where the cylinder hides them;
6. measures the result (4.7) and maps it back to the scan's coordinates.

It refuses (:class:`RegistrationError`) inputs it cannot register and
scans it fails on (landmarks that do not fit the reference, too little of
the face covered, a result far from the scan) instead of returning garbage.

Bootstrapping (4.2), where registered scans join the model before the next
ones, is :mod:`facemorph_addon.registration.bootstrapping`.

Results are in the scan's units and coordinates; internal tolerances are
multiples of the reference's median edge length (its *spacing*).
"""

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..geometry.alignment import LandmarkError, Similarity, align_landmarks, landmark_positions
from ..geometry.cylindrical import ProjectionError, cylinder_frame, project
from ..geometry.laplacian import edge_lengths
from ..geometry.mesh import (MeshError, check_faces, check_vertices, edge_face_counts, triangle_areas,
                             triangulate, unique_edges)
from ..geometry.stray_vertices import MAX_STRAY_FRACTION, stray_vertex_mask, without_vertices
from ..models.model_file import FaceModel, ModelFileError, check_topology
from ..texture.approximation import fit_scan_colors, vertex_texture_model
from ..words import listed_names
from .cancellation import cancellable, check_cancelled
from .correspondence import estimate_correspondence
from .energy import RegistrationEnergy, adaptive_weights, model_examples, residual_rigid_motion, stiffness_matrix
from .expression_prior import expression_gain, overruled, prior_use
from .landmarks import match_landmark_names
from .model_fit import fit_coefficients, fit_model, robust_sigma, shape_basis
from .options import RegistrationOptions
from .quality import caricature_bounds, displacement_smoothness, surface_distances
from .surface_fit import fit_to_surface, outward_scan_points


class RegistrationError(ValueError):
    """A scan cannot be registered, or its registration failed; the message says why."""


@dataclass(frozen=True)
class Reference:
    """The reference head (template) whose topology every result shares.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
    faces : ndarray, shape (f, 3) or (f, 4)
        Oriented outwards.
    landmarks : dict of str to int
        Landmark name to vertex index.
    face_mask : ndarray, shape (n,), bool
        The region registered to the scan; other vertices are always filled.
    uv : ndarray, shape (u, 2), optional
    uv_faces : ndarray, shape like ``faces``, optional
    up : ndarray, shape (3,)
        The head's up direction (the cylinder axis).
    name : str
    units : str
        The length unit of ``vertices`` (``"mm"``), or ``""`` when not known.
    """

    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict
    face_mask: np.ndarray
    uv: np.ndarray = None
    uv_faces: np.ndarray = None
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    name: str = "reference"
    units: str = ""

    @classmethod
    def from_mesh(cls, vertices, faces, landmarks, face_mask=None, *, uv=None, uv_faces=None,
                  up=(0.0, 1.0, 0.0), name="reference", units=""):
        """Build and check a reference from any mesh.

        Parameters
        ----------
        vertices : array_like, shape (n, 3)
        faces : array_like, shape (f, 3) or (f, 4)
        landmarks : mapping or sequence of (name, int) pairs
            Landmark vertex indices; at least 3.
        face_mask : array_like, shape (n,), bool, optional
            Region to register (all vertices by default).
        uv, uv_faces : array_like, optional
        up : array_like, shape (3,)
        name : str
        units : str
            The length unit of ``vertices``, ``""`` when not known.

        Raises
        ------
        RegistrationError
        """
        try:
            vertices = check_vertices(vertices, name)
            faces = check_faces(faces, len(vertices), name)
            positions = landmark_positions(landmarks, vertices)
        except (MeshError, LandmarkError) as error:
            raise RegistrationError(f"{name}: {error}") from error
        if len(positions) < 3:
            raise RegistrationError(f"{name}: needs at least 3 landmarks, got {len(positions)}")
        mask = np.ones(len(vertices), dtype=bool) if face_mask is None else np.asarray(face_mask)
        if mask.shape != (len(vertices),) or mask.dtype != bool or not mask.any():
            raise RegistrationError(f"{name}: face_mask must be a non-empty bool mask of shape "
                                    f"({len(vertices)},)")
        landmarks = {key: int(value) for key, value in dict(landmarks).items()}
        return cls(vertices, faces, landmarks, mask, uv, uv_faces,
                   np.asarray(up, dtype=np.float64), name, units)


@dataclass(frozen=True)
class RegistrationResult:
    """A registered scan.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        The deformed reference, in the scan's coordinates and units.
    no_data : ndarray, shape (n,), bool
        Vertices filled without scan data (holes, outside the scan, outside the face region).
    distance : ndarray, shape (n,)
        Exact distance to the scan surface, scan units (NaN where ``no_data``).
    smoothness : ndarray, shape (n,)
        Displacement smoothness from the reference (fig. 4.9).
    caricature_lower, caricature_upper : ndarray, shape (t,)
        Caricature bounds per triangle of ``triangulate(reference.faces)`` (fig. 4.11).
    model_vertices : ndarray, shape (n, 3)
        The result in the reference's frame and units without residual pose
        (what a model is built from).
    alignment : LandmarkFit
        Landmark similarity from the scan to the reference.
    pose : Similarity
        Maps ``model_vertices`` to ``vertices``.
    coefficients : ndarray, shape (k,)
        Model coefficients of the approximation (empty without model fit).
    approximation : ndarray, shape (n, 3)
        The model fit, in the scan's coordinates.
    timings : dict of str to float
        Seconds per stage.
    warnings : list of str
        Repaired input problems (dropped triangles, non-manifold edges) and landmark names
        that do not match the reference's (:func:`align_scan`).
    debug : dict or None
        Intermediate images when ``options.debug``.
    texture_fit : TextureFit or None
        Texture coefficients ``beta`` and colour transform ``gamma`` of the
        scan's colours (thesis 4.3), with the approximation's colour (n, 3) per
        vertex in scan colour units; None without a texture model or scan colours.
    prior : PriorUse
        Which prior the model fit used (none, identity only, identity and expression;
        the model's file), how far its expression coefficients went and whether the
        expression fallback fired (:mod:`~.expression_prior`).
    """

    vertices: np.ndarray
    no_data: np.ndarray
    distance: np.ndarray
    smoothness: np.ndarray
    caricature_lower: np.ndarray
    caricature_upper: np.ndarray
    model_vertices: np.ndarray
    alignment: object
    pose: Similarity
    coefficients: np.ndarray
    approximation: np.ndarray
    timings: dict
    warnings: list
    debug: dict = None
    texture_fit: object = None
    prior: object = None


@dataclass(frozen=True)
class RegistrationSetup:
    """Everything :func:`register` derives from the reference and the model, reusable."""

    reference: Reference
    model: FaceModel
    frame: object
    spacing: float
    energy: RegistrationEnergy
    basis: object
    fill_basis: object


def prepare(reference, model=None, options=RegistrationOptions()):
    """Cylinder frame, stiffness and model basis of a reference (shared by many scans).

    Parameters
    ----------
    reference : Reference
    model : FaceModel, optional
        In correspondence with the reference (same vertex count and faces).
    options : RegistrationOptions

    Returns
    -------
    RegistrationSetup

    Raises
    ------
    RegistrationError
        If the model's topology is not the reference's or the frame cannot be built.
    """
    n = len(reference.vertices)
    if model is not None:
        try:
            check_topology(model, n, reference.faces, name=reference.name)
        except ModelFileError as error:
            raise RegistrationError(str(error)) from error
    try:
        frame = cylinder_frame(reference.vertices, reference.faces, reference.face_mask,
                               up=reference.up, pixels_per_edge=options.resolution)
    except ProjectionError as error:
        raise RegistrationError(f"{reference.name}: {error}") from error
    edges = unique_edges(reference.faces)
    spacing = float(np.median(edge_lengths(reference.vertices, edges)))
    examples = None if model is None else model_examples(model.identity, model.expression)
    energy = RegistrationEnergy(stiffness_matrix(reference.faces, n, examples))
    use_model = model is not None and not options.no_rec
    basis = shape_basis(model if use_model else None, reference.vertices, options.use_expression,
                        options.expression_sigma)
    fill_basis = basis if options.fill_with_expression else shape_basis(
        model if use_model else None, reference.vertices, include_expression=False)
    return RegistrationSetup(reference, model, frame, spacing, energy, basis, fill_basis)


@dataclass(frozen=True)
class ScanMesh:
    """A checked scan: finite vertices, non-degenerate triangles, per-vertex colours."""

    vertices: np.ndarray
    triangles: np.ndarray
    colors: np.ndarray
    warnings: list


def check_scan(vertices, faces, colors=None, exclude=None, name="scan"):
    """Validate and repair a scan mesh.

    Degenerate triangles (repeated corners or zero area) are dropped and
    reported; non-manifold edges are reported (every later stage handles
    them); triangles touching an excluded vertex are removed. Vertices with
    NaN or infinite coordinates and stray importer-made origin points
    (:mod:`~facemorph_addon.geometry.stray_vertices`) are dropped with their triangles
    and reported, up to :data:`~facemorph_addon.geometry.stray_vertices.MAX_STRAY_FRACTION`
    of the vertices; the returned scan is renumbered without them.

    Raises
    ------
    RegistrationError
        No faces, bad shapes, more stray vertices than the threshold, a bad
        exclusion mask or one that removes everything.
    """
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
        triangles = triangulate(check_faces(faces, len(vertices), name))
    except MeshError as error:
        raise RegistrationError(str(error)) from error
    warnings = []
    if exclude is not None:
        exclude = np.asarray(exclude)
        if exclude.shape != (len(vertices),) or exclude.dtype != bool:
            raise RegistrationError(f"{name}: exclude must be a bool mask of shape "
                                    f"({len(vertices)},), got {exclude.dtype} {exclude.shape}")
        triangles = triangles[~exclude[triangles].any(axis=1)]
        if len(triangles) == 0:
            raise RegistrationError(f"{name}: the exclusion mask removes every face")
    stray = stray_vertex_mask(vertices, triangles)
    if stray.mean() > MAX_STRAY_FRACTION:
        raise RegistrationError(f"{name}: {int(stray.sum())} of {len(vertices)} vertices have NaN or "
                                f"infinite coordinates or are stray points at the origin (more than "
                                f"{100 * MAX_STRAY_FRACTION:g} %): the scan is damaged")
    if stray.any():
        warnings.append(f"{name}: dropped {int(stray.sum())} vertices with NaN or infinite coordinates "
                        f"or stray at the origin (first at index {int(np.flatnonzero(stray)[0])}), "
                        f"with their triangles")
        vertices, triangles, colors = without_vertices(vertices, triangles, stray, colors)
    try:
        vertices = check_vertices(vertices, name)
    except MeshError as error:
        raise RegistrationError(str(error)) from error
    scale = np.ptp(vertices[np.unique(triangles)], axis=0).max()
    area = triangle_areas(vertices, triangles)
    repeated = ((triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2])
                | (triangles[:, 0] == triangles[:, 2]))
    degenerate = repeated | (area <= 1e-12 * scale ** 2)
    if degenerate.all():
        raise RegistrationError(f"{name}: every triangle is degenerate (zero area)")
    if degenerate.any():
        warnings.append(f"{name}: dropped {int(degenerate.sum())} degenerate triangles")
        triangles = triangles[~degenerate]
    _, counts = edge_face_counts(triangles)
    if (counts > 2).any():
        warnings.append(f"{name}: {int((counts > 2).sum())} non-manifold edges")
    if colors is not None:
        colors = np.asarray(colors, dtype=np.float64)
        if colors.ndim != 2 or len(colors) != len(vertices) or not np.isfinite(colors).all():
            raise RegistrationError(f"{name}: scan_colors must be finite, shape "
                                    f"({len(vertices)}, C), got {colors.shape}")
    return ScanMesh(vertices, triangles, colors, warnings)


def align_scan(scan, scan_landmarks, reference, options=RegistrationOptions(), name="scan"):
    """Landmark similarity from the scan to the reference, after checking the landmarks.

    Parameters
    ----------
    scan : ScanMesh
    scan_landmarks : mapping or sequence of (name, xyz) pairs
    reference : Reference
    options : RegistrationOptions
    name : str
        The scan (and where its landmarks came from) in messages.

    Returns
    -------
    fit : LandmarkFit
    warning : str or None
        Names the scan's landmarks that the reference does not have (with the closest
        reference name) and the reference's required landmarks it lacks
        (:meth:`~.landmarks.LandmarkNames.warning`); None when there is nothing to say.

    Raises
    ------
    RegistrationError
        Fewer than 3 landmarks of the reference's names, duplicated names, collinear
        landmarks, landmarks far from the scan surface, or landmarks that no
        similarity maps onto the reference's (not a face, or mislabelled).
    """
    names = match_landmark_names(dict(scan_landmarks), reference.landmarks)
    if names.too_few():
        raise RegistrationError(f"{name}: {names.too_few_text()}")
    reference_points = landmark_positions(reference.landmarks, reference.vertices)
    try:
        fit = align_landmarks(scan_landmarks, reference_points)
    except LandmarkError as error:
        raise RegistrationError(f"{name}: landmarks: {error}") from error
    source = np.stack([np.asarray(dict(scan_landmarks)[key], dtype=np.float64)
                       for key in fit.names])
    spread = float(np.sqrt(np.mean(np.sum((source - source.mean(axis=0)) ** 2, axis=1))))
    off = surface_distances(source, scan.vertices, scan.triangles)
    tolerance = options.landmark_surface_tolerance * spread
    far = off > tolerance
    if far.any():
        worst = int(np.argmax(off))
        scale, units = fit.transform.scale, reference.units
        raise RegistrationError(
            f"{name}: landmark {fit.names[worst]!r} is {_scan_length(off[worst], scale, units)} from the "
            f"scan surface (tolerance {_scan_length(tolerance, scale, units)}); {int(far.sum())} landmarks "
            "are off the surface")
    target_spread = spread * fit.transform.scale
    if fit.rms > options.max_landmark_error * target_spread:
        raise RegistrationError(
            f"{name}: the landmarks do not match the reference's (RMS residual "
            f"{fit.rms / target_spread:.0%} of their spread after the best similarity); "
            f"the scan is not a face like the reference or the landmarks are mislabelled; residual "
            f"per landmark, largest first: {_residuals_in_words(fit.residual_by_name)}")
    return fit, names.warning()


def _residuals_in_words(residuals):
    """``{name: residual}`` for a message, the largest first: ``chin 12.3, nose_tip 4.56``."""
    ordered = sorted(residuals.items(), key=lambda item: -item[1])
    return listed_names(f"{name} {residual:.3g}" for name, residual in ordered)


def _scan_length(length, scale, units):
    """A length on the scan for a message: in the reference's ``units`` at the landmark fit's
    ``scale`` (scan to reference) when those are known, else in scan units."""
    return f"{length * scale:.3g} {units}" if units else f"{length:.3g} scan units"


def register(scan_vertices, scan_faces, scan_landmarks, reference, model=None, *,
             scan_colors=None, exclude=None, options=RegistrationOptions(), name="scan",
             setup=None, cancelled=None, stage_finished=None, texture_model=None,
             detected_landmarks=(), landmark_source=""):
    """Register a scan: deform the reference to fit it (thesis chapter 4).

    Parameters
    ----------
    scan_vertices : array_like, shape (m, 3)
        In any units and pose.
    scan_faces : array_like, shape (g, 3) or (g, 4)
    scan_landmarks : mapping or sequence of (name, xyz) pairs
        Scan landmark positions; names matching ``reference.landmarks``
        (at least 3 non-collinear).
    reference : Reference
    model : FaceModel, optional
        Morphable model in correspondence with the reference; without it
        only pose and anisotropic scale are fit and the smoothness uses the
        umbrella operator.
    scan_colors : array_like, shape (m, C), optional
        Per-vertex colours (RGB for ``texture_model``); the flow uses them
        when the approximation has colours too.
    exclude : array_like, shape (m,), bool, optional
        Scan vertices to ignore (hair, clothes, mouth interior...).
    options : RegistrationOptions
    name : str
        Name of the scan in messages.
    setup : RegistrationSetup, optional
        From :func:`prepare` for this reference, model and options, to reuse.
    cancelled : callable, optional
        ``cancelled() -> bool``, checked at every safe point: between the stages and
        inside their loops (:mod:`.cancellation`), so that a cancel stops the
        registration within a fraction of a second; when it returns True the
        registration stops with :class:`~.cancellation.RegistrationCancelled` (e.g. the
        user pressed Esc).
    stage_finished : callable, optional
        ``stage_finished(stage)`` with the name of each stage before the measures
        (``"alignment"``, ``"model_fit"``, ``"correspondence_energy"``,
        ``"surface_fit"``) as it ends (progress).
    texture_model : TextureModel, optional
        In the reference's topology or UV layout: with ``scan_colors`` its
        coefficients and the colour transform are fit at the model fit
        (thesis 4.3), and the fitted colours join the flow's features.
    detected_landmarks : collection of str, optional
        Names of the ``scan_landmarks`` a detector found rather than the user placed
        (:mod:`~facemorph_addon.landmark_detection`): they align the scan like any, but are no
        evidence for the expression fallback (:func:`~.expression_prior.overruled`).
    landmark_source : str, optional
        Where ``scan_landmarks`` came from, named after the scan in messages about them
        (``"landmarks from 'anna.landmarks.json'"``).

    Returns
    -------
    RegistrationResult

    Raises
    ------
    RegistrationError
    RegistrationCancelled
        See ``cancelled``.
    """
    stages = _Stages(stage_finished)
    with cancellable(cancelled, name):
        setup = setup or prepare(reference, model, options)
        state = stages.run("alignment", _aligned_scan, setup, scan_vertices, scan_faces, scan_colors, exclude,
                           scan_landmarks, options, name, landmark_source)
        state, approximation = stages.run("model_fit", _approximate, state, scan_landmarks, texture_model,
                                          frozenset(detected_landmarks))
        registered = stages.run("correspondence_energy", _correspond, state, approximation)
        current, no_data = stages.run("surface_fit", _pull_to_surface, state, registered)
        result = stages.run("measures", _finish, state, current, no_data, registered, approximation.fit,
                            last=True)
    return replace(result, timings=stages.timings, texture_fit=approximation.texture_fit,
                   prior=approximation.prior)


class _Stages:
    """Runs the stages of :func:`register` in order: the seconds of each (from the end of
    the one before), a safe point after each but the last, and ``stage_finished(stage)``."""

    def __init__(self, stage_finished):
        self.timings, self.stage_finished, self.clock = {}, stage_finished, time.perf_counter()

    def run(self, stage, function, *args, last=False):
        """``function(*args)`` as the stage named ``stage``."""
        value = function(*args)
        now = time.perf_counter()
        self.timings[stage], self.clock = now - self.clock, now
        if not last:
            check_cancelled(f"the end of {stage}")
            if self.stage_finished is not None:
                self.stage_finished(stage)
        return value


@dataclass(frozen=True)
class _ScanState:
    """What the stages of :func:`register` after the alignment read: the setup, the checked
    :class:`ScanMesh`, its landmark alignment, its vertices in the reference frame (m, 3),
    its projection on the reference's cylinder (computed once by the model fit, reused by
    every later stage), the options and the scan's name in messages."""

    setup: RegistrationSetup
    scan: ScanMesh
    alignment: object
    aligned: np.ndarray
    options: RegistrationOptions
    name: str
    image: object = None


@dataclass(frozen=True)
class _Approximation:
    """The model fit of :func:`register`: the :class:`~.model_fit.ModelFit`, the texture
    model's fit to the scan colours (or None), the fit's pose as a :class:`Similarity`
    from the model frame to the aligned scan, and the
    :class:`~facemorph_addon.registration.expression_prior.PriorUse`."""

    fit: object
    texture_fit: object
    pose: Similarity
    prior: object


@dataclass(frozen=True)
class _Round:
    """The state after a correspondence round: the result (n, 3) in the model frame, the
    approximation it is relative to (n, 3), the pose to the aligned scan, the vertices
    with scan data (n,) bool, and the debug images."""

    vertices: np.ndarray
    base: np.ndarray
    pose: Similarity
    covered: np.ndarray
    debug: dict


def _aligned_scan(setup, scan_vertices, scan_faces, scan_colors, exclude, scan_landmarks, options, name,
                  landmark_source):
    """Stage 1-2 of :func:`register`: the checked scan and its landmark alignment, as a :class:`_ScanState`
    (the scan's warnings with the alignment's)."""
    scan = check_scan(scan_vertices, scan_faces, scan_colors, exclude, name)
    with_source = f"{name} ({landmark_source})" if landmark_source else name
    alignment, warning = align_scan(scan, scan_landmarks, setup.reference, options, with_source)
    if warning is not None:
        scan = replace(scan, warnings=[*scan.warnings, f"{with_source}: {warning}"])
    return _ScanState(setup, scan, alignment, alignment.transform.apply(scan.vertices), options, name)


def _approximate(state, scan_landmarks, texture_model=None, detected=frozenset()):
    """Stage 3 of :func:`register`: the scan's projection on the reference's cylinder and the
    model fit to it (pose-only without a model, identity with no_rec), refused when it fails.

    Returns the state (with the projection; its setup's basis the identity part when the
    scan overruled the expression part, :func:`_overrule_expression`, which counts the landmarks
    not ``detected`` (names)) and the :class:`_Approximation`.
    """
    state = replace(state, image=project(state.setup.frame, state.aligned, state.scan.triangles,
                                         colors=state.scan.colors))
    setup, options, name = state.setup, state.options, state.name
    fit_with = _model_fitter(state, scan_landmarks)
    fit = fit_with(setup.basis)
    if _fit_options(options).iterations and fit.residual_p90 > options.max_fit_residual * setup.spacing:
        raise RegistrationError(
            f"{name}: the model fit failed: 10% of the face region is more than "
            f"{fit.residual_p90 / setup.spacing:.1f} reference edge lengths from the scan "
            f"(limit {options.max_fit_residual}); the scan does not look like the reference's face")
    placed = np.array([name not in detected for name in state.alignment.names], dtype=bool)
    state, fit, prior = _overrule_expression(state, fit, fit_with, placed)
    pose = Similarity(1.0, fit.rotation, fit.centre + fit.translation - fit.rotation @ fit.centre)
    return state, _Approximation(fit, _fit_colors(setup, texture_model, state.image, fit, name), pose, prior)


def _model_fitter(state, scan_landmarks):
    """``fit_with(basis)``: the :class:`~.model_fit.ModelFit` of a shape basis to the scan's
    projection, with the landmarks."""
    setup, alignment, options = state.setup, state.alignment, state.options
    reference = setup.reference
    names = alignment.names
    indices = [reference.landmarks[key] for key in names]
    positions = alignment.transform.apply(np.stack([np.asarray(dict(scan_landmarks)[key],
                                                               dtype=np.float64)
                                                    for key in names]))
    fit_options = _fit_options(options)

    def fit_with(basis):
        return fit_model(state.image, basis, reference.faces, setup.frame, setup.spacing,
                         mask=reference.face_mask, landmark_vertices=indices,
                         landmark_positions=positions, options=fit_options)

    return fit_with


def _fit_options(options):
    """The model fit's options: none of its iterations with ``no_rec``."""
    return options.fit if not options.no_rec else replace(options.fit, iterations=0)


def _overrule_expression(state, fit, fit_with, placed):
    """The fit's expression part kept, or left out when the scan overrules it.

    With ``options.expression_min_gain`` and an expression part in the fit, the identity
    part alone is fit too (``fit_with(basis)``: the model fit on another basis); when
    :func:`~.expression_prior.overruled` finds that the expression part does not explain
    the scan (its surface, or the landmarks ``placed``, bool (L,) in the alignment's order),
    the identity-only fit and basis are used for the rest of the registration.
    Returns the state, the fit and the
    :class:`~facemorph_addon.registration.expression_prior.PriorUse`.
    """
    setup, options = state.setup, state.options
    model = None if options.no_rec else setup.model
    k_identity = model.identity.n_components if model is not None else 0
    expression = fit.coefficients[k_identity:]
    if not (options.expression_min_gain > 0 and len(expression)):
        return state, fit, prior_use(model, k_identity, expression, options.expression_sigma)
    identity_basis = shape_basis(model, include_expression=False)
    identity_fit = fit_with(identity_basis)
    shares = expression_gain(fit, identity_fit, placed)
    reason = overruled(fit, identity_fit, options.expression_min_gain,
                       options.expression_min_landmark_gain, placed)
    use = prior_use(model, k_identity, expression, options.expression_sigma, reason, shares)
    if not reason:
        return state, fit, use
    chosen = replace(setup, basis=identity_basis, fill_basis=identity_basis)
    return replace(state, setup=chosen), identity_fit, use


def _fit_colors(setup, texture_model, scan_image, fit, name):
    """The texture model's fit to the scan colours at the model fit's vertices, or None."""
    if texture_model is None or scan_image.colors is None or not fit.used.any():
        return None
    reference = setup.reference
    try:
        per_vertex = vertex_texture_model(texture_model, reference.faces, len(reference.vertices),
                                          reference.uv, reference.uv_faces)
        return fit_scan_colors(per_vertex, scan_image, fit.vertices, fit.used)
    except ValueError as error:
        raise RegistrationError(f"{name}: {error}") from error


def _colors(texture_fit):
    """Per-vertex approximation colours (n, 3) of a texture fit, or None."""
    return None if texture_fit is None else texture_fit.texture


def _correspond(state, approximation):
    """Stage 4 of :func:`register`: the correspondence rounds from the approximation, as the last :class:`_Round`."""
    fit = approximation.fit
    round_ = _Round(fit.approximation, fit.approximation, approximation.pose,
                    np.zeros(len(fit.approximation), dtype=bool), {})
    for flow_settings in _flow_rounds(state.options, approximation.texture_fit is not None):
        round_ = _correspondence_round(state, approximation, flow_settings, round_)
    return round_


def _correspondence_round(state, approximation, flow_settings, previous):
    """One round of stage 4 after ``previous`` (a :class:`_Round`): optical-flow correspondence
    from the current result to the scan, the residual rigid motion, the outlier trimming and
    the energy (relative to the model refit with ``refit_model``)."""
    setup, options, reference = state.setup, state.options, state.setup.reference
    placed = previous.pose.apply(previous.vertices)
    correspondence = estimate_correspondence(placed, reference.faces, state.image,
                                             visible=reference.face_mask, norm_cos=options.norm_cos,
                                             settings=flow_settings,
                                             approximation_colors=_colors(approximation.texture_fit))
    found, covered = correspondence.found, correspondence.covered
    _check_coverage(covered, reference.face_mask, options, state.name)
    pose = _compose(residual_rigid_motion(placed, correspondence.points, found), previous.pose)
    targets = pose.inverse().apply(correspondence.points)
    found = _trim_corrections(previous.base, targets, found, options.max_correction_mad)
    targets[~found] = np.nan
    if options.refit_model and setup.basis.n_components:
        base, current = _refit_and_solve(setup, approximation.fit, targets, found, covered, options)
    else:
        base, current = previous.base, _solve(setup, previous.base, targets, found, options)
    return _Round(current, base, pose, covered, {"scan": state.image, "correspondence": correspondence})


def _flow_rounds(options, with_colors):
    """Flow settings of each correspondence round: ``iterations`` rounds, then the colour rounds."""
    extra = options.color_rounds if with_colors else 0
    return [options.flow] * options.iterations + [options.refine_flow] * extra


def _refit_and_solve(setup, fit, targets, found, covered, options):
    """Refit the model and solve the energy relative to it, twice, then fill; returns
    (base, result).

    The first refit matches the flow's trusted correspondences, the second
    the energy's result on every vertex with scan data (the smoothed flow
    also covers the low-confidence areas there); :func:`_fill` then fills
    the vertices without data.
    """
    base = _refit(setup, fit, targets, found, options)
    current = _solve(setup, base, targets, found, options)
    base = _refit(setup, fit, current, covered, options)
    current = _solve(setup, base, targets, found, options)
    return base, _fill(setup, fit, current, covered, options)


def _fill(setup, fit, current, covered, options):
    """The result refilled where the scan has no data, guided by ``setup.fill_basis``.

    That basis (the identity model unless ``fill_with_expression``) is fit
    to the result on the ``covered`` vertices, which keep the result with
    weight ``fill_weight``; the others are the fit plus the harmonically
    diffused residual of their border (chapter 3).
    """
    guide = _refit(setup, fit, current, covered, options, setup.fill_basis)
    weights = np.where(covered, options.fill_weight, options.energy.lambda_min)
    return setup.energy.solve(guide, np.where(covered[:, None], current, np.nan), weights)


def _solve(setup, base, targets, found, options):
    """The adaptive-smoothness energy's minimiser relative to ``base``."""
    check_cancelled("the energy")
    lambdas, _ = adaptive_weights(base, targets, found, setup.reference.faces, options.energy)
    return setup.energy.solve(base, targets, lambdas)


def _refit(setup, fit, targets, found, options, basis=None):
    """The model refit to known correspondences (thesis 4.3) as the new approximation.

    ``basis`` is ``setup.basis`` (default) or ``setup.fill_basis``.
    """
    check_cancelled("the model refit")
    basis = setup.basis if basis is None else basis
    coefficients = fit.coefficients[:basis.n_components]
    _, _, base = fit_coefficients(basis, setup.frame, coefficients, fit.scale, targets, found,
                                  options.fit.data_sigma * setup.spacing, options.fit.scale_sigma)
    return base


def _trim_corrections(base, targets, found, mad_factor):
    """Drop correspondences whose correction ``|w - a|`` is a robust outlier (0 disables)."""
    if mad_factor <= 0 or not found.any():
        return found
    correction = np.linalg.norm(targets[found] - base[found], axis=1)
    limit = np.median(correction) + mad_factor * robust_sigma(correction)
    kept = found.copy()
    kept[np.flatnonzero(found)[correction > limit]] = False
    return kept


def _compose(outer, inner):
    """The similarity ``x -> outer(inner(x))``."""
    rotation = outer.rotation @ inner.rotation
    translation = outer.apply(inner.translation)
    return Similarity(outer.scale * inner.scale, rotation, translation)


def _check_coverage(covered, face_mask, options, name):
    """Refuse a registration where too little of the face region has scan data."""
    coverage = covered[face_mask].mean()
    if coverage < options.min_coverage:
        raise RegistrationError(
            f"{name}: only {coverage:.0%} of the reference's face region found a corresponding "
            f"point on the scan (need {options.min_coverage:.0%}); the scan does not look like "
            f"the reference's face, or it covers too little of it")


def _pull_to_surface(state, registered):
    """Stage 5 of :func:`register`: the surface fit after the last :class:`_Round`; returns
    the vertices (n, 3) in the model frame and the no-data flags (n,) bool."""
    setup, options, pose, covered = state.setup, state.options, registered.pose, registered.covered
    if options.surface.iterations == 0:
        return registered.vertices, ~covered
    scan_points = (outward_scan_points(setup.frame, state.aligned, state.scan.triangles)
                   if options.surface.closest_distance > 0 else None)
    pulled = fit_to_surface(pose.apply(registered.vertices), setup.reference.faces, setup.energy,
                            state.image, setup.spacing, allowed=setup.reference.face_mask,
                            scan_points=scan_points, options=options.surface)
    return pose.inverse().apply(pulled.vertices), ~(pulled.on_surface | covered)


def _finish(state, current, no_data, registered, fit):
    """Stage 6 of :func:`register`: map back to scan coordinates, measure, and refuse results
    far from the scan (the timings and the texture fit are the caller's to add)."""
    setup, scan, alignment, options, name = state.setup, state.scan, state.alignment, state.options, state.name
    pose = registered.pose
    reference = setup.reference
    to_scan = alignment.transform.inverse()
    vertices = to_scan.apply(pose.apply(current))
    distance = surface_distances(vertices, scan.vertices, scan.triangles, ~no_data)
    check_cancelled("the measures")
    scale = alignment.transform.scale
    median = float(np.median(distance[~no_data])) * scale if (~no_data).any() else np.inf
    if median > options.max_median_distance * setup.spacing:
        raise RegistrationError(
            f"{name}: the registration failed: the result is a median "
            f"{median / setup.spacing:.2f} reference edge lengths from the scan (limit "
            f"{options.max_median_distance}); the scan may not be a face like the reference")
    smoothness = displacement_smoothness(current - reference.vertices, reference.vertices,
                                         reference.faces)
    lower, upper = caricature_bounds(current, reference.vertices, reference.faces)
    return RegistrationResult(
        vertices=vertices, no_data=no_data, distance=distance, smoothness=smoothness,
        caricature_lower=lower, caricature_upper=upper, model_vertices=current,
        alignment=alignment, pose=_compose(to_scan, pose), coefficients=fit.coefficients,
        approximation=to_scan.apply(fit.vertices), timings={}, warnings=scan.warnings,
        debug=registered.debug if options.debug else None)
