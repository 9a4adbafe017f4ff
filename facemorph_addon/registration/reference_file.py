"""Reference files: a JSON file naming the reference mesh, its landmarks, units and regions.

Example (``samples/reference/reference.json``)::

    {"mesh": "head_closed.obj", "units": "mm",
     "landmarks": {"nose_tip": 5120, ...},
     "regions": {"face": [0, 1, ...], "eyes": [...], ...}}

``mesh`` is relative to the file; landmarks are vertex indices and must include
:data:`~.landmarks.REQUIRED_LANDMARKS`; the ``face`` region is registered (all vertices
without it) and the ``eyes`` region's texture coordinates are reconstructed.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files.reads import read_json
from ..files.vertex_indices import vertex_index_array
from ..words import listed_names
from .landmarks import missing_required
from .pipeline import Reference

FACE_REGION = "face"
EYES_REGION = "eyes"

MAX_REFERENCE_FILE_BYTES = 1 << 26
"""A reference file larger than this is refused (its regions list at most a few 100k indices)."""


class ReferenceLandmarksError(ValueError):
    """A reference lacks required landmarks; the message names the reference and them."""


@dataclass(frozen=True)
class ReferenceInfo:
    """What a reference file says, checked in form but not against its mesh (not read yet).

    Attributes
    ----------
    mesh_path : Path
        The reference mesh, relative paths resolved against the file's folder.
    units : str
        The mesh's length unit, ``""`` when the file names none.
    landmarks : dict of str to object
        Landmark name -> vertex index as the file gives it (checked once the mesh is read).
    regions : dict of str to object
        Region name -> vertex index list as the file gives it.
    """

    mesh_path: Path
    units: str
    landmarks: dict
    regions: dict


def read_reference_info(path):
    """Read a reference file's JSON and check its form.

    Raises
    ------
    ValueError
        Naming the file, in words: not a regular UTF-8 JSON file, not an object, no
        ``mesh`` (text) or ``landmarks`` (an object) entry, a mesh that does not exist, or
        ``regions`` not an object.
    """
    path = Path(path)
    info = read_json(path, MAX_REFERENCE_FILE_BYTES, "reference file", ValueError)
    if not isinstance(info, dict):
        raise ValueError(f"reference file '{path}' must hold a JSON object with 'mesh' and 'landmarks'")
    entries = (("mesh", str, "the mesh file's name"), ("landmarks", dict, "an object of name -> vertex index"))
    for key, kind, form in entries:
        if key not in info:
            raise ValueError(f"reference file '{path}' has no '{key}' entry ({form})")
        if not isinstance(info[key], kind):
            raise ValueError(f"reference file '{path}' needs '{key}' to be {form}")
    mesh_path = path.parent / info["mesh"]
    if not mesh_path.exists():
        raise ValueError(f"reference file '{path}' names the mesh '{mesh_path}', which does not exist")
    regions = info.get("regions", {})
    if not isinstance(regions, dict):
        raise ValueError(f"reference file '{path}': 'regions' must be an object of name -> vertex indices")
    return ReferenceInfo(mesh_path, str(info.get("units", "")), dict(info["landmarks"]), regions)


@dataclass(frozen=True)
class ReferenceFile:
    """A read reference file: the :class:`~.pipeline.Reference`, its units (text) and its
    ``eyes`` region (n,) bool mask or None."""

    reference: Reference
    units: str
    eyes: np.ndarray = None


def read_reference_file(path, read_mesh, up=(0.0, 1.0, 0.0), landmark_map=None):
    """Read a reference file.

    Parameters
    ----------
    path : path-like
    read_mesh : callable
        ``read_mesh(mesh_path, what) -> (vertices, faces, uv, uv_faces)`` reads the mesh
        file (e.g. through Blender's importers); ``what`` names it in messages.
    up : array_like, shape (3,)
        The head's up direction in the mesh's frame.
    landmark_map : dict of str to str, optional
        The file's own landmark names as a prior knows them (``{"pronasale": "nose_tip"}``):
        a landmark counts as the required one it maps to. The landmarks keep their names.

    Returns
    -------
    ReferenceFile

    Raises
    ------
    ValueError
        Naming the file, if it is not a regular UTF-8 JSON file of that form (landmark
        indices whole numbers, regions lists of vertex indices in range) or lacks a
        required landmark (:class:`ReferenceLandmarksError`).
    """
    info = read_reference_info(path)
    lacking = missing_required((landmark_map or {}).get(name, name) for name in info.landmarks)
    if lacking:
        raise ReferenceLandmarksError(f"reference file '{path}' lacks the landmarks {listed_names(lacking)}")
    vertices, faces, uv, uv_faces = read_mesh(info.mesh_path, "reference mesh")
    face_mask, eyes = (region_mask(info.regions.get(name), len(vertices), f"reference file '{path}': region '{name}'")
                       for name in (FACE_REGION, EYES_REGION))
    reference = Reference.from_mesh(vertices, faces, info.landmarks, face_mask, uv=uv, uv_faces=uv_faces,
                                    up=up, name=f"reference '{path}'", units=info.units)
    return ReferenceFile(reference, info.units or "reference units", eyes)


def region_mask(indices, count, what):
    """An (count,) bool mask of a region's vertex indices (a JSON list), or None for a missing
    region; ``what`` names the region in messages."""
    if indices is None:
        return None
    mask = np.zeros(count, dtype=bool)
    mask[vertex_index_array(indices, count, what)] = True
    return mask
