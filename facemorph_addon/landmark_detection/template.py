"""The template a scan's landmarks are detected with: a face mesh, its landmarks, a shape model.

A template is plain arrays: the vertices and faces of a face (or head) mesh
in known units, the vertex index of every landmark to detect, optionally the
face region to match against scans and optionally a linear shape model
(:class:`~facemorph_addon.model_fit.ShapeBasis`, mean plus modes at one prior
standard deviation) fitted to the scan after the pose, whose last
``expression_modes`` components are the expression part (optionally with
bounds on their coefficients, e.g. blendshape weights in 0..1). The user's reference
with its model is one (:func:`template_from_reference`); any other mesh in
the same form is another (e.g. ICT-FaceKit's neutral face with its 68
Multi-PIE landmark vertices and its identity and expression modes).

:class:`PreparedTemplate` is the template in millimetres with what detection
needs precomputed: evenly spaced samples of the face region, its normals,
the anchor (the most protruding landmark, the nose tip on a face), the
coefficient bounds and the starts of the model fit: the mean shape and the
expression part's largest motion both ways (:func:`expression_starts`; on a
face, the jaw opening: a fit started from a closed mouth explains an open
one with closed lips on the teeth).
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..geometry.mesh import MeshError, check_faces, check_vertices, vertex_normals
from ..models.ict import FACE_VERTEX_COUNT
from ..models.model_file import ModelFileError, check_topology
from ..models.shape_import import model_from_ict
from ..registration.model_fit import ShapeBasis, shape_basis
from ..synthetic.scanner import MILLIMETRES_PER_UNIT
from .surface_features import local_frames, robust_extent, voxel_sample


class TemplateError(ValueError):
    """A template cannot be used for detection; the message names it and the problem."""


SAMPLE_SPACING_MM = 5.0
"""Spacing of the template samples matched against the scan."""

COARSE_SPACING_MM = 9.0
"""Spacing of the samples that score the pose hypotheses."""

COARSE_RADIUS_MM = 75.0
"""Only template samples this close to the anchor score the pose hypotheses."""


@dataclass(frozen=True)
class Template:
    """A face mesh with landmarks (and optionally a shape model) to detect on scans.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        In ``units``; the model mean when ``basis`` is given.
    faces : ndarray, shape (f, 3) or (f, 4)
    landmarks : dict of str to int
        Vertex index of each landmark name.
    units : {"mm", "cm", "m"}
    face_mask : ndarray, shape (n,), bool
        Vertices matched against the scan (the face region).
    basis : ShapeBasis or None
        Linear shape model in ``units`` whose mean is ``vertices``.
    name : str
        What messages call it (see :attr:`label`): e.g. ``reference 'head.json'`` for the
        user's reference (:func:`template_from_reference`), ``ICT-FaceKit face``.
    expression_modes : int
        How many of the basis's last components are its expression part.
    expression_bounds : tuple of float or None
        (lowest, highest) expression coefficient (None: unbounded).
    """

    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict
    units: str
    face_mask: np.ndarray
    basis: ShapeBasis = None
    name: str = "template"
    expression_modes: int = 0
    expression_bounds: tuple = None

    @property
    def label(self):
        """The template as a sentence names it: ``name`` itself when it already says what it is
        and quotes its own part (``reference 'head.json'``), ``the template`` or ``the reference``
        for those bare defaults, else ``the template 'NAME'`` (``the template 'ICT-FaceKit face'``)."""
        if "'" in self.name or '"' in self.name:
            return self.name
        if self.name in ("template", "reference"):
            return f"the {self.name}"
        return f"the template '{self.name}'"

    @classmethod
    def from_arrays(cls, vertices, faces, landmarks, units="mm", face_mask=None, basis=None,
                    name="template", expression_modes=0, expression_bounds=None):
        """Check and build a template.

        Parameters
        ----------
        vertices : array_like, shape (n, 3)
        faces : array_like, shape (f, 3) or (f, 4)
        landmarks : mapping of str to int
            At least three landmark vertex indices.
        units : {"mm", "cm", "m"}
        face_mask : array_like, shape (n,), bool, optional
            Face region (all vertices by default).
        basis : ShapeBasis, optional
            Shape model of the same vertices; its mean replaces ``vertices``.
        name : str
        expression_modes : int
            How many of the basis's last components are its expression part.
        expression_bounds : (float, float), optional
            Lowest and highest expression coefficient (blendshape weights: (0, 1)).

        Raises
        ------
        TemplateError
        """
        try:
            vertices = check_vertices(vertices, name)
            faces = check_faces(faces, len(vertices), name)
        except MeshError as error:
            raise TemplateError(str(error)) from error
        if units not in MILLIMETRES_PER_UNIT:
            raise TemplateError(f"{name}: units must be one of {sorted(MILLIMETRES_PER_UNIT)}, "
                                f"got {units!r}")
        landmarks = {str(key): int(value) for key, value in dict(landmarks).items()}
        if len(landmarks) < 3 or not all(0 <= v < len(vertices) for v in landmarks.values()):
            raise TemplateError(f"{name}: needs at least 3 landmark vertex indices below "
                                f"{len(vertices)}")
        mask = (np.ones(len(vertices), dtype=bool) if face_mask is None
                else np.asarray(face_mask, dtype=bool))
        if mask.shape != (len(vertices),) or mask.sum() < 100:
            raise TemplateError(f"{name}: face_mask must be a bool mask of shape "
                                f"({len(vertices)},) with at least 100 vertices")
        if basis is not None:
            if basis.mean.shape != vertices.shape:
                raise TemplateError(f"{name}: the shape model has {len(basis.mean)} vertices, "
                                    f"the mesh {len(vertices)}")
            vertices = basis.mean
        components = 0 if basis is None else basis.n_components
        if not 0 <= expression_modes <= components:
            raise TemplateError(f"{name}: expression_modes must be in 0 .. {components}, got "
                                f"{expression_modes}")
        if expression_bounds is not None:
            expression_bounds = tuple(float(bound) for bound in expression_bounds)
            if len(expression_bounds) != 2 or not expression_bounds[0] < expression_bounds[1]:
                raise TemplateError(f"{name}: expression_bounds must be (lowest, highest), got "
                                    f"{expression_bounds}")
        return cls(vertices, faces, landmarks, units, mask, basis, name, int(expression_modes),
                   expression_bounds)

    @cached_property
    def prepared(self):
        """This template in millimetres with its samples and anchor (:class:`PreparedTemplate`)."""
        return PreparedTemplate.of(self)


def template_from_reference(reference, model=None, units="mm"):
    """The template of a registration reference and, when given, its face model (whose
    expression coefficients are bounded to :data:`BLENDSHAPE_WEIGHTS` when they are
    blendshape weights, :func:`has_blendshapes`).

    Parameters
    ----------
    reference : facemorph_addon.registration.pipeline.Reference
    model : FaceModel, optional
        Identity (and expression) model of the reference topology (as
        :func:`~facemorph_addon.registration.pipeline.register` requires it).
    units : str
        Units of the reference: ``"mm"``, ``"cm"`` or ``"m"``; any other text (a reference
        file's ``"reference units"``, a missing unit) is taken as mm.

    Returns
    -------
    Template

    Raises
    ------
    TemplateError
        If the model is not in the reference's topology.
    """
    units = units if units in MILLIMETRES_PER_UNIT else "mm"
    basis, expression_modes, bounds = None, 0, None
    if model is not None:
        try:
            check_topology(model, len(reference.vertices), reference.faces, name=reference.name)
        except ModelFileError as error:
            raise TemplateError(str(error)) from error
        basis = shape_basis(model)
        expression_modes = basis.n_components - model.identity.components.shape[1]
        bounds = BLENDSHAPE_WEIGHTS if has_blendshapes(model) else None
    return Template.from_arrays(reference.vertices, reference.faces, reference.landmarks, units,
                                reference.face_mask, basis, reference.name, expression_modes,
                                bounds)


BLENDSHAPE_WEIGHTS = (0.0, 1.0)
"""Range of a blendshape's weight (ICT-FaceKit's and ARKit's convention)."""


def has_blendshapes(model):
    """Whether a face model's expression part is blendshapes: every expression component is
    one of its named expressions (as the bundled ICT prior, its transfers and
    :func:`~facemorph_addon.models.shape_import.model_from_ict` build them), so that its
    coefficients are blendshape weights (:data:`BLENDSHAPE_WEIGHTS`) rather than a PCA
    model's signed coefficients.

    Parameters
    ----------
    model : FaceModel

    Returns
    -------
    bool
    """
    if model.expression is None or not model.named_expressions:
        return False
    components = model.expression.components.T
    named = np.stack([np.asarray(delta, dtype=np.float64).ravel()
                      for delta in model.named_expressions.values()])
    if named.shape[1] != components.shape[1]:
        return False
    size = np.abs(components).max(axis=1, keepdims=True)
    return all(np.any(np.abs(named - column).max(axis=1) <= 1e-4 * scale)
               for column, scale in zip(components, size[:, 0]))


ICT_NOSE_TIP = 30
"""Multi-PIE 68 index (0-based) of the nose tip."""


def ict_template(ict, n_identity=20, front_radius_cm=11.0):
    """The ICT-FaceKit face as a template: its 68 Multi-PIE landmarks (``"multipie_00"`` ...)
    and its identity and expression modes as the shape model (cm). The
    expression coefficients are blendshape weights, bounded to 0..1 (ICT's
    and ARKit's convention: outside it the blendshapes make no face, and an
    unbounded fit explains an open mouth with a lip pushed down by -2 and
    closed by +1).

    Its face mask (the part matched against scans) is the front of the face:
    vertices within ``front_radius_cm`` of the nose tip whose normal faces
    forwards (+Z; ICT's face sub-mesh also holds the neck and the ears, which
    most scans lack).

    Parameters
    ----------
    ict : facemorph_addon.models.ict.IctFaceKit
    n_identity : int
        Identity modes of the shape model (with all 57 expression blendshapes).
    front_radius_cm : float

    Returns
    -------
    Template
    """
    model = model_from_ict(ict, n_identity=n_identity, units="cm")
    vertices, faces = ict.neutral[:FACE_VERTEX_COUNT], ict.face_faces()
    nose_tip = vertices[ict.landmarks_multipie68[ICT_NOSE_TIP]]
    front = ((np.linalg.norm(vertices - nose_tip, axis=1) < front_radius_cm)
             & (vertex_normals(vertices, faces)[:, 2] > 0.0))
    return Template.from_arrays(vertices, faces, model.landmarks, "cm", front,
                                shape_basis(model), name="ICT-FaceKit face",
                                expression_modes=len(ict.expression_names),
                                expression_bounds=BLENDSHAPE_WEIGHTS)


@dataclass(frozen=True)
class PreparedTemplate:
    """A template in millimetres with the samples detection matches.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
        Mean shape, mm.
    modes : ndarray, shape (n, 3, k)
        Shape modes, mm (k = 0 without a model).
    samples : ndarray, shape (s,) int
        Face-region vertices about :data:`SAMPLE_SPACING_MM` apart.
    coarse : ndarray, shape (c,) int
        Indices into ``samples`` that score pose hypotheses.
    normals : ndarray, shape (n, 3)
    anchor : int
        Vertex of the most protruding landmark (the nose tip).
    extent : float
        :func:`robust_extent` of the face region, mm.
    lower, upper : ndarray, shape (k,)
        Bounds of the shape coefficients (-inf, inf where unbounded).
    starts : list of ndarray (k,)
        Coefficients the model fit starts from (:func:`expression_starts`).
    """

    vertices: np.ndarray
    modes: np.ndarray
    samples: np.ndarray
    coarse: np.ndarray
    normals: np.ndarray
    anchor: int
    extent: float
    lower: np.ndarray
    upper: np.ndarray
    starts: list

    @classmethod
    def of(cls, template):
        """Prepare ``template`` (see :class:`Template`)."""
        to_mm = MILLIMETRES_PER_UNIT[template.units]
        vertices = template.vertices * to_mm
        modes = (np.zeros(vertices.shape + (0,)) if template.basis is None
                 else template.basis.components * to_mm)
        region = np.flatnonzero(template.face_mask)
        samples = region[voxel_sample(vertices[region], SAMPLE_SPACING_MM)]
        landmark_vertices = np.array(sorted(set(template.landmarks.values())))
        frame_points = vertices[region[voxel_sample(vertices[region], 0.5 * COARSE_SPACING_MM)]]
        _, protrusion, _ = local_frames(vertices[landmark_vertices], frame_points)
        anchor = int(landmark_vertices[np.argmax(protrusion)])
        close = np.linalg.norm(vertices[samples] - vertices[anchor], axis=1) < COARSE_RADIUS_MM
        coarse = np.flatnonzero(close)[voxel_sample(vertices[samples[close]], COARSE_SPACING_MM)]
        k, identity = modes.shape[2], modes.shape[2] - template.expression_modes
        lower, upper = np.full(k, -np.inf), np.full(k, np.inf)
        if template.expression_bounds is not None:
            lower[identity:], upper[identity:] = template.expression_bounds
        starts = expression_starts(modes[samples][:, :, identity:], lower[identity:],
                                   upper[identity:])
        starts = [np.concatenate([np.zeros(identity), start]) for start in starts]
        return cls(vertices, modes, samples, coarse, vertex_normals(vertices, template.faces),
                   anchor, robust_extent(vertices[samples]), lower, upper, starts)


STARTS_DISTINCT = 0.1
"""Starts whose coefficients differ by less than this (largest difference) are one."""


def expression_starts(modes, lower, upper):
    """Expression coefficients the model fit starts from: none, and the expression part's
    largest motion both ways.

    The largest motion is the first right singular vector of the expression
    modes over the face samples, scaled to a largest coefficient of 1 (one
    standard deviation of a PCA mode, a full blendshape weight) and clipped to
    the bounds, taken both ways (a PCA mode's sign is arbitrary); on a face
    model it opens the jaw (ICT-FaceKit: jawOpen 0.89, mouthClose -0.34 of
    the unit vector).

    Parameters
    ----------
    modes : ndarray, shape (s, 3, e)
        Expression modes at the face samples (e may be 0).
    lower, upper : ndarray, shape (e,)
        Coefficient bounds.

    Returns
    -------
    list of ndarray (e,)
        Distinct starts, the zero coefficients first.
    """
    zero = np.clip(np.zeros(modes.shape[2]), lower, upper)
    if modes.shape[2] == 0:
        return [zero]
    direction = np.linalg.svd(modes.reshape(-1, modes.shape[2]), full_matrices=False)[2][0]
    direction /= np.abs(direction).max()
    starts = [zero]
    for start in (np.clip(direction, lower, upper), np.clip(-direction, lower, upper)):
        if all(np.abs(start - other).max() >= STARTS_DISTINCT for other in starts):
            starts.append(start)
    return starts
