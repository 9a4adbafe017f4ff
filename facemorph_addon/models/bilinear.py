"""Bilinear expression model, thesis section 5.1 ("Comparison with Bilinear Models").

A face is modelled as::

    s = mean_id + C_id a_id + T x2 [1, a_id[:j]] x3 a_xp + e

where ``T`` is a 3-mode tensor of shape (3n, j + 1, k_xp): the expression
displacement depends on the person through its first ``j`` identity
coefficients. Deviation from the thesis's (3n, k_id, k_xp): the identity mode
is augmented with a constant 1, so slice ``T[:, 0, :]`` is an
identity-independent (linear) expression model and the mean person still has
expressions (with centred identity coefficients the pure bilinear term would
vanish at ``a_id = 0``).

Fitting needs a complete grid: the same ``e`` expressions for each of ``p``
persons, with their neutrals. The identity coefficients of each person are
inferred from its neutral with the given identity model and kept fixed; then
``T`` and the training expression coefficients minimise the squared error of
the displacements exactly (QR of the person factor, then a truncated SVD of
the expression-mode unfolding). With ``j = p - 1`` the person factor is square
and ``T`` reproduces every training person's displacements, whatever they owe
to identity: by default ``j`` is the count whose leave-one-person-out
prediction of the displacements is best (:func:`select_identity_modes`). Inference of a new face is alternating least
squares on ``a_id`` and ``a_xp`` with the Gaussian priors of the linear model
(ridge weight ``sigma2``). Lengths are in the data's units.
"""

from dataclasses import dataclass

import numpy as np

from .ppca import (PPCAModel, check_examples, infer, observed_rows, posterior_coefficients,
                   reconstruct, residuals)


@dataclass(frozen=True)
class BilinearModel:
    """Identity PPCA model plus a bilinear expression tensor.

    Attributes
    ----------
    identity : PPCAModel
    tensor : ndarray, shape (d, j + 1, k_xp)
        ``T``; ``tensor[:, 0, :]`` is the identity-independent part.
    training_expression_coefficients : ndarray, shape (e, k_xp)
        Coefficients of the training expressions, scaled to unit mean square
        per component.
    """

    identity: PPCAModel
    tensor: np.ndarray
    training_expression_coefficients: np.ndarray

    @property
    def n_identity_modes(self):
        """Number ``j`` of identity coefficients that modulate the expressions."""
        return self.tensor.shape[1] - 1

    @property
    def n_expression_components(self):
        """Number ``k_xp`` of expression coefficients."""
        return self.tensor.shape[2]


@dataclass(frozen=True)
class BilinearFit:
    """Result of :func:`infer_bilinear`.

    Attributes
    ----------
    identity_coefficients : ndarray, shape (k_id,)
    expression_coefficients : ndarray, shape (k_xp,)
    reconstruction : ndarray, shape (d,)
        Model face on every vertex.
    iterations : int
        Alternating least-squares sweeps done.
    """

    identity_coefficients: np.ndarray
    expression_coefficients: np.ndarray
    reconstruction: np.ndarray
    iterations: int


def _augmented(identity_coefficients, n_modes):
    """``[1, a_id[:j]]`` for (k,) or ``[[1, a_id[:j]], ...]`` for (p, k) coefficients."""
    leading = identity_coefficients[..., :n_modes]
    return np.concatenate([np.ones(leading.shape[:-1] + (1,)), leading], axis=-1)


def _person_basis(identity, neutrals, n_identity_modes):
    """Orthonormal ``Q`` and triangular ``R`` of the person factor ``P = [1, a_id[:j]]``."""
    coefficients = infer(identity, neutrals)
    n_persons = len(neutrals)
    limit = min(n_persons - 1, identity.n_components)
    modes = int(n_identity_modes)
    if not 0 <= modes <= limit:
        raise ValueError(f"n_identity_modes={modes} is outside 0 .. {limit} "
                         f"({n_persons} persons, {identity.n_components} identity components)")
    basis, triangular = np.linalg.qr(_augmented(coefficients, modes))
    diagonal = np.abs(np.diag(triangular))
    if diagonal.min() <= 1e-10 * diagonal.max():
        raise ValueError("the persons' identity coefficients are linearly dependent: "
                         "use fewer identity modes or more distinct persons")
    return basis, triangular


def _check_grid(neutrals, expressions):
    """Validate the (p, d) neutrals and (p, e, d) expressions of a complete grid."""
    neutrals = check_examples(neutrals, "neutrals")
    expressions = np.asarray(expressions, dtype=np.float64)
    p, d = neutrals.shape
    if expressions.ndim != 3 or expressions.shape[0] != p or expressions.shape[2] != d:
        raise ValueError(f"expressions must have shape ({p}, e, {d}) (a complete person x "
                         f"expression grid), got {expressions.shape}")
    if not np.isfinite(expressions).all():
        raise ValueError("expressions have NaN or infinite values")
    return neutrals, expressions


def fit_bilinear(identity, neutrals, expressions, n_identity_modes=None, n_components=None):
    """Fit the bilinear expression tensor on a complete person x expression grid.

    Parameters
    ----------
    identity : PPCAModel
        Identity model (from neutral faces).
    neutrals : array_like, shape (p, d)
        Neutral face of each training person.
    expressions : array_like, shape (p, e, d)
        ``expressions[i, j]``: person ``i`` making expression ``j``.
    n_identity_modes : int, optional
        ``j``, the identity coefficients that modulate expressions, at most
        ``min(p - 1, k_id)``; by default chosen by leave-one-person-out
        validation (:func:`select_identity_modes`).
    n_components : int, optional
        ``k_xp``; default every expression direction with non-zero variance
        (at most ``e``).

    Returns
    -------
    BilinearModel
    """
    neutrals, expressions = _check_grid(neutrals, expressions)
    if n_identity_modes is None:
        n_identity_modes = select_identity_modes(identity, neutrals, expressions)
    basis, triangular = _person_basis(identity, neutrals, n_identity_modes)
    displacements = expressions - neutrals[:, None, :]
    projected = np.tensordot(basis.T, displacements, axes=1)      # (j+1, e, d)
    unfolded = projected.transpose(1, 0, 2).reshape(expressions.shape[1], -1)
    squares, directions = np.linalg.eigh(unfolded @ unfolded.T)
    squares, directions = squares[::-1], directions[:, ::-1]
    rank = int(np.sum(squares > squares.max() * len(squares) * np.finfo(float).eps))
    count = rank if n_components is None else int(n_components)
    if not 0 <= count <= len(squares):
        raise ValueError(f"n_components={count} is outside 0 .. {len(squares)}")
    n_expressions = expressions.shape[1]
    coefficients = directions[:, :count] * np.sqrt(n_expressions)
    core = (coefficients.T @ unfolded / n_expressions).reshape(count, *projected.shape[::2])
    tensor = np.tensordot(np.linalg.inv(triangular), core, axes=([1], [1]))  # (j+1, k, d)
    return BilinearModel(identity=identity, tensor=np.ascontiguousarray(tensor.transpose(2, 0, 1)),
                         training_expression_coefficients=coefficients)


def select_identity_modes(identity, neutrals, expressions):
    """The ``j`` whose tensor best predicts a person left out of the grid.

    For each ``j`` in ``0 .. min(p - 2, k_id)`` the displacements of every
    person are predicted by the tensor fitted to the other persons (the
    person's identity coefficients times ``T``, every expression direction
    kept); the sum of squared prediction errors (PRESS, from the hat matrix
    of the person factor) is least at the returned ``j``, ties going to the
    smaller one (errors within ``1e-9`` of the displacements' total square
    count as ties). ``j = 0`` (identity-independent expressions) when the grid
    has fewer than 3 persons.

    Parameters
    ----------
    identity : PPCAModel
    neutrals : array_like, shape (p, d)
    expressions : array_like, shape (p, e, d)

    Returns
    -------
    int
    """
    neutrals, expressions = _check_grid(neutrals, expressions)
    n_persons = len(neutrals)
    limit = min(n_persons - 2, identity.n_components)
    if limit <= 0:
        return 0
    displacements = (expressions - neutrals[:, None, :]).reshape(n_persons, -1)
    gram = displacements @ displacements.T
    factor = _augmented(infer(identity, neutrals), limit)
    errors = np.array([_prediction_error(factor[:, :modes + 1], gram)
                       for modes in range(limit + 1)])
    tolerance = 1e-9 * np.trace(gram)
    return int(np.flatnonzero(errors <= errors.min() + tolerance)[0])


def _prediction_error(factor, gram):
    """Leave-one-out squared error of regressing the rows of ``D`` on ``factor`` (p, c).

    ``gram`` is ``D D^T`` (p, p); row ``i``'s left-out residual is its fitted
    residual divided by ``1 - h_ii``. Infinite when a row is interpolated.
    """
    basis, _ = np.linalg.qr(factor)
    leverage = np.sum(basis ** 2, axis=1)
    remainder = np.eye(len(gram)) - basis @ basis.T
    squared = np.einsum("ij,jk,ki->i", remainder, gram, remainder)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.sum(np.where(leverage < 1 - 1e-9,
                                     squared / (1 - leverage) ** 2, np.inf)))


def bilinear_displacement(model, identity_coefficients, expression_coefficients):
    """Expression displacement ``T x2 [1, a_id[:j]] x3 a_xp``, shape (d,)."""
    identity_coefficients = np.asarray(identity_coefficients, dtype=np.float64)
    weights = _augmented(identity_coefficients, model.n_identity_modes)
    by_identity = np.tensordot(model.tensor, weights, axes=([1], [0]))
    return by_identity @ np.asarray(expression_coefficients, dtype=np.float64)


def bilinear_shape(model, identity_coefficients, expression_coefficients):
    """Face ``mean_id + C_id a_id + T x2 [1, a_id[:j]] x3 a_xp``, shape (d,)."""
    return (reconstruct(model.identity, identity_coefficients)
            + bilinear_displacement(model, identity_coefficients, expression_coefficients))


def _objective(residual, prediction, sigma2, a_id, a_xp):
    return float(np.sum((residual - prediction) ** 2) + sigma2 * (a_id @ a_id + a_xp @ a_xp))


def infer_bilinear(model, shape, observed=None, sigma2=None, max_iterations=100, tolerance=1e-10):
    """Coefficients of a face under the bilinear model, by alternating least squares.

    Minimises ``||r - C_id a_id - T x2 [1, a_id] x3 a_xp||^2 + sigma2 (||a_id||^2
    + ||a_xp||^2)`` over the observed rows, ``r = s - mean_id``: with ``a_xp``
    fixed the problem is linear in ``a_id`` and vice versa; each half-step is
    solved exactly (as in eq. 2.7), so the objective never increases. Starts
    from the linear model ``[C_id, T[:, 0, :]]``. The objective is not convex:
    the result is a local minimum.

    Parameters
    ----------
    model : BilinearModel
    shape : array_like, shape (d,)
        One face in the model's units.
    observed : ndarray of bool, shape (d // 3,), optional
        Vertices with data; all by default.
    sigma2 : float, optional
        Ridge weight; the identity model's noise variance by default.
    max_iterations : int
    tolerance : float
        Stop when a sweep lowers the objective by less than this fraction.

    Returns
    -------
    BilinearFit
    """
    identity = model.identity
    rows = observed_rows(observed, identity.dim)
    residual = residuals(identity.mean, shape, rows)
    if residual.ndim != 1:
        raise ValueError("infer_bilinear takes one shape of shape (d,)")
    components = identity.components if rows is None else identity.components[rows]
    tensor = model.tensor if rows is None else model.tensor[rows]
    noise = identity.sigma2 if sigma2 is None else float(sigma2)
    j, k_id = model.n_identity_modes, identity.n_components
    start = posterior_coefficients(np.hstack([components, tensor[:, 0, :]]), noise, residual)
    a_id, a_xp = start[:k_id], start[k_id:]
    previous = np.inf
    for iteration in range(1, max_iterations + 1):
        by_expression = tensor @ a_xp                                  # (p, j+1)
        design = components.copy()
        design[:, :j] += by_expression[:, 1:]
        a_id = posterior_coefficients(design, noise, residual - by_expression[:, 0])
        by_identity = np.tensordot(tensor, _augmented(a_id, j), axes=([1], [0]))  # (p, k_xp)
        linear = components @ a_id
        a_xp = posterior_coefficients(by_identity, noise, residual - linear)
        value = _objective(residual, linear + by_identity @ a_xp, noise, a_id, a_xp)
        if previous - value <= tolerance * value:
            break
        previous = value
    return BilinearFit(identity_coefficients=a_id, expression_coefficients=a_xp,
                       reconstruction=bilinear_shape(model, a_id, a_xp), iterations=iteration)
