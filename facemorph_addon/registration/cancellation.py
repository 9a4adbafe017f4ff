"""Stopping a running registration at its next safe point (e.g. when the user presses Esc).

:func:`~facemorph_addon.registration.pipeline.register` runs its stages inside
:func:`cancellable` with the caller's ``cancelled`` callable; the stages' loops call
:func:`check_cancelled` at their safe points (every model-fit iteration, every optical-flow
pass and conjugate-gradient step, every energy solve, every surface-fit iteration), which
raises :class:`RegistrationCancelled` once ``cancelled()`` returns True. Outside
:func:`cancellable` (the stages called on their own) :func:`check_cancelled` does nothing.
The check is held in a :mod:`contextvars` variable, so registrations in other threads
(the Blender operator's worker thread, a thread pool) each see only their own.
"""

from contextlib import contextmanager
from contextvars import ContextVar

_CHECK = ContextVar("facemorph_registration_cancelled", default=None)


class RegistrationCancelled(Exception):
    """The caller's ``cancelled`` callable stopped a registration."""


@contextmanager
def cancellable(cancelled, name="scan"):
    """Run the enclosed stages with ``cancelled()`` checked at their safe points.

    Parameters
    ----------
    cancelled : callable or None
        ``cancelled() -> bool``, cheap (it is called many times a second); None: never.
    name : str
        The scan's name in the message of :class:`RegistrationCancelled`.
    """
    token = _CHECK.set(None if cancelled is None else (cancelled, name))
    try:
        yield
    finally:
        _CHECK.reset(token)


def check_cancelled(where):
    """A safe point: raise :class:`RegistrationCancelled` if the running registration's
    caller asks to stop.

    Parameters
    ----------
    where : str
        The stage or step, for the message.
    """
    check = _CHECK.get()
    if check is not None and check[0]():
        raise RegistrationCancelled(f"{check[1]}: registration cancelled during {where}")
