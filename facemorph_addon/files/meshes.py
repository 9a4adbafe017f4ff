"""Mesh files checked before an importer reads them: PLY (ASCII and binary) and OBJ.

Blender's importers trust what a file says about itself: a 250-byte PLY whose header
claims 2**31 vertices makes the importer allocate for them and crash the whole process
(SIGSEGV, or SIGABRT for 1e10), which no ``try`` can catch. :func:`check_mesh_file`
reads the header (PLY) or scans the lines (OBJ) in pure Python and refuses, with a
:class:`MeshFileError` naming the file, anything an importer could not read safely:

* a path that is not a regular file (a folder, a FIFO, a device), an empty file;
* a PLY header that is malformed, unterminated, longer than :data:`MAX_HEADER_BYTES`, of
  an unknown format or property type, or whose element counts need more bytes than the
  file holds after its header (binary: the exact row sizes, lists counted empty; ASCII:
  at least two characters per value);
* an OBJ file that is not text or whose faces name vertices or texture coordinates
  that do not exist (indices from 1, or negative relative ones).

It also finds the vertices whose coordinates are NaN or infinite, which Blender's
importers turn into the origin, so that the caller can restore them as non-finite
(PLY files whose first element is the vertex element, and OBJ files).
"""

import math
import re
from pathlib import Path

import numpy as np

from .reads import regular_file_size

MESH_SUFFIXES = (".ply", ".obj")
"""The mesh file formats facemorph reads."""

REGISTERED_SUFFIX = "_registered"
"""How the stem of every file ``register`` writes for a scan ends (``NAME_registered.obj``)."""

MAX_HEADER_BYTES = 1 << 16
"""A PLY header longer than this is refused (real headers are a few hundred bytes)."""

PLY_TYPE_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2,
                  "ushort": 2, "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4,
                  "float": 4, "float32": 4, "double": 8, "float64": 8}
"""Bytes of each PLY scalar type, by every name the format allows."""

PLY_NUMPY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
                   "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
                   "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
"""The numpy type code of each PLY scalar type (byte order added by the caller)."""

PLY_FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")

_OBJ_FACE_KEYS = (b"f", b"l", b"p")
"""OBJ statements whose corners index vertices (``v/vt/vn``)."""


def without_registered_suffix(stem):
    """``stem`` less a trailing :data:`REGISTERED_SUFFIX` (``anna_smile_registered`` -> ``anna_smile``)."""
    return stem.removesuffix(REGISTERED_SUFFIX)


def mesh_paths(inputs, *, registered):
    """The mesh files of files and folders, in order, as absolute paths.

    A file is taken as given; a folder gives its .ply / .obj files (:data:`MESH_SUFFIXES`;
    not its subfolders) sorted by name.

    Parameters
    ----------
    inputs : iterable of path-like
    registered : bool
        Whether a folder's meshes named like ``register``'s outputs (``*_registered.*``)
        are taken: True for the inputs of commands that want meshes in the reference's
        topology (identify, fit, build-model), False for raw scans (register and
        detect-landmarks skip their own outputs in a scan folder).

    Returns
    -------
    list of Path
    """
    paths = []
    for item in inputs:
        item = Path(item).absolute()
        if not item.is_dir():
            paths.append(item)
            continue
        paths += sorted(path for path in item.iterdir() if path.suffix.lower() in MESH_SUFFIXES
                        and not path.is_dir()
                        and (registered or without_registered_suffix(path.stem) == path.stem))
    return paths


class MeshFileError(ValueError):
    """A mesh file cannot be read; the message names the file and the reason."""


def check_mesh_suffix(path, what="mesh file"):
    """Raise :class:`MeshFileError` unless ``path`` ends in a suffix of :data:`MESH_SUFFIXES`."""
    suffix = Path(path).suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshFileError(f"{what} '{path}': unsupported mesh format {suffix!r} (use .ply or .obj)")


def check_mesh_file(path, what="mesh file"):
    """Check that a PLY or OBJ file is safe to give to an importer.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message (``"scan file"``, ``"reference mesh"``).

    Returns
    -------
    (k,) int64 array
        The vertices (0-based, in file order) with a NaN or infinite coordinate.

    Raises
    ------
    MeshFileError
        If the file is missing, not a regular file, empty, of an unsupported suffix, or
        its header or face indices are inconsistent with its contents (module docstring).
    """
    path = Path(path)
    if not path.exists():
        raise MeshFileError(f"{what} '{path}' does not exist")
    size = regular_file_size(path, what, MeshFileError)
    check_mesh_suffix(path, what)
    suffix = path.suffix.lower()
    if size == 0:
        raise MeshFileError(f"{what} '{path}' is empty")
    try:
        return _check_ply(path, size) if suffix == ".ply" else _check_obj(path)
    except OSError as error:
        raise MeshFileError(f"{what} '{path}' cannot be read: {error.strerror}") from error
    except _Invalid as error:
        raise MeshFileError(f"{what} '{path}' could not be read: not a valid {suffix[1:].upper()} file: "
                            f"{error}") from None


class _Invalid(Exception):
    """Why a file is invalid (turned into a :class:`MeshFileError` naming the file)."""


def ply_header(data):
    """Parse the header at the start of a PLY file's bytes.

    Parameters
    ----------
    data : bytes
        The file's first bytes (at least its whole header).

    Returns
    -------
    format : str
        One of :data:`PLY_FORMATS`.
    elements : list of (name, count, properties)
        ``properties`` is a list of ``(name, type, count_size, item_size)``: ``count_size``
        0 for a scalar property of ``type`` and ``item_size`` bytes, else the size of a
        list's length prefix (``type`` and ``item_size`` are then its items').
    header_bytes : int
        Length of the header including the ``end_header`` line.
    """
    end = re.search(rb"end_header[ \t]*\r?\n", data)
    if not data.startswith(b"ply"):
        raise _Invalid("it does not start with 'ply'")
    if end is None:
        raise _Invalid(f"no 'end_header' line in its first {len(data)} bytes")
    try:
        lines = data[:end.start()].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise _Invalid("its header is not ASCII text") from None
    form, elements = None, []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3 and words[1] in PLY_FORMATS and form is None:
            form = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(_ply_property(words, number))
        else:
            raise _Invalid(f"header line {number} {_clip(line)!r} is not understood")
    if form is None:
        raise _Invalid("its header has no known 'format' line")
    return form, elements, end.end()


def _ply_property(words, number):
    """``(name, type, count_size, item_size)`` of one ``property`` header line (split into ``words``)."""
    if len(words) == 3 and words[1] in PLY_TYPE_SIZES:
        return words[2], words[1], 0, PLY_TYPE_SIZES[words[1]]
    if len(words) == 5 and words[1] == "list" and words[2] in PLY_TYPE_SIZES and words[3] in PLY_TYPE_SIZES:
        return words[4], words[3], PLY_TYPE_SIZES[words[2]], PLY_TYPE_SIZES[words[3]]
    raise _Invalid(f"header line {number} {_clip(' '.join(words))!r} is not a known property")


def ply_minimum_data_bytes(form, elements):
    """The fewest bytes after the header that a PLY file with these elements can have.

    Binary rows take the sizes of their scalars and list length prefixes (lists counted
    empty); ASCII rows at least two characters (a digit and a separator) per value.
    """
    total = 0
    for _, count, properties in elements:
        if form == "ascii":
            row = 2 * len(properties)
        else:
            row = sum(count_size or item_size for _, _, count_size, item_size in properties)
        total += count * row
    return total - 1 if form == "ascii" and total else total


def _check_ply(path, size):
    """Raise :class:`_Invalid` unless the PLY header's element counts fit the file size;
    return the non-finite vertices."""
    with open(path, "rb") as file:
        head = file.read(MAX_HEADER_BYTES)
    form, elements, header_bytes = ply_header(head)
    names = [name for name, _, _ in elements]
    if "vertex" not in names:
        raise _Invalid("its header declares no 'vertex' element")
    needed = ply_minimum_data_bytes(form, elements)
    available = size - header_bytes
    if needed > available:
        counts = ", ".join(f"{count} {name}" for name, count, _ in elements)
        raise _Invalid(f"its header declares {counts}, which need at least {needed} bytes, but only "
                       f"{available} bytes follow the header (truncated or damaged file)")
    return _ply_nonfinite_vertices(path, form, elements[0], header_bytes)


def _ply_nonfinite_vertices(path, form, element, header_bytes):
    """The vertices of a PLY file with a NaN or infinite x, y or z, when its first element
    is the vertex element of scalar properties (else none are looked for)."""
    name, count, properties = element
    names = [prop[0] for prop in properties]
    if name != "vertex" or any(prop[2] for prop in properties) or not {"x", "y", "z"} <= set(names):
        return np.zeros(0, dtype=np.int64)
    columns = [names.index(axis) for axis in "xyz"]
    if form == "ascii":
        with open(path, "rb") as file:
            file.seek(header_bytes)
            rows = [file.readline().split() for _ in range(count)]
        try:
            xyz = np.array([[float(row[i]) for i in columns] for row in rows])
        except (ValueError, IndexError):
            raise _Invalid("a vertex line does not hold its x, y and z numbers") from None
    else:
        order = "<" if form == "binary_little_endian" else ">"
        fields = [(prop[0], order + PLY_NUMPY_TYPES[prop[1]]) for prop in properties]
        rows = np.fromfile(path, dtype=np.dtype(fields), count=count, offset=header_bytes)
        xyz = np.column_stack([rows[axis].astype(np.float64) for axis in "xyz"])
    return np.flatnonzero(~np.isfinite(xyz).all(axis=1)).astype(np.int64)


def _check_obj(path):
    """Raise :class:`_Invalid` unless every face corner of an OBJ file names an existing
    vertex (and texture coordinate / normal); return the non-finite vertices."""
    counts = {b"v": 0, b"vt": 0, b"vn": 0}
    nonfinite = []
    highest = {b"v": (0, 0), b"vt": (0, 0), b"vn": (0, 0)}
    with open(path, "rb") as file:
        for number, line in enumerate(file, start=1):
            words = line.split()
            if not words:
                continue
            key = words[0]
            if key == b"v" and not _finite_position(words[1:4], number):
                nonfinite.append(counts[key])
            if key in counts:
                counts[key] += 1
            elif key in _OBJ_FACE_KEYS:
                _check_obj_corners(words[1:], counts, highest, number)
            elif b"\0" in line:
                raise _Invalid(f"line {number} holds binary data")
    for key, (index, number) in highest.items():
        if index > counts[key]:
            raise _Invalid(f"line {number}: a face names {key.decode()} {index}, but the file "
                           f"defines {counts[key]}")
    return np.array(nonfinite, dtype=np.int64)


_OBJ_VERTEX_LINE = re.compile(rb"^v[ \t]", re.MULTILINE)
_OBJ_POSITION = re.compile(rb"^v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.MULTILINE)
_OBJ_FACE_LINE = re.compile(rb"^f ", re.MULTILINE)


def written_obj_contents(path):
    """The vertex positions and face count of an OBJ file an exporter just wrote.

    For checking a written file against the mesh it should hold (a full disk truncates
    it): a whole-file parse with numpy, some 30 ms for 11k vertices where reading it back
    through an importer took 80-170 ms. It trusts the exporter's layout (one ``v x y z``
    or ``f ...`` statement per line) and is not a reader of other OBJ files.

    Returns
    -------
    vertices : (n, 3) float64 array
    face_count : int

    Raises
    ------
    ValueError
        If the file does not end with a complete line or a vertex line does not start with
        three numbers.
    """
    data = Path(path).read_bytes()
    if not data.endswith(b"\n"):
        raise ValueError("its last line is incomplete")
    positions = _OBJ_POSITION.findall(data)
    if len(positions) != len(_OBJ_VERTEX_LINE.findall(data)):
        raise ValueError("a vertex line does not hold a position")
    try:
        vertices = np.array(positions, dtype=bytes).astype(float).reshape(-1, 3)
    except ValueError:
        raise ValueError("a vertex position is not three numbers") from None
    return vertices, len(_OBJ_FACE_LINE.findall(data))


def _finite_position(words, number):
    """Whether the ``x y z`` words of an OBJ vertex line are finite numbers."""
    try:
        return len(words) == 3 and all(math.isfinite(float(word)) for word in words)
    except ValueError:
        raise _Invalid(f"line {number}: a vertex position is not three numbers") from None


def _check_obj_corners(corners, counts, highest, number):
    """Check the ``v/vt/vn`` corners of one OBJ face line: relative (negative) indices
    against the counts so far; the highest absolute index of each kind is kept in
    ``highest`` (``(index, line)``) to check against the final counts."""
    for corner in corners:
        for key, text in zip((b"v", b"vt", b"vn"), corner.split(b"/")):
            if not text:
                continue
            try:
                index = int(text)
            except ValueError:
                raise _Invalid(f"line {number}: {_clip(corner.decode('latin-1'))!r} is not a face corner") from None
            if index == 0 or index < -counts[key]:
                raise _Invalid(f"line {number}: a face names {key.decode()} {index}, which does not "
                               f"exist ({counts[key]} defined before it)")
            if index > highest[key][0]:
                highest[key] = (index, number)


def _clip(text, length=80):
    """``text`` shortened to ``length`` characters for a message."""
    return text if len(text) <= length else text[:length] + "..."
