"""The facemorph face-model file: one versioned ``.npz`` (numpy zip, no pickles).

Format version 1 holds these arrays (``n`` vertices, ``d = 3n``):

==============================  =================  =========================================
key                             dtype, shape       meaning
==============================  =================  =========================================
``format_version``              int64 ()           :data:`FORMAT_VERSION`
``units``                       str ()             length unit of every array, e.g. ``"mm"``
``faces``                       int64 (f, 3|4)     polygons, -1 pads triangles in (f, 4)
``uv``                          float (u, 2)       texture coordinates (optional, with uv_faces)
``uv_faces``                    int64 (f, 3|4)     indices into ``uv`` per face corner
``identity_mean``               float (d,)         identity PPCA model (see ``ppca``)
``identity_components``         float (d, k)
``identity_sigma2``             float64 ()
``identity_variances``          float (k,)
``identity_spectrum``           float (r,)
``expression_*``                as identity        expression model (all five or none)
``landmark_names``              str (L,)           landmark names ...
``landmark_indices``            int64 (L,)         ... and their vertex indices
``person_names``                str (P,)           persons the model was built from
``expression_names``            str (E,)           expressions the model was built from
``named_expression_names``      str (Q,)           labelled expressions (sliders) ...
``named_expression_deltas``     float (Q, d)       ... and their displacement vectors
``region_names``                str (R,)           vertex regions ...
``region_masks``                bool (R, n)        ... and their masks
==============================  =================  =========================================

Floating arrays keep the precision they were saved with (float32 or float64),
so a save/load round trip is exact. Anything else in the file, a missing key,
a wrong dtype or shape, a non-finite value or an out-of-range index raises
:class:`ModelFileError` naming the file.
"""

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import npz as npz_file
from ..files.atomic import atomic_path
from ..geometry.mesh import MeshError, check_faces
from .ppca import PPCAModel, check_ppca_model

FORMAT_VERSION = 1
"""Version of the layout written by :func:`save_model` and read by :func:`load_model`."""

_PPCA_FIELDS = ("mean", "components", "sigma2", "variances", "spectrum")
_REQUIRED = {"format_version", "units", "faces", "landmark_names", "landmark_indices",
             "person_names", "expression_names", "named_expression_names",
             "named_expression_deltas", "region_names", "region_masks"}
_REQUIRED |= {f"identity_{name}" for name in _PPCA_FIELDS}
_OPTIONAL_GROUPS = ({f"expression_{name}" for name in _PPCA_FIELDS}, {"uv", "uv_faces"})


class ModelFileError(ValueError):
    """A face-model file or object is unusable; the message names it and says why."""


@dataclass(eq=False)
class FaceModel:
    """A morphable face model with its topology, ready to save or to drive a mesh.

    Attributes
    ----------
    identity : PPCAModel
        Identity model of neutral faces, in ``units``.
    faces : ndarray, shape (f, 3) or (f, 4)
        Polygons (-1 pads triangles in quad arrays).
    expression : PPCAModel or None
        Expression-displacement model (section 2.1.1).
    uv : ndarray, shape (u, 2), optional
    uv_faces : ndarray, shape like ``faces``, optional
        Indices into ``uv`` per face corner; with ``uv`` or not at all.
    landmarks : dict of str to int
        Landmark name to vertex index.
    units : str
        Length unit of all coordinates, e.g. ``"mm"``.
    person_names, expression_names : list of str
        Persons and expressions the model was built from.
    named_expressions : dict of str to ndarray (3n,)
        Labelled expression displacements (e.g. ``"smile"``) for sliders.
    region_masks : dict of str to ndarray of bool (n,)
        Named vertex regions.
    source : str
        The file it was read from (not stored in the file; empty for a model made in memory),
        named in what a registration records about its prior.
    """

    identity: PPCAModel
    faces: np.ndarray
    expression: PPCAModel = None
    uv: np.ndarray = None
    uv_faces: np.ndarray = None
    landmarks: dict = field(default_factory=dict)
    units: str = ""
    person_names: list = field(default_factory=list)
    expression_names: list = field(default_factory=list)
    named_expressions: dict = field(default_factory=dict)
    region_masks: dict = field(default_factory=dict)
    source: str = ""

    @property
    def n_vertices(self):
        """Number of vertices ``n`` (the shape vectors have length 3n)."""
        return self.identity.dim // 3


def check_face_model(model, name="face model"):
    """Raise :class:`ModelFileError` naming ``name`` unless ``model`` is a consistent FaceModel."""
    if not isinstance(model, FaceModel):
        raise ModelFileError(f"{name}: expected a FaceModel, got {type(model).__name__}")
    _check_parts(model, name)
    n = model.n_vertices
    try:
        faces = check_faces(model.faces, n, name)
    except MeshError as error:
        raise ModelFileError(str(error)) from error
    _check_uv(model, faces, name)
    _check_landmarks(model.landmarks, n, name)
    if not isinstance(model.units, str):
        raise ModelFileError(f"{name}: units must be a str, got {type(model.units).__name__}")
    for label in ("person_names", "expression_names"):
        if not all(isinstance(item, str) for item in getattr(model, label)):
            raise ModelFileError(f"{name}: {label} must be strings")
    _check_named_arrays(model.named_expressions, (3 * n,), "f", f"{name}: named expression")
    _check_named_arrays(model.region_masks, (n,), "b", f"{name}: region")


def _check_parts(model, name):
    parts = [("identity", model.identity)]
    if model.expression is not None:
        parts.append(("expression", model.expression))
    for label, part in parts:
        if not isinstance(part, PPCAModel):
            raise ModelFileError(f"{name}: {label} must be a PPCAModel, got {type(part).__name__}")
        try:
            check_ppca_model(part, f"{name}: {label} model")
        except ValueError as error:
            raise ModelFileError(str(error)) from error
    if model.identity.dim % 3:
        raise ModelFileError(f"{name}: identity model length {model.identity.dim} is not 3n")
    if model.expression is not None and model.expression.dim != model.identity.dim:
        raise ModelFileError(f"{name}: expression model has length {model.expression.dim}, "
                             f"identity model {model.identity.dim}")


def _check_uv(model, faces, name):
    if (model.uv is None) != (model.uv_faces is None):
        raise ModelFileError(f"{name}: uv and uv_faces must be given together")
    if model.uv is None:
        return
    uv = np.asarray(model.uv)
    uv_faces = np.asarray(model.uv_faces)
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.dtype.kind != "f" or not np.isfinite(uv).all():
        raise ModelFileError(f"{name}: uv must be finite floats of shape (u, 2), got "
                             f"{uv.dtype} {uv.shape}")
    if uv_faces.shape != faces.shape or uv_faces.dtype.kind not in "iu":
        raise ModelFileError(f"{name}: uv_faces must be integers of shape {faces.shape}, got "
                             f"{uv_faces.dtype} {uv_faces.shape}")
    if np.any((uv_faces < 0) != (faces < 0)) or uv_faces.max(initial=-1) >= len(uv):
        raise ModelFileError(f"{name}: uv_faces out of range for {len(uv)} uv coordinates "
                             f"or padded differently from faces")


def _check_landmarks(landmarks, n_vertices, name):
    if not isinstance(landmarks, dict):
        raise ModelFileError(f"{name}: landmarks must be a dict name -> vertex index")
    for label, index in landmarks.items():
        if not isinstance(label, str) or not isinstance(index, (int, np.integer)) \
                or isinstance(index, (bool, np.bool_)) or not 0 <= index < n_vertices:
            raise ModelFileError(f"{name}: landmark {label!r} -> {index!r} is not a vertex "
                                 f"index in 0 .. {n_vertices - 1}")


def _check_named_arrays(arrays, shape, kind, label):
    if not isinstance(arrays, dict):
        raise ModelFileError(f"{label}s must be a dict name -> array")
    for key, value in arrays.items():
        value = np.asarray(value)
        if not isinstance(key, str) or value.shape != shape or value.dtype.kind != kind:
            raise ModelFileError(f"{label} {key!r} must be an array of shape {shape} and kind "
                                 f"{kind!r}, got {value.dtype} {value.shape}")
        if kind == "f" and not np.isfinite(value).all():
            raise ModelFileError(f"{label} {key!r} has NaN or infinite values")


def _strings(values):
    return np.array(list(values), dtype=str).reshape(-1)


def _stacked(arrays, length, dtype):
    if not arrays:
        return np.zeros((0, length), dtype=dtype)
    return np.stack([np.asarray(value) for value in arrays.values()])


def _model_arrays(model):
    """The named arrays of the file layout for a checked ``model``."""
    n = model.n_vertices
    arrays = {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "units": np.array(model.units),
        "faces": np.asarray(model.faces, dtype=np.int64),
        "landmark_names": _strings(model.landmarks),
        "landmark_indices": np.array(list(model.landmarks.values()), dtype=np.int64),
        "person_names": _strings(model.person_names),
        "expression_names": _strings(model.expression_names),
        "named_expression_names": _strings(model.named_expressions),
        "named_expression_deltas": _stacked(model.named_expressions, 3 * n, np.float64),
        "region_names": _strings(model.region_masks),
        "region_masks": _stacked(model.region_masks, n, bool),
    }
    if model.uv is not None:
        arrays["uv"] = np.asarray(model.uv)
        arrays["uv_faces"] = np.asarray(model.uv_faces, dtype=np.int64)
    parts = [("identity", model.identity)]
    if model.expression is not None:
        parts.append(("expression", model.expression))
    for prefix, part in parts:
        for name in _PPCA_FIELDS:
            arrays[f"{prefix}_{name}"] = np.asarray(getattr(part, name))
        arrays[f"{prefix}_sigma2"] = np.array(part.sigma2, dtype=np.float64)
    return arrays


def save_model(path, model, compress=False):
    """Write ``model`` to ``path`` atomically (:func:`~facemorph_addon.files.atomic.atomic_path`).

    Parameters
    ----------
    path : str or Path
        Destination, conventionally ending in ``.npz`` (used as given).
    model : FaceModel
    compress : bool
        Deflate the arrays (smaller, slower).

    Raises
    ------
    ModelFileError
        If ``model`` is inconsistent; nothing is written then.
    """
    path = Path(path)
    check_face_model(model, f"model to save to {path}")
    arrays = _model_arrays(model)
    with atomic_path(path) as temporary, open(temporary, "wb") as stream:
        (np.savez_compressed if compress else np.savez)(stream, **arrays)
        stream.flush()
        os.fsync(stream.fileno())


def _read_arrays(path):
    return npz_file.read_arrays(path, ModelFileError, "facemorph model file")


def _check_keys(arrays, name):
    npz_file.check_keys(arrays, name, ModelFileError, "facemorph model file", FORMAT_VERSION,
                        _REQUIRED, _OPTIONAL_GROUPS)


def _expect(arrays, key, kind, ndim, name):
    return npz_file.expect(arrays, key, kind, ndim, name, ModelFileError)


def _read_ppca(arrays, prefix, name):
    values = {field_name: _expect(arrays, f"{prefix}_{field_name}", "f", ndim, name)
              for field_name, ndim in zip(_PPCA_FIELDS, (1, 2, 0, 1, 1))}
    values["sigma2"] = float(values["sigma2"])
    try:
        return PPCAModel(**values)
    except ValueError as error:
        raise ModelFileError(f"{name}: {prefix} model: {error}") from error


def _named(names, values, name, label):
    if len(names) != len(values):
        raise ModelFileError(f"{name}: {len(names)} {label} names for {len(values)} {label}s")
    if len(set(names.tolist())) != len(names):
        raise ModelFileError(f"{name}: duplicate {label} names")
    return dict(zip(names.tolist(), values))


def _model_from_arrays(arrays, name):
    _check_keys(arrays, name)
    identity = _read_ppca(arrays, "identity", name)
    expression = _read_ppca(arrays, "expression", name) if "expression_mean" in arrays else None
    uv = _expect(arrays, "uv", "f", 2, name) if "uv" in arrays else None
    uv_faces = _expect(arrays, "uv_faces", "iu", 2, name) if "uv" in arrays else None
    landmarks = _named(_expect(arrays, "landmark_names", "U", 1, name),
                       [int(i) for i in _expect(arrays, "landmark_indices", "iu", 1, name)],
                       name, "landmark")
    model = FaceModel(
        identity=identity, expression=expression,
        faces=_expect(arrays, "faces", "iu", 2, name), uv=uv, uv_faces=uv_faces,
        landmarks=landmarks, units=str(_expect(arrays, "units", "U", 0, name)),
        person_names=_expect(arrays, "person_names", "U", 1, name).tolist(),
        expression_names=_expect(arrays, "expression_names", "U", 1, name).tolist(),
        named_expressions=_named(_expect(arrays, "named_expression_names", "U", 1, name),
                                 list(_expect(arrays, "named_expression_deltas", "f", 2, name)),
                                 name, "named expression"),
        region_masks=_named(_expect(arrays, "region_names", "U", 1, name),
                            list(_expect(arrays, "region_masks", "b", 2, name)), name, "region"),
        source=name)
    check_face_model(model, name)
    return model


def load_model(path):
    """Read a face model written by :func:`save_model`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    FaceModel

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    ModelFileError
        If the file is not a readable npz, has another format version, or any
        array is missing, unexpected, of the wrong type or shape, non-finite
        or out of range (pickled objects are refused, never loaded).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"face model file not found: {path}")
    return _model_from_arrays(_read_arrays(path), str(path))


def _padded(faces):
    """Faces as (f, 4) with -1 padding, to compare triangle and quad layouts."""
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim == 2 and faces.shape[1] == 3:
        return np.hstack([faces, np.full((len(faces), 1), -1)])
    return faces


def check_topology(model, n_vertices, faces=None, name="mesh", model_name="face model"):
    """Raise :class:`ModelFileError` unless ``model`` fits a mesh of ``n_vertices`` vertices.

    Parameters
    ----------
    model : FaceModel
    n_vertices : int
        Vertex count of the target mesh.
    faces : array_like, shape (f, 3) or (f, 4), optional
        The target's polygons; when given they must equal the model's
        (a triangle array equals a quad array that pads every face with -1).
    name, model_name : str
        Names of the target and of the model in the message.
    """
    if model.n_vertices != n_vertices:
        raise ModelFileError(f"{model_name} has {model.n_vertices} vertices but {name} has "
                             f"{n_vertices}: they are not in correspondence")
    if faces is None:
        return
    theirs, ours = _padded(faces), _padded(model.faces)
    if theirs.shape != ours.shape:
        raise ModelFileError(f"{model_name} has {len(ours)} faces but {name} has {len(theirs)}")
    if not np.array_equal(theirs, ours):
        first = int(np.flatnonzero((theirs != ours).any(axis=1))[0])
        raise ModelFileError(f"{name}: faces differ from those of {model_name} "
                             f"(first at face {first}): the topology does not match")
