"""Coefficients of a face model for meshes in its topology (thesis 2.1.2, 5.1 fig. 5.3).

The face of a model with identity coefficients ``a_id`` and expression coefficients
``a_xp`` is ``mean_id + C_id a_id + mean_xp + C_xp a_xp``; without an expression model
the last two terms are absent. Lengths are in the model's units.
"""

from dataclasses import dataclass

import numpy as np

from .expression import combined_infer, combined_shape
from .model_file import check_topology
from .ppca import infer, reconstruct


@dataclass(frozen=True)
class ModelFit:
    """Posterior-mean coefficients of one mesh.

    Attributes
    ----------
    identity : ndarray, shape (k_id,)
    expression : ndarray, shape (k_xp,) or None
        None when the model has no expression model.
    reconstruction : ndarray, shape (n, 3)
        The model face for these coefficients.
    rms : float
        Root mean square vertex distance between the mesh and the reconstruction,
        over the observed vertices, in model units.
    """

    identity: np.ndarray
    expression: np.ndarray
    reconstruction: np.ndarray
    rms: float


def fit_coefficients(model, vertices, observed=None, name="mesh"):
    """Infer identity (and expression) coefficients of ``vertices`` (n, 3).

    Parameters
    ----------
    model : FaceModel
    vertices : array_like, shape (n, 3)
        A mesh in the model's topology and units.
    observed : array_like of bool, shape (n,), optional
        Vertices with data (thesis eq. 3.1); all by default.
    name : str
        Name of the mesh in error messages.

    Returns
    -------
    ModelFit
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    check_topology(model, len(vertices), name=name)
    shape = vertices.reshape(-1)
    if model.expression is None:
        identity = infer(model.identity, shape, observed=observed)
        expression, reconstruction = None, reconstruct(model.identity, identity)
    else:
        fit = combined_infer(model.identity, model.expression, shape, observed=observed)
        identity, expression, reconstruction = (fit.identity_coefficients, fit.expression_coefficients,
                                                fit.reconstruction)
    reconstruction = reconstruction.reshape(-1, 3)
    errors = np.linalg.norm(vertices - reconstruction, axis=1)
    if observed is not None:
        errors = errors[np.asarray(observed, dtype=bool)]
    return ModelFit(identity, expression, reconstruction, float(np.sqrt(np.mean(errors ** 2))))


def model_face(model, identity, expression=None):
    """Vertices (n, 3) of the model face with the given coefficients (expression optional)."""
    if model.expression is None or expression is None:
        return reconstruct(model.identity, identity).reshape(-1, 3)
    return combined_shape(model.identity, model.expression, identity, expression).reshape(-1, 3)
