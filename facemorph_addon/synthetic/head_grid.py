"""Topology and parameterisation of the procedural head.

The head is a grid of rings around the vertical axis through
``HeadShape.ray_centre``: vertex 0 is the pole on top of the head, then
``n_rings`` rings of ``n_columns`` vertices each, from the crown down to the
open neck boundary. Columns are denser on the face (azimuth 0, +Z) and rings
denser between forehead and chin. Column 0 is the back midline (the UV seam),
column ``n_columns // 2`` the front midline; column ``j`` mirrors column
``n_columns - j``.

The mouth is a slit along ring ``mouth_ring`` between the corner columns: the
slit vertices belong to the upper lip, duplicates follow them for the lower
lip, and a closed pocket (the mouth interior) of ``pocket_rings`` loops goes
inward from the slit and is closed by a back wall. The pocket geometry is
built from the lips in :mod:`facemorph_addon.synthetic.reference_head`.
"""

from dataclasses import dataclass

import numpy as np

from .head_shape import HeadShape, base_radii

POCKET_RINGS = 6
"""Loops of the mouth pocket behind the slit."""


@dataclass(frozen=True)
class HeadGrid:
    """Index layout of the procedural head mesh.

    Attributes
    ----------
    azimuth : ndarray, shape (n_columns,)
        Azimuth of each column in radians, 0 = front (+Z), increasing towards +X.
    elevation : ndarray, shape (n_rings,)
        Elevation of each ring in radians seen from the ray centre.
    mouth_ring : int
        Ring holding the mouth slit.
    mouth_corners : tuple of int
        Columns of the right (x < 0) and left mouth corner.
    pocket_rings : int
    """

    azimuth: np.ndarray
    elevation: np.ndarray
    mouth_ring: int
    mouth_corners: tuple
    pocket_rings: int = POCKET_RINGS

    @property
    def n_columns(self):
        """Vertices per ring."""
        return len(self.azimuth)

    @property
    def n_rings(self):
        """Rings below the pole."""
        return len(self.elevation)

    @property
    def slit_columns(self):
        """Columns of the slit from the right to the left corner, inclusive."""
        return np.arange(self.mouth_corners[0], self.mouth_corners[1] + 1)

    @property
    def n_grid_vertices(self):
        """Pole plus ring vertices."""
        return 1 + self.n_rings * self.n_columns

    @property
    def loop_size(self):
        """Vertices around the slit (upper lip corner to corner, lower lip back)."""
        return 2 * (len(self.slit_columns) - 1)

    @property
    def n_vertices(self):
        """All vertices: grid, lower lip duplicates and pocket loops."""
        lower = len(self.slit_columns) - 2
        return self.n_grid_vertices + lower + self.pocket_rings * self.loop_size

    def ring_vertex(self, ring, column):
        """Index of the grid vertex on ``ring`` and ``column`` (arrays allowed)."""
        return 1 + np.asarray(ring) * self.n_columns + np.asarray(column) % self.n_columns

    def lower_lip_vertex(self, column):
        """Vertex of the lower lip edge at a slit column (corners are shared)."""
        column = np.asarray(column)
        duplicate = self.n_grid_vertices + column - self.mouth_corners[0] - 1
        corner = (column == self.mouth_corners[0]) | (column == self.mouth_corners[1])
        return np.where(corner, self.ring_vertex(self.mouth_ring, column), duplicate)

    def pocket_loop(self, level):
        """Vertex indices (loop_size,) of pocket loop ``level``; 0 is the slit itself.

        The loop runs along the upper lip from the right to the left corner,
        then back along the lower lip.
        """
        columns = self.slit_columns
        if level == 0:
            upper = self.ring_vertex(self.mouth_ring, columns)
            lower = self.lower_lip_vertex(columns[-2:0:-1])
            return np.concatenate([upper, lower])
        start = self.n_grid_vertices + len(columns) - 2 + (level - 1) * self.loop_size
        return np.arange(start, start + self.loop_size)

    def pocket_layout(self):
        """Slit column (loop_size,) and side (+1 upper, -1 lower, 0 corner) of loop positions."""
        columns = self.slit_columns
        column = np.concatenate([columns, columns[-2:0:-1]])
        side = np.concatenate([np.ones(len(columns)), -np.ones(len(columns) - 2)])
        side[[0, len(columns) - 1]] = 0
        return column, side

    def vertex_rays(self):
        """Ray (elevation, azimuth) in radians of the grid and lower-lip vertices.

        Returns arrays of shape (n_grid_vertices + lower lip,); the pole has
        elevation pi / 2 and azimuth 0.
        """
        ring, column = np.divmod(np.arange(self.n_rings * self.n_columns), self.n_columns)
        lower_columns = self.slit_columns[1:-1]
        elevation = np.concatenate([[np.pi / 2], self.elevation[ring],
                                    np.full(len(lower_columns), self.elevation[self.mouth_ring])])
        azimuth = np.concatenate([[0.0], self.azimuth[column], self.azimuth[lower_columns]])
        return elevation, azimuth

    def faces(self):
        """Quads and triangles (f, 4), -1 padded, outward oriented."""
        return np.concatenate([self._pole_faces(), self._ring_faces(), self._pocket_faces(),
                               self._back_wall_faces()])

    def _pole_faces(self):
        """Triangle fan from the pole to the first ring."""
        j = np.arange(self.n_columns)
        return np.stack([np.zeros_like(j), self.ring_vertex(0, j), self.ring_vertex(0, j + 1),
                         np.full_like(j, -1)], axis=1)

    def _ring_faces(self):
        """Quads between consecutive rings; below the slit they use the lower lip vertices."""
        ring, column = np.divmod(np.arange((self.n_rings - 1) * self.n_columns), self.n_columns)
        top_left = self.ring_vertex(ring, column)
        top_right = self.ring_vertex(ring, column + 1)
        below_slit = (ring == self.mouth_ring) & (column >= self.mouth_corners[0]) \
            & (column < self.mouth_corners[1])
        top_left = np.where(below_slit, self.lower_lip_vertex(column), top_left)
        top_right = np.where(below_slit, self.lower_lip_vertex(column + 1), top_right)
        return np.stack([top_left, self.ring_vertex(ring + 1, column),
                         self.ring_vertex(ring + 1, column + 1), top_right], axis=1)

    def _pocket_faces(self):
        """Quads between consecutive pocket loops, from the slit inward."""
        quads = []
        for level in range(self.pocket_rings):
            outer, inner = self.pocket_loop(level), self.pocket_loop(level + 1)
            quads.append(np.stack([outer, inner, np.roll(inner, -1), np.roll(outer, -1)], axis=1))
        return np.concatenate(quads)

    def _back_wall_faces(self):
        """Close the innermost loop by joining upper and lower vertices per column."""
        loop = self.pocket_loop(self.pocket_rings)
        n = len(self.slit_columns)
        upper = loop[:n]
        lower = np.concatenate([[loop[0]], loop[n:][::-1], [loop[n - 1]]])
        quads = np.stack([upper[:-1], lower[:-1], lower[1:], upper[1:]], axis=1)
        quads[0] = [upper[0], lower[1], upper[1], -1]
        quads[-1] = [upper[-2], lower[-2], upper[-1], -1]
        return quads

    def uv(self):
        """Texture coordinates ``(uv, uv_faces)`` matching :meth:`faces`.

        The outer surface is a cylindrical unwrap with the seam at the back
        (u = 0 and 1) and the pole on the top edge, in v in [0.15, 1]; the
        mouth pocket and its back wall are laid out in strips below it.
        """
        parts = [self._pole_uv(), self._ring_uv(), self._pocket_uv(), self._back_wall_uv()]
        uv = []
        uv_faces = []
        offset = 0
        for coordinates, corners in parts:
            uv.append(coordinates)
            uv_faces.append(np.where(corners >= 0, corners + offset, -1))
            offset += len(coordinates)
        return np.concatenate(uv), np.concatenate(uv_faces)

    def _ring_v(self):
        """v coordinate of each ring, from 1 at the pole down to 0.15 at the neck."""
        top, bottom = np.pi / 2, self.elevation[-1]
        return 0.15 + 0.85 * (self.elevation - bottom) / (top - bottom)

    def _column_u(self):
        """u of each column plus the seam duplicate, shape (n_columns + 1,)."""
        return np.append(self.azimuth + np.pi, 2 * np.pi) / (2 * np.pi)

    def _ring_uv(self):
        """Grid UVs with a duplicated seam column, and the ring quads' UV corners."""
        u, v = np.meshgrid(self._column_u(), self._ring_v())
        coordinates = np.stack([u.ravel(), v.ravel()], axis=1)
        ring, column = np.divmod(np.arange((self.n_rings - 1) * self.n_columns), self.n_columns)
        index = lambda r, c: r * (self.n_columns + 1) + c
        corners = np.stack([index(ring, column), index(ring + 1, column),
                            index(ring + 1, column + 1), index(ring, column + 1)], axis=1)
        return coordinates, corners

    def _pole_uv(self):
        """One pole UV per fan triangle (top edge) and the first ring's UVs."""
        j = np.arange(self.n_columns)
        u = self._column_u()
        v_first = self._ring_v()[0]
        pole = np.stack([0.5 * (u[:-1] + u[1:]), np.ones(self.n_columns)], axis=1)
        ring = np.stack([u, np.full(len(u), v_first)], axis=1)
        coordinates = np.concatenate([pole, ring])
        corners = np.stack([j, self.n_columns + j, self.n_columns + j + 1, np.full_like(j, -1)],
                           axis=1)
        return coordinates, corners

    def _pocket_uv(self):
        """Loops as rows of a strip in v in [0.02, 0.12], u along the loop."""
        u = np.linspace(0.0, 1.0, self.loop_size + 1)
        v = np.linspace(0.12, 0.02, self.pocket_rings + 1)
        uu, vv = np.meshgrid(u, v)
        coordinates = np.stack([uu.ravel(), vv.ravel()], axis=1)
        level, position = np.divmod(np.arange(self.pocket_rings * self.loop_size), self.loop_size)
        index = lambda lv, p: lv * (self.loop_size + 1) + p
        corners = np.stack([index(level, position), index(level + 1, position),
                            index(level + 1, position + 1), index(level, position + 1)], axis=1)
        return coordinates, corners

    def _back_wall_uv(self):
        """Back wall as a lens in the strip v in [0.001, 0.019], u in [0, 1]."""
        n = len(self.slit_columns)
        t = np.linspace(0.0, 1.0, n)
        half = 0.009 * np.sqrt(np.clip(1.0 - (2 * t - 1) ** 2, 0.0, None))
        upper = np.stack([t, 0.01 + half], axis=1)
        lower = np.stack([t[1:-1], 0.01 - half[1:-1]], axis=1)
        coordinates = np.concatenate([upper, lower])
        lower_index = np.concatenate([[0], n + np.arange(n - 2), [n - 1]])
        upper_index = np.arange(n)
        corners = np.stack([upper_index[:-1], lower_index[:-1], lower_index[1:], upper_index[1:]],
                           axis=1)
        corners[0] = [upper_index[0], lower_index[1], upper_index[1], -1]
        corners[-1] = [upper_index[-2], lower_index[-2], upper_index[-1], -1]
        return coordinates, corners


def head_grid(shape=HeadShape(), n_columns=120, n_rings=92, mouth_y=-68.0, mouth_half_width=25.0):
    """Build the grid layout for a head shape.

    Parameters
    ----------
    shape : HeadShape
        Shape whose base surface places the mouth slit.
    n_columns : int
        Columns around the head (even).
    n_rings : int
        Rings below the pole.
    mouth_y : float
        Height (mm) of the mouth line on the midline; the nearest ring is used.
    mouth_half_width : float
        Half width (mm) of the mouth; the nearest columns are the corners.

    Returns
    -------
    HeadGrid
    """
    if n_columns % 2:
        raise ValueError(f"n_columns must be even, got {n_columns}")
    azimuth = column_azimuths(n_columns)
    elevation = ring_elevations(n_rings)
    centre = np.asarray(shape.ray_centre)
    front = ray_directions(elevation, np.zeros(n_rings))
    radius, _ = base_radii(front, shape)
    mouth_ring = int(np.argmin(np.abs(centre[1] + radius * front[:, 1] - mouth_y)))
    ring = ray_directions(np.full(n_columns, elevation[mouth_ring]), azimuth)
    radius, _ = base_radii(ring, shape)
    x = radius * ring[:, 0]
    front_left = (azimuth >= 0) & (np.cos(azimuth) > 0)
    left = int(np.argmin(np.where(front_left, np.abs(x - mouth_half_width), np.inf)))
    return HeadGrid(azimuth, elevation, mouth_ring, (n_columns - left, left))


def column_azimuths(n_columns, front_density=2.5):
    """Column azimuths (radians), ``front_density`` times denser at the front than average.

    Uses ``azimuth = s - a sin(s)`` on a uniform ``s`` in [-pi, pi), which is
    symmetric about the front midline.
    """
    s = -np.pi + 2 * np.pi * np.arange(n_columns) / n_columns
    a = 1.0 - 1.0 / front_density
    return s - a * np.sin(s)


def ring_elevations(n_rings, bottom=-70.0):
    """Ring elevations (radians) from just below the pole to ``bottom`` degrees.

    The spacing is smallest between forehead and chin (elevation about
    -45 to +50 degrees), larger on the crown and on the neck.
    """
    elevation = np.radians(np.linspace(90.0, bottom, 2001))
    spacing = _band_spacing(np.degrees(elevation))
    density = 1.0 / spacing
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1])
                                                  * np.abs(np.diff(elevation)))])
    targets = cumulative[-1] * np.arange(1, n_rings + 1) / n_rings
    return np.interp(targets, cumulative, elevation)


def _band_spacing(degrees):
    """Relative ring spacing as a smooth function of elevation in degrees."""
    crown = np.clip((degrees - 50.0) / 20.0, 0.0, 1.0)
    neck = np.clip((-45.0 - degrees) / 15.0, 0.0, 1.0)
    return 1.0 + 2.0 * crown ** 2 + 0.6 * neck ** 2


def ray_directions(elevation, azimuth):
    """Unit vectors (n, 3) for elevation and azimuth (radians, broadcast)."""
    elevation, azimuth = np.broadcast_arrays(elevation, azimuth)
    cos_e = np.cos(elevation)
    return np.stack([cos_e * np.sin(azimuth), np.sin(elevation), cos_e * np.cos(azimuth)], axis=-1)


def elevation_tangents(elevation, azimuth):
    """Unit vectors (n, 3) along increasing elevation, orthogonal to the rays."""
    elevation, azimuth = np.broadcast_arrays(elevation, azimuth)
    sin_e = np.sin(elevation)
    return np.stack([-sin_e * np.sin(azimuth), np.cos(elevation), -sin_e * np.cos(azimuth)],
                    axis=-1)
