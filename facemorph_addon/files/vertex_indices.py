"""Vertex index lists read from JSON files (reference regions, missing vertices).

JSON gives ``true``, ``2.5`` and ``-1`` as readily as ``2``; none of them names a vertex,
and converting them (``true`` -> 1, ``2.5`` -> 2, ``-1`` -> the last vertex) would select
the wrong vertices silently. :func:`vertex_index_array` refuses them with a message.
"""

import numpy as np

from ..words import listed_names


def vertex_index_array(value, n_vertices, what, labels=None):
    """The vertex indices of a parsed JSON value as an int64 (k,) array.

    Parameters
    ----------
    value : object
        What ``json.loads`` gave; must be a list of whole numbers (not booleans).
    n_vertices : int
        The indices must lie in ``[0, n_vertices)``.
    what : str
        What the list is, e.g. ``"reference file 'r.json': region 'face'"``, for the message.
    labels : sequence of str, optional
        A name for each index (the landmarks of a reference file): the message then names
        those whose index is wrong after ``what``.

    Raises
    ------
    ValueError
        If ``value`` is not such a list.
    """
    if not isinstance(value, list):
        raise ValueError(f"{what} must be a list of vertex indices, got {type(value).__name__}")
    wrong = [position for position, item in enumerate(value) if type(item) is not int]
    if wrong:
        raise ValueError(f"{named(what, labels, wrong)}: vertex indices must be whole numbers, "
                         f"got {value[wrong[0]]!r}")
    indices = np.array(value, dtype=np.int64)
    outside = np.flatnonzero((indices < 0) | (indices >= n_vertices))
    if len(outside):
        raise ValueError(f"{named(what, labels, outside)}: vertex index {int(indices[outside[0]])} is out of "
                         f"range for {n_vertices} vertices ({len(outside)} such)")
    return indices


def named(what, labels, positions):
    """``what`` followed by the ``labels`` at ``positions`` (just ``what`` without labels)."""
    return what if labels is None else f"{what} {listed_names(labels[position] for position in positions)}"
