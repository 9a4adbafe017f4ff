"""Combined identity + expression model, thesis sections 2.1.1 and 2.1.2.

A face is ``s = mean_id + mean_xp + C_id a_id + C_xp a_xp + e``: an identity
PPCA model learned from neutral faces of many persons plus an expression PPCA
model learned from expression displacements (expression minus the same
person's neutral). Both are :class:`~facemorph_addon.models.ppca.PPCAModel` objects;
the functions here take the pair. The noise variance of the combined model is
the identity model's ``sigma2`` (section 5.1), and the expression model keeps
the number of components whose own noise estimate is closest to it
(section 2.1.1). Lengths are in the data's units.
"""

from dataclasses import dataclass

import numpy as np

from .ppca import (check_examples, fit_ppca, observed_rows, posterior_coefficients,
                   reconstruct, residuals)


def expression_deltas(expressions, neutrals, persons):
    """Expression displacements ``B``: each expression minus its person's neutral.

    Parameters
    ----------
    expressions : array_like, shape (m, d)
        Expression shape vectors.
    neutrals : array_like, shape (p, d)
        Neutral shape vector of each person.
    persons : array_like of int, shape (m,)
        Index into ``neutrals`` of the person of each expression.

    Returns
    -------
    ndarray, shape (m, d)
    """
    expressions = check_examples(expressions, "expressions")
    neutrals = np.asarray(neutrals, dtype=np.float64)
    persons = np.asarray(persons)
    if neutrals.ndim != 2 or neutrals.shape[1] != expressions.shape[1]:
        raise ValueError(f"neutrals must have shape (p, {expressions.shape[1]}), "
                         f"got {neutrals.shape}")
    if persons.shape != (len(expressions),) or not np.issubdtype(persons.dtype, np.integer):
        raise ValueError(f"persons must be {len(expressions)} integer indices, got {persons.shape}")
    if persons.min() < 0 or persons.max() >= len(neutrals):
        raise ValueError(f"persons must index the {len(neutrals)} neutrals")
    return expressions - neutrals[persons]


def fit_expression_model(expressions, neutrals, persons, sigma2=None, n_components=None):
    """Fit the expression PPCA model of section 2.1.1.

    The displacements of all persons are stacked, recentred (their mean is
    the model's ``mean``, the average expression displacement) and fit with
    eq. 2.5.

    Parameters
    ----------
    expressions, neutrals, persons
        See :func:`expression_deltas`.
    sigma2 : float, optional
        Noise variance of the identity model: ``k_xp`` is chosen so that the
        expression model's noise variance is closest to it.
    n_components : int, float or None
        Explicit ``k_xp`` instead (see :func:`~facemorph_addon.models.ppca.fit_ppca`);
        with neither argument every component is kept (``sigma2 = 0``).

    Returns
    -------
    PPCAModel
    """
    deltas = expression_deltas(expressions, neutrals, persons)
    return fit_ppca(deltas, n_components=n_components, target_sigma2=sigma2)


@dataclass(frozen=True)
class CombinedFit:
    """Result of combined-model inference.

    Attributes
    ----------
    identity_coefficients : ndarray, shape (k_id,) or (b, k_id)
    expression_coefficients : ndarray, shape (k_xp,) or (b, k_xp)
    reconstruction : ndarray, shape (d,) or (b, d)
        ``mean_id + mean_xp + C_id a_id + C_xp a_xp`` on every vertex, also
        those without data.
    """

    identity_coefficients: np.ndarray
    expression_coefficients: np.ndarray
    reconstruction: np.ndarray


def _check_pair(identity, expression):
    if expression.dim != identity.dim:
        raise ValueError(f"expression model has length {expression.dim}, "
                         f"identity model {identity.dim}")


def combined_infer(identity, expression, shape, observed=None, sigma2=None):
    """Posterior-mean identity and expression coefficients of ``shape`` (section 2.1.2).

    Solves ``(Q^T Q + sigma2 I) a = Q^T (s - mean_id - mean_xp)`` with
    ``Q`` the observed rows of ``C = [C_id C_xp]``, through the SVD of ``Q``:
    ``a = V W (W^2 + sigma2 I)^-1 U^T (s - mean)``.

    Parameters
    ----------
    identity, expression : PPCAModel
    shape : array_like, shape (d,) or (b, d)
        Face(s) in the models' units; unobserved vertices are ignored.
    observed : ndarray of bool, shape (d // 3,), optional
        Vertices with data (eq. 3.1); all by default.
    sigma2 : float, optional
        Noise variance; the identity model's by default.

    Returns
    -------
    CombinedFit
    """
    _check_pair(identity, expression)
    rows = observed_rows(observed, identity.dim)
    mean = identity.mean + expression.mean
    components = np.hstack([identity.components, expression.components])
    if rows is not None:
        components = components[rows]
    noise = identity.sigma2 if sigma2 is None else float(sigma2)
    coefficients = posterior_coefficients(components, noise, residuals(mean, shape, rows))
    a_id = coefficients[..., :identity.n_components]
    a_xp = coefficients[..., identity.n_components:]
    return CombinedFit(identity_coefficients=a_id, expression_coefficients=a_xp,
                       reconstruction=combined_shape(identity, expression, a_id, a_xp))


def expression_displacement(expression, coefficients):
    """Expression displacement ``mean_xp + C_xp a_xp``, shape (d,) or (b, d)."""
    return reconstruct(expression, coefficients)


def combined_shape(identity, expression, identity_coefficients, expression_coefficients):
    """Face ``mean_id + C_id a_id + mean_xp + C_xp a_xp``, shape (d,) or (b, d)."""
    _check_pair(identity, expression)
    return (reconstruct(identity, identity_coefficients)
            + expression_displacement(expression, expression_coefficients))


def expression_free(identity, fit):
    """Expression-free reconstruction ``mean_id + C_id a_id`` (a_xp = 0) of a :class:`CombinedFit`.

    This is the neutral face of the person (thesis fig. 5.3).
    """
    return reconstruct(identity, fit.identity_coefficients)


def transfer_expression(identity, expression, source, target, sigma2=None):
    """Give ``target`` the expression of ``source``.

    Both faces are decomposed with :func:`combined_infer`; the target's own
    expression displacement is replaced by the source's, keeping the target's
    residual detail: ``target - disp(a_xp target) + disp(a_xp source)``.

    Parameters
    ----------
    identity, expression : PPCAModel
    source, target : array_like, shape (d,)
        Complete faces in the models' units.
    sigma2 : float, optional
        Noise variance; the identity model's by default.

    Returns
    -------
    ndarray, shape (d,)
    """
    pair = np.stack([np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)])
    fit = combined_infer(identity, expression, pair, sigma2=sigma2)
    source_xp, target_xp = fit.expression_coefficients
    change = expression.components @ (source_xp - target_xp)
    return pair[1] + change
