"""Colour transform of the approximation step (thesis section 4.3).

A model texture ``T`` (rows are RGB colours) is mapped to the scan's colours by

    T' = T M(gamma)^T U + a,
    M(gamma) = gamma I + (1 - gamma) 1 l^T,    l = (0.3, 0.59, 0.11),

that is, for one colour ``c`` (a column vector)

    c' = U (gamma c + (1 - gamma) (l . c) 1) + a

with ``gamma`` the *contrast* (1 keeps the colours, 0 turns them into their
luminance ``l . c``, above 1 saturates), ``U = diag(gains)`` the per-channel
*gains* and ``a`` the colour *offset*. Colours are in the units of the data
(e.g. [0, 1]); gains and contrast are unitless, the offset is in colour units.

:func:`fit_color_transform` finds the least-squares transform between two
sets of colours: for a fixed contrast the gains and offsets are a linear
regression per channel, so the contrast is found by a bounded scalar search
on the profiled residual (variable projection) and the rest in closed form.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

LUMINANCE = np.array([0.3, 0.59, 0.11])
"""Luminance weights ``l`` of the contrast matrix ``M(gamma)``."""

CONTRAST_BOUNDS = (-1.0, 4.0)
"""Search interval of :func:`fit_color_transform` for the contrast."""


@dataclass(frozen=True)
class ColorTransform:
    """Gains, contrast and offset of the colour transform (thesis 4.3).

    Attributes
    ----------
    gains : ndarray, shape (3,)
        Per-channel gains (the diagonal of ``U``).
    contrast : float
        ``gamma`` of ``M(gamma)``.
    offset : ndarray, shape (3,)
        Colour offset ``a``, in colour units.
    """

    gains: np.ndarray = field(default_factory=lambda: np.ones(3))
    contrast: float = 1.0
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def matrix(self):
        """The linear part ``U M(gamma)``, shape (3, 3): ``c' = matrix @ c + offset``."""
        return np.asarray(self.gains, dtype=np.float64)[:, None] * contrast_matrix(self.contrast)


def contrast_matrix(contrast):
    """``M(gamma) = gamma I + (1 - gamma) 1 l^T``, shape (3, 3)."""
    return contrast * np.eye(3) + (1.0 - contrast) * np.tile(LUMINANCE, (3, 1))


def apply_color_transform(colors, transform):
    """Transformed colours ``T M^T U + a``.

    Parameters
    ----------
    colors : array_like, shape (..., 3)
        Per-vertex colours (n, 3), a texture (H, W, 3) or any stack of RGB.
    transform : ColorTransform

    Returns
    -------
    ndarray, shape like ``colors``, float64
    """
    colors = _rgb(colors)
    return colors @ transform.matrix.T + np.asarray(transform.offset, dtype=np.float64)


def invert_color_transform(colors, transform):
    """Colours ``c`` whose transform is ``colors``: ``(colors - a) (U M)^-T``.

    Raises
    ------
    numpy.linalg.LinAlgError
        If the transform is singular (a zero gain, or contrast 0).
    """
    colors = _rgb(colors)
    shifted = colors - np.asarray(transform.offset, dtype=np.float64)
    return np.linalg.solve(transform.matrix, shifted.reshape(-1, 3).T).T.reshape(colors.shape)


def fit_color_transform(source, target, weights=None, bounds=CONTRAST_BOUNDS):
    """Least-squares colour transform taking ``source`` colours to ``target``.

    Minimises ``sum_i w_i || target_i - transform(source_i) ||^2``.

    Parameters
    ----------
    source, target : array_like, shape (..., 3)
        Corresponding colours, e.g. the model texture and the scan colours
        at the same vertices or texels. Non-finite rows are ignored.
    weights : array_like, shape source.shape[:-1], optional
        Non-negative weight of each colour (e.g. area or confidence).
    bounds : tuple of float
        Search interval of the contrast.

    Returns
    -------
    ColorTransform

    Raises
    ------
    ValueError
        If fewer than two colours are usable. When the source colours have no
        chroma (all grey) the contrast is unidentifiable and comes out as 1.
    """
    source, target, weights = _usable(source, target, weights)
    luminance = source @ LUMINANCE
    chroma = source - luminance[:, None]
    if np.average(np.sum(chroma ** 2, axis=1), weights=weights) <= 1e-24:
        return _regress(source, target, weights, 1.0)
    result = minimize_scalar(lambda gamma: _profiled_residual(luminance, chroma, target, weights,
                                                              gamma),
                             bounds=bounds, method="bounded", options={"xatol": 1e-12})
    return _regress(source, target, weights, float(result.x))


def _rgb(colors):
    colors = np.asarray(colors, dtype=np.float64)
    if colors.shape[-1:] != (3,):
        raise ValueError(f"colours must have a last axis of length 3, got shape {colors.shape}")
    return colors


def _usable(source, target, weights):
    """Flattened finite colour pairs (m, 3) and their weights (m,)."""
    source, target = _rgb(source), _rgb(target)
    if source.shape != target.shape:
        raise ValueError(f"source {source.shape} and target {target.shape} differ in shape")
    source, target = source.reshape(-1, 3), target.reshape(-1, 3)
    weights = np.ones(len(source)) if weights is None else \
        np.asarray(weights, dtype=np.float64).reshape(-1)
    if weights.shape != (len(source),) or np.any(weights < 0):
        raise ValueError(f"weights must be {len(source)} non-negative values")
    usable = np.isfinite(source).all(axis=1) & np.isfinite(target).all(axis=1) & (weights > 0)
    if usable.sum() < 2:
        raise ValueError("a colour transform needs at least two usable colour pairs")
    return source[usable], target[usable], weights[usable]


def _regressors(luminance, chroma, gamma):
    """``M(gamma) c`` for every colour: ``l.c + gamma (c - l.c)``, shape (m, 3)."""
    return luminance[:, None] + gamma * chroma


def _line_fits(x, y, w):
    """Weighted least-squares lines ``y = g x + a`` per channel; returns (g, a, residual)."""
    total = w.sum()
    mean_x, mean_y = w @ x / total, w @ y / total
    dx, dy = x - mean_x, y - mean_y
    sxx, sxy = w @ (dx * dx), w @ (dx * dy)
    gains = np.divide(sxy, sxx, out=np.zeros(3), where=sxx > 0)
    residual = w @ (dy * dy) - gains * sxy
    return gains, mean_y - gains * mean_x, float(residual.sum())


def _profiled_residual(luminance, chroma, target, weights, gamma):
    """Weighted residual of the best gains and offsets for contrast ``gamma``."""
    return _line_fits(_regressors(luminance, chroma, gamma), target, weights)[2]


def _regress(source, target, weights, gamma):
    luminance = source @ LUMINANCE
    x = _regressors(luminance, source - luminance[:, None], gamma)
    gains, offset, _ = _line_fits(x, target, weights)
    return ColorTransform(gains=gains, contrast=gamma, offset=offset)
