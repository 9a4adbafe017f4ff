"""Quality measures of a statistical shape model: compactness, generalization, specificity.

Distances between two shapes are the mean over vertices of the Euclidean
distance between corresponding vertices, in the data's units (the error of
thesis fig. 4.13 and fig. 3.3).
"""

import numpy as np

from .ppca import check_examples, fit_ppca, infer, reconstruct, sample

_BLOCK_ELEMENTS = 1 << 22
"""Elements of one block of examples compared at a time (32 MB of float64)."""


def per_vertex_distance(first, second):
    """Mean Euclidean distance between corresponding vertices of shape vectors.

    Parameters
    ----------
    first, second : array_like, shape (..., 3n)
        Broadcastable shape vectors.

    Returns
    -------
    float or ndarray, shape (...)
        In the data's units.
    """
    difference = np.asarray(first, dtype=np.float64) - np.asarray(second, dtype=np.float64)
    if difference.shape[-1] % 3:
        raise ValueError(f"shape vectors must have length 3n, got {difference.shape[-1]}")
    vectors = difference.reshape(difference.shape[:-1] + (-1, 3))
    return np.linalg.norm(vectors, axis=-1).mean(axis=-1)


def compactness(model):
    """Cumulative fraction of the sample variance explained by the first k components.

    Parameters
    ----------
    model : PPCAModel

    Returns
    -------
    ndarray, shape (r,)
        Entry ``k - 1`` is ``sum(spectrum[:k]) / sum(spectrum)``; the last is 1.
    """
    spectrum = model.spectrum
    total = spectrum.sum()
    if total <= 0:
        raise ValueError("the model's spectrum has no variance")
    return np.cumsum(spectrum) / total


def generalization(examples, n_components=None, folds=10, rng=None):
    """k-fold cross-validated reconstruction error of held-out examples (thesis fig. 4.13).

    The examples are split at random into ``folds`` groups; each group is
    reconstructed (posterior mean, eq. 2.7) by a PPCA model fit on the others.

    Parameters
    ----------
    examples : array_like, shape (m, 3n)
    n_components : int, float or None
        Passed to :func:`~facemorph_addon.models.ppca.fit_ppca` for every fold (an
        int must not exceed the training folds' ``m_train - 1``).
    folds : int
        Number of groups, 2 .. m.
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    ndarray, shape (m,)
        Mean per-vertex error of each example when held out, in data units
        (in the order of ``examples``); its mean is the generalization error.
    """
    examples = check_examples(examples)
    if not 2 <= folds <= len(examples):
        raise ValueError(f"folds must be in 2 .. {len(examples)}, got {folds}")
    order = np.random.default_rng(rng).permutation(len(examples))
    errors = np.empty(len(examples))
    for held_out in np.array_split(order, folds):
        training = np.delete(examples, held_out, axis=0)
        model = fit_ppca(training, n_components)
        reconstruction = reconstruct(model, infer(model, examples[held_out]))
        errors[held_out] = per_vertex_distance(reconstruction, examples[held_out])
    return errors


def specificity(model, examples, count=100, rng=None):
    """Distance of random model samples to the nearest training example.

    Parameters
    ----------
    model : PPCAModel
    examples : array_like, shape (m, 3n)
        The training examples.
    count : int
        Number of random faces drawn from the prior (without noise).
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    ndarray, shape (count,)
        For each sample, the mean per-vertex distance to its nearest example
        (by that distance), in data units; its mean is the specificity.
    """
    examples = check_examples(examples)
    return np.array([_nearest_distance(examples, face) for face in sample(model, rng, count)])


def _nearest_distance(examples, face):
    """Smallest per-vertex distance from ``face`` to the examples, in blocks of about 32 MB."""
    width = max(1, _BLOCK_ELEMENTS // examples.shape[1])
    return min(per_vertex_distance(examples[start:start + width], face).min()
               for start in range(0, len(examples), width))
