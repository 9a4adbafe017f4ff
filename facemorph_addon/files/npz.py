"""Reading versioned ``.npz`` files safely (no pickles) with clear errors.

Shared by the face-model and texture-model files: every failure raises the caller's
error class with a message naming the file.
"""

import numpy as np


def read_arrays(path, error, what):
    """Every array of the npz at ``path``; any failure to read becomes ``error``.

    Parameters
    ----------
    path : str or Path
    error : type
        Exception class to raise (a ``ValueError`` subclass).
    what : str
        What the file should be, e.g. ``"facemorph model file"``, for the message.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                raise ValueError("it holds a single array, not a zip of named arrays")
            return {key: data[key] for key in data.files}
    except Exception as failure:  # a damaged zip fails in many ways: report them all alike
        raise error(f"{path}: not a readable {what} ({type(failure).__name__}: {failure})") from failure


def check_keys(arrays, name, error, what, version, required, optional_groups=()):
    """Check the format version and that exactly the expected arrays are present.

    ``optional_groups`` are sets of keys that must be present all together or not at all.
    """
    found = arrays.get("format_version")
    if found is None:
        raise error(f"{name}: not a {what} (no format_version)")
    if found.shape != () or found.dtype.kind not in "iu" or int(found) != version:
        raise error(f"{name}: format version {found!r} is not supported; this facemorph reads "
                    f"version {version}")
    keys = set(arrays)
    missing = set(required) - keys
    for group in optional_groups:
        if keys & group:
            missing |= group - keys
    if missing:
        raise error(f"{name}: missing arrays {sorted(missing)} (truncated or damaged file)")
    unknown = keys - set(required) - set().union(*optional_groups)
    if unknown:
        raise error(f"{name}: unknown arrays {sorted(unknown)}")


def expect(arrays, key, kind, ndim, name, error):
    """``arrays[key]`` after checking its dtype kind (one of ``kind``) and dimensions."""
    value = arrays[key]
    if value.dtype.kind not in kind or value.ndim != ndim:
        raise error(f"{name}: array {key!r} has dtype {value.dtype} and {value.ndim} "
                    f"dimensions; expected kind {kind!r} with {ndim}")
    return value
