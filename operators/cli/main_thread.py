"""Blender calls from other threads, run in the main thread.

Blender's operators (the mesh importers and exporters) work only in the thread that
imported bpy. A Dask worker (:mod:`.dask_worker`) imports bpy in its main thread, where its
event loop runs, and registers its scans in a thread of its own, so that the event loop
goes on answering the scheduler's heartbeats while a scan registers; it reads a scan's
file and exports the scan's registered mesh through :func:`call`, which hands the call to
the event loop.
"""

import threading
from concurrent.futures import Future

_main = {}
"""``loop`` and ``thread``: the asyncio event loop of the thread that imported bpy, once
:func:`use_loop` set it."""


def use_loop(loop):
    """Run :func:`call` from other threads on ``loop``; called in the loop's thread, the one
    that imported bpy."""
    _main.update(loop=loop, thread=threading.current_thread())


def call(function, *args):
    """``function(*args)`` in the thread that imported bpy; at once when called there or
    when no loop is set (a Blender session, a serial batch).

    Raises
    ------
    Exception
        What ``function`` raises.
    """
    if not _main or threading.current_thread() is _main["thread"]:
        return function(*args)
    done = Future()

    def run():
        if done.set_running_or_notify_cancel():
            try:
                done.set_result(function(*args))
            except BaseException as error:  # handed to the calling thread, which raises it
                done.set_exception(error)

    _main["loop"].call_soon_threadsafe(run)
    return done.result()
