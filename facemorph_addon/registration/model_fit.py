"""Fit of a linear shape model to the cylindrical projection of a scan (thesis 4.3, A.2).

The posed model shape is (eq. 4.4, written for column vectors)

    x_i = R (U s_i(alpha) - c) + c + t,   s(alpha) = mean + sum_j alpha_j B_j,

with ``U = diag(rho_1, rho_2, (rho_1 + rho_2) / 2)`` an anisotropic scale
along the cylinder frame's side, axis and forward directions (about the frame
origin), ``R`` a rotation about the model centroid ``c`` and ``t`` a
translation. The fit minimises

    E = sum_i w_i r_i^2 / sigma_d^2  +  sum_l |x_l - l_l|^2 / sigma_l^2
        + sum_j alpha_j^2  +  sum_k (rho_k - 1)^2 / sigma_s^2

where ``r_i`` is the distance of ``x_i`` from the tangent plane of the scan
point seen at the same image position (the projective correspondence of the
thesis's 2D data term, linearised point-to-plane), ``w_i`` is the vertex's
area share, ``l_l`` the scan landmarks (the term ``E_l``), and the
coefficients' Gaussian prior is ``N(0, I)`` because the model columns are
scaled to one standard deviation (:class:`facemorph_addon.models.ppca.PPCAModel`).

Deviation from the thesis: instead of a stochastic diagonal Newton descent
on random vertex samples (appendix A.2), every iteration is a damped
Gauss-Newton (Levenberg-Marquardt) step on *all* visible vertices with the
full Hessian; with at most a few hundred parameters this converges in tens
of iterations and is deterministic. Vertices hidden behind the model's own
surface in the projection, vertices over void scan pixels, and vertices
whose residual or normal disagrees too much (robust trimming, outliers and
non-face parts of the scan) are left out of the data term.

The texture coefficients and colour transform (``beta``, ``gamma`` of the
thesis) are fit after the shape, at the posed vertices ``x_i``
(:func:`facemorph_addon.texture.approximation.fit_scan_colors`, called by
registration): the colour data term is independent of the shape given the
vertex positions, so the two fits are done one after the other.

Lengths are in the units of the reference (the scan has been aligned to it).
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.cylindrical import project
from ..geometry.mesh import triangle_areas, triangulate, vertex_normals
from .cancellation import check_cancelled


@dataclass(frozen=True)
class ShapeBasis:
    """A linear shape model in vertex layout.

    Attributes
    ----------
    mean : ndarray, shape (n, 3)
    components : ndarray, shape (n, 3, k)
        Displacement of each coefficient at one prior standard deviation.
    """

    mean: np.ndarray
    components: np.ndarray

    @property
    def n_components(self):
        """Number of coefficients k."""
        return self.components.shape[2]

    def shape(self, coefficients):
        """Vertices (n, 3) of ``mean + components @ coefficients``."""
        return self.mean + self.components @ np.asarray(coefficients, dtype=np.float64)


def shape_basis(model=None, mean=None, include_expression=True, expression_sigma=1.0):
    """The :class:`ShapeBasis` of a face model, or a basis with no component.

    Parameters
    ----------
    model : FaceModel, optional
        Identity components, followed by the expression components when
        ``include_expression`` and the model has them (thesis 2.1.1).
    mean : array_like, shape (n, 3), optional
        Mean used without a model (the reference vertices).
    include_expression : bool
    expression_sigma : float
        Prior standard deviation of the expression coefficients in the model's own
        standard deviations: the expression components are scaled by it, so the basis's
        coefficients keep their ``N(0, I)`` prior; 0 leaves the expression part out.

    Returns
    -------
    ShapeBasis
    """
    if model is None:
        mean = np.asarray(mean, dtype=np.float64)
        return ShapeBasis(mean, np.zeros(mean.shape + (0,)))
    n = model.n_vertices
    parts = [(model.identity, 1.0)]
    if include_expression and expression_sigma > 0 and model.expression is not None:
        parts.append((model.expression, expression_sigma))
    total_mean = sum(part.mean for part, _ in parts).reshape(n, 3)
    components = np.concatenate([part.components * scale for part, scale in parts], axis=1)
    return ShapeBasis(total_mean.astype(np.float64),
                      components.reshape(n, 3, -1).astype(np.float64))


@dataclass(frozen=True)
class FitOptions:
    """Settings of :func:`fit_model`; lengths are multiples of the reference spacing.

    Attributes
    ----------
    iterations : int
        Gauss-Newton iterations.
    data_sigma : float
        ``sigma_d``, the expected model-to-scan residual, in spacings.
    landmark_sigma : float
        ``sigma_l``, the landmark placement uncertainty, in spacings.
    scale_sigma : float
        ``sigma_s``, prior standard deviation of the anisotropic scales.
    start_distance : float
        Initial trimming distance, in spacings; it then follows 3 robust
        standard deviations of the residuals, but never below ``min_distance``.
    min_distance : float
        Smallest trimming distance, in spacings.
    min_normal_cos : float
        Least cosine between model and scan normals for a vertex to be used.
    damping : float
        Levenberg-Marquardt damping relative to the Hessian diagonal.
    visibility_every : int
        Iterations between visibility updates of the model's own projection.
    """

    iterations: int = 8
    data_sigma: float = 4.0
    landmark_sigma: float = 2.0
    scale_sigma: float = 0.05
    start_distance: float = 10.0
    min_distance: float = 2.0
    min_normal_cos: float = 0.5
    damping: float = 1e-3
    visibility_every: int = 5


@dataclass(frozen=True)
class ModelFit:
    """Result of :func:`fit_model`.

    Attributes
    ----------
    coefficients : ndarray, shape (k,)
        Shape coefficients ``alpha``.
    scale : ndarray, shape (2,)
        ``(rho_1, rho_2)``.
    rotation : ndarray, shape (3, 3)
    translation : ndarray, shape (3,)
    centre : ndarray, shape (3,)
        Rotation centre ``c``.
    approximation : ndarray, shape (n, 3)
        ``U s(alpha)``, the unposed scaled shape (the thesis's ``a_i``).
    vertices : ndarray, shape (n, 3)
        The posed shape ``x_i``.
    used : ndarray, shape (n,), bool
        Vertices in the data term at the last iteration.
    rms : float
        RMS point-to-plane residual of the used vertices, reference units.
    landmark_distances : ndarray, shape (L,)
        Distance of each landmark vertex from its scan landmark, reference units (in the
        order of ``landmark_vertices``; empty without landmarks).
    residual_p90 : float
        90th percentile of the absolute point-to-plane residual over every
        vertex of the region that sees scan data, trimmed or not, reference
        units: large when the scan is not a face like the model.
    """

    coefficients: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    centre: np.ndarray
    approximation: np.ndarray
    vertices: np.ndarray
    used: np.ndarray
    rms: float
    landmark_distances: np.ndarray
    residual_p90: float

    def landmark_rms(self, counted=None):
        """RMS of :attr:`landmark_distances`, reference units, over the landmarks
        ``counted`` (bool (L,); all by default); NaN when none is counted."""
        distances = self.landmark_distances if counted is None else self.landmark_distances[counted]
        return float(np.sqrt(np.mean(distances ** 2))) if len(distances) else float("nan")

    def to_model(self, points):
        """Bring points (m, 3) posed like ``vertices`` back to the frame of ``approximation``."""
        return (np.asarray(points, dtype=np.float64) - self.centre - self.translation) \
            @ self.rotation + self.centre

    def to_posed(self, points):
        """Inverse of :meth:`to_model`: points (m, 3) of the approximation's frame, posed."""
        return (np.asarray(points, dtype=np.float64) - self.centre) @ self.rotation.T \
            + self.centre + self.translation


def fit_model(scan, basis, faces, frame, spacing, *, mask=None, landmark_vertices=(),
              landmark_positions=None, options=FitOptions()):
    """Fit shape coefficients, anisotropic scale and pose to a scan projection.

    Parameters
    ----------
    scan : Projection
        The scan rasterized on ``frame`` (already aligned to the reference).
    basis : ShapeBasis
    faces : array_like, shape (f, 3) or (f, 4)
        Topology of the basis.
    frame : CylinderFrame
    spacing : float
        Median edge length of the reference, the length unit of ``options``.
    mask : array_like, shape (n,), bool, optional
        Vertices allowed in the data term (the face region); all by default.
    landmark_vertices : sequence of int
        Vertex indices of the landmarks.
    landmark_positions : array_like, shape (L, 3), optional
        Their positions on the scan.
    options : FitOptions

    Returns
    -------
    ModelFit
    """
    n, k = basis.mean.shape[0], basis.n_components
    mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    landmark_vertices = np.asarray(landmark_vertices, dtype=np.int64)
    landmarks = (np.zeros((0, 3)) if landmark_positions is None
                 else np.asarray(landmark_positions, dtype=np.float64))
    area = _area_shares(basis.mean, faces) * mask
    problem = _Problem(basis, frame, basis.mean[mask].mean(axis=0), area, landmark_vertices, landmarks,
                       spacing, options)
    pose = _Pose.of(_State(np.zeros(k), np.ones(2), np.eye(3), np.zeros(3)), problem)
    visible = np.ones(n, dtype=bool)
    distance = options.start_distance * spacing
    data, seen = _Data(np.zeros(n, dtype=bool), np.zeros((n, 3)), np.zeros(0)), np.zeros(0)
    for iteration in range(options.iterations):
        check_cancelled("the model fit")
        if iteration % options.visibility_every == 0:
            visible = _visible(frame, pose.posed, faces, spacing)
        target, normal, found = _correspondence(scan, frame, pose.posed, faces, options.min_normal_cos)
        residual_all = np.einsum("ij,ij->i", pose.posed - target, normal)
        used = found & visible & (area > 0) & (np.abs(residual_all) <= distance)
        data = _Data(used, normal, residual_all[used])
        seen = residual_all[found & visible & (area > 0)]
        distance = max(options.min_distance * spacing, 3.0 * robust_sigma(data.residual)) \
            if len(data.residual) else distance
        pose = _Pose.of(pose.state.updated(_gauss_newton_step(problem, pose, data)), problem)
    residual, state, posed = data.residual, pose.state, pose.posed
    rms = float(np.sqrt(np.mean(residual ** 2))) if len(residual) else np.nan
    landmark_distances = np.linalg.norm(posed[landmark_vertices] - landmarks, axis=1)
    p90 = float(np.percentile(np.abs(seen), 90)) if len(seen) else np.inf
    return ModelFit(state.alpha, state.scale, state.rotation, state.translation, problem.centre,
                    pose.scaled, posed, data.used, rms, landmark_distances, p90)


@dataclass(frozen=True)
class _State:
    alpha: np.ndarray
    scale: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    def updated(self, step):
        """State after a parameter step ``(d alpha, d rho, d omega, d t)``."""
        k = len(self.alpha)
        turn = Rotation.from_rotvec(step[k + 2:k + 5]).as_matrix()
        return _State(self.alpha + step[:k], self.scale + step[k:k + 2], turn @ self.rotation,
                      self.translation + step[k + 5:])


@dataclass(frozen=True)
class _Problem:
    """What stays fixed over the iterations of :func:`fit_model`: the basis and frame, the
    rotation centre (3,), the vertices' area shares (n,), the landmarks (their vertex
    indices (L,) and scan positions (L, 3)), the spacing and the options."""

    basis: ShapeBasis
    frame: object
    centre: np.ndarray
    area: np.ndarray
    landmark_vertices: np.ndarray
    landmarks: np.ndarray
    spacing: float
    options: FitOptions


@dataclass(frozen=True)
class _Pose:
    """One iterate: the parameters and the shape (n, 3) they give, unscaled, scaled by ``U``
    and posed (rotated about the centre and translated; None where no pose applies)."""

    state: _State
    shape: np.ndarray
    scaled: np.ndarray
    posed: np.ndarray = None

    @classmethod
    def of(cls, state, problem):
        """The iterate of ``state`` for ``problem``."""
        shape = problem.basis.shape(state.alpha)
        scaled = _scale(problem.frame, shape, state.scale)
        posed = (scaled - problem.centre) @ state.rotation.T + problem.centre + state.translation
        return cls(state, shape, scaled, posed)


@dataclass(frozen=True)
class _Data:
    """One iteration's data term: the vertices used (n,) bool, the scan normals (n, 3) and
    the signed point-to-plane residuals (m,) of the used vertices."""

    used: np.ndarray
    normal: np.ndarray
    residual: np.ndarray


def _area_shares(vertices, faces):
    """Each vertex's share of the mesh area, normalised to mean 1, shape (n,)."""
    triangles = triangulate(faces)
    areas = triangle_areas(vertices, triangles)
    share = np.zeros(len(vertices))
    for corner in range(3):
        np.add.at(share, triangles[:, corner], areas / 3.0)
    return share / share[share > 0].mean()


def _scale_matrix(scale):
    """``U`` of eq. 4.4 in frame axes, shape (3, 3)."""
    return np.diag([scale[0], scale[1], 0.5 * (scale[0] + scale[1])])


def _scale(frame, shape, scale):
    """Apply ``U`` along the frame's axes about its origin; shape (n, 3)."""
    return frame.from_local(frame.to_local(shape) @ _scale_matrix(scale))


def _visible(frame, vertices, faces, spacing):
    """Vertices not hidden behind the mesh's own outermost surface in the projection."""
    shown, seen = project(frame, vertices, faces).outermost(vertices, spacing)
    return shown | ~seen


def _correspondence(scan, frame, posed, faces, min_normal_cos):
    """Scan points and normals seen at each vertex's image position, and where usable."""
    xy, _ = frame.to_image(posed)
    target, found = scan.sample(scan.points, xy)
    normal, _ = scan.sample(scan.normals, xy)
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    agree = np.einsum("ij,ij->i", normal, vertex_normals(posed, faces)) >= min_normal_cos
    found &= agree
    return np.where(found[:, None], target, 0.0), normal, found


def robust_sigma(residual):
    """Median absolute deviation of ``residual`` (m,) scaled to a Gaussian standard deviation."""
    return 1.4826 * float(np.median(np.abs(residual - np.median(residual))))


def _point_jacobian(pose, basis, frame, centre, indices):
    """Derivatives (m, 3, p) of posed vertices ``indices`` w.r.t. (alpha, rho, omega, t) at
    ``pose`` (rotated about ``centre``)."""
    rotation = pose.state.rotation
    axes = frame.rotation
    scale = _scale_matrix(pose.state.scale)
    local = (pose.shape[indices] - frame.origin) @ axes.T
    linear = rotation @ axes.T @ scale @ axes
    d_alpha = np.einsum("ab,mbk->mak", linear, basis.components[indices])
    d_rho = np.stack([local * np.array(weights) for weights in ((1, 0, 0.5), (0, 1, 0.5))],
                     axis=-1)
    d_rho = np.einsum("ab,mbk->mak", rotation @ axes.T, d_rho)
    arm = (pose.scaled[indices] - centre) @ rotation.T
    d_omega = -_cross_matrices(arm)
    d_t = np.broadcast_to(np.eye(3), (len(indices), 3, 3))
    return np.concatenate([d_alpha, d_rho, d_omega, d_t], axis=2)


def _cross_matrices(vectors):
    """Skew matrices ``[v]x`` (m, 3, 3) with ``[v]x w = v x w``."""
    x, y, z = vectors.T
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1),
                     np.stack([-y, x, zero], -1)], axis=1)


def _gauss_newton_step(problem, pose, data):
    """Damped Gauss-Newton step of the MAP energy at ``pose``, shape (k + 8,)."""
    options, state, spacing = problem.options, pose.state, problem.spacing
    k = problem.basis.n_components
    indices = np.flatnonzero(data.used)
    jacobian = np.einsum("ma,map->mp", data.normal[indices],
                         _point_jacobian(pose, problem.basis, problem.frame, problem.centre, indices))
    weight = problem.area[indices] / (options.data_sigma * spacing) ** 2
    hessian = jacobian.T @ (weight[:, None] * jacobian)
    gradient = jacobian.T @ (weight * data.residual)
    if len(problem.landmarks):
        lm_jacobian = _point_jacobian(pose, problem.basis, problem.frame, problem.centre,
                                      problem.landmark_vertices).reshape(-1, k + 8)
        lm_residual = (pose.posed[problem.landmark_vertices] - problem.landmarks).reshape(-1)
        lm_weight = 1.0 / (options.landmark_sigma * spacing) ** 2
        hessian += lm_weight * lm_jacobian.T @ lm_jacobian
        gradient += lm_weight * lm_jacobian.T @ lm_residual
    prior = np.zeros(k + 8)
    prior[:k] = 1.0
    prior[k:k + 2] = 1.0 / options.scale_sigma ** 2
    hessian += np.diag(prior)
    gradient[:k] += state.alpha
    gradient[k:k + 2] += (state.scale - 1.0) * prior[k:k + 2]
    hessian += options.damping * np.diag(np.diag(hessian))
    return np.linalg.solve(hessian, -gradient)


def fit_coefficients(basis, frame, coefficients, scale, points, used, sigma, scale_sigma,
                     iterations=4):
    """Shape coefficients and anisotropic scale that best match known corresponding points.

    Gauss-Newton on the MAP energy
    ``sum_i |U s(alpha)_i - p_i|^2 / sigma^2 + |alpha|^2 + sum_k (rho_k - 1)^2 / sigma_s^2``
    over the vertices ``used`` (the known-correspondence fit of thesis 4.3,
    after the flow; the pose has been removed by the caller). The energy is
    linear in ``alpha`` and nearly linear in ``rho``, so a few steps converge.

    Parameters
    ----------
    basis : ShapeBasis
    frame : CylinderFrame
    coefficients : array_like, shape (k,)
        Starting ``alpha``.
    scale : array_like, shape (2,)
        Starting ``(rho_1, rho_2)``.
    points : array_like, shape (n, 3)
        Corresponding points, in the frame of the scaled shape.
    used : array_like, shape (n,), bool
        Vertices with a correspondence.
    sigma : float
        Expected point-to-point residual.
    scale_sigma : float
        ``sigma_s``.
    iterations : int

    Returns
    -------
    coefficients : ndarray, shape (k,)
    scale : ndarray, shape (2,)
    approximation : ndarray, shape (n, 3)
        ``U s(alpha)``.
    """
    k = basis.n_components
    indices = np.flatnonzero(used)
    points = np.asarray(points, dtype=np.float64)[indices]
    state = _State(np.asarray(coefficients, dtype=np.float64), np.asarray(scale, dtype=np.float64),
                   np.eye(3), np.zeros(3))
    prior = np.concatenate([np.ones(k), np.full(2, 1.0 / scale_sigma ** 2)])
    for _ in range(iterations):
        check_cancelled("the model refit")
        shape = basis.shape(state.alpha)
        scaled = _scale(frame, shape, state.scale)
        jacobian = _point_jacobian(_Pose(state, shape, scaled), basis, frame, np.zeros(3),
                                   indices)[:, :, :k + 2].reshape(-1, k + 2)
        residual = (scaled[indices] - points).reshape(-1)
        hessian = jacobian.T @ jacobian / sigma ** 2 + np.diag(prior)
        gradient = (jacobian.T @ residual / sigma ** 2
                    + prior * np.concatenate([state.alpha, state.scale - 1.0]))
        step = np.linalg.solve(hessian, -gradient)
        state = _State(state.alpha + step[:k], state.scale + step[k:], state.rotation,
                       state.translation)
    return state.alpha, state.scale, _scale(frame, basis.shape(state.alpha), state.scale)
