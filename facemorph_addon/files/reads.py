"""Bounded reads: regular files only, and at most a size limit.

A FIFO given as an input file would block the reader forever and ``/dev/zero`` never
ends; a huge file would be read into memory whole. Every input file facemorph reads
itself (landmark, reference, config and index files, npz archives) goes through
:func:`regular_file_size` or :func:`read_limited` first.
"""

import os
import stat


def regular_file_size(path, what, error):
    """The size in bytes of ``path`` after checking it is an existing regular file.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the message (``"landmark file"``).
    error : type
        Exception class to raise (a ``ValueError`` subclass), with a message naming the file.
    """
    try:
        status = os.stat(path)
    except OSError as failure:
        raise error(f"{what} '{path}' cannot be read: {failure.strerror}") from failure
    if not stat.S_ISREG(status.st_mode):
        raise error(f"{what} '{path}' is not a regular file")
    return status.st_size


def read_limited(path, limit, what, error):
    """The bytes of the regular file ``path``, refused (``error``) above ``limit`` bytes."""
    size = regular_file_size(path, what, error)
    if size > limit:
        raise error(f"{what} '{path}' is {size} bytes, more than the {limit} a {what} may have")
    try:
        with open(path, "rb") as file:
            return file.read(limit + 1)
    except OSError as failure:
        raise error(f"{what} '{path}' cannot be read: {failure.strerror}") from failure
