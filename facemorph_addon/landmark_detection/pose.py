"""The template's pose on a scan: pose hypotheses, their scores and a robust similarity ICP.

Each hypothesis puts the template's anchor (its nose tip) on a protruding
scan point with the anchor's outward normal along the point's, turned about
that normal by one of :data:`ROLLS` angles, at one of a few scales. A
hypothesis is rarely within the reach of its score (the outward directions
of scan and template differ by 10-20 degrees, the scale by up to 15%), so
every hypothesis is first refined by a few iterations of a batched ICP whose
matches are lookups in a voxel grid of nearest scan samples
(:func:`coarse_search`; the worse half dropped after each stage). The
refined poses are scored by the truncated point-to-plane distances of the
template's inner-face samples, measured in template units so that poses of
any scale compete fairly; the best distinct ones are refined by a robust ICP
on the scan samples and the refined pose that fits the most template samples
wins.

Lengths are millimetres: the scan has been brought to about the template's
size by the caller.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.spatial.transform import Rotation

from ..geometry.alignment import Similarity

ROLLS = 24
"""Turns about the anchor normal per candidate (15 degrees apart)."""

SCALES = tuple(1.3 ** np.arange(-5, 3))
"""Scale hypotheses relative to the extent-based estimate (0.46 .. 1.69: a whole head or a
scan with neck and shoulders is larger than a face region); the ICP refines the scale."""

COARSE_TRUNCATION_MM = 12.0
"""Distances above this (template mm) count as this in the hypothesis score."""

FIELD_SPACING_MM = 4.0
FIELD_MAX_VOXELS = 1_000_000
"""Voxel size and largest voxel count of the :class:`NearestField` that scores hypotheses."""

COARSE_STAGES = (2, 2, 2)
"""Iterations of the distance-field ICP per stage of :func:`coarse_search`."""

SHORTLIST = 24
"""Best-scored distinct refined hypotheses refined further by a short ICP of the inner-face
samples."""

DISTINCT_MM = 5.0
"""Shortlisted poses move the inner-face samples at least this far (RMS) from each other."""

SHORT_ITERATIONS = 4

FINALISTS = 3
"""Best shortlisted poses refined by the full ICP of all face samples."""

ICP_ITERATIONS = 20
ICP_START_DISTANCE_MM = 25.0
ICP_MIN_DISTANCE_MM = 2.5

INLIER_DISTANCE_MM = 3.0
"""A template sample fits the scan when its matched scan point is this close."""

MIN_NORMAL_COS = 0.5
"""Least |cosine| between template and scan normals of a match (scans may be oriented
either way)."""

SCALE_RANGE = (0.2, 2.0)
"""Poses whose scale leaves this range (relative to the estimate) are discarded: the ICP
could otherwise shrink the template until every sample fits anything."""


@dataclass(frozen=True)
class PoseFit:
    """A template pose on the scan and how well it fits.

    Attributes
    ----------
    transform : Similarity
        Template (mm) to normalised scan (mm).
    distance : ndarray, shape (s,)
        Distance of each template sample to its matched scan sample, template mm (inf: none).
    inliers : ndarray, shape (s,) bool
        Matched within :data:`INLIER_DISTANCE_MM` with agreeing normals (:func:`pose_fit`).
    fraction : float
        Share of inliers.
    """

    transform: Similarity
    distance: np.ndarray
    inliers: np.ndarray
    fraction: float


@dataclass(frozen=True)
class Poses:
    """Many similarities ``p -> scale * rotation @ p + translation`` as arrays.

    Attributes
    ----------
    scales : ndarray, shape (h,)
    rotations : ndarray, shape (h, 3, 3)
    translations : ndarray, shape (h, 3)
    """

    scales: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray

    def __len__(self):
        return len(self.scales)

    def __getitem__(self, index):
        """The ``index``-th pose as a :class:`~facemorph_addon.geometry.alignment.Similarity`."""
        return Similarity(float(self.scales[index]), self.rotations[index],
                          self.translations[index])

    def apply(self, points):
        """Every pose applied to ``points`` (p, 3): (h, p, 3)."""
        return self.scales[:, None, None] * self.turn(points) + self.translations[:, None]

    def turn(self, normals):
        """Every pose's rotation applied to ``normals`` (p, 3): (h, p, 3)."""
        return np.matmul(normals, self.rotations.transpose(0, 2, 1))

    @staticmethod
    def concatenate(groups):
        """One :class:`Poses` of all poses in the sequence ``groups``."""
        return Poses(*(np.concatenate([getattr(group, field) for group in groups])
                       for field in ("scales", "rotations", "translations")))

    def take(self, indices):
        """The poses at ``indices``."""
        return Poses(self.scales[indices], self.rotations[indices], self.translations[indices])

    def after(self, step):
        """The poses followed by the ``step`` poses (one each)."""
        return Poses(step.scales * self.scales, step.rotations @ self.rotations,
                     step.scales[:, None] * np.einsum("hij,hj->hi", step.rotations,
                                                      self.translations) + step.translations)


def hypotheses(anchor, anchor_normal, candidates, candidate_normals, scale):
    """Similarities (template mm -> scan mm) putting the anchor on every candidate, turned about
    its normal by every one of :data:`ROLLS` angles, at one scale.

    Parameters
    ----------
    anchor, anchor_normal : ndarray, shape (3,)
        Template anchor point and its outward unit normal.
    candidates, candidate_normals : ndarray, shape (c, 3)
        Protruding scan points and their outward unit normals.
    scale : float

    Returns
    -------
    Poses
    """
    rolls = np.arange(ROLLS) * 2 * np.pi / ROLLS
    rotations = []
    for normal in candidate_normals:
        tilt, _ = Rotation.align_vectors(normal[None], anchor_normal[None])
        rotations.append((Rotation.from_rotvec(np.outer(rolls, normal)) * tilt).as_matrix())
    rotations = np.concatenate(rotations)
    translations = np.repeat(candidates, ROLLS, axis=0) - scale * rotations @ anchor
    return Poses(np.full(len(rotations), float(scale)), rotations, translations)


@dataclass(frozen=True)
class NearestField:
    """The nearest scan sample of every cell of a voxel grid.

    Thousands of hypotheses are scored and refined by lookups instead of
    nearest-neighbour queries.

    Attributes
    ----------
    origin : ndarray, shape (3,)
    spacing : float
        Voxel edge, mm.
    nearest : ndarray, shape (a, b, c) int
        Index of the sample nearest to each voxel centre.
    points, normals : ndarray, shape (m, 3)
        The scan samples and their unit normals.
    """

    origin: np.ndarray
    spacing: float
    nearest: np.ndarray
    points: np.ndarray
    normals: np.ndarray

    @classmethod
    def of(cls, points, normals, spacing=FIELD_SPACING_MM, max_voxels=FIELD_MAX_VOXELS):
        """The field of scan samples ``points`` (m, 3) with unit ``normals`` (m, 3) (the voxel
        grows for large scans)."""
        margin = COARSE_TRUNCATION_MM
        origin = points.min(axis=0) - margin
        size = points.max(axis=0) + margin - origin
        spacing = max(spacing, float(np.cbrt(np.prod(size) / max_voxels)))
        shape = tuple(np.ceil(size / spacing).astype(np.int64) + 1)
        cells = tuple(np.floor((points - origin) / spacing).astype(np.int64).T)
        sample = np.zeros(shape, dtype=np.int32)
        sample[cells] = np.arange(len(points))
        empty = np.ones(shape, dtype=bool)
        empty[cells] = False
        nearest = distance_transform_edt(empty, return_distances=False, return_indices=True)
        return cls(origin, spacing, sample[tuple(nearest)], points, normals)

    def residuals(self, poses, points, normals, reach):
        """Matches of template ``points`` (p, 3) with unit ``normals`` (p, 3) in every pose.

        A point is matched to its voxel's sample when that sample is within
        ``reach`` (h,) of it, mm, and their normals agree.

        Returns
        -------
        moved : ndarray, shape (h, p, 3)
            The posed template points.
        normal : ndarray, shape (h, p, 3)
            The matched samples' normals.
        along : ndarray, shape (h, p)
            Signed distance from each point to its sample's tangent plane, mm (0 where not
            found).
        found : ndarray, shape (h, p) bool
        """
        moved, turned = poses.apply(points), poses.turn(normals)
        cells = np.floor((moved - self.origin) / self.spacing + 0.5).astype(np.int64)
        inside = ((cells >= 0) & (cells < np.array(self.nearest.shape))).all(axis=2)
        index = np.where(inside, self.nearest[tuple(np.where(inside[..., None], cells, 0).T)].T, 0)
        normal = self.normals[index]
        offset = self.points[index] - moved
        found = inside & (np.abs((normal * turned).sum(axis=2)) >= MIN_NORMAL_COS) \
            & ((offset * offset).sum(axis=2) < np.asarray(reach)[:, None] ** 2)
        return moved, normal, np.where(found, (offset * normal).sum(axis=2), 0.0), found


def coarse_scores(points, normals, poses, field):
    """Mean truncated squared point-to-plane distance of template ``points`` (p, 3) with unit
    ``normals`` (p, 3) in each of the :class:`Poses`, in template mm^2.

    Distances are measured in the template's units (divided by the pose's
    scale, so that a smaller template does not score better); a point
    without a match within :data:`COARSE_TRUNCATION_MM` (see
    :meth:`NearestField.residuals`) counts as that. Poses outside
    :data:`SCALE_RANGE` score infinity.
    """
    _, _, along, found = field.residuals(poses, points, normals,
                                         COARSE_TRUNCATION_MM * poses.scales)
    relative = np.where(found, np.minimum(np.abs(along) / poses.scales[:, None],
                                          COARSE_TRUNCATION_MM), COARSE_TRUNCATION_MM)
    scores = (relative ** 2).mean(axis=1)
    scores[(poses.scales < SCALE_RANGE[0]) | (poses.scales > SCALE_RANGE[1])] = np.inf
    return scores


def coarse_icp(points, normals, poses, field, reaches):
    """Every pose refined at once by a point-to-plane similarity ICP on the nearest-sample field.

    Like :func:`icp`, but each template point is matched to the scan sample
    its voxel of ``field`` names (no tree queries), so that thousands of
    hypotheses are refined in one array computation.

    Parameters
    ----------
    points, normals : ndarray, shape (p, 3)
        Template samples (mm) and their unit normals.
    poses : Poses
    field : NearestField
    reaches : sequence of float
        Largest match distance of each iteration, template mm.

    Returns
    -------
    Poses
    """
    for reach in reaches:
        moved, normal, along, found = field.residuals(poses, points, normals,
                                                      reach * poses.scales)
        spread = (found * np.abs(along)).sum(axis=1) / np.maximum(found.sum(axis=1), 1)
        sigma = np.maximum(1.2533 * spread, 0.3 * poses.scales)
        weights = found / (1.0 + (along / sigma[:, None]) ** 2)
        poses = poses.after(plane_steps(moved, normal, along, weights))
    return poses


def coarse_search(points, normals, poses, field):
    """All hypotheses refined by :func:`coarse_icp` in stages, the worse half dropped after
    each (:data:`COARSE_STAGES`); returns the kept poses and their :func:`coarse_scores`."""
    reaches = iter(np.geomspace(ICP_START_DISTANCE_MM, ICP_MIN_DISTANCE_MM,
                                sum(COARSE_STAGES)))
    for iterations in COARSE_STAGES:
        poses = coarse_icp(points, normals, poses, field,
                           [next(reaches) for _ in range(iterations)])
        scores = coarse_scores(points, normals, poses, field)
        kept = np.argsort(scores)[:max(SHORTLIST, len(poses) // 2)]
        poses, scores = poses.take(kept), scores[kept]
    return poses, scores


def search(template_points, template_normals, inner, poses, tree, scan_points, scan_normals):
    """The best pose among hypotheses, refined in three stages.

    All ``poses`` are refined by :func:`coarse_icp` and then scored by
    :func:`coarse_scores` of the ``inner`` samples; the :data:`SHORTLIST`
    best distinct ones get a short ICP of those samples, the
    :data:`FINALISTS` that then fit best the full ICP of all samples, and the
    pose fitting the largest share of the template wins.

    Parameters
    ----------
    template_points, template_normals : ndarray, shape (s, 3)
        Face-region samples of the template (mm) and their unit normals.
    inner : ndarray, shape (c,) int
        Indices of the samples that score hypotheses.
    poses : Poses
        Pose hypotheses.
    tree : scipy.spatial.cKDTree
        Of ``scan_points``.
    scan_points, scan_normals : ndarray, shape (m, 3)

    Returns
    -------
    list of PoseFit
        The finalists within :data:`SCALE_RANGE`, best first.
    """
    field = NearestField.of(scan_points, scan_normals)
    points, normals = template_points[inner], template_normals[inner]
    poses, scores = coarse_search(points, normals, poses, field)
    shortlist = [icp(points, normals, poses[i], tree, scan_points, scan_normals,
                     SHORT_ITERATIONS) for i in distinct(poses, scores, points, SHORTLIST)]
    finalists = [icp(template_points, template_normals, fit.transform, tree, scan_points,
                     scan_normals) for fit in _best(shortlist, FINALISTS)]
    return _best(finalists, len(finalists))


def distinct(poses, scores, points, count):
    """Indices of the ``count`` best-scored finite poses that differ: each moves the template
    ``points`` (p, 3) by at least :data:`DISTINCT_MM` RMS from every better one."""
    chosen = []
    for index in np.argsort(scores):
        if not np.isfinite(scores[index]) or len(chosen) == count:
            break
        moved = poses[index].apply(points)
        if all(np.sqrt(((moved - other) ** 2).sum(axis=1).mean()) >= DISTINCT_MM
               for _, other in chosen):
            chosen.append((index, moved))
    return [index for index, _ in chosen]


def _best(fits, count):
    """The ``count`` fits within :data:`SCALE_RANGE` that fit the largest share, best first."""
    usable = [fit for fit in fits if SCALE_RANGE[0] <= fit.transform.scale <= SCALE_RANGE[1]]
    return sorted(usable, key=lambda fit: -fit.fraction)[:count]


def match(points, normals, transform, tree, scan_normals, reach):
    """Closest scan points of transformed template points within ``reach`` (mm).

    Returns
    -------
    distance : ndarray, shape (p,)
        inf where none or where the normals disagree.
    index : ndarray, shape (p,) int
        Scan sample index (``len(scan)`` where none).
    moved : ndarray, shape (p, 3)
    """
    moved = transform.apply(points)
    distance, index = tree.query(moved, distance_upper_bound=reach)
    found = np.isfinite(distance)
    turned = normals @ transform.rotation.T
    cosine = np.abs(np.einsum("ij,ij->i", turned[found], scan_normals[index[found]]))
    disagree = np.flatnonzero(found)[cosine < MIN_NORMAL_COS]
    distance[disagree] = np.inf
    return distance, index, moved


def icp(points, normals, transform, tree, scan_points, scan_normals, iterations=ICP_ITERATIONS):
    """Robust point-to-plane similarity ICP of template samples onto the scan samples.

    Every iteration matches each template point to its closest scan sample
    (within a reach that shrinks from :data:`ICP_START_DISTANCE_MM` to three
    robust standard deviations of the residuals, never below
    :data:`ICP_MIN_DISTANCE_MM`; normals must agree) and takes one
    Gauss-Newton step of the Cauchy-weighted point-to-plane distances over a
    small rotation, translation and scale change (:func:`plane_step`).

    Parameters
    ----------
    points, normals : ndarray, shape (p, 3)
        Template samples (mm) and their unit normals.
    transform : Similarity
        Starting pose.
    tree : scipy.spatial.cKDTree
        Of ``scan_points``.
    scan_points, scan_normals : ndarray, shape (m, 3)
    iterations : int

    Returns
    -------
    PoseFit
    """
    reach = ICP_START_DISTANCE_MM
    for _ in range(iterations):
        distance, index, moved = match(points, normals, transform, tree, scan_normals,
                                       reach * transform.scale)
        found = np.isfinite(distance)
        if found.sum() < 10:
            break
        normal = scan_normals[index[found]]
        along = np.einsum("ij,ij->i", scan_points[index[found]] - moved[found], normal)
        sigma = max(1.4826 * np.median(np.abs(along)), 0.3 * transform.scale)
        step = plane_step(moved[found], normal, along, 1.0 / (1.0 + (along / sigma) ** 2))
        transform = compose(step, transform)
        if not SCALE_RANGE[0] <= transform.scale <= SCALE_RANGE[1]:
            break
        reach = max(ICP_MIN_DISTANCE_MM, 3.0 * sigma / transform.scale, 0.7 * reach)
    return pose_fit(points, normals, transform, tree, scan_normals)


def plane_step(points, normals, along, weights):
    """The small similarity moving ``points`` (p, 3) by ``along`` (p,) along ``normals``
    (see :func:`plane_steps`; weights (p,))."""
    return plane_steps(points[None], normals[None], along[None], weights[None])[0]


def plane_steps(points, normals, along, weights):
    """For each of h point sets, the small similarity moving ``points`` (h, p, 3) by ``along``
    (h, p) along ``normals`` (h, p, 3).

    Weighted (``weights`` (h, p)) least squares of the linearised
    point-to-plane residuals measured in template units, ``(n . ((1 + d)
    (x - c) + w x (x - c) + t) - along) / (1 + d)``, over the rotation vector
    ``w``, translation ``t`` and scale change ``d`` about the weighted
    centroid ``c``. Measuring in template units keeps the fit from shrinking
    the template (which would shrink every residual); the scale column becomes
    ``n . (q - c)`` with ``q`` the target point. A set without weight gets the
    identity; a scale change is kept within +-30% per step.

    Returns
    -------
    Poses
    """
    total = weights.sum(axis=1)
    centre = np.matmul(weights[:, None], points)[:, 0] / np.maximum(total, 1e-12)[:, None]
    offset = points - centre[:, None]
    jacobian = np.concatenate([np.cross(offset, normals), normals,
                               ((normals * offset).sum(axis=2) + along)[..., None]], axis=2)
    weighted = jacobian * weights[..., None]
    normal_matrix = np.matmul(weighted.transpose(0, 2, 1), jacobian) + 1e-9 * np.eye(7)
    step = np.linalg.solve(normal_matrix, np.matmul(along[:, None], weighted)[:, 0, :, None])
    step = step[..., 0]
    step[~np.isfinite(step).all(axis=1)] = 0.0
    step[:, 6] = np.clip(step[:, 6], -0.3, 0.3)
    rotation = Rotation.from_rotvec(step[:, :3]).as_matrix()
    scale = 1.0 + step[:, 6]
    translation = centre + step[:, 3:6] - scale[:, None] * np.einsum("hij,hj->hi", rotation,
                                                                     centre)
    return Poses(scale, rotation, translation)


def compose(outer, inner):
    """The similarity applying ``inner`` then ``outer``."""
    return Similarity(outer.scale * inner.scale, outer.rotation @ inner.rotation,
                      outer.scale * outer.rotation @ inner.translation + outer.translation)


def pose_fit(points, normals, transform, tree, scan_normals):
    """How well the template samples fit the scan in ``transform`` (:class:`PoseFit`): a sample
    is an inlier when its closest scan sample is within :data:`INLIER_DISTANCE_MM` (template mm:
    scan distances divided by the transform's scale) and their normals agree."""
    distance, _, _ = match(points, normals, transform, tree, scan_normals,
                           4 * INLIER_DISTANCE_MM * transform.scale)
    distance = distance / transform.scale
    inliers = distance <= INLIER_DISTANCE_MM
    return PoseFit(transform, distance, inliers, float(inliers.mean()))
