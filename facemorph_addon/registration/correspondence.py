"""Dense correspondence from the approximation to the scan by optical flow (thesis 4.4).

Both the approximation (the model fit, or any deformed reference) and the
scan are rasterized on the same :class:`~facemorph_addon.geometry.cylindrical.CylinderFrame`;
their feature images, the normals (and colours, when both sides have them),
are matched by :func:`facemorph_addon.registration.optical_flow.optical_flow` (algorithm 1,
appendix A.3). Each vertex of the approximation at image position ``p_i``
then corresponds to the scan point seen at ``p'_i = p_i + Delta(p_i)``.

A vertex gets no correspondence when it is hidden behind the approximation's
own surface, when the flow is not valid there, when ``p'_i`` falls on or
next to a void scan pixel (holes are never bridged), or, with
``norm_cos > 0``, when the scan surface at ``p'_i`` is seen at a grazing angle
(the cosine between its normal and the projection direction is below
``norm_cos``, option ``--norm_cos`` of appendix B.4.2).

Lengths are in the frame's units.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..geometry.cylindrical import project
from .optical_flow import optical_flow


@dataclass(frozen=True)
class FlowOptions:
    """Parameters passed to :func:`~facemorph_addon.registration.optical_flow.optical_flow`.

    Attributes
    ----------
    levels : int
        Pyramid levels.
    window_size : int
        Least-squares window, pixels.
    iterations : int
        Passes per level.
    color_weight : float
        Weight ``w_c`` of the colour channels relative to the normals
        (``w_n = 1``), used when both images have colours.
    min_confidence : float
        Least flow confidence (0 low contrast, 0.5 an edge, 1 a corner,
        bilinearly interpolated at the vertex) for a correspondence; 0 keeps
        the smoothed flow everywhere, as the thesis does.
    stiffness : float
        Weight ``t`` of the data anchors of the flow smoothing relative to its
        springs (appendix A.3); lower is smoother.
    smoothing_iterations : int
        Conjugate-gradient iterations of that smoothing at the finest level
        (twice as many per coarser level); on the registration benchmark 20
        correspond as well as 50 (10 scans: 1.056 against 1.058 mm) in 0.7 s
        less per scan.
    """

    levels: int = 4
    window_size: int = 5
    iterations: int = 2
    color_weight: float = 4.0
    min_confidence: float = 0.5
    stiffness: float = 0.02
    smoothing_iterations: int = 20


@dataclass(frozen=True)
class Correspondence:
    """Corresponding scan points of the approximation's vertices.

    Attributes
    ----------
    points : ndarray, shape (n, 3)
        The scan point ``w_i`` corresponding to each vertex, NaN where ``found`` is False.
    found : ndarray, shape (n,), bool
        The vertex has a trusted correspondence (the data term uses it).
    covered : ndarray, shape (n,), bool
        The scan has data at ``p'_i`` (whether or not the flow there is
        confident): the vertex is not in a hole.
    image_positions : ndarray, shape (n, 2)
        ``p'_i`` as (column, row), pixels.
    flow : FlowResult
    approximation : Projection
        The rasterized approximation (the flow's reference image).
    """

    points: np.ndarray
    found: np.ndarray
    covered: np.ndarray
    image_positions: np.ndarray
    flow: object
    approximation: object


def feature_image(projection, use_colors):
    """Feature image (H, W, C) of a projection: normals, then colours when asked (thesis J)."""
    if use_colors:
        return np.concatenate([projection.normals, projection.colors], axis=-1)
    return projection.normals


def estimate_correspondence(approximation, faces, scan, *, visible=None, norm_cos=0.0,
                            settings=FlowOptions(), approximation_colors=None):
    """Correspondence from each approximation vertex to a point of the scan.

    Parameters
    ----------
    approximation : array_like, shape (n, 3)
        Vertices of the approximation, in the frame of ``scan``.
    faces : array_like, shape (f, 3) or (f, 4)
    scan : Projection
        The scan rasterized on the frame.
    visible : array_like, shape (n,), bool, optional
        Vertices allowed a correspondence (e.g. the face region); all by default.
    norm_cos : float
        Least cosine between the scan normal and the projection direction at
        the corresponding point; 0 disables the test.
    settings : FlowOptions
    approximation_colors : array_like, shape (n, C), optional
        Per-vertex colours of the approximation (a colour model's fit); the
        colour channels join the features when the scan has colours too.

    Returns
    -------
    Correspondence
    """
    frame = scan.frame
    approximation = np.asarray(approximation, dtype=np.float64)
    n = len(approximation)
    allowed = np.ones(n, dtype=bool) if visible is None else np.array(visible, dtype=bool)
    own = project(frame, approximation, faces, colors=approximation_colors)
    use_colors = own.colors is not None and scan.colors is not None
    channels = 3 + (scan.colors.shape[-1] if use_colors else 0)
    weights = np.concatenate([np.ones(3), np.full(channels - 3, settings.color_weight)])
    flow = optical_flow(feature_image(own, use_colors), feature_image(scan, use_colors),
                        own.void, scan.void, channel_weights=weights, levels=settings.levels,
                        window_size=settings.window_size, iterations=settings.iterations,
                        stiffness=settings.stiffness, cg_maxiter=settings.smoothing_iterations)
    xy, _ = frame.to_image(approximation)
    allowed &= own.outermost(approximation)[0]
    moved, flow_valid, confidence = _displace(xy, flow)
    points, covered = scan.sample(scan.points, moved)
    covered &= allowed & flow_valid
    if norm_cos > 0:
        facing, _ = scan.sample(scan.facing, moved)
        covered &= np.nan_to_num(facing) >= norm_cos
    found = covered & (confidence >= settings.min_confidence)
    points[~found] = np.nan
    return Correspondence(points, found, covered, moved, flow, own)


def _displace(xy, flow):
    """Image positions ``xy + Delta(xy)`` (m, 2), where the flow is valid, and its confidence."""
    coordinates = np.stack([xy[:, 1] - 0.5, xy[:, 0] - 0.5])
    d_row = ndimage.map_coordinates(flow.flow[..., 0], coordinates, order=1, mode="nearest")
    d_col = ndimage.map_coordinates(flow.flow[..., 1], coordinates, order=1, mode="nearest")
    valid = ndimage.map_coordinates(flow.valid.astype(np.float64), coordinates, order=1,
                                    mode="constant", cval=0.0) > 1.0 - 1e-9
    confidence = ndimage.map_coordinates(flow.confidence, coordinates, order=1,
                                         mode="constant", cval=0.0)
    return xy + np.stack([d_col, d_row], axis=1), valid, confidence
