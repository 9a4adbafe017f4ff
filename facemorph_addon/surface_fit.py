"""Final pull of the registered vertices onto the scan surface.

The thesis (4.7.1) notes that the smoothing keeps some vertices up to about
a millimetre off the scan and suggests a surface term. After the
correspondence rounds, a few iterations here replace the data term of the
same adaptive-smoothness energy (:class:`~facemorph_addon.registration_energy.RegistrationEnergy`)
by the distance to the scan's tangent plane at the scan point seen along
the vertex's projection ray (the radial distance of fig. 4.12, linearised
point-to-plane), so vertices with data move onto the surface, slide along it
only a little (their correspondence is kept) and stay smooth.

A vertex gets a surface target only where the scan projection has data
around its image position (never across a hole: the four neighbouring
pixels must be non-void), within reach of it, with agreeing normals, and
where the registered surface itself shows the vertex along its ray. A
vertex hidden behind the registered surface (an inner lip, the skin under
the chin) cannot see the scan along that ray, and a scan point well in front
of the vertex is mostly another surface over its skin (the eyeball seen
through the template's open eye), so those targets have a shorter reach.
The others keep a weak pull towards their current position and follow their
neighbours.

Lengths are in the units of the vertices given.
"""

from dataclasses import dataclass

import numpy as np

from .cylindrical import project
from .mesh import vertex_normals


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
    """

    iterations: int = 2
    weight: float = 20.0
    free_weight: float = 0.01
    tangential: float = 1e-3
    max_distance: float = 2.0
    front_distance: float = 1.0
    min_normal_cos: float = 0.5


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


def fit_to_surface(vertices, faces, energy, scan, spacing, *, allowed=None,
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
    options : SurfaceFitOptions

    Returns
    -------
    SurfaceFit
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    usable = np.zeros(len(vertices), dtype=bool)
    for _ in range(options.iterations):
        targets, normals, usable = surface_targets(
            vertices, faces, scan, options.max_distance * spacing, options.min_normal_cos,
            allowed, front_distance=options.front_distance * spacing)
        lambdas = np.where(usable, options.weight, options.free_weight)
        vertices = energy.solve_point_to_plane(vertices, targets, normals, lambdas,
                                               options.tangential)
    return SurfaceFit(vertices, usable)
