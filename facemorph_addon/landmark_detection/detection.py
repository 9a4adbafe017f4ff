"""Landmarks of a raw scan found with no clicks: pose search, robust ICP, model fit, read-off.

:func:`detect_landmarks` finds a template's landmarks on a scan mesh in any
pose (any rotation, upside down or seen from the side), in any units, with
holes, noise, outlier blobs, hair, shoulders and any expression:

1. The scan is scaled to about the template's size from the ratio of their
   robust extents (:func:`~.surface_features.robust_extent`) and sampled
   about :data:`SCAN_SPACING_MM` apart.
2. The most protruding scan points (:func:`~.surface_features.local_frames`)
   are nose-tip candidates; every candidate, turn about its normal and scale
   is a pose hypothesis of the template (:mod:`.pose`). All hypotheses are
   refined at once by a coarse ICP on a nearest-sample voxel field and scored
   by the template's inner face; the best distinct ones are refined by a
   robust similarity ICP and the one that fits most of the template's face
   region wins.
3. With a shape model, its coefficients are fitted to the scan in turn with
   the pose (point-to-plane, Gaussian prior on the coefficients, within the
   template's bounds), from every start of the template (the mean shape and
   its largest expression motion, the jaw opening, both ways); the start
   whose fit fits the largest share of the template's samples wins.
4. The landmarks are read off the fitted template and moved onto the tangent
   plane of the closest scan sample (so that they lie on the scan). Each gets
   a confidence in 0..1: the share of the template's samples within
   :data:`CONFIDENCE_RADIUS_MM` of it that fit the scan, times the share of
   the whole face that fits (relative to
   :data:`GOOD_FIT_FRACTION`).

A mesh on which too little of the template fits (a sphere, a cube, a plane,
a random blob) is refused with :class:`LandmarkDetectionError`.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree

from ..geometry.alignment import Similarity
from ..geometry.mesh import MeshError, check_faces, check_vertices, vertex_normals
from ..synthetic.scanner import MILLIMETRES_PER_UNIT
from .pose import SCALES, Poses, hypotheses, icp, match, search
from .surface_features import (FRAME_RADIUS_MM, local_frames, protruding_points, robust_extent,
                               voxel_sample)

SCAN_SPACING_MM = 2.0
"""Spacing of the scan samples the template is matched to."""

FEATURE_SPACING_MM = 6.0
"""Spacing of the scan samples whose protrusion is measured."""

CANDIDATES = 10
"""Nose-tip candidates tried."""

CANDIDATE_SEPARATION_MM = 20.0

MODEL_ROUNDS = 8
"""Alternations of shape-coefficient fit and pose."""

MODEL_REACH_MM = (10.0, 3.0)
"""Match distance of the model fit's first and last rounds (geometric in between): far
enough at first for an open jaw, close at the end."""

MODEL_SIGMA_MM = 1.5
"""Expected point-to-plane residual of the model fit (weighs the data against the prior)."""

MIN_FIT_FRACTION = 0.45
"""A scan on which fewer of the template's face samples fit is refused as not a face."""

MIN_ANCHOR_FRACTION = 0.4
"""... and likewise when fewer of the samples around the template's nose tip fit (a sphere,
a cube and a smooth random blob fit at most 30% there; faces with nostril holes 45% and more)."""

ANCHOR_RADIUS_MM = 30.0

GOOD_FIT_FRACTION = 0.8
"""A face fitting this share of the template's face region gets full global confidence."""

CONFIDENCE_RADIUS_MM = 15.0

MIN_SCAN_VERTICES = 100


class LandmarkDetectionError(ValueError):
    """Landmarks cannot be detected on a mesh; the message names it and says why."""


@dataclass(frozen=True)
class DetectedLandmarks:
    """Landmarks found on a scan.

    Attributes
    ----------
    positions : dict of str to ndarray (3,)
        Every template landmark, in the scan's units and frame.
    confidence : dict of str to float
        In 0..1 (1: the scan fits the template all around the landmark).
    vertices : ndarray, shape (n, 3)
        The fitted template in the scan's frame.
    transform : Similarity
        Template (its units) to scan.
    fit_fraction : float
        Share of the template's face samples that fit the scan.
    """

    positions: dict
    confidence: dict
    vertices: np.ndarray
    transform: Similarity
    fit_fraction: float


@dataclass(frozen=True)
class _ScanSamples:
    """The scan in normalised millimetres: ``mm = (scan - centre) * scale``."""

    centre: np.ndarray
    scale: float
    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree

    @classmethod
    def of(cls, vertices, normals, centre, scale):
        """Samples :data:`SCAN_SPACING_MM` apart of the scan ``vertices`` (m, 3) with unit
        vertex ``normals`` (m, 3), normalised by ``centre`` (3,) and ``scale``."""
        points = (vertices - centre) * scale
        kept = voxel_sample(points, SCAN_SPACING_MM)
        return cls(centre, scale, points[kept], normals[kept], cKDTree(points[kept]))

    def to_scan(self, points_mm):
        return np.asarray(points_mm) / self.scale + self.centre


def detect_landmarks(vertices, faces, template, name="scan"):
    """Find the template's landmarks on a scan mesh.

    Parameters
    ----------
    vertices : array_like, shape (m, 3)
        Scan vertices, any units and pose.
    faces : array_like, shape (f, 3) or (f, 4)
    template : Template
    name : str
        Used in error messages.

    Returns
    -------
    DetectedLandmarks

    Raises
    ------
    LandmarkDetectionError
        The mesh is not a usable mesh, or not a face like the template.
    """
    try:
        vertices = check_vertices(vertices, name)
        faces = check_faces(faces, len(vertices), name)
    except MeshError as error:
        raise LandmarkDetectionError(str(error)) from error
    if len(vertices) < MIN_SCAN_VERTICES:
        raise LandmarkDetectionError(f"{name}: has {len(vertices)} vertices, too few for a face "
                                     f"scan (at least {MIN_SCAN_VERTICES})")
    prepared = template.prepared
    normals = vertex_normals(vertices, faces)
    scan = _normalised(vertices, normals, prepared.extent, name)
    pose = _search_pose(prepared, scan, name)
    shape, pose = _fit_shape(prepared, scan, pose)
    _check_face(template, name, pose.fraction, _anchor_fraction(prepared, shape, pose))
    return _read_off(template, prepared, shape, pose, scan)


def _check_face(template, name, fraction, anchor_fraction):
    """Refuse a scan that ``fraction`` of the template's face samples fit, ``anchor_fraction``
    of those around its nose tip: as not a face, or, when the face as a whole fits, as a face
    unlike the template around the nose (a sculpted or procedural head) whose landmarks the
    user has to give."""
    if fraction >= MIN_FIT_FRACTION and anchor_fraction >= MIN_ANCHOR_FRACTION:
        return
    fits = (f"{100 * fraction:.0f}% of {template.label} fits it, {100 * anchor_fraction:.0f}% "
            f"around the nose tip; a face needs {100 * MIN_FIT_FRACTION:.0f}% and "
            f"{100 * MIN_ANCHOR_FRACTION:.0f}%")
    if fraction < MIN_FIT_FRACTION:
        raise LandmarkDetectionError(f"{name}: is not a face: at best {fits}")
    raise LandmarkDetectionError(
        f"{name}: is not a face like {template.label} around the nose tip ({fits}); if it is a "
        f"face whose nose is unlike the template's (a sculpted or procedural head), place or "
        f"import its landmarks instead of detecting them")


def _normalised(vertices, normals, template_extent, name):
    """Scan samples scaled to about the template's size (:class:`_ScanSamples`) by the ratio of
    their robust extents (``normals`` (m, 3): the vertex normals)."""
    size = float(np.ptp(vertices, axis=0).max())
    if size <= 0:
        raise LandmarkDetectionError(f"{name}: all vertices coincide")
    even = vertices[voxel_sample(vertices, size / 100.0)]
    extent = robust_extent(even)
    if extent <= 1e-9 * size:
        raise LandmarkDetectionError(f"{name}: is not a face: it is flat along a line")
    return _ScanSamples.of(vertices, normals, np.median(even, axis=0), template_extent / extent)


def _search_pose(prepared, scan, name):
    """The best refined pose hypothesis (:class:`~.pose.PoseFit`): the most protruding scan
    points are the nose-tip candidates, each tried at every scale of :data:`~.pose.SCALES`."""
    coarse = scan.points[voxel_sample(scan.points, FEATURE_SPACING_MM)]
    normals, protrusion, count = local_frames(coarse, coarse)
    chosen = protruding_points(coarse, protrusion, count, CANDIDATES, CANDIDATE_SEPARATION_MM)
    if len(chosen) == 0:
        raise LandmarkDetectionError(f"{name}: is not a face: it has no protruding point like a "
                                     f"nose tip")
    anchor = prepared.vertices[prepared.anchor]
    poses = Poses.concatenate([hypotheses(anchor, normal, coarse[chosen], normals[chosen], scale)
                               for scale, normal in _anchor_normals(prepared).items()])
    fits = search(prepared.vertices[prepared.samples], prepared.normals[prepared.samples],
                  prepared.coarse, poses, scan.tree, scan.points, scan.normals)
    if not fits:
        raise LandmarkDetectionError(f"{name}: is not a face: no pose of the template fits it at "
                                     f"a face's size")
    return fits[0]


def _anchor_normals(prepared):
    """The template anchor's outward normal seen at each scale hypothesis (``{scale: (3,)}``):
    measured like the scan's features, on samples :data:`FEATURE_SPACING_MM` / scale apart
    within :data:`~.surface_features.FRAME_RADIUS_MM` / scale."""
    region = prepared.vertices[prepared.samples]
    result = {}
    for scale in SCALES:
        surface = region[voxel_sample(region, FEATURE_SPACING_MM / scale)]
        normal, _, _ = local_frames(prepared.vertices[prepared.anchor][None], surface,
                                    FRAME_RADIUS_MM / scale)
        result[scale] = normal[0]
    return result


def _fit_shape(prepared, scan, pose):
    """Shape coefficients and pose fitted in turn from every start of the template
    (:attr:`~.template.PreparedTemplate.starts`); returns (shape (n, 3) mm, PoseFit) of the
    fit that fits the largest share of the scan, or the rigid template when none fits more
    than it."""
    if prepared.modes.shape[2] == 0:
        return prepared.vertices, pose
    best_alpha, best = None, pose
    for start in prepared.starts:
        alpha, fitted = _fit_coefficients(prepared, scan, pose, start)
        if fitted.fraction > best.fraction:
            best_alpha, best = alpha, fitted
    if best_alpha is None:
        return prepared.vertices, pose
    return prepared.vertices + prepared.modes @ best_alpha, best


def _fit_coefficients(prepared, scan, pose, alpha):
    """Shape coefficients (k,) and pose (PoseFit) fitted in turn from the coefficients ``alpha``.

    Each round matches the template samples of the current shape to the scan,
    solves the coefficients ``alpha`` of
    ``sum_i w_i (n_i . (mean_i + B_i alpha - q_i))^2 / sigma^2 + |alpha|^2``
    within the template's bounds (``q_i`` the matched scan point and ``n_i``
    its normal in the template's frame, Cauchy weights ``w_i``), then refits
    the pose by ICP.
    """
    k = prepared.modes.shape[2]
    samples = prepared.samples
    mean, modes = prepared.vertices[samples], prepared.modes[samples]
    normals = prepared.normals[samples]
    for reach in np.geomspace(*MODEL_REACH_MM, MODEL_ROUNDS):
        shape = mean + modes @ alpha
        distance, index, _ = match(shape, normals, pose.transform, scan.tree, scan.normals, reach)
        found = np.isfinite(distance)
        if found.sum() < k:
            break
        back = pose.transform.inverse()
        target = back.apply(scan.points[index[found]])
        normal = scan.normals[index[found]] @ pose.transform.rotation
        jacobian = np.einsum("ij,ijk->ik", normal, modes[found])
        offset = np.einsum("ij,ij->i", normal, target - mean[found])
        residual = offset - jacobian @ alpha
        sigma = max(1.4826 * np.median(np.abs(residual)), MODEL_SIGMA_MM)
        weight = 1.0 / (1.0 + (residual / (2 * sigma)) ** 2) / MODEL_SIGMA_MM ** 2
        hessian = jacobian.T @ (weight[:, None] * jacobian) + np.eye(k)
        alpha = _bounded_minimum(hessian, jacobian.T @ (weight * offset), prepared.lower,
                                 prepared.upper)
        pose = icp(mean + modes @ alpha, normals, pose.transform, scan.tree, scan.points,
                   scan.normals, iterations=5)
    return alpha, pose


def _bounded_minimum(hessian, gradient, lower, upper):
    """The minimum (k,) of ``a^T H a / 2 - g^T a`` with ``lower <= a <= upper``.

    ``hessian`` (k, k) is positive definite; ``gradient`` (k,), ``lower`` and
    ``upper`` (k,) (infinite where unbounded). With ``H = L L^T`` and the
    unbounded minimum ``a*`` it is the bounded least squares of
    ``|L^T (a - a*)|``.
    """
    free = np.linalg.solve(hessian, gradient)
    if np.all((free >= lower) & (free <= upper)):
        return free
    root = np.linalg.cholesky(hessian)
    return lsq_linear(root.T, root.T @ free, bounds=(lower, upper), method="bvls").x


def _anchor_fraction(prepared, shape, pose):
    """Share of the template samples near the anchor that fit the scan."""
    near = np.linalg.norm(shape[prepared.samples] - shape[prepared.anchor],
                          axis=1) < ANCHOR_RADIUS_MM
    return float(pose.inliers[near].mean())


def _read_off(template, prepared, shape, pose, scan):
    """Landmarks of the fitted shape, moved onto the scan, with confidences."""
    posed = pose.transform.apply(shape)
    names = list(template.landmarks)
    indices = np.array([template.landmarks[n] for n in names])
    points = posed[indices]
    _, index = scan.tree.query(points)
    normal = scan.normals[index]
    along = np.einsum("ij,ij->i", scan.points[index] - points, normal)
    points += along[:, None] * normal
    sample_points = shape[prepared.samples]
    overall = min(1.0, pose.fraction / GOOD_FIT_FRACTION)
    confidence = {}
    for name, vertex in zip(names, indices):
        near = np.linalg.norm(sample_points - shape[vertex], axis=1) < CONFIDENCE_RADIUS_MM
        local = float(pose.inliers[near].mean()) if near.any() else 0.0
        confidence[name] = round(local * overall, 3)
    to_mm = MILLIMETRES_PER_UNIT[template.units]
    transform = pose.transform
    whole = Similarity(transform.scale * to_mm / scan.scale, transform.rotation,
                       transform.translation / scan.scale + scan.centre)
    positions = dict(zip(names, scan.to_scan(points)))
    return DetectedLandmarks(positions, confidence, scan.to_scan(posed), whole, pose.fraction)
