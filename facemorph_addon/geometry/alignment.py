"""Least-squares similarity and rigid alignment of corresponding 3D points.

Implements the coarse landmark alignment of the thesis (section 4.2.1,
appendix A.1, after Umeyama 1991) and its rigid-only variant used to extract
the residual rigid motion from a correspondence (section 4.5.1). A transform
maps a *source* point ``p`` to ``scale * rotation @ p + translation`` in the
*target* frame; residuals are reported in the target's units.

The rotation is solved by :meth:`scipy.spatial.transform.Rotation.align_vectors`
(weighted Kabsch, reflections excluded) on the weighted-centred points; the
scale is then Umeyama's closed form ``sum w <q, R p> / sum w |p|^2`` over the
centred points, so weighted and unweighted fits share one code path.

Landmarks are mappings ``name -> xyz`` (or ``name -> vertex index`` on a
mesh, see :func:`landmark_positions`); a sequence of ``(name, value)`` pairs
is accepted wherever a mapping is, so duplicated names can be reported.
"""

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

MIN_POINTS = 3
"""A similarity in 3D needs at least three non-collinear correspondences."""


class LandmarkError(ValueError):
    """Raised when landmarks cannot define an alignment; the message says why."""


@dataclass(frozen=True)
class Similarity:
    """The transform ``p -> scale * rotation @ p + translation``.

    Attributes
    ----------
    scale : float
        Isotropic scale factor (target units per source unit); 1 for a rigid motion.
    rotation : ndarray, shape (3, 3)
        Proper rotation matrix (determinant +1).
    translation : ndarray, shape (3,)
        Translation, in target units.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points):
        """Transform ``points`` (n, 3) or (3,) from the source to the target frame."""
        points = np.asarray(points, dtype=np.float64)
        return self.scale * points @ self.rotation.T + self.translation

    def inverse(self):
        """The transform from the target back to the source frame."""
        rotation = self.rotation.T
        return Similarity(1.0 / self.scale, rotation, -rotation @ self.translation / self.scale)

    def matrix(self):
        """The homogeneous (4, 4) matrix of the transform, acting on column vectors."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.scale * self.rotation
        matrix[:3, 3] = self.translation
        return matrix


@dataclass(frozen=True)
class SimilarityFit:
    """A fitted transform and how well it maps the source points onto the target.

    Attributes
    ----------
    transform : Similarity
    residuals : ndarray, shape (n,)
        Distance between each transformed source point and its target, in target units.
    rms : float
        Root mean square of ``residuals`` (unweighted), in target units.
    """

    transform: Similarity
    residuals: np.ndarray
    rms: float


@dataclass(frozen=True)
class LandmarkFit:
    """A landmark alignment: the fit plus the landmark names it used.

    Attributes
    ----------
    fit : SimilarityFit
    names : list of str
        The landmarks common to source and target, in the order of ``fit.residuals``.
    """

    fit: SimilarityFit
    names: list

    @property
    def transform(self):
        """The fitted :class:`Similarity`."""
        return self.fit.transform

    @property
    def rms(self):
        """RMS landmark residual, in target units."""
        return self.fit.rms

    @property
    def residual_by_name(self):
        """Residual of each landmark, ``name -> distance`` in target units."""
        return dict(zip(self.names, self.fit.residuals.tolist()))


def fit_similarity(source, target, weights=None, *, with_scale=True, tolerance=1e-6):
    """Least-squares similarity (or rigid motion) mapping ``source`` onto ``target``.

    Minimises ``sum_i w_i |s R source_i + t - target_i|^2`` over the rotation
    ``R``, the translation ``t`` and, if ``with_scale``, the scale ``s``
    (Umeyama 1991; thesis appendix A.1).

    Parameters
    ----------
    source, target : array_like, shape (n, 3)
        Corresponding points, each in its own units; n >= 3.
    weights : array_like, shape (n,), optional
        Non-negative weight of each correspondence; points of weight 0 are
        ignored by the fit but still get a residual. Default: all 1.
    with_scale : bool
        Estimate the scale; if False the scale is fixed to 1 (rigid motion).
    tolerance : float
        Relative tolerance of the degeneracy test: the points are rejected as
        collinear when the second singular value of their centred, weighted
        coordinates is below ``tolerance`` times the first.

    Returns
    -------
    SimilarityFit

    Raises
    ------
    LandmarkError
        Shapes differ, fewer than three weighted points, NaN or infinite
        values, negative weights, or coincident / collinear points.
    """
    source, target = _check_points(source, "source"), _check_points(target, "target")
    if source.shape != target.shape:
        raise LandmarkError(f"source has {len(source)} points but target has {len(target)}")
    weights = _check_weights(weights, len(source))
    used = weights > 0
    _check_spread(source[used], weights[used], "source", tolerance)
    _check_spread(target[used], weights[used], "target", tolerance)
    transform = _solve(source[used], target[used], weights[used], with_scale)
    residuals = np.linalg.norm(transform.apply(source) - target, axis=1)
    return SimilarityFit(transform, residuals, float(np.sqrt(np.mean(residuals ** 2))))


def fit_rigid(source, target, weights=None, *, tolerance=1e-6):
    """Least-squares rigid motion (scale fixed to 1); see :func:`fit_similarity`.

    Used for the residual rigid motion between the approximation and its
    corresponding points on the scan (thesis section 4.5.1).
    """
    return fit_similarity(source, target, weights, with_scale=False, tolerance=tolerance)


def align_landmarks(source, target, weights=None, *, with_scale=True, tolerance=1e-6):
    """Align ``source`` landmarks onto the ``target`` landmarks of the same name.

    Parameters
    ----------
    source, target : mapping or sequence of (name, xyz) pairs
        Landmark positions, ``name -> (3,)``; ``target`` is typically the
        reference head, ``source`` the scan (thesis section 4.2.1).
    weights : mapping, optional
        ``name -> weight`` (non-negative); missing names weigh 1.
    with_scale, tolerance
        As in :func:`fit_similarity`.

    Returns
    -------
    LandmarkFit

    Raises
    ------
    LandmarkError
        Duplicated names, fewer than three common names, NaN coordinates,
        or degenerate (coincident / collinear) common landmarks.
    """
    names, source_points, target_points = match_landmarks(source, target)
    weight_of = dict(weights or {})
    point_weights = np.array([weight_of.get(name, 1.0) for name in names], dtype=np.float64)
    fit = fit_similarity(source_points, target_points, point_weights,
                         with_scale=with_scale, tolerance=tolerance)
    return LandmarkFit(fit, names)


def match_landmarks(source, target):
    """Pair the landmarks of ``source`` and ``target`` by name.

    Parameters
    ----------
    source, target : mapping or sequence of (name, xyz) pairs

    Returns
    -------
    names : list of str
        Common names, sorted.
    source_points, target_points : ndarray, shape (k, 3)

    Raises
    ------
    LandmarkError
        Duplicated names, fewer than three common names, or a position that
        is not three finite numbers.
    """
    source, target = _as_dict(source, "source"), _as_dict(target, "target")
    names = sorted(set(source) & set(target))
    if len(names) < MIN_POINTS:
        source_only = sorted(set(source) - set(target))
        target_only = sorted(set(target) - set(source))
        raise LandmarkError(
            f"need at least {MIN_POINTS} landmarks common to source and target, found "
            f"{len(names)} ({', '.join(names) or 'none'}); source only: {_few(source_only)}, "
            f"target only: {_few(target_only)}")
    return names, _positions(source, names, "source"), _positions(target, names, "target")


def _few(names, shown=10):
    """``names`` for a message: the first ``shown`` (each cut to 40 characters) and a count of the rest."""
    listed = ", ".join(repr(name if len(name) <= 40 else name[:40] + "...") for name in names[:shown])
    return f"[{listed}{f', and {len(names) - shown} more' if len(names) > shown else ''}]"


def landmark_positions(landmark_vertices, vertices):
    """Positions of landmarks given as vertex indices of a mesh.

    Parameters
    ----------
    landmark_vertices : mapping or sequence of (name, int) pairs
        ``name -> vertex index``.
    vertices : array_like, shape (n, 3)

    Returns
    -------
    dict
        ``name -> ndarray (3,)`` in the mesh's units.

    Raises
    ------
    LandmarkError
        Duplicated names, an index that is not an integer or is out of range,
        or two names on the same vertex.
    """
    landmark_vertices = _as_dict(landmark_vertices, "landmark vertices")
    vertices = np.asarray(vertices, dtype=np.float64)
    owner = {}
    for name, index in landmark_vertices.items():
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise LandmarkError(f"landmark {name!r}: vertex index must be an integer, "
                                f"got {index!r}")
        if not 0 <= index < len(vertices):
            raise LandmarkError(f"landmark {name!r}: vertex index {index} is out of range "
                                f"for {len(vertices)} vertices")
        if index in owner:
            raise LandmarkError(f"landmarks {owner[index]!r} and {name!r} are both on "
                                f"vertex {index}")
        owner[index] = name
    return {name: vertices[index].copy() for name, index in landmark_vertices.items()}


def _solve(source, target, weights, with_scale):
    """Weighted Umeyama solve on already validated points."""
    total = weights.sum()
    source_mean = weights @ source / total
    target_mean = weights @ target / total
    centred_source, centred_target = source - source_mean, target - target_mean
    rotation = Rotation.align_vectors(centred_target, centred_source, weights)[0].as_matrix()
    scale = 1.0
    if with_scale:
        rotated = centred_source @ rotation.T
        scale = float(np.sum(weights * np.einsum("ij,ij->i", centred_target, rotated))
                      / np.sum(weights * np.einsum("ij,ij->i", centred_source, centred_source)))
    return Similarity(scale, rotation, target_mean - scale * rotation @ source_mean)


def _check_points(points, name):
    """Return ``points`` as a finite float64 (n, 3) array with n >= 3."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise LandmarkError(f"{name}: points must have shape (n, 3), got {points.shape}")
    if len(points) < MIN_POINTS:
        raise LandmarkError(f"{name}: need at least {MIN_POINTS} points, got {len(points)}")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise LandmarkError(f"{name}: {int(bad.sum())} points have NaN or infinite coordinates "
                            f"(first at index {int(np.flatnonzero(bad)[0])})")
    return points


def _check_weights(weights, count):
    """Return per-point weights (count,), all finite and >= 0, at least three > 0."""
    if weights is None:
        return np.ones(count)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (count,):
        raise LandmarkError(f"weights must have shape ({count},), got {weights.shape}")
    if not np.isfinite(weights).all() or (weights < 0).any():
        raise LandmarkError("weights must be finite and non-negative")
    if np.count_nonzero(weights) < MIN_POINTS:
        raise LandmarkError(f"need at least {MIN_POINTS} points with a positive weight, "
                            f"got {np.count_nonzero(weights)}")
    return weights


def _check_spread(points, weights, name, tolerance):
    """Reject coincident or collinear points, which leave the rotation undetermined."""
    centred = points - weights @ points / weights.sum()
    singular = np.linalg.svd(np.sqrt(weights)[:, None] * centred, compute_uv=False)
    if singular[0] == 0:
        raise LandmarkError(f"{name}: all points coincide")
    if singular[1] <= tolerance * singular[0]:
        raise LandmarkError(f"{name}: points are collinear (or nearly so), the rotation "
                            f"about their line is undetermined")


def _as_dict(landmarks, name):
    """``name -> value`` from a mapping or from (name, value) pairs; reject duplicated names."""
    if isinstance(landmarks, Mapping):
        return dict(landmarks)
    result = {}
    for key, value in landmarks:
        if key in result:
            raise LandmarkError(f"{name}: landmark name {key!r} is duplicated")
        result[key] = value
    return result


def _positions(landmarks, names, name):
    """Stack the positions of ``names`` into (k, 3); reject malformed or non-finite ones."""
    rows = []
    for key in names:
        position = np.asarray(landmarks[key], dtype=np.float64)
        if position.shape != (3,):
            raise LandmarkError(f"{name}: landmark {key!r} must be 3 coordinates, "
                                f"got shape {position.shape}")
        if not np.isfinite(position).all():
            raise LandmarkError(f"{name}: landmark {key!r} has NaN or infinite coordinates")
        rows.append(position)
    return np.stack(rows)
