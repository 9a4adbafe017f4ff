"""An advisory lock on a folder, so that two batches never write into the same one.

The lock is an OS lock (``flock`` on POSIX, ``msvcrt.locking`` on Windows) on the file
:data:`LOCK_NAME` in the folder, which holds the owner's process id. The OS releases
the lock when its process dies, so a lock file left by a killed batch is *stale*: the
next batch takes it over and reports the dead process. Temporary files of
:func:`~facemorph_addon.files.atomic.atomic_path` carry their process id and machine, and
only those of this machine's processes that no longer run are deleted
(:func:`remove_stale_temporaries`): a process id of another machine (a Dask worker writing
into a shared folder) says nothing here.
"""

import os
import re
import sys
from contextlib import contextmanager
from pathlib import Path

from .atomic import this_host

LOCK_NAME = ".facemorph.lock"
TEMPORARY_PATTERN = re.compile(r"\.pid(\d+)(?:@([A-Za-z0-9-]+))?\.[^.]+\.partial")
"""Matches the names :func:`~facemorph_addon.files.atomic.atomic_path` gives its temporaries:
process id and machine (a name without a machine, written by an earlier version, counts as
this machine's)."""

if sys.platform == "win32":
    import msvcrt

    def _try_lock(handle):
        msvcrt.locking(handle, msvcrt.LK_NBLCK, 1)

    def _unlock(handle):
        msvcrt.locking(handle, msvcrt.LK_UNLCK, 1)
else:
    import fcntl

    def _try_lock(handle):
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)

    def _unlock(handle):
        fcntl.flock(handle, fcntl.LOCK_UN)


class FolderLockedError(OSError):
    """Another live process holds the folder's lock; the message names it."""


def process_alive(pid):
    """Whether process ``pid`` runs (on Windows every pid counts as running)."""
    if sys.platform == "win32":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def folder_lock(folder, report=None):
    """Hold the lock of ``folder`` (created if needed) while the block runs.

    Parameters
    ----------
    folder : path-like
    report : callable, optional
        ``report(text)`` is told when a stale lock of a dead process is taken over.

    Raises
    ------
    FolderLockedError
        If another running process holds it.
    OSError
        If the folder cannot be created or written.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    handle = _locked_handle(path, folder)
    try:
        previous = _read_pid(handle)
        if previous and previous != os.getpid() and report is not None:
            report(f"a batch (process {previous}) ended in '{folder}' without finishing; resuming its work")
        os.ftruncate(handle, 0)
        os.lseek(handle, 0, os.SEEK_SET)
        os.write(handle, f"{os.getpid()}\n".encode())
        yield path
    finally:
        path.unlink(missing_ok=True)
        _unlock(handle)
        os.close(handle)


def _locked_handle(path, folder):
    """An open descriptor of ``path`` holding its lock; the file is the one at ``path`` now
    (not one a finishing owner just removed)."""
    while True:
        handle = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _try_lock(handle)
        except OSError:
            pid = _read_pid(handle)
            os.close(handle)
            owner = f"process {pid}" if pid else "another process"
            raise FolderLockedError(f"output folder '{folder}' is in use by another facemorph batch "
                                    f"({owner}); wait for it to finish or choose another folder") from None
        if _same_file(handle, path):
            return handle
        _unlock(handle)
        os.close(handle)


def _same_file(handle, path):
    try:
        return os.path.samestat(os.fstat(handle), os.stat(path))
    except FileNotFoundError:
        return False


def _read_pid(handle):
    """The process id stored in the lock file, or None."""
    os.lseek(handle, 0, os.SEEK_SET)
    text = os.read(handle, 32).decode(errors="replace").strip()
    return int(text) if text.isdigit() else None


def remove_stale_temporaries(folder):
    """Delete the temporary files of this machine's processes that no longer run; return
    their names. Those of other machines' processes are left alone, whether they run or not."""
    removed, host = [], this_host()
    for path in Path(folder).glob(".*.partial*"):
        match = TEMPORARY_PATTERN.search(path.name)
        if (match and match.group(2) in (None, host) and int(match.group(1)) != os.getpid()
                and not process_alive(int(match.group(1)))):
            path.unlink(missing_ok=True)
            removed.append(path.name)
    return removed
