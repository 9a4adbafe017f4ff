"""Reduced model for vertices with little or no data, thesis section 2.2.

The model is estimated from the data matrix ``A*`` without the rows of the
excluded vertices, ``A* = U* W* V*^T``; its noise variance follows eq. 2.5
over the ``3 n*`` included coordinates. The generative matrix is then extended
to every vertex as a combination of the (complete) examples::

    C = A V*_k (I / m - sigma2 W*_k^-2)^(1/2)

so that ``C`` restricted to the included rows is exactly the reduced model's
``C* = U*_k (Lambda*_k - sigma2 I)^(1/2)``. Lengths are in the data's units.
"""

import numpy as np

from .ppca import assemble, check_examples, decompose, select_components


def fit_reduced_ppca(examples, excluded, n_components=None, target_sigma2=None):
    """Fit a PPCA model from the included vertices and extend it to all vertices.

    Parameters
    ----------
    examples : array_like, shape (m, 3n)
        Complete training shape vectors (the excluded vertices' values are
        used only to extend ``C``, not to estimate it).
    excluded : ndarray of bool, shape (n,)
        Vertices left out of the estimation.
    n_components : int, float or None
        As in :func:`~facemorph_addon.models.ppca.fit_ppca`, counted on the reduced data.
    target_sigma2 : float, optional
        As in :func:`~facemorph_addon.models.ppca.fit_ppca`.

    Returns
    -------
    PPCAModel
        Full-length ``mean`` and ``components`` (3n, k); ``sigma2``,
        ``variances`` and ``spectrum`` are those of the reduced model. The
        columns of ``components`` are orthogonal only on the included rows.

    Notes
    -----
    Always decomposes the m x m Gram matrix of the reduced examples when
    ``m <= 3 n*`` (otherwise the 3n* x 3n* scatter), like ``fit_ppca``.
    """
    examples = check_examples(examples)
    excluded = np.asarray(excluded)
    n_vertices = examples.shape[1] // 3
    if excluded.dtype != bool or excluded.shape != (n_vertices,) or examples.shape[1] % 3:
        raise ValueError(f"excluded must be a bool vertex mask of shape ({n_vertices},), "
                         f"got {excluded.dtype} {excluded.shape}")
    if excluded.all():
        raise ValueError("every vertex is excluded: nothing to estimate the model from")
    decomposition = decompose(examples, rows=np.repeat(~excluded, 3))
    n_retained = select_components(decomposition.spectrum, decomposition.dim,
                                   n_components, target_sigma2)
    return assemble(examples, decomposition, n_retained)
