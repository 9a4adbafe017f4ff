"""Vertex index lists read from JSON files (reference regions, missing vertices).

JSON gives ``true``, ``2.5`` and ``-1`` as readily as ``2``; none of them names a vertex,
and converting them (``true`` -> 1, ``2.5`` -> 2, ``-1`` -> the last vertex) would select
the wrong vertices silently. :func:`vertex_index_array` refuses them with a message.
"""

import numpy as np


def vertex_index_array(value, n_vertices, what):
    """The vertex indices of a parsed JSON value as an int64 (k,) array.

    Parameters
    ----------
    value : object
        What ``json.loads`` gave; must be a list of whole numbers (not booleans).
    n_vertices : int
        The indices must lie in ``[0, n_vertices)``.
    what : str
        What the list is, e.g. ``"reference file 'r.json': region 'face'"``, for the message.

    Raises
    ------
    ValueError
        If ``value`` is not such a list.
    """
    if not isinstance(value, list):
        raise ValueError(f"{what} must be a list of vertex indices, got {type(value).__name__}")
    wrong = next((item for item in value if type(item) is not int), None)
    if wrong is not None:
        raise ValueError(f"{what}: vertex indices must be whole numbers, got {wrong!r}")
    indices = np.array(value, dtype=np.int64)
    outside = indices[(indices < 0) | (indices >= n_vertices)]
    if len(outside):
        raise ValueError(f"{what}: vertex index {int(outside[0])} is out of range for {n_vertices} "
                         f"vertices ({len(outside)} such)")
    return indices
