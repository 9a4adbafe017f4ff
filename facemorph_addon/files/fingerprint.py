"""What identifies an input file's content: its path, size and SHA-256 hash."""

import hashlib
from pathlib import Path

CHUNK_BYTES = 1 << 20


def file_fingerprint(path):
    """``{"path": str, "size": int, "sha256": str}`` of a regular file.

    The path is the absolute one; the hash is of the bytes, read in chunks of
    :data:`CHUNK_BYTES`.

    Raises
    ------
    OSError
        If the file cannot be read or is not a regular file.
    """
    path = Path(path).absolute()
    if not path.is_file():
        raise OSError(f"'{path}' is not a regular file")
    digest, size = hashlib.sha256(), 0
    with open(path, "rb") as stream:
        for chunk in iter(lambda: stream.read(CHUNK_BYTES), b""):
            digest.update(chunk)
            size += len(chunk)
    return {"path": str(path), "size": size, "sha256": digest.hexdigest()}


def fingerprints(named_paths):
    """``{name: file_fingerprint(path) or None}``: None for a file that cannot be read (its
    reader reports why when the file is used)."""
    found = {}
    for name, path in named_paths.items():
        try:
            found[name] = file_fingerprint(path)
        except OSError:
            found[name] = None
    return found
