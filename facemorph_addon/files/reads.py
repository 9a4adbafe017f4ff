"""Bounded reads: regular files only, and at most a size limit.

A FIFO given as an input file would block the reader forever and ``/dev/zero`` never
ends; a huge file would be read into memory whole. Every input file facemorph reads
itself (landmark, reference, config and index files, npz archives) goes through
:func:`regular_file_size` or :func:`read_limited` first; :func:`read_json` reads a JSON file
so, with a message in words when it is not UTF-8 JSON.
"""

import json
import os
import stat

from .atomic import reason_in_words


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


def read_json(path, limit, what, error, object_pairs_hook=None):
    """The parsed JSON of the regular UTF-8 file ``path`` (a byte-order mark allowed).

    Parameters
    ----------
    path : str or Path
    limit : int
        Larger files (bytes) are refused (:func:`read_limited`).
    what : str
        What the file is, for the message (``"reference file"``).
    error : type
        Exception class to raise (a ``ValueError`` subclass), with a message naming the file
        and saying in words what is wrong (not UTF-8, or where the JSON breaks).
    object_pairs_hook : callable, optional
        As in :func:`json.loads` (``list`` keeps repeated names).
    """
    data = read_limited(path, limit, what, error)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as failure:
        raise error(f"{what} '{path}' is not UTF-8 text (byte {failure.start}; save it as UTF-8)") from None
    try:
        return json.loads(text, object_pairs_hook=object_pairs_hook)
    except json.JSONDecodeError as failure:
        raise error(f"{what} '{path}' is not valid JSON: {failure.msg[0].lower()}{failure.msg[1:]} at line "
                    f"{failure.lineno}, column {failure.colno}") from None


def error_text(error):
    """An exception in words for a message to the user.

    An ``OSError`` gives its file and reason without the errno (``"'/x/a.npz': permission
    denied"``, not ``"[Errno 13] Permission denied: '/x/a.npz'"``); any other exception its
    own message (facemorph's messages name the file already), or its kind when it has none.
    """
    if isinstance(error, OSError) and error.strerror:
        reason = reason_in_words(error)
        return f"'{error.filename}': {reason}" if error.filename else reason
    return str(error) or type(error).__name__
