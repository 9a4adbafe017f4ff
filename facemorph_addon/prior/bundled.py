"""The prior that ships with the add-on, and the reference head it defines.

The bundled file ``data/ict_face_prior.npz`` (beside ICT-FaceKit's LICENSE and
CREDITS.md) is written by :func:`~facemorph_addon.prior.ict_prior.build_ict_prior`
through the ``make-prior`` command; it is an ordinary model file
(:mod:`facemorph_addon.models.model_file`).
"""

from pathlib import Path

import numpy as np

from ..models.model_file import load_model
from ..registration import Reference

DATA_FOLDER = Path(__file__).resolve().parent / "data"
BUNDLED_PRIORS = {"ict": DATA_FOLDER / "ict_face_prior.npz"}
"""Names accepted wherever a prior is asked for, and their files."""

PRIOR_UP = np.array([0.0, 1.0, 0.0])
"""The ICT prior's up direction (ICT-FaceKit is Y up, looking along +Z)."""


def prior_path(name_or_path):
    """The file of a bundled prior name (``"ict"``) or the given path itself."""
    return BUNDLED_PRIORS.get(str(name_or_path), Path(name_or_path))


def load_prior(name_or_path):
    """A prior :class:`~facemorph_addon.models.model_file.FaceModel`: a bundled name or a model file.

    Raises
    ------
    FileNotFoundError, ModelFileError
        No such file, or not a readable model file of this version.
    """
    return load_model(prior_path(name_or_path))


def prior_reference(model, name="ICT face", up=PRIOR_UP):
    """The reference head a prior defines: its mean, faces, UVs, landmarks and ``face`` region.

    Parameters
    ----------
    model : FaceModel
    name : str
    up : array_like, shape (3,)

    Returns
    -------
    Reference
    """
    vertices = model.identity.mean.reshape(-1, 3)
    return Reference.from_mesh(vertices, model.faces, model.landmarks,
                               model.region_masks.get("face"), uv=model.uv,
                               uv_faces=model.uv_faces, up=up, name=name, units=model.units)
