"""Probabilistic PCA (linear Gaussian model), thesis section 2.1 and 2.1.2.

A shape vector ``s`` (d,) is modelled as ``s = mean + C a + e`` with
``a ~ N(0, I)`` and ``e ~ N(0, sigma2 I)`` (eq. 2.2, 2.3). The closed-form
maximum-likelihood fit (eq. 2.5) takes the eigen-decomposition of the sample
covariance ``Sigma = A A^T / m`` of the centred examples ``A`` and keeps ``k``
directions::

    sigma2 = (sum of the discarded eigenvalues) / (d - k)
    C      = U_k (Lambda_k - sigma2 I)^(1/2)

The sum runs over the ``min(m - 1, d) - k`` discarded non-zero eigenvalues, the
division over all ``d - k`` discarded dimensions (the others have eigenvalue
zero): this is eq. 2.5, ``sigma2 = sum_{i>k} w_i^2 / (m (3n - k))``, i.e. the
mean of the ``d - k`` smallest eigenvalues of ``Sigma``. Eigenvalues are
``w_i^2 / m`` (maximum likelihood, divided by ``m`` and not ``m - 1``).

The fit never forms a d x d matrix when ``d >= m``: it eigen-decomposes the
m x m Gram matrix of the centred examples (accumulated over column blocks, so
the examples are never copied whole) and builds ``C`` as a combination of the
examples (section 2.2), ``C = A^T V_k (I / m - sigma2 W_k^-2)^(1/2)``. When
``m > d`` it eigen-decomposes the d x d scatter matrix instead, which is then
the smaller one. Lengths are in the units of the examples; variances in those
units squared.
"""

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import scipy.linalg

_BLOCK_ELEMENTS = 1 << 22
"""Elements (float64) of one block of examples processed at a time: 32 MB."""


@dataclass(frozen=True)
class PPCAModel:
    """A linear Gaussian model ``s = mean + components @ a + e``.

    Attributes
    ----------
    mean : ndarray, shape (d,)
        Mean shape vector, in data units.
    components : ndarray, shape (d, k)
        Generative matrix ``C = U_k (Lambda_k - sigma2 I)^(1/2)``; column ``i``
        is the displacement of coefficient ``a_i = 1`` (one standard deviation
        of the prior), in data units.
    sigma2 : float
        Isotropic noise variance, in data units squared; 0 for plain PCA.
    variances : ndarray, shape (k,)
        Eigenvalues ``Lambda_k`` of the model covariance ``C C^T + sigma2 I``
        along its principal directions, in decreasing order. For a model from
        :func:`fit_ppca` these are the retained sample-covariance eigenvalues
        and ``variances[i] - sigma2`` is the squared norm of column ``i``.
    spectrum : ndarray, shape (r,)
        Every non-zero eigenvalue of the sample covariance the model was fit
        from (``r = min(m - 1, d)``), decreasing; the first ``k`` equal
        ``variances``. Used for compactness.
    """

    mean: np.ndarray
    components: np.ndarray
    sigma2: float
    variances: np.ndarray
    spectrum: np.ndarray

    def __post_init__(self):
        check_ppca_model(self)

    @property
    def dim(self):
        """Length ``d`` of the shape vectors."""
        return self.mean.shape[0]

    @property
    def n_components(self):
        """Number ``k`` of retained components."""
        return self.components.shape[1]

    @property
    def total_variance(self):
        """Trace of the sample covariance (sum of ``spectrum``), in data units squared."""
        return float(np.sum(self.spectrum))


def check_ppca_model(model, name="PPCA model"):
    """Raise ``ValueError`` naming ``name`` unless the model's arrays are consistent and finite."""
    mean, components = model.mean, model.components
    if mean.ndim != 1 or mean.shape[0] == 0:
        raise ValueError(f"{name}: mean must have shape (d,), got {mean.shape}")
    if components.ndim != 2 or components.shape[0] != mean.shape[0]:
        raise ValueError(f"{name}: components must have shape ({mean.shape[0]}, k), "
                         f"got {components.shape}")
    k = components.shape[1]
    if model.variances.shape != (k,):
        raise ValueError(f"{name}: variances must have shape ({k},), got {model.variances.shape}")
    if model.spectrum.ndim != 1 or model.spectrum.shape[0] < k:
        raise ValueError(f"{name}: spectrum must have shape (r,) with r >= {k}, "
                         f"got {model.spectrum.shape}")
    for label, array in (("mean", mean), ("components", components),
                         ("variances", model.variances), ("spectrum", model.spectrum)):
        if not np.issubdtype(array.dtype, np.floating):
            raise ValueError(f"{name}: {label} must be floating point, got {array.dtype}")
        if not np.isfinite(array).all():
            raise ValueError(f"{name}: {label} has NaN or infinite values")
    if (model.variances < 0).any():
        raise ValueError(f"{name}: variances must be >= 0, got {model.variances.min():.6g}")
    if not (np.isfinite(model.sigma2) and model.sigma2 >= 0):
        raise ValueError(f"{name}: sigma2 must be finite and >= 0, got {model.sigma2}")


@dataclass(frozen=True)
class SampleDecomposition:
    """Eigen-decomposition of a sample covariance, expressed through the examples.

    Attributes
    ----------
    spectrum : ndarray, shape (r,)
        Non-zero eigenvalues ``Lambda = w^2 / m``, decreasing, ``r = min(m - 1, dim)``.
    weights : ndarray, shape (m, r)
        Right singular vectors ``V`` of the centred examples: principal
        direction ``u_i = A^T v_i / w_i`` (a column with ``w_i = 0`` spans no
        direction and gets weight 0 in :func:`assemble`).
    dim : int
        Dimension ``d`` of the decomposed space (the rows used), which
        divides the discarded variance in eq. 2.5.
    """

    spectrum: np.ndarray
    weights: np.ndarray
    dim: int


def _blocks(count, block_length):
    """Slices splitting ``range(count)`` into pieces of ``_BLOCK_ELEMENTS // block_length``."""
    width = max(1, _BLOCK_ELEMENTS // max(block_length, 1))
    return [slice(start, min(start + width, count)) for start in range(0, count, width)]


def _centred(examples, mean, rows, columns):
    """Float64 block ``examples[rows][:, columns] - mean[columns]``, allocated once.

    ``columns`` is a slice or an index array; a contiguous index array is read as a slice.
    """
    contiguous = not isinstance(columns, slice) and len(columns) > 0 \
        and columns[-1] - columns[0] + 1 == len(columns)
    if contiguous:
        columns = slice(int(columns[0]), int(columns[-1]) + 1)
    return np.subtract(examples[rows][:, columns], mean[columns], dtype=np.float64)


def check_examples(examples, name="examples"):
    """Return ``examples`` as a 2-D floating array (m, d) with m >= 2; reject NaN/inf.

    float32 input stays float32 (no copy); it is converted block by block.
    """
    examples = np.asarray(examples)
    if not np.issubdtype(examples.dtype, np.floating):
        examples = examples.astype(np.float64)
    if examples.ndim != 2:
        raise ValueError(f"{name} must have shape (m, d), got {examples.shape}")
    if examples.shape[0] < 2 or examples.shape[1] == 0:
        raise ValueError(f"{name}: need at least 2 examples of length >= 1, got {examples.shape}")
    for block in _blocks(examples.shape[1], examples.shape[0]):
        if not np.isfinite(examples[:, block]).all():
            raise ValueError(f"{name} have NaN or infinite values")
    return examples


def _selected_columns(rows, dim):
    """Indices of the coordinates in the bool mask ``rows`` (d,), or all of them."""
    if rows is None:
        return np.arange(dim)
    rows = np.asarray(rows)
    if rows.dtype != bool or rows.shape != (dim,):
        raise ValueError(f"rows must be a bool mask of shape ({dim},), "
                         f"got {rows.dtype} {rows.shape}")
    if not rows.any():
        raise ValueError("rows selects no coordinate")
    return np.flatnonzero(rows)


def decompose(examples, rows=None):
    """Eigen-decompose the sample covariance of ``examples`` restricted to ``rows``.

    Parameters
    ----------
    examples : ndarray, shape (m, d)
        Training shape vectors, float32 or float64, as rows.
    rows : ndarray of bool, shape (d,), optional
        Coordinates used for the estimate (all by default); see section 2.2.

    Returns
    -------
    SampleDecomposition

    Notes
    -----
    Uses the m x m Gram matrix ``A A^T`` when ``m <= d`` and the d x d scatter
    ``A^T A`` otherwise, accumulated block by block; memory beyond the input
    is O(min(m, d)^2) plus one block.
    """
    examples = check_examples(examples)
    m = examples.shape[0]
    columns = _selected_columns(rows, examples.shape[1])
    d = len(columns)
    mean = examples.mean(axis=0, dtype=np.float64)
    rank = min(m - 1, d)
    if m <= d:
        gram = np.zeros((m, m))
        for block in _blocks(d, m):
            centred = _centred(examples, mean, slice(None), columns[block])
            gram += centred @ centred.T
        squares, weights = _top_eigenpairs(gram, rank)
    else:
        squares, directions = _top_eigenpairs(_scatter(examples, mean, columns), rank)
        weights = _weights_from_directions(examples, mean, columns, directions, squares)
    return SampleDecomposition(spectrum=squares / m, weights=weights, dim=d)


def _scatter(examples, mean, columns):
    """The d x d scatter matrix ``A^T A`` of the centred examples, accumulated over row blocks."""
    d = len(columns)
    scatter = np.zeros((d, d))
    for block in _blocks(examples.shape[0], d):
        centred = _centred(examples, mean, block, columns)
        scatter += centred.T @ centred
    return scatter


def _weights_from_directions(examples, mean, columns, directions, squares):
    """Right singular vectors ``V = A U W^-1`` (zero where ``w = 0``)."""
    weights = np.zeros((examples.shape[0], directions.shape[1]))
    scale = _inverse_sqrt(squares)
    for block in _blocks(examples.shape[0], len(columns)):
        weights[block] = (_centred(examples, mean, block, columns) @ directions) * scale
    return weights


def _inverse_sqrt(squares):
    """``1 / sqrt(squares)``, 0 where ``squares`` is numerically zero."""
    tolerance = np.finfo(np.float64).eps * max(squares.max(initial=0.0), np.finfo(float).tiny)
    safe = np.where(squares > tolerance * len(squares), squares, np.inf)
    return 1.0 / np.sqrt(safe)


def _top_eigenpairs(symmetric, count):
    """The ``count`` largest eigenvalues (clipped at 0, decreasing) and their eigenvectors.

    The divide-and-conquer driver decomposes the whole matrix faster than a
    partial decomposition would.
    """
    values, vectors = scipy.linalg.eigh(symmetric, driver="evd", overwrite_a=True,
                                        check_finite=False)
    order = np.argsort(values)[::-1][:count]
    return np.clip(values[order], 0.0, None), vectors[:, order]


def noise_variances(spectrum, dim):
    """Noise variance ``sigma2`` of eq. 2.5 for every ``k = 0 .. r``.

    Parameters
    ----------
    spectrum : ndarray, shape (r,)
        Non-zero sample-covariance eigenvalues, decreasing.
    dim : int
        Dimension ``d`` of the data; the discarded ``d - k`` eigenvalues
        include ``d - r`` zeros.

    Returns
    -------
    ndarray, shape (r + 1,)
        ``sum(spectrum[k:]) / (d - k)``; 0 where ``k >= d``.
    """
    tails = np.append(np.cumsum(spectrum[::-1])[::-1], 0.0)
    discarded = dim - np.arange(len(tails))
    return np.divide(tails, discarded, out=np.zeros_like(tails), where=discarded > 0)


def select_components(spectrum, dim, n_components=None, target_sigma2=None):
    """Number ``k`` of components to retain.

    Parameters
    ----------
    spectrum : ndarray, shape (r,)
        Non-zero sample-covariance eigenvalues, decreasing.
    dim : int
        Dimension ``d`` of the data.
    n_components : int, float or None
        An int is the count ``0 <= k <= r``; a float in (0, 1] is the fraction
        of the total variance to retain (smallest ``k`` reaching it); None keeps
        all ``r`` (plain PCA, ``sigma2 = 0``) unless ``target_sigma2`` is given.
    target_sigma2 : float, optional
        Choose the ``k`` whose eq. 2.5 noise variance is closest to this value
        (section 2.1.1: expression components matched to the identity model's
        noise; ties go to the smaller ``k``). Exclusive with ``n_components``.

    Returns
    -------
    int
    """
    rank = len(spectrum)
    if target_sigma2 is not None:
        if n_components is not None:
            raise ValueError("give either n_components or target_sigma2, not both")
        return int(np.argmin(np.abs(noise_variances(spectrum, dim) - float(target_sigma2))))
    if n_components is None:
        return rank
    if isinstance(n_components, (bool, np.bool_)):
        raise TypeError("n_components must be an int, a float in (0, 1] or None, not a bool")
    if isinstance(n_components, Integral):
        if not 0 <= n_components <= rank:
            raise ValueError(f"n_components={n_components} is outside 0 .. {rank} "
                             f"(the number of non-zero eigenvalues)")
        return int(n_components)
    if isinstance(n_components, Real) and 0 < n_components <= 1:
        return _components_for_fraction(spectrum, float(n_components))
    raise ValueError(f"n_components must be an int, a float in (0, 1] or None, "
                     f"got {n_components!r}")


def _components_for_fraction(spectrum, fraction):
    """Smallest ``k`` whose cumulative variance reaches ``fraction`` of the total."""
    total = spectrum.sum()
    if total <= 0:
        return 0
    cumulative = np.cumsum(spectrum) / total
    reached = np.flatnonzero(cumulative >= fraction * (1 - 1e-12))
    return int(reached[0]) + 1 if len(reached) else len(spectrum)


def assemble(examples, decomposition, n_retained):
    """The PPCA model (eq. 2.5) of ``examples`` keeping ``n_retained`` components.

    ``C = A^T V_k (I / m - sigma2 W_k^-2)^(1/2)`` is evaluated on every
    coordinate of ``examples``, also those left out of ``decomposition``
    (section 2.2), block by block.

    Parameters
    ----------
    examples : ndarray, shape (m, d)
    decomposition : SampleDecomposition
        From :func:`decompose` of these examples (possibly of a subset of rows).
    n_retained : int
        ``k``, from :func:`select_components`.

    Returns
    -------
    PPCAModel
    """
    examples = check_examples(examples)
    m, d = examples.shape
    spectrum = decomposition.spectrum
    sigma2 = float(noise_variances(spectrum, decomposition.dim)[n_retained])
    variances = spectrum[:n_retained]
    retained = np.clip(variances - sigma2, 0.0, None)
    scale = np.sqrt(retained / m) * _inverse_sqrt(variances)
    weights = decomposition.weights[:, :n_retained] * scale
    mean = examples.mean(axis=0, dtype=np.float64)
    components = np.empty((d, n_retained))
    for block in _blocks(d, m):
        np.matmul(_centred(examples, mean, slice(None), block).T, weights, out=components[block])
    return PPCAModel(mean=mean, components=components, sigma2=sigma2,
                     variances=variances.copy(), spectrum=spectrum.copy())


def fit_ppca(examples, n_components=None, target_sigma2=None):
    """Fit a PPCA model in closed form (thesis eq. 2.5).

    Parameters
    ----------
    examples : array_like, shape (m, d)
        Training shape vectors as rows (float32 or float64, in data units).
    n_components : int, float or None
        Count, fraction of variance in (0, 1], or None for all ``min(m-1, d)``
        components (plain PCA, ``sigma2 = 0``); see :func:`select_components`.
    target_sigma2 : float, optional
        Instead of ``n_components``, retain the count whose noise variance is
        closest to this value (section 2.1.1).

    Returns
    -------
    PPCAModel

    Notes
    -----
    Cost O(m^2 d) for ``m <= d`` (O(d^2 m) otherwise); memory beyond the
    input is the (d, k) components, an m x m (or d x d) matrix and one 32 MB
    block: the examples are never copied whole, never a d x d matrix when
    ``d >= m``.
    """
    decomposition = decompose(examples)
    n_retained = select_components(decomposition.spectrum, decomposition.dim,
                                   n_components, target_sigma2)
    return assemble(examples, decomposition, n_retained)


def ppca_from_components(mean, components, sigma2=0.0):
    """A PPCA model with a given generative matrix, e.g. modes at +1 standard deviation.

    ``variances`` and ``spectrum`` become the eigenvalues of ``C C^T + sigma2 I``
    on the column space of ``C`` (squared singular values of ``C`` plus ``sigma2``).

    Parameters
    ----------
    mean : array_like, shape (d,)
    components : array_like, shape (d, k)
        Columns need not be orthogonal.
    sigma2 : float
    """
    mean = np.asarray(mean, dtype=np.float64)
    components = np.asarray(components, dtype=np.float64)
    if components.ndim != 2:
        raise ValueError(f"components must have shape (d, k), got {components.shape}")
    singular = np.linalg.svd(components.T @ components, compute_uv=False, hermitian=True)
    variances = np.sort(np.clip(singular, 0.0, None))[::-1] + float(sigma2)
    return PPCAModel(mean=mean, components=components, sigma2=float(sigma2),
                     variances=variances, spectrum=variances.copy())


def observed_rows(observed, dim):
    """Coordinate mask (d,) from a vertex mask (d // 3,), or None for all coordinates."""
    if observed is None:
        return None
    observed = np.asarray(observed)
    if observed.dtype != bool or observed.shape != (dim // 3,) or dim % 3:
        raise ValueError(f"observed must be a bool vertex mask of shape ({dim // 3},), "
                         f"got {observed.dtype} {observed.shape}")
    if not observed.any():
        raise ValueError("observed selects no vertex")
    return np.repeat(observed, 3)


def residuals(mean, shape, rows=None):
    """``shape - mean`` on ``rows`` for one (d,) or many (b, d) shapes, checked finite there."""
    shape = np.asarray(shape, dtype=np.float64)
    if shape.shape[-1:] != mean.shape or shape.ndim > 2:
        raise ValueError(f"shape must have shape ({mean.shape[0]},) or (b, {mean.shape[0]}), "
                         f"got {shape.shape}")
    if rows is not None:
        shape, mean = shape[..., rows], mean[rows]
    if not np.isfinite(shape).all():
        raise ValueError("shape has NaN or infinite values on the observed vertices")
    return shape - mean


def posterior_coefficients(components, sigma2, residual):
    """Solve ``(Q^T Q + sigma2 I) a = Q^T r`` through the SVD of ``Q`` (eq. 2.7, 3.1).

    ``a = V W (W^2 + sigma2 I)^-1 U^T r``. With ``sigma2 = 0`` this is the
    minimum-norm least-squares solution: singular values below
    ``max(Q.shape) * eps * w_max`` are treated as zero.

    Parameters
    ----------
    components : ndarray, shape (p, k)
        ``Q``, the generative matrix restricted to the observed coordinates
        (float32 is promoted to float64).
    sigma2 : float
    residual : ndarray, shape (p,) or (b, p)

    Returns
    -------
    ndarray, shape (k,) or (b, k)
    """
    components = np.asarray(components, dtype=np.float64)
    if components.shape[1] == 0:
        return np.zeros(residual.shape[:-1] + (0,))
    left, singular, right_t = np.linalg.svd(components, full_matrices=False)
    if sigma2 > 0:
        gain = singular / (singular ** 2 + sigma2)
    else:
        cutoff = max(components.shape) * np.finfo(np.float64).eps * singular.max(initial=0.0)
        gain = np.divide(1.0, singular, out=np.zeros_like(singular), where=singular > cutoff)
    projected = residual @ left
    return (projected * gain) @ right_t


def infer(model, shape, observed=None):
    """Posterior-mean coefficients of ``shape`` (eq. 2.7; eq. 3.1 for partial data).

    Parameters
    ----------
    model : PPCAModel
    shape : array_like, shape (d,) or (b, d)
        Shape vector(s) in the model's units. Values of vertices outside
        ``observed`` are ignored (they may be NaN).
    observed : ndarray of bool, shape (d // 3,), optional
        Vertices with data; all by default.

    Returns
    -------
    ndarray, shape (k,) or (b, k)
        Coefficients ``a`` solving ``(Q^T Q + sigma2 I) a = Q^T (s - mean)``
        with ``Q`` the rows of ``C`` of the observed vertices.
    """
    rows = observed_rows(observed, model.dim)
    residual = residuals(model.mean, shape, rows)
    components = model.components if rows is None else model.components[rows]
    return posterior_coefficients(components, model.sigma2, residual)


def reconstruct(model, coefficients):
    """Shape vector(s) ``mean + C a`` for coefficients (k,) or (b, k); returns (d,) or (b, d)."""
    coefficients = np.asarray(coefficients, dtype=np.float64)
    if coefficients.shape[-1:] != (model.n_components,):
        raise ValueError(f"coefficients must end with length {model.n_components}, "
                         f"got {coefficients.shape}")
    return model.mean + coefficients @ model.components.T


def sample(model, rng=None, count=1, noise=False):
    """Random shapes from the prior: ``mean + C a (+ e)`` with ``a ~ N(0, I)``.

    Parameters
    ----------
    model : PPCAModel
    rng : numpy.random.Generator or int, optional
        Generator or seed.
    count : int
        Number of shapes.
    noise : bool
        Add isotropic noise ``e ~ N(0, sigma2 I)``.

    Returns
    -------
    ndarray, shape (count, d)
    """
    rng = np.random.default_rng(rng)
    shapes = reconstruct(model, rng.standard_normal((count, model.n_components)))
    if noise and model.sigma2 > 0:
        shapes += rng.normal(scale=np.sqrt(model.sigma2), size=shapes.shape)
    return shapes


def mahalanobis_norm(model, coefficients):
    """Mahalanobis norm ``||a||`` of coefficients under the prior ``N(0, I)``; (k,) or (b, k)."""
    coefficients = np.asarray(coefficients, dtype=np.float64)
    if coefficients.shape[-1:] != (model.n_components,):
        raise ValueError(f"coefficients must end with length {model.n_components}, "
                         f"got {coefficients.shape}")
    return np.linalg.norm(coefficients, axis=-1)
