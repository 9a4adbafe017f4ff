"""The template's pose on a scan: pose hypotheses, their scores and a robust similarity ICP.

Each hypothesis puts the template's anchor (its nose tip) on a protruding
scan point with the anchor's outward normal along the point's, turned about
that normal by one of :data:`ROLLS` angles, at one of a few scales. The
hypotheses are scored by the truncated squared distances of the template's
inner-face samples to the scan; the best few are refined by a robust ICP and
the refined pose that fits the most template samples wins.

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

SCALES = tuple(1.3 ** np.arange(-3, 3))
"""Scale hypotheses relative to the extent-based estimate (0.46 .. 1.69: a whole head or a
scan with neck and shoulders is larger than a face region); the ICP refines the scale."""

COARSE_TRUNCATION_MM = 12.0
"""Distances above this count as this in the hypothesis score."""

FIELD_SPACING_MM = 4.0
FIELD_MAX_VOXELS = 1_000_000
"""Voxel size and largest voxel count of the :class:`DistanceField` that scores hypotheses."""

SHORTLIST = 96
"""Best-scored hypotheses refined by a short ICP of the inner-face samples."""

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

SCALE_RANGE = (0.35, 2.0)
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
        Distance of each template sample to its matched scan point (inf: none).
    inliers : ndarray, shape (s,) bool
        Matched within :data:`INLIER_DISTANCE_MM` with agreeing normals.
    fraction : float
        Share of inliers.
    """

    transform: Similarity
    distance: np.ndarray
    inliers: np.ndarray
    fraction: float


def hypotheses(anchor, anchor_normals, candidates, candidate_normals):
    """Similarities (template mm -> scan mm) for every candidate, scale and roll.

    Parameters
    ----------
    anchor : ndarray, shape (3,)
        Template anchor point.
    anchor_normals : dict of float to ndarray (3,)
        The anchor's outward unit normal at each scale hypothesis (measured on
        the neighbourhood the scan's features see at that scale).
    candidates, candidate_normals : ndarray, shape (c, 3)
        Protruding scan points and their outward unit normals.

    Returns
    -------
    list of Similarity
    """
    result = []
    for point, normal in zip(candidates, candidate_normals):
        for scale, anchor_normal in anchor_normals.items():
            tilt, _ = Rotation.align_vectors(normal[None], anchor_normal[None])
            for roll in np.arange(ROLLS) * 2 * np.pi / ROLLS:
                rotation = (Rotation.from_rotvec(roll * normal) * tilt).as_matrix()
                result.append(Similarity(scale, rotation, point - scale * rotation @ anchor))
    return result


@dataclass(frozen=True)
class DistanceField:
    """Distance (mm) to the nearest scan sample and that sample's normal on a voxel grid.

    Distances are truncated at :data:`COARSE_TRUNCATION_MM`; thousands of
    hypotheses are scored by lookups instead of nearest-neighbour queries.
    """

    origin: np.ndarray
    spacing: float
    distance: np.ndarray
    normal: np.ndarray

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
        sample = np.zeros(shape, dtype=np.int64)
        sample[cells] = np.arange(len(points))
        empty = np.ones(shape, dtype=bool)
        empty[cells] = False
        distance, nearest = distance_transform_edt(empty, sampling=spacing, return_indices=True)
        normal = normals[sample[tuple(nearest)]].astype(np.float32)
        return cls(origin, spacing, np.minimum(distance, COARSE_TRUNCATION_MM), normal)

    def __call__(self, points, normals):
        """Truncated distances (p,) of ``points`` (p, 3), mm; where the nearest sample's normal
        disagrees with ``normals`` (p, 3) the distance counts as the truncation."""
        cells = np.floor((points - self.origin) / self.spacing + 0.5).astype(np.int64)
        inside = ((cells >= 0) & (cells < np.array(self.distance.shape))).all(axis=1)
        result = np.full(len(points), COARSE_TRUNCATION_MM)
        index = tuple(cells[inside].T)
        agree = np.abs(np.einsum("ij,ij->i", self.normal[index], normals[inside])) \
            >= MIN_NORMAL_COS
        result[inside] = np.where(agree, self.distance[index], COARSE_TRUNCATION_MM)
        return result


def coarse_scores(points, normals, transforms, field):
    """Mean truncated squared distance of template ``points`` (p, 3) with unit ``normals``
    (p, 3) under each transform (see :class:`DistanceField`), in template mm^2 (distances
    divided by the transform's scale, so that a smaller template does not score better)."""
    scales = np.array([transform.scale for transform in transforms])
    rotations = np.stack([transform.rotation for transform in transforms])
    translations = np.stack([transform.translation for transform in transforms])
    moved = scales[:, None, None] * np.einsum("hij,pj->hpi", rotations, points) \
        + translations[:, None]
    turned = np.einsum("hij,pj->hpi", rotations, normals)
    distance = field(moved.reshape(-1, 3), turned.reshape(-1, 3)).reshape(len(transforms), -1)
    relative = np.minimum(distance / scales[:, None], COARSE_TRUNCATION_MM)
    return (relative ** 2).mean(axis=1)


def search(template_points, template_normals, inner, transforms, tree, scan_points,
           scan_normals):
    """The best pose among hypotheses, refined in three stages.

    All ``transforms`` are scored by :func:`coarse_scores` of the ``inner``
    samples; the :data:`SHORTLIST` best get a short ICP of those samples, the
    :data:`FINALISTS` that then fit best the full ICP of all samples, and the
    pose fitting the largest share of the template wins.

    Parameters
    ----------
    template_points, template_normals : ndarray, shape (s, 3)
        Face-region samples of the template (mm) and their unit normals.
    inner : ndarray, shape (c,) int
        Indices of the samples that score hypotheses.
    transforms : list of Similarity
        Pose hypotheses.
    tree : scipy.spatial.cKDTree
        Of ``scan_points``.
    scan_points, scan_normals : ndarray, shape (m, 3)

    Returns
    -------
    list of PoseFit
        The finalists within :data:`SCALE_RANGE`, best first.
    """
    scores = coarse_scores(template_points[inner], template_normals[inner], transforms,
                           DistanceField.of(scan_points, scan_normals))
    shortlist = [icp(template_points[inner], template_normals[inner], transforms[i], tree,
                     scan_points, scan_normals, SHORT_ITERATIONS)
                 for i in np.argsort(scores)[:SHORTLIST]]
    finalists = [icp(template_points, template_normals, fit.transform, tree, scan_points,
                     scan_normals) for fit in _best(shortlist, FINALISTS)]
    return _best(finalists, len(finalists))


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
        distance, index, moved = match(points, normals, transform, tree, scan_normals, reach)
        found = np.isfinite(distance)
        if found.sum() < 10:
            break
        normal = scan_normals[index[found]]
        along = np.einsum("ij,ij->i", scan_points[index[found]] - moved[found], normal)
        sigma = max(1.4826 * np.median(np.abs(along)), 0.3)
        step = plane_step(moved[found], normal, along, 1.0 / (1.0 + (along / sigma) ** 2))
        transform = compose(step, transform)
        if not SCALE_RANGE[0] <= transform.scale <= SCALE_RANGE[1]:
            break
        reach = max(ICP_MIN_DISTANCE_MM, 3.0 * sigma, 0.7 * reach)
    return pose_fit(points, normals, transform, tree, scan_normals)


def plane_step(points, normals, along, weights):
    """The small similarity moving ``points`` (p, 3) by ``along`` (p,) along ``normals``.

    Weighted least squares of the linearised point-to-plane residuals
    measured in template units, ``(n . ((1 + d) (x - c) + w x (x - c) + t) -
    along) / (1 + d)``, over the rotation vector ``w``, translation ``t`` and
    scale change ``d`` about the weighted centroid ``c``. Measuring in
    template units keeps the fit from shrinking the template (which would
    shrink every residual); the scale column becomes ``n . (q - c)`` with ``q``
    the target point.

    Returns
    -------
    Similarity
    """
    centre = weights @ points / weights.sum()
    offset = points - centre
    jacobian = np.concatenate([np.cross(offset, normals), normals,
                               (np.einsum("ij,ij->i", normals, offset) + along)[:, None]],
                              axis=1)
    weighted = jacobian * weights[:, None]
    step = np.linalg.solve(weighted.T @ jacobian + 1e-9 * np.eye(7), weighted.T @ along)
    rotation = Rotation.from_rotvec(step[:3]).as_matrix()
    scale = 1.0 + step[6]
    return Similarity(scale, rotation, centre + step[3:6] - scale * rotation @ centre)


def compose(outer, inner):
    """The similarity applying ``inner`` then ``outer``."""
    return Similarity(outer.scale * inner.scale, outer.rotation @ inner.rotation,
                      outer.scale * outer.rotation @ inner.translation + outer.translation)


def pose_fit(points, normals, transform, tree, scan_normals):
    """How well the template samples fit the scan in ``transform`` (:class:`PoseFit`)."""
    distance, _, _ = match(points, normals, transform, tree, scan_normals, 4 * INLIER_DISTANCE_MM)
    inliers = distance <= INLIER_DISTANCE_MM
    return PoseFit(transform, distance, inliers, float(inliers.mean()))
