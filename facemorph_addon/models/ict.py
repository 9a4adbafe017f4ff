"""ICT-FaceKit (ICT Face Model Light) as plain arrays.

Reads the single-file layout ``ict_facekit_light_float32.npz`` (see
``../shared/data/ict-facekit/``). ICT-FaceKit is in centimetres, Y up, the
face looking along +Z. A head is ``neutral + identity_deltas^T w_id +
expression_deltas^T w_xp`` with identity weights distributed as N(0, 1).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import npz as npz_file
from ..words import listed_names

FACE_VERTEX_COUNT = 9409
"""The face sub-mesh of ICT-FaceKit is vertices 0 .. 9408."""

CENTIMETRES_TO_MILLIMETRES = 10.0

SCANNED_MATERIALS = ("M_Face", "M_BackHead", "M_GumsTongue", "M_Teeth", "M_ScleraLeft",
                     "M_IrisLeft", "M_ScleraRight", "M_IrisRight")
"""Materials of the surfaces a range scanner measures: skin, mouth interior and eyeballs. The
others are render helpers a scanner cannot see: transparent shells over the eyes (lacrimal
fluid, eye blend, eye occlusion) and alpha-mapped eyelash cards (real lashes give holes)."""


ICT_ARRAYS = ("neutral", "identity_deltas", "expression_deltas", "identity_names", "expression_names",
              "faces_quad_padded", "uv", "faces_uv_quad_padded", "face_material", "material_names",
              "landmarks_multipie68")
"""The arrays of ICT-FaceKit's npz that :func:`load_ict_facekit` reads."""


class IctFileError(ValueError):
    """A file is not a readable ICT-FaceKit npz; the message names it."""


@dataclass(frozen=True)
class IctFaceKit:
    """The ICT-FaceKit linear model, in centimetres.

    Attributes
    ----------
    neutral : ndarray, shape (n, 3)
    identity_deltas : ndarray, shape (100, n, 3)
        Offsets at +1 standard deviation of each identity mode.
    expression_deltas : ndarray, shape (57, n, 3)
        Blendshape offsets (ARKit names), weight 1 is the full expression.
    identity_names, expression_names : list of str
    faces : ndarray, shape (f, 4)
        Quads and triangles (-1 pads the fourth corner).
    uv : ndarray, shape (u, 2)
    uv_faces : ndarray, shape (f, 4)
        Indices into ``uv`` per face corner, -1 padded like ``faces``.
    face_material : ndarray, shape (f,)
    material_names : list of str
    landmarks_multipie68 : ndarray, shape (68,)
        Vertex indices of the 68 Multi-PIE landmarks.
    """

    neutral: np.ndarray
    identity_deltas: np.ndarray
    expression_deltas: np.ndarray
    identity_names: list
    expression_names: list
    faces: np.ndarray
    uv: np.ndarray
    uv_faces: np.ndarray
    face_material: np.ndarray
    material_names: list
    landmarks_multipie68: np.ndarray

    def head(self, identity=None, expression=None):
        """Vertices (n, 3) in cm for identity weights (<=100,) and expression weights (<=57,).

        ``expression`` may also be a dict mapping blendshape names to weights.
        """
        vertices = self.neutral.astype(np.float64)
        if identity is not None:
            identity = np.asarray(identity, dtype=np.float64)
            vertices = vertices + np.tensordot(identity, self.identity_deltas[:len(identity)], axes=1)
        if expression is not None:
            weights = self.expression_weights(expression)
            vertices = vertices + np.tensordot(weights, self.expression_deltas, axes=1)
        return vertices

    def expression_weights(self, expression):
        """Full (57,) weight vector from a dict ``{name: weight}`` or an array."""
        if isinstance(expression, dict):
            weights = np.zeros(len(self.expression_names))
            for name, value in expression.items():
                if name not in self.expression_names:
                    raise KeyError(f"ICT-FaceKit has no blendshape named {name!r}")
                weights[self.expression_names.index(name)] = value
            return weights
        weights = np.zeros(len(self.expression_names))
        expression = np.asarray(expression, dtype=np.float64)
        weights[:len(expression)] = expression
        return weights

    def face_faces(self):
        """Faces (f, 4) of the face sub-mesh, whose vertices are 0 .. 9408."""
        keep = (self.faces < FACE_VERTEX_COUNT).all(axis=1)
        return self.faces[keep]

    def scanned_faces(self):
        """Faces (f, 4) of the surfaces a scanner sees (:data:`SCANNED_MATERIALS`)."""
        scanned = [self.material_names.index(name) for name in SCANNED_MATERIALS]
        return self.faces[np.isin(self.face_material, scanned)]


def load_ict_facekit(path):
    """Load ICT-FaceKit from the npz file or the folder that holds it.

    Parameters
    ----------
    path : str or Path
        ``ict_facekit_light_float32.npz`` or its folder.

    Returns
    -------
    IctFaceKit
    """
    path = Path(path)
    if path.is_dir():
        path = path / "ict_facekit_light_float32.npz"
    if not path.is_file():
        raise FileNotFoundError(f"ICT-FaceKit file not found: {path}")
    data = npz_file.read_arrays(path, IctFileError, "ICT-FaceKit npz")
    missing = sorted(set(ICT_ARRAYS) - set(data))
    if missing:
        raise IctFileError(f"{path}: not an ICT-FaceKit npz (missing arrays {listed_names(missing)})")
    try:
        return IctFaceKit(
            neutral=data["neutral"].astype(np.float64),
            identity_deltas=data["identity_deltas"],
            expression_deltas=data["expression_deltas"],
            identity_names=[str(s) for s in data["identity_names"]],
            expression_names=[str(s) for s in data["expression_names"]],
            faces=data["faces_quad_padded"].astype(np.int64),
            uv=data["uv"].astype(np.float64),
            uv_faces=data["faces_uv_quad_padded"].astype(np.int64),
            face_material=data["face_material"].astype(np.int64),
            material_names=[str(s) for s in data["material_names"]],
            landmarks_multipie68=data["landmarks_multipie68"].astype(np.int64),
        )
    except (TypeError, ValueError) as error:
        raise IctFileError(f"{path}: not an ICT-FaceKit npz ({error})") from error

