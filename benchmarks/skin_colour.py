"""Realistic per-vertex skin colour of virtual ICT-FaceKit persons (registration benchmark).

Real faces share colour across persons only where facial features are: the
brows, the lash line and eyelids, the lips and the nostrils. Everywhere else a
person's colour is their own: tone, a slow flush, freckles, moles, pores and
fine structure at the mesh's resolution (ICT's face region has 2.5 mm median
edges), under their own lighting. :func:`realistic_skin_colours` paints one
person so: the features are placed from the ICT reference's Multi-PIE
landmarks (brow, eye and lip contours, the nose base) with per-person shape
(offset, thickness, scale), contrast and hue; nothing else is common to two
persons. All lengths in mm on the neutral ICT head (``ict.neutral * 10``);
colours are RGB in [0, 1].

What it cannot show: real skin texture (specular highlights, hair, make-up,
the colour of a real scanner's images); the colour moves with the skin on
the neutral head, so shading does not follow the expression.
"""

import numpy as np
import skimage.measure
from scipy.spatial import cKDTree

from facemorph_addon.texture.color_transform import ColorTransform, apply_color_transform
from facemorph_addon.models.ict import FACE_VERTEX_COUNT
from facemorph_addon.geometry.mesh import unique_edges, vertex_normals

MM_PER_CM = 10.0

BROWS = (range(17, 22), range(22, 27))
"""Multi-PIE indices of the two brows, inner end last for the right and first for the left."""

UPPER_LIDS = ((36, 37, 38, 39), (42, 43, 44, 45))
LOWER_LIDS = ((39, 40, 41, 36), (45, 46, 47, 42))
OUTER_LIPS = tuple(range(48, 60))
NOSE_BASE = (31, 33, 35)
"""Multi-PIE indices of the eye contours, the outer lip contour and the nose base
(left alar, subnasale, right alar)."""


def segment_distances(points, polyline):
    """Distance (n,) of points (n, 3) to a polyline (k, 3) and the position t (n,) in [0, 1]
    along it of the nearest point."""
    starts, ends = polyline[:-1], polyline[1:]
    along = ends - starts
    length2 = np.maximum(np.sum(along ** 2, axis=1), 1e-12)
    t = np.clip(np.einsum("nsk,sk->ns", points[:, None] - starts, along) / length2, 0.0, 1.0)
    nearest = starts + t[..., None] * along
    distance = np.linalg.norm(points[:, None] - nearest, axis=2)
    segment = np.argmin(distance, axis=1)
    rows = np.arange(len(points))
    lengths = np.sqrt(length2)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    position = (cumulative[segment] + t[rows, segment] * lengths[segment]) / cumulative[-1]
    return distance[rows, segment], position


def soft_band(distance, half_width, edge=0.7):
    """1 inside ``half_width`` (mm) fading to 0 over about ``edge`` mm outside."""
    return 1.0 / (1.0 + np.exp((distance - half_width) / edge))


def blend(colour, mask, feature, strength):
    """``colour`` (n, 3) pulled towards ``feature`` (3,) by ``strength * mask`` (n,)."""
    weight = np.clip(strength * mask, 0.0, 1.0)[:, None]
    return (1.0 - weight) * colour + weight * feature


class FaceFeatures:
    """The ICT reference's feature geometry, in mm on the neutral face region.

    Parameters
    ----------
    ict : IctFaceKit
    """

    def __init__(self, ict):
        self.vertices = ict.neutral[:FACE_VERTEX_COUNT] * MM_PER_CM
        self.landmarks = self.vertices[ict.landmarks_multipie68]
        faces = ict.face_faces()
        self.normals = vertex_normals(self.vertices, faces)
        self.edges = unique_edges(faces)
        self.tree = cKDTree(self.vertices)

    def points(self, indices):
        """Landmark positions (k, 3) of Multi-PIE indices."""
        return self.landmarks[list(indices)]

    def smooth(self, values, steps):
        """Per-vertex values (n, ...) averaged with their mesh neighbours ``steps`` times."""
        count = np.bincount(self.edges.ravel(), minlength=len(self.vertices)) + 1.0
        for _ in range(steps):
            total = values.copy()
            np.add.at(total, self.edges[:, 0], values[self.edges[:, 1]])
            np.add.at(total, self.edges[:, 1], values[self.edges[:, 0]])
            values = total / count.reshape((-1,) + (1,) * (values.ndim - 1))
        return values

    def spots(self, centres, radii):
        """Sum (n,) of Gaussian spots of the given radii (mm) at vertex indices ``centres``."""
        field = np.zeros(len(self.vertices))
        for centre, radius in zip(self.vertices[centres], radii):
            near = self.tree.query_ball_point(centre, 3.0 * radius)
            distance2 = np.sum((self.vertices[near] - centre) ** 2, axis=1)
            field[near] += np.exp(-0.5 * distance2 / radius ** 2)
        return np.clip(field, 0.0, 1.0)


def skin_structure(features, rng):
    """One person's own skin (n, 3): tone, flush, freckles, moles and pores."""
    lightness = rng.uniform(0.35, 0.85)
    tone = lightness * np.array([1.0, rng.uniform(0.72, 0.82), rng.uniform(0.58, 0.70)])
    colour = np.tile(tone, (len(features.vertices), 1))
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    flush = np.sin(features.vertices @ direction / rng.uniform(20.0, 40.0) + rng.uniform(0, 6.3))
    colour += rng.uniform(0.0, 0.05) * flush[:, None] * np.array([1.0, 0.3, 0.3])
    n = len(features.vertices)
    freckles = int(rng.choice([0, 0, 60, 250, 700]))
    freckle_field = features.spots(rng.integers(0, n, freckles), rng.uniform(1.0, 2.0, freckles))
    colour = blend(colour, freckle_field, 0.7 * tone, rng.uniform(0.15, 0.4))
    moles = int(rng.integers(0, 7))
    mole_field = features.spots(rng.integers(0, n, moles), rng.uniform(1.0, 2.5, moles))
    colour = blend(colour, mole_field, np.array([0.25, 0.15, 0.1]), rng.uniform(0.4, 0.8))
    pores = features.smooth(rng.standard_normal(n), 1)
    return colour * (1.0 + rng.uniform(0.02, 0.06) * pores[:, None])


def feature_colours(features, colour, rng):
    """``colour`` (n, 3) with one person's brows, lash lines, eyelids, lips and nostrils."""
    up = np.array([0.0, 1.0, 0.0])
    hair = rng.uniform(0.05, 0.45) * np.array([1.0, rng.uniform(0.6, 0.85), rng.uniform(0.35, 0.6)])
    brow_lift, brow_width = rng.uniform(-1.0, 3.0), rng.uniform(2.0, 4.5)
    brow_strength = rng.uniform(0.35, 0.9)
    for side, indices in enumerate(BROWS):
        distance, along = segment_distances(features.vertices, features.points(indices)
                                            + brow_lift * up)
        inner = along if side == 0 else 1.0 - along
        colour = blend(colour, soft_band(distance, brow_width * (0.55 + 0.45 * inner)), hair,
                       brow_strength)
    lash_width, lash_strength = rng.uniform(0.8, 1.8), rng.uniform(0.4, 0.9)
    lid_strength = rng.uniform(0.0, 0.3)
    lid = np.clip(colour.mean(axis=0) * rng.uniform(0.6, 0.9, 3), 0.0, 1.0)
    for upper, lower in zip(UPPER_LIDS, LOWER_LIDS):
        distance, _ = segment_distances(features.vertices, features.points(upper))
        colour = blend(colour, soft_band(distance, lash_width), hair * 0.5, lash_strength)
        lifted, _ = segment_distances(features.vertices, features.points(upper) + 4.0 * up)
        colour = blend(colour, soft_band(lifted, 3.0, edge=1.5), lid, lid_strength)
        distance, _ = segment_distances(features.vertices, features.points(lower))
        colour = blend(colour, soft_band(distance, 0.6 * lash_width), hair * 0.6,
                       0.5 * lash_strength)
    colour = blend(colour, lip_mask(features, rng), np.array(
        [rng.uniform(0.55, 0.8), rng.uniform(0.2, 0.35), rng.uniform(0.25, 0.4)])
        * rng.uniform(0.6, 1.0), rng.uniform(0.25, 0.65))
    left, middle, right = features.points(NOSE_BASE)
    radius, depth = rng.uniform(2.0, 3.5), rng.uniform(0.4, 0.8)
    for alar in (left, right):
        opening = 0.5 * (alar + middle) + np.array([0.0, 1.0, -3.0])
        distance = np.linalg.norm(features.vertices - opening, axis=1)
        colour = blend(colour, soft_band(distance, radius), np.array([0.12, 0.07, 0.06]), depth)
    return colour


def lip_mask(features, rng):
    """Soft mask (n,) of the lips: inside the outer lip contour, seen from the front,
    scaled about its centre by the person's own factors (and the lining behind it)."""
    contour = features.points(OUTER_LIPS)
    centre = contour.mean(axis=0)
    scale = np.array([rng.uniform(0.9, 1.1), rng.uniform(0.85, 1.2)])
    outline = centre[:2] + (contour[:, :2] - centre[:2]) * scale
    inside = skimage.measure.points_in_poly(features.vertices[:, :2], outline)
    inside &= features.vertices[:, 2] > contour[:, 2].min() - 15.0
    return features.smooth(inside.astype(np.float64), 1)


def lighting(features, colour, rng):
    """``colour`` (n, 3) under one person's light: soft shading and a colour transform."""
    light = np.array([rng.normal(0.0, 0.4), rng.normal(0.3, 0.3), 1.0])
    light /= np.linalg.norm(light)
    shading = 1.0 - rng.uniform(0.05, 0.25) * (1.0 - np.clip(features.normals @ light, 0.0, 1.0))
    transform = ColorTransform(gains=rng.uniform(0.9, 1.1, 3), contrast=rng.uniform(0.85, 1.1),
                               offset=rng.normal(0.0, 0.02, 3))
    return apply_color_transform(colour * shading[:, None], transform)


def realistic_skin_colours(features, rng):
    """Per-vertex skin colour (n, 3) in [0, 1] of one virtual person's ICT face region.

    Parameters
    ----------
    features : FaceFeatures
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (9409, 3)
    """
    colour = feature_colours(features, skin_structure(features, rng), rng)
    return np.clip(lighting(features, colour, rng), 0.0, 1.0)
