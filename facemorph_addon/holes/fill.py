"""Hole filling by method name, with or without a face model: what users call.

Chooses the Laplacian weights and the guide of :mod:`facemorph_addon.holes.reconstruction`
for each method of thesis chapter 3:

- ``statistical``: the model's reconstruction from the known part (needs a model);
- ``poisson``: statistical guide, learned edge weights (needs a model);
- ``poisson_umbrella``: statistical guide, umbrella weights (needs a model);
- ``poisson_mean``: the model mean, or any given guide, umbrella weights;
- ``laplace``: a membrane, umbrella weights (no model).

Learned weights are the inverse variance of each edge's length (thesis 3.4.1) over
shapes drawn from the model's prior, which has the covariance of the examples the
model was built from (less the isotropic noise). Lengths are in the mesh's units.
"""

import numpy as np

from .reconstruction import HoleFiller, HoleFillingError, statistical_guide, statistical_reconstruction
from ..geometry.laplacian import mesh_laplacian
from ..models.ppca import ppca_from_components, sample

FILL_METHODS = ("statistical", "poisson", "poisson_umbrella", "poisson_mean", "laplace")
LEARNED_WEIGHT_SAMPLES = 200
"""Shapes drawn from the prior to estimate the edge-length variances."""


def shape_prior(face_model):
    """The face model as one PPCA model: identity plus expression when it has one.

    ``mean = mean_id + mean_xp`` and ``C = [C_id C_xp]`` with the identity model's
    noise variance: the combined model of thesis 2.1.2.
    """
    identity, expression = face_model.identity, face_model.expression
    if expression is None:
        return identity
    return ppca_from_components(identity.mean + expression.mean,
                                np.hstack([identity.components, expression.components]),
                                identity.sigma2)


def learned_laplacian(face_model, faces, seed=0, n_samples=LEARNED_WEIGHT_SAMPLES):
    """Laplacian with inverse edge-length variance weights learned from the model's prior."""
    prior = shape_prior(face_model)
    examples = sample(prior, rng=seed, count=n_samples)
    return mesh_laplacian(faces, prior.dim // 3, weights="inverse_variance", examples=examples)


def fill_holes(vertices, faces, missing, method="poisson", model=None, guide=None):
    """Reconstruct the ``missing`` vertices of a mesh; known vertices stay exact.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        The mesh in the model's topology; values of missing vertices are ignored.
    faces : array_like, shape (f, 3) or (f, 4)
    missing : array_like, shape (n,), bool
    method : str
        One of :data:`FILL_METHODS`.
    model : FaceModel, optional
        Required by the statistical methods, and by ``poisson_mean`` without ``guide``.
    guide : array_like, shape (n, 3), optional
        Guide surface of ``poisson_mean`` (default: the model's mean).

    Returns
    -------
    ndarray, shape (n, 3)

    Raises
    ------
    HoleFillingError
        Unknown method, or a method that needs a model without one.
    """
    if method not in FILL_METHODS:
        raise HoleFillingError(f"unknown hole-filling method {method!r}; expected one of {FILL_METHODS}")
    vertices = np.asarray(vertices, dtype=np.float64)
    missing = np.asarray(missing, dtype=bool)
    if method == "laplace":
        return HoleFiller(mesh_laplacian(faces, len(vertices)), missing).laplace(vertices)
    if method == "poisson_mean" and guide is not None:
        return HoleFiller(mesh_laplacian(faces, len(vertices)), missing, "guide").poisson(vertices, guide)
    if model is None:
        raise HoleFillingError(f"hole-filling method {method!r} needs a face model")
    prior = shape_prior(model)
    if method == "poisson_mean":
        mean = prior.mean.reshape(-1, 3)
        return HoleFiller(mesh_laplacian(faces, len(vertices)), missing, "guide").poisson(vertices, mean)
    if method == "statistical":
        return statistical_reconstruction(prior, vertices, missing)
    statistical = statistical_guide(prior, vertices, missing)
    laplacian = learned_laplacian(model, faces) if method == "poisson" else mesh_laplacian(faces, len(vertices))
    return HoleFiller(laplacian, missing, "guide").poisson(vertices, statistical)
