"""Final pull of the registered vertices onto the scan surface.

The thesis (4.7.1) notes that the smoothing keeps some vertices up to about
a millimetre off the scan and suggests a surface term. After the
correspondence rounds, a few iterations here replace the data term of the
same adaptive-smoothness energy (:class:`~facemorph_addon.registration.energy.RegistrationEnergy`)
by the distance to the scan's tangent plane at the scan point seen along
the vertex's projection ray (the radial distance of fig. 4.12, linearised
point-to-plane), so vertices with data move onto the surface, slide along it
only a little (their correspondence is kept) and stay smooth.

A vertex gets a surface target only where the scan projection has data
around its image position (never across a hole: the four neighbouring
pixels must be non-void), within reach of it, with agreeing normals, and
where the registered surface itself shows the vertex along its ray. A
scan point well in front of the vertex is mostly another surface over its
skin (the eyeball seen through the template's open eye), so those targets
have a shorter reach. A vertex hidden behind the registered surface (the
back of an ear, the skin behind its rim or under the chin, an inner lip)
cannot see the scan along its ray; such a vertex, and any other without a
ray target, takes the nearest scan vertex instead (point-to-plane on that
vertex's normal, ICP-style) when it lies within a short reach and the
normals agree (:func:`outward_scan_points`). A range scanner sees much of what the
cylinder hides (its cameras are not on the axis: views from the front-left
and front-right look behind an ear's rim), and on the benchmark's virtual
scans these targets take the 95th percentile of the correspondence error
from 2.64 to 2.43 mm (10 scans). The rest keep a weak pull towards their
current position and follow their neighbours.

Lengths are in the units of the vertices given.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..geometry.closest_points import NearestVertex
from ..geometry.cylindrical import orient_outward, project
from ..geometry.mesh import vertex_normals
from .cancellation import check_cancelled


@dataclass(frozen=True)
class SurfaceFitOptions:
    """Settings of :func:`fit_to_surface`; distances are multiples of the reference spacing.

    Attributes
    ----------
    iterations : int
        Target / solve rounds.
    weight : float
        Data weight ``lambda`` of vertices with a surface target.
    free_weight : float
        Weight of the pull towards the current position for the others.
    tangential : float
        Relative weight of sliding along the surface.
    max_distance : float
        Largest accepted distance to a target behind the vertex (towards
        the axis), in spacings.
    front_distance : float
        Largest accepted distance to a target in front of it, in spacings.
        The correspondence rounds leave vertices with data near the scan; a
        scan point far in front along the ray is mostly another surface over
        the skin the vertex stands for (the eyeball seen through the
        template's open eye, one lip over the other).
    min_normal_cos : float
        Least cosine between the vertex normal and the scan normal.
    closest_distance : float
        Reach of the nearest-scan-vertex target of a vertex without a ray
        target, in spacings; 0 disables those targets. On the benchmark's
        10 scans the 95th percentile is 2.55 mm at 0.5, 2.43 at 1.0 and
        1.25, 2.46 at 1.5 and 2.64 at 2.
    closest_normal_cos : float
        Least cosine between the vertex normal and that scan vertex's
        normal (0.5 and 0.85 gave 2.46 mm).
    """

    iterations: int = 2
    weight: float = 20.0
    free_weight: float = 0.01
    tangential: float = 1e-3
    max_distance: float = 2.0
    front_distance: float = 1.0
    min_normal_cos: float = 0.5
    closest_distance: float = 1.0
    closest_normal_cos: float = 0.7


@dataclass(frozen=True)
class SurfaceFit:
    """Result of :func:`fit_to_surface`.

    Attributes
    ----------
    vertices : ndarray, shape (n, 3)
    on_surface : ndarray, shape (n,), bool
        Vertices that had a surface target in the last round (they have data).
    """

    vertices: np.ndarray
    on_surface: np.ndarray


def outward_scan_points(frame, vertices, triangles):
    """The scan's vertices, for nearest-vertex targets, with normals facing away from the axis.

    Parameters
    ----------
    frame : CylinderFrame
    vertices : array_like, shape (m, 3)
        Scan vertices in the frame's coordinates.
    triangles : array_like, shape (t, 3)

    Returns
    -------
    NearestVertex
        The vertices used by a triangle, with area-weighted unit normals
        oriented like the projection's.
    """
    scan_points = NearestVertex.of_mesh(vertices, triangles)
    normals, _ = orient_outward(frame, scan_points.points, scan_points.normals)
    return replace(scan_points, normals=normals)


def closest_targets(vertices, faces, scan_points, candidates, max_distance, min_normal_cos):
    """The nearest scan vertex of each candidate vertex, with its normal, and where usable.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like, shape (f, 3) or (f, 4)
    scan_points : NearestVertex
        In the frame of ``vertices`` (:func:`outward_scan_points`).
    candidates : array_like, shape (n,), bool
        Vertices that may get a target.
    max_distance : float
        Largest vertex-to-target distance, in the vertices' units.
    min_normal_cos : float
        Least cosine between the vertex normal and the scan vertex's normal.

    Returns
    -------
    targets, normals, usable
        As :func:`surface_targets` returns them.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    targets = np.full_like(vertices, np.nan)
    normals = np.zeros_like(vertices)
    usable = np.zeros(len(vertices), dtype=bool)
    index = np.flatnonzero(candidates)
    distance, nearest = scan_points.query(vertices[index], max_distance=max_distance)
    index, nearest = index[np.isfinite(distance)], nearest[np.isfinite(distance)]
    agree = np.einsum("ij,ij->i", vertex_normals(vertices, faces)[index],
                      scan_points.normals[nearest]) >= min_normal_cos
    index, nearest = index[agree], nearest[agree]
    targets[index] = scan_points.points[nearest]
    normals[index] = scan_points.normals[nearest]
    usable[index] = True
    return targets, normals, usable


def surface_targets(vertices, faces, scan, max_distance, min_normal_cos, allowed=None, *,
                    front_distance=np.inf):
    """Scan points and normals along each vertex's projection ray, and where they are usable.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
    faces : array_like, shape (f, 3) or (f, 4)
    scan : Projection
        The scan rasterized on the frame of ``vertices``.
    max_distance : float
        Largest accepted vertex-to-target distance, in the vertices' units.
    min_normal_cos : float
    allowed : array_like, shape (n,), bool, optional
    front_distance : float
        Largest accepted distance to a target farther from the axis than
        the vertex, in the vertices' units.

    Returns
    -------
    targets : ndarray, shape (n, 3)
        NaN where not usable.
    normals : ndarray, shape (n, 3)
        Unit scan normals, zero where not usable.
    usable : ndarray, shape (n,), bool
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    xy, rho = scan.frame.to_image(vertices)
    targets, usable = scan.sample(scan.points, xy)
    normals, _ = scan.sample(scan.normals, xy)
    normals = np.nan_to_num(normals)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    if allowed is not None:
        usable &= np.asarray(allowed, dtype=bool)
    usable &= project(scan.frame, vertices, faces).outermost(vertices)[0]
    distance = np.linalg.norm(np.nan_to_num(targets) - vertices, axis=1)
    in_front = scan.frame.to_image(np.nan_to_num(targets))[1] > rho
    reach = np.where(in_front, min(front_distance, max_distance), max_distance)
    agree = np.einsum("ij,ij->i", normals, vertex_normals(vertices, faces)) >= min_normal_cos
    usable &= (distance <= reach) & agree
    targets[~usable] = np.nan
    normals[~usable] = 0.0
    return targets, normals, usable


def fit_to_surface(vertices, faces, energy, scan, spacing, *, allowed=None, scan_points=None,
                   options=SurfaceFitOptions()):
    """Pull vertices with data onto the scan surface, keeping the energy's smoothness.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Registered vertices, in the frame of ``scan``.
    faces : array_like, shape (f, 3) or (f, 4)
        Their topology.
    energy : RegistrationEnergy
    scan : Projection
        The scan rasterized on the cylinder frame.
    spacing : float
        Reference edge length, the unit of ``options`` distances.
    allowed : array_like, shape (n,), bool, optional
        Vertices that may get a surface target (e.g. the face region).
    scan_points : NearestVertex, optional
        The scan's vertices in the frame of ``scan``: vertices without a ray
        target take their nearest one (``options.closest_distance``).
    options : SurfaceFitOptions

    Returns
    -------
    SurfaceFit
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    allowed = np.ones(len(vertices), dtype=bool) if allowed is None else np.asarray(allowed, bool)
    usable = np.zeros(len(vertices), dtype=bool)
    for _ in range(options.iterations):
        check_cancelled("the surface fit")
        targets, normals, usable = surface_targets(
            vertices, faces, scan, options.max_distance * spacing, options.min_normal_cos,
            allowed, front_distance=options.front_distance * spacing)
        if scan_points is not None and options.closest_distance > 0:
            near, near_normals, found = closest_targets(
                vertices, faces, scan_points, allowed & ~usable,
                options.closest_distance * spacing, options.closest_normal_cos)
            targets[found], normals[found], usable = near[found], near_normals[found], usable | found
        check_cancelled("the surface fit")
        lambdas = np.where(usable, options.weight, options.free_weight)
        vertices = energy.solve_point_to_plane(vertices, targets, normals, lambdas,
                                               options.tangential)
    return SurfaceFit(vertices, usable)
