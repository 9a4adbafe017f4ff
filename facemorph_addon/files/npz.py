"""Reading versioned ``.npz`` files safely (no pickles, bounded sizes) with clear errors.

Shared by the face-model, texture-model and ICT-FaceKit files: every failure raises the
caller's error class with a message naming the file. The arrays' sizes are read from
the ``.npy`` headers inside the zip before anything is loaded, so a zip bomb (a few MB
that decompress to gigabytes) is refused without being decompressed.
"""

import zipfile

import numpy as np

from ..words import listed_names
from .reads import regular_file_size

MAX_ARRAY_BYTES = 1 << 30
"""Total bytes the arrays of one npz file may take once loaded (a 30k-vertex model with
a hundred components and expressions takes under 100 MB)."""


def read_arrays(path, error, what, limit=MAX_ARRAY_BYTES):
    """Every array of the npz at ``path``; any failure to read becomes ``error``.

    Parameters
    ----------
    path : str or Path
    error : type
        Exception class to raise (a ``ValueError`` subclass).
    what : str
        What the file should be, e.g. ``"facemorph model file"``, for the message.
    limit : int
        Most bytes the arrays may take together once loaded.
    """
    regular_file_size(path, what, error)
    total = loaded_bytes(path, error, what)
    if total > limit:
        raise error(f"{path}: its arrays would take {total} bytes once loaded, more than the "
                    f"{limit} a {what} may have (damaged or hostile file)")
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise ValueError("it holds a single array, not a zip of named arrays")
            return {key: data[key] for key in data.files}
    except Exception as failure:  # a damaged zip fails in many ways: report them all alike
        raise _unreadable(path, what, failure, error) from failure


def loaded_bytes(path, error, what):
    """The bytes the arrays of the npz at ``path`` take once loaded, from their headers."""
    try:
        with zipfile.ZipFile(path) as archive:
            return sum(_member_bytes(archive, info) for info in archive.infolist())
    except Exception as failure:  # a damaged zip fails in many ways: report them all alike
        raise _unreadable(path, what, failure, error) from failure


def _unreadable(path, what, failure, error):
    """The ``error`` saying that ``path`` is not a readable ``what``, with the reader's reason
    in its own words (no exception class names)."""
    reason = str(failure).strip() or "the file is damaged"
    return error(f"{path}: not a readable {what} ({reason[0].lower()}{reason[1:]})")


def _member_bytes(archive, info):
    """Bytes of one ``.npy`` member of a zip once loaded (its header's shape and dtype)."""
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                       else np.lib.format.read_array_header_2_0)
        shape, _, dtype = read_header(member)
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def check_keys(arrays, name, error, what, version, required, optional_groups=()):
    """Check the format version and that exactly the expected arrays are present.

    ``optional_groups`` are sets of keys that must be present all together or not at all.
    """
    found = arrays.get("format_version")
    if found is None:
        raise error(f"{name}: not a {what} (no format_version)")
    if found.shape != () or found.dtype.kind not in "iu" or int(found) != version:
        shown = found.item() if found.shape == () else f"of shape {found.shape}"
        raise error(f"{name}: format version {shown!r} is not supported; this facemorph reads "
                    f"version {version}")
    keys = set(arrays)
    missing = set(required) - keys
    for group in optional_groups:
        if keys & group:
            missing |= group - keys
    if missing:
        raise error(f"{name}: missing arrays {listed_names(sorted(missing))} (truncated or damaged file)")
    unknown = keys - set(required) - set().union(*optional_groups)
    if unknown:
        raise error(f"{name}: unknown arrays {listed_names(sorted(unknown))}")


def expect(arrays, key, kind, ndim, name, error):
    """``arrays[key]`` after checking its dtype kind (one of ``kind``) and dimensions."""
    value = arrays[key]
    if value.dtype.kind not in kind or value.ndim != ndim:
        raise error(f"{name}: array {key!r} has dtype {value.dtype} and {value.ndim} "
                    f"dimensions; expected kind {kind!r} with {ndim}")
    return value
