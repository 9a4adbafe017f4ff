"""Coarse-to-fine optical flow between multi-channel images with void pixels.

The correspondence step of the registration (thesis section 4.4, algorithm 1,
appendix A.3): the flow from the 2D projection of the model approximation (the
*reference image*) to the projection of the scan (the *moving image*), both
(H, W, C) feature images (3 channels of normals, or 6 of normals and colour)
with a boolean *void* mask marking pixels that are not on the surface.

Conventions
-----------
- A flow is an (H, W, 2) float array in pixels, **(row, col) order** like
  :func:`skimage.registration.optical_flow_tvl1`: ``flow[..., 0]`` is the
  displacement along rows (the thesis's ``v``), ``flow[..., 1]`` along columns
  (the thesis's ``u``).
- The flow lives on the reference grid: ``reference(p) ~ moving(p + flow(p))``,
  so the point of the scan corresponding to a reference pixel ``p`` is
  ``p + flow(p)`` (the thesis's ``p'_i = p_i + Delta(p_i)``).
- ``p`` is an array index ``(row, col)``: pixel centres are at integers. An
  image position ``xy = (column, row)`` of :mod:`facemorph_addon.geometry.cylindrical`
  (centres at integer + 0.5) is the index ``xy[::-1] - 0.5``.

Algorithm 1 warps the reference and solves the flow from the warped
reference to the scan; here the moving image (the scan) is warped onto the
reference grid instead, so the flow is obtained directly at the reference
pixels where the registration reads it.

Per pyramid level (coarse to fine) the moving image is warped by the current
flow ``psi``, a windowed least-squares (Lucas-Kanade) flow ``phi`` is solved
from the symmetric derivatives of both images under the channel-weighted
inner product, ``phi`` is composed with ``psi`` and the result is smoothed by
the mass-spring system of appendix A.3 (:func:`smooth_flow`).
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.linalg import cg
from skimage.filters import gaussian
from skimage.transform import pyramid_gaussian, pyramid_laplacian, resize

from .cancellation import check_cancelled

MIN_LEVEL_SIZE = 8
"""The coarsest pyramid level keeps at least this many pixels along each axis."""

PYRAMID_SIGMA = 2.0 / 3.0
"""Gaussian smoothing of the pyramids, pixels of each level (scikit-image's default for 2)."""

VOID_TOLERANCE = 0.01
"""Largest void fraction of a pyramid value's support for the value to count as data."""


class FlowError(ValueError):
    """Raised when the images or masks cannot be used; the message says why."""


@dataclass(frozen=True)
class FlowResult:
    """The flow from a reference image to a moving image.

    Attributes
    ----------
    flow : ndarray, shape (H, W, 2)
        Displacement in pixels, (row, col) order, defined on the reference grid
        (extrapolated smoothly over voids and low-contrast areas).
    valid : ndarray, shape (H, W), bool
        The reference pixel is not void and ``p + flow(p)`` falls inside the
        moving image, away from its voids.
    confidence : ndarray, shape (H, W)
        Fraction of the two flow directions fixed by the data at the finest
        level: 0 (low contrast), 0.5 (an edge: only the direction across it),
        1 (both); 0 where not ``valid``.
    """

    flow: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray


def optical_flow(reference_image, moving_image, reference_void=None, moving_void=None, *,
                 channel_weights=None, levels=4, window_size=5, iterations=2, order=1,
                 contrast_threshold=0.05, stiffness=0.3, cg_maxiter=50, cg_rtol=1e-6):
    """Coarse-to-fine optical flow on Laplacian pyramids (thesis algorithm 1).

    Parameters
    ----------
    reference_image, moving_image : array_like, shape (H, W, C) or (H, W)
        Feature images of the same shape (e.g. normals, or normals and colour);
        values in void pixels are ignored and may be NaN.
    reference_void, moving_void : array_like, shape (H, W), bool, optional
        True where the pixel is void (no surface). Default: no voids.
    channel_weights : array_like, shape (C,), optional
        Weights ``w_i`` of the inner product ``<a, b> = sum_i w_i a_i b_i``
        used for all derivative products (the thesis's ``w_n``, ``w_c``);
        they make heterogeneous channels commensurate. Default: all 1.
    levels : int
        Number of pyramid levels, capped so that the coarsest level keeps
        at least ``MIN_LEVEL_SIZE`` pixels per axis. Displacements of up to
        about ``2 ** (levels - 1)`` pixels are recovered (somewhat more on
        coarse textures); 4 levels as in the thesis's figure 4.3.
    window_size : int
        Side, in pixels, of the square window of the least-squares solve.
    iterations : int
        Warp-solve-smooth passes per level (the thesis uses 1; 2 recovers
        shifts of several pixels per level reliably).
    order : int
        Spline order of the warp of the moving image: 1 (bilinear, a few
        hundredths of a pixel of bias) or 3 (cubic, more accurate, slower).
    contrast_threshold : float
        Threshold ``s`` of appendix A.3, relative to the mean largest
        eigenvalue of the windowed structure tensor at each level (so it does
        not depend on the units of the channels): a flow direction is fixed
        by the data where its eigenvalue exceeds it.
    stiffness : float
        Constant ``t`` of the mass potential, relative to the unit springs.
    cg_maxiter : int
        Conjugate-gradient iterations per smoothing at the finest level; each
        coarser level, with a quarter of the pixels, gets twice as many
        so that the flow over low-contrast areas converges there.
    cg_rtol : float
        Relative residual tolerance of the conjugate gradients.

    Returns
    -------
    FlowResult

    Raises
    ------
    FlowError
        Mismatched shapes, a non-finite value in a non-void pixel, or bad weights.
    """
    _check_settings(levels, window_size, iterations, order)
    reference, moving, reference_valid, moving_valid = _check_inputs(
        reference_image, moving_image, reference_void, moving_void, channel_weights)
    count = _level_count(reference.shape[:2], levels)
    reference_levels = _pyramid(reference, reference_valid, count)
    moving_levels = _pyramid(moving, moving_valid, count)
    flow = np.zeros(reference_levels[-1][0].shape[:2] + (2,))
    for level in reversed(range(count)):
        settings = _FlowParameters(window_size, order, contrast_threshold, stiffness,
                             cg_maxiter * 2 ** level, cg_rtol)
        flow = _expand(flow, reference_levels[level][0].shape[:2])
        for _ in range(iterations):
            check_cancelled("the optical flow")
            flow, fixed = _refine(reference_levels[level], moving_levels[level], flow, settings)
    valid = reference_valid & _warp_valid(moving_valid, _targets(flow))
    confidence = np.where(valid, fixed.sum(axis=-1) / 2.0, 0.0)
    return FlowResult(flow, valid, confidence)


def smooth_flow(flow, tensor, threshold, *, stiffness=0.3, maxiter=50, rtol=1e-6):
    """Mass-spring smoothing of a flow field (thesis appendix A.3).

    Minimises ``E_s + E_m`` where the springs ``E_s = 1/2 sum |v(p + e) - v(p)|^2``
    join 4-neighbours and the mass potential anchors ``v`` to the initial flow
    ``v0`` along the directions the data fix::

        E_m(p) = 0                         if lambda_1 <= s
                 t (a_1 . (v - v0))^2      if lambda_1 > s >= lambda_2
                 t |v - v0|^2              if lambda_2 > s

    with ``lambda_1 >= lambda_2`` and ``a_1`` the eigenvalues and leading
    eigenvector of the structure tensor ``W``. The equilibrium solves the
    sparse system ``(L + 2 t P) v = 2 t P v0``, with ``L`` the graph Laplacian
    of the pixel grid and ``P`` the per-pixel projector onto the fixed
    directions, by Jacobi-preconditioned conjugate gradients started at ``v0``.

    Parameters
    ----------
    flow : array_like, shape (H, W, 2)
        Initial flow ``v0``, pixels.
    tensor : array_like, shape (H, W, 2, 2)
        Windowed structure tensor ``W`` of each pixel, in the same (row, col)
        order as ``flow``.
    threshold : float
        Contrast threshold ``s``, in the units of ``tensor``.
    stiffness : float
        The constant ``t``.
    maxiter : int
        Conjugate-gradient iterations.
    rtol : float
        Relative residual tolerance of the conjugate gradients.

    Returns
    -------
    ndarray, shape (H, W, 2)
        The smoothed flow, pixels.
    """
    flow = np.asarray(flow, dtype=np.float64)
    eigenvalues, eigenvectors = _symmetric_eigen(np.asarray(tensor, dtype=np.float64))
    return _smooth(flow, _anchors(eigenvectors, eigenvalues > threshold), stiffness, maxiter, rtol)


@dataclass(frozen=True)
class _FlowParameters:
    """Solver parameters of one pyramid level; see :func:`optical_flow`."""

    window_size: int
    order: int
    contrast_threshold: float
    stiffness: float
    cg_maxiter: int
    cg_rtol: float


def _refine(reference, moving, flow, settings):
    """One warp / least-squares / compose / smooth pass at one level.

    ``reference`` and ``moving`` are (band, non-void mask) pairs. Returns the
    new flow and the fixed directions (H, W, 2) bool of each pixel.
    """
    warped = _warp(*moving, _targets(flow), settings.order)
    tensor, rhs = _windowed_system(*reference, *warped, settings.window_size)
    eigenvalues, eigenvectors = _symmetric_eigen(tensor)
    fixed = eigenvalues > _threshold(eigenvalues, settings.contrast_threshold)
    step = _solve_fixed(eigenvalues, eigenvectors, fixed, rhs)
    composed = step + _sample(flow, _targets(step), order=1)
    smoothed = _smooth(composed, _anchors(eigenvectors, fixed), settings.stiffness,
                       settings.cg_maxiter, settings.cg_rtol)
    return smoothed, fixed


def _check_settings(levels, window_size, iterations, order):
    """Reject non-positive counts and unsupported spline orders."""
    for name, value in (("levels", levels), ("window_size", window_size),
                        ("iterations", iterations)):
        if int(value) != value or value < 1:
            raise FlowError(f"{name} must be a positive integer, got {value!r}")
    if order not in (1, 3):
        raise FlowError(f"order must be 1 (bilinear) or 3 (cubic), got {order!r}")


def _check_inputs(reference_image, moving_image, reference_void, moving_void, channel_weights):
    """Validate the inputs; return weighted (H, W, C) images with voids filled, and valid masks."""
    reference = _as_channels(reference_image, "reference_image")
    moving = _as_channels(moving_image, "moving_image")
    if reference.shape != moving.shape:
        raise FlowError(f"reference_image {reference.shape} and moving_image {moving.shape} "
                        f"must have the same shape")
    if min(reference.shape[:2]) < MIN_LEVEL_SIZE:
        raise FlowError(f"images must be at least {MIN_LEVEL_SIZE} pixels along each axis, "
                        f"got {reference.shape[:2]}")
    weights = _channel_weights(channel_weights, reference.shape[2])
    reference_valid = _valid_mask(reference_void, reference, "reference")
    moving_valid = _valid_mask(moving_void, moving, "moving")
    return (_fill_voids(reference, reference_valid) * weights,
            _fill_voids(moving, moving_valid) * weights, reference_valid, moving_valid)


def _as_channels(image, name):
    """Return ``image`` as a float64 (H, W, C) array."""
    image = np.asarray(image, dtype=np.float64)
    if image.ndim == 2:
        image = image[..., None]
    if image.ndim != 3:
        raise FlowError(f"{name} must have shape (H, W, C) or (H, W), got {image.shape}")
    return image


def _channel_weights(channel_weights, channels):
    """Square roots (C,) of the inner-product weights: scaling channels by them weights products."""
    if channel_weights is None:
        return np.ones(channels)
    weights = np.asarray(channel_weights, dtype=np.float64)
    if weights.shape != (channels,) or not np.isfinite(weights).all() or (weights < 0).any():
        raise FlowError(f"channel_weights must be {channels} finite non-negative numbers, "
                        f"got {channel_weights!r}")
    return np.sqrt(weights)


def _valid_mask(void, image, name):
    """Non-void mask (H, W); reject a void mask of the wrong shape and non-finite data pixels."""
    shape = image.shape[:2]
    valid = np.ones(shape, dtype=bool) if void is None else ~np.asarray(void, dtype=bool)
    if valid.shape != shape:
        raise FlowError(f"{name}_void must have shape {shape}, got {valid.shape}")
    bad = valid & ~np.isfinite(image).all(axis=2)
    if bad.any():
        raise FlowError(f"{name}_image has {int(bad.sum())} non-void pixels with NaN or "
                        f"infinite values; mark them void")
    if not valid.any():
        raise FlowError(f"{name}_image is void everywhere")
    return valid


def _fill_voids(image, valid):
    """Copy into each void pixel the value of the nearest non-void pixel.

    Keeps the pyramid filters from seeing steps at void boundaries; the
    filled values are never used as data (masks exclude them).
    """
    nearest = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return image[nearest[0], nearest[1]]


def _level_count(shape, levels):
    """Number of pyramid levels, at least 1, the coarsest >= MIN_LEVEL_SIZE per axis."""
    fitting = int(np.floor(np.log2(min(shape) / MIN_LEVEL_SIZE))) + 1
    return max(1, min(int(levels), fitting))


def _pyramid(image, valid, count):
    """Laplacian pyramid of ``image`` and non-void masks per level, fine to coarse.

    A band pixel is non-void when at most ``VOID_TOLERANCE`` of the
    Gaussian-weighted area its value was computed from is void, so values
    blended with void pixels (even filled ones) are never used as data.
    """
    bands = pyramid_laplacian(image, max_layer=count - 1, sigma=PYRAMID_SIGMA,
                              channel_axis=-1, preserve_range=True)
    fractions = pyramid_gaussian(valid.astype(np.float64), max_layer=count - 1,
                                 sigma=PYRAMID_SIGMA, preserve_range=True)
    return [(band, gaussian(fraction, sigma=PYRAMID_SIGMA) >= 1.0 - VOID_TOLERANCE)
            for band, fraction in zip(bands, fractions)]


def _targets(flow):
    """Where each pixel ``p`` goes, ``p + flow(p)``: coordinates (2, H, W), (row, col) order."""
    return np.indices(flow.shape[:2], dtype=np.float64) + np.moveaxis(flow, -1, 0)


def _sample(image, coordinates, order):
    """Spline samples of an (H, W, K) image at (2, H', W') coordinates, shape (H', W', K).

    Coordinates outside the image take the value of the nearest border pixel.
    """
    return np.stack([ndimage.map_coordinates(image[..., k], coordinates, order=order,
                                             mode="nearest")
                     for k in range(image.shape[-1])], axis=-1)


def _warp(image, valid, coordinates, order):
    """The moving image pulled back onto the reference grid, ``image(p + flow(p))``, and its mask.

    ``coordinates`` (2, H, W) are the targets ``p + flow(p)``.
    """
    return _sample(image, coordinates, order), _warp_valid(valid, coordinates)


def _warp_valid(valid, coordinates):
    """True where ``coordinates`` are inside the image with all bilinear neighbours non-void."""
    fraction = ndimage.map_coordinates(valid.astype(np.float64), coordinates, order=1,
                                       mode="constant", cval=0.0)
    return fraction > 1.0 - 1e-6


def _expand(flow, shape):
    """Resize a flow to ``shape`` (H, W), scaling the displacements to the new pixel size."""
    if flow.shape[:2] == shape:
        return flow
    ratio = np.array(shape, dtype=np.float64) / flow.shape[:2]
    return resize(flow, shape + (2,), order=1, mode="edge", anti_aliasing=False) * ratio


def _derivative(image, valid, axis):
    """Void-aware first derivative of (H, W, C) ``image`` along ``axis`` (0 rows, 1 cols).

    Central difference where both neighbours are non-void, forward or
    backward difference where only one is (image borders count as void).
    Returns the derivative (H, W, C) and where it is defined (H, W).
    """
    image, valid = np.moveaxis(image, axis, 0), np.moveaxis(valid, axis, 0)
    step = np.diff(image, axis=0)
    pair = valid[1:] & valid[:-1]
    step = step * pair[..., None]
    total = np.zeros_like(image)
    total[:-1] += step
    total[1:] += step
    sides = np.zeros(valid.shape)
    sides[:-1] += pair
    sides[1:] += pair
    derivative = total / np.maximum(sides, 1.0)[..., None]
    return np.moveaxis(derivative, 0, axis), np.moveaxis(sides > 0, 0, axis)


def _windowed_system(reference, reference_valid, warped, warped_valid, window_size):
    """Windowed normal equations ``W phi = b`` of the symmetric Lucas-Kanade energy.

    With ``g = (grad reference + grad warped) / 2`` (thesis eq. 4.8) and the
    difference ``reference - warped``, ``W = mean_R <g_a, g_b>`` and
    ``b = mean_R <g_a, reference - warped>`` over the window ``R``, counting
    only pixels non-void in both images with defined derivatives. Returns
    ``W`` (H, W, 2, 2) and ``b`` (H, W, 2), (row, col) order.
    """
    usable = reference_valid & warped_valid
    gradient = []
    for axis in (0, 1):
        ref_d, ref_defined = _derivative(reference, reference_valid, axis)
        warp_d, warp_defined = _derivative(warped, warped_valid, axis)
        usable &= ref_defined & warp_defined
        gradient.append((ref_d + warp_d) / 2.0)
    gradient = np.stack(gradient, axis=-1) * usable[..., None, None]
    difference = reference - warped
    tensor = np.swapaxes(gradient, -1, -2) @ gradient
    products = np.concatenate([tensor.reshape(usable.shape + (4,)),
                               np.einsum("hwca,hwc->hwa", gradient, difference)], axis=-1)
    windowed = ndimage.uniform_filter(products, size=(window_size, window_size, 1),
                                      mode="constant")
    return windowed[..., :4].reshape(usable.shape + (2, 2)), windowed[..., 4:]


def _symmetric_eigen(tensor):
    """Eigenvalues (..., 2), ascending, and unit eigenvectors (..., 2, 2), as columns, of
    symmetric 2 x 2 matrices (..., 2, 2); the closed form of ``np.linalg.eigh``."""
    a, b, c = tensor[..., 0, 0], tensor[..., 0, 1], tensor[..., 1, 1]
    mean, radius = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
    angle = 0.5 * np.arctan2(2.0 * b, a - c)
    cos, sin = np.cos(angle), np.sin(angle)
    eigenvectors = np.stack([np.stack([-sin, cos], axis=-1), np.stack([cos, sin], axis=-1)],
                            axis=-1)
    return np.stack([mean - radius, mean + radius], axis=-1), eigenvectors


def _threshold(eigenvalues, contrast_threshold):
    """Absolute contrast threshold: ``contrast_threshold`` times the mean largest eigenvalue."""
    largest = eigenvalues[..., 1]
    mean = largest[largest > 0].mean() if (largest > 0).any() else np.inf
    return contrast_threshold * mean


def _solve_fixed(eigenvalues, eigenvectors, fixed, rhs):
    """Least-squares flow restricted to the fixed directions: ``sum a_i (a_i . b) / lambda_i``."""
    coefficients = np.einsum("hwki,hwk->hwi", eigenvectors, rhs)
    coefficients = np.divide(coefficients, eigenvalues, out=np.zeros_like(coefficients),
                             where=fixed)
    return np.einsum("hwki,hwi->hwk", eigenvectors, coefficients)


def _anchors(eigenvectors, fixed):
    """Projector onto the fixed directions of each pixel, shape (H, W, 2, 2)."""
    return (eigenvectors * fixed[..., None, :]) @ np.swapaxes(eigenvectors, -1, -2)


@lru_cache(maxsize=16)
def _grid_laplacian(shape):
    """Graph Laplacian (N, N) of the 4-connected pixel grid of ``shape``, row-major order."""
    rows, cols = (_path_laplacian(n) for n in shape)
    return (sparse.kron(rows, sparse.identity(shape[1])) +
            sparse.kron(sparse.identity(shape[0]), cols)).tocsr()


def _path_laplacian(n):
    """Graph Laplacian (n, n) of a path of n nodes."""
    difference = sparse.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))
    return difference.T @ difference


def _smooth(flow, anchors, stiffness, maxiter, rtol):
    """Mass-spring equilibrium ``(L + 2 t P) v = 2 t P v0``; see :func:`smooth_flow`."""
    shape = flow.shape[:2]
    laplacian = _grid_laplacian(shape)
    potential = 2.0 * stiffness * anchors.reshape(-1, 2, 2)
    coupling = sparse.bmat([[sparse.diags(potential[:, a, b]) for b in (0, 1)] for a in (0, 1)])
    system = (sparse.block_diag((laplacian, laplacian)) + coupling).tocsr()
    initial = flow.reshape(-1, 2)
    rhs = np.einsum("nab,nb->an", potential, initial).ravel()
    jacobi = sparse.diags(1.0 / system.diagonal())
    solution, _ = cg(system, rhs, x0=initial.T.ravel(), rtol=rtol, maxiter=maxiter, M=jacobi,
                     callback=lambda _: check_cancelled("the flow smoothing"))
    return solution.reshape(2, *shape).transpose(1, 2, 0)
