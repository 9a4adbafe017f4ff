"""Colours for per-vertex error values (heatmaps of registration quality)."""

import numpy as np

MISSING_COLOR = (0.45, 0.45, 0.45, 1.0)
"""Colour of vertices without a value (no scan data)."""

_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_COLORS = np.array([[0.05, 0.15, 0.75], [0.0, 0.65, 0.85], [0.2, 0.8, 0.2],
                    [0.95, 0.8, 0.1], [0.85, 0.1, 0.1]])


def heatmap_colors(values, high, missing=None):
    """RGBA colours (n, 4) from blue (0) through green to red (``high`` and above).

    Parameters
    ----------
    values : array_like, shape (n,)
        Non-negative values, e.g. distances in the scan's units; NaN counts as missing.
    high : float
        The value shown as full red, in the units of ``values``.
    missing : array_like of bool, shape (n,), optional
        Vertices shown in :data:`MISSING_COLOR` whatever their value.
    """
    values = np.asarray(values, dtype=np.float64)
    t = np.clip(np.nan_to_num(values, nan=0.0) / max(float(high), 1e-12), 0.0, 1.0)
    rgb = np.stack([np.interp(t, _STOPS, _COLORS[:, channel]) for channel in range(3)], axis=1)
    colors = np.concatenate([rgb, np.ones((len(t), 1))], axis=1)
    absent = np.isnan(values) if missing is None else np.asarray(missing, dtype=bool) | np.isnan(values)
    colors[absent] = MISSING_COLOR
    return colors
