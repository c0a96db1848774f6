"""Native resources of the simulator (EGL renderers, rollout thread pools), released in time.

A :class:`~dppt.sim.camera.Camera` holds MuJoCo renderers, each with an EGL context, and an
:class:`~dppt.sim.execution.Executor` holds a ``mujoco.rollout.Rollout`` thread pool. Closing
them (``close()``, or a task used as a context manager) is the deterministic way. Left to the
garbage collector at interpreter (or Jupyter kernel) exit, a renderer is freed only while the
interpreter tears its modules down, after ``mujoco.egl``'s globals are gone, and prints
``AttributeError: 'NoneType' object has no attribute 'eglGetCurrentContext'``.

So every such object registers itself here when it acquires its native handle (:func:`track`).
The registry is weak (a tracked object is still collected, and freed, as usual when the
program drops it), and an ``atexit`` hook (:func:`close_all`) closes whatever is still alive at
exit, before teardown. The hook is moved to the end of ``atexit``'s list at every
:func:`track`, so it runs before every exit hook registered earlier, among them ``mujoco.egl``'s
``eglTerminate``, which the first EGL context registers.
"""

from __future__ import annotations

import atexit
import os
import threading
import weakref
from typing import Protocol


class Closeable(Protocol):
    """Anything with an idempotent ``close()``."""

    def close(self) -> None: ...


_LIVE: weakref.WeakSet[Closeable] = weakref.WeakSet()
_LOCK = threading.Lock()


def track(resource: Closeable) -> None:
    """Close ``resource`` at interpreter exit if it is still alive then (see module docstring).

    Call it right after ``resource`` acquired its native handle (a renderer, a thread pool), so
    the exit hook runs before the exit hooks of the library that made the handle.
    """
    with _LOCK:
        _LIVE.add(resource)
        atexit.unregister(close_all)
        atexit.register(close_all)


def untrack(resource: Closeable) -> None:
    """Forget ``resource`` (it closed itself)."""
    with _LOCK:
        _LIVE.discard(resource)


def live() -> list[Closeable]:
    """The tracked resources that are still open (for tests and diagnostics)."""
    with _LOCK:
        return list(_LIVE)


def close_all() -> None:
    """Close every tracked resource still alive: the exit hook, safe to call at any time.

    Every resource is closed even if one fails; the first failure is then raised (``atexit``
    prints it), since a failing ``close`` is a bug to see, not to hide.
    """
    with _LOCK:
        resources = list(_LIVE)
        _LIVE.clear()
    errors = []
    for resource in resources:
        try:
            resource.close()
        except Exception as err:  # close the others, then report it
            errors.append(err)
    if errors:
        raise errors[0]


def _forget_in_child() -> None:
    # a forked child inherits the parent's handles but not their EGL contexts or threads: they
    # are not its to close (renderers are made inside the process that uses them, camera.py);
    # a new lock, in case another thread of the parent held it at the fork
    global _LOCK
    _LOCK = threading.Lock()
    _LIVE.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_in_child)


__all__ = ["Closeable", "close_all", "live", "track", "untrack"]
