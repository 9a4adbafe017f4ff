"""Atomic file writes: a reader never sees a half-written file.

A writer that reports success on a full disk (Blender's OBJ exporter does) is caught by
checking what was written before the rename: :class:`IncompleteWriteError`. Any other
failure to write is a :class:`WriteError` that names the file asked for, never its
temporary, and says why in words.
"""

import errno
import os
import re
import socket
import tempfile
from contextlib import contextmanager
from pathlib import Path


class IncompleteWriteError(OSError):
    """A written file is shorter or other than what was written (usually a full disk)."""


class WriteError(OSError):
    """A file cannot be written: ``cannot write 'PATH': REASON`` (``errno`` kept)."""


def reason_in_words(error):
    """Why an OSError happened, in lower-case words: ``'read-only file system'``."""
    if not error.strerror:
        return str(error)
    return error.strerror[:1].lower() + error.strerror[1:]


def write_error(path, error):
    """The :class:`WriteError` for ``path`` from the OSError ``error``."""
    failure = WriteError(f"cannot write '{path}': {reason_in_words(error)}")
    failure.errno = error.errno
    return failure


def incomplete_write(path, reason):
    """The :class:`IncompleteWriteError` for ``path``: ``disk full writing 'PATH' (reason)``."""
    return IncompleteWriteError(f"disk full writing '{path}' ({reason})")


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; move it onto ``path`` only on success.

    The temporary file keeps the suffix of ``path`` so that writers choosing a format
    by suffix (numpy, Blender's exporters) still work, and the process id and the machine's
    name (``.pid<N>@<host>.``, :data:`~facemorph_addon.files.folder_lock.TEMPORARY_PATTERN`),
    so that only a dead process's leftovers are ever deleted, and only by a process of the
    same machine (a Dask worker elsewhere writes into a shared folder too). On an exception
    the temporary file is removed and ``path`` is left as it was.

    Raises
    ------
    WriteError
        For an OSError while creating, writing or renaming the temporary: it names ``path``.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.pid{os.getpid()}@{this_host()}.",
                                             suffix=f".partial{path.suffix}", dir=path.parent)
    except OSError as error:
        raise write_error(path, error) from error
    os.close(handle)
    try:
        yield Path(temporary)
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException as error:
        Path(temporary).unlink(missing_ok=True)
        if isinstance(error, OSError) and not isinstance(error, (WriteError, IncompleteWriteError)):
            raise write_error(path, error) from error
        raise


def check_file_targets(paths):
    """Raise the :class:`WriteError` (``cannot write 'PATH': is a directory``) that moving a
    temporary onto the first of ``paths`` that is a folder would give, before anything is
    written: for a writer of several files that must write all of them or none."""
    for path in paths:
        if Path(path).is_dir():
            raise write_error(path, IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR)))


def this_host():
    """This machine's name as a temporary file name carries it: letters, digits and ``-``."""
    return re.sub(r"[^A-Za-z0-9-]+", "-", socket.gethostname()) or "host"


def _umask():
    """The process's file-creation mask (temporary files are created private)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path, text):
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as temporary:
        temporary.write_text(text, encoding="utf-8")


def move_aside(path):
    """Rename ``path`` to the first free ``<name>.old``, ``<name>.old2``, ... beside it.

    For a file that no longer belongs with what is written beside it but that nothing may
    delete: it keeps its bytes, and whoever looks for ``path`` no longer finds it. An
    earlier ``.old`` is never overwritten.

    Returns
    -------
    pathlib.Path
        Where the file now is.
    """
    path = Path(path)
    number = 1
    while True:
        aside = path.with_name(f"{path.name}.old{number if number > 1 else ''}")
        if not os.path.lexists(aside):
            os.rename(path, aside)
            return aside
        number += 1
