"""What runs inside a worker of the execution layer (executor.py): a job's call and its
`Done`, the objects a worker keeps across its jobs (`worker_resource`), and a local worker's
set-up: a process group of its own, so that a Ctrl-C at the terminal reaches only the parent,
and ended with its parent, even one killed with SIGKILL (which gives the parent no chance to
end them): on Linux the kernel sends it SIGKILL when the parent ends (prctl
PR_SET_PDEATHSIG), elsewhere a thread of the worker watches the parent's pid and ends the
worker once it has changed.
"""
from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Hashable


@dataclass
class Done:
    """A finished job: its position in the list, its result or its error."""

    index: int
    result: Any = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


# ---------------------------------------------------------------------- what a worker keeps

_RESOURCES: dict[Hashable, Any] = {}  # this process's reusable objects (one worker's systems)


def worker_resource(key: Hashable, build: Callable[[], Any], limit: int = 4) -> Any:
    """The object this process built for `key`, or `build()` kept for the next jobs (at most
    `limit` kept: the oldest is closed when a new one comes).  Objects with a `close()` are
    closed at exit."""
    if key in _RESOURCES:
        return _RESOURCES[key]
    while len(_RESOURCES) >= limit:
        _close(_RESOURCES.pop(next(iter(_RESOURCES))))
    _RESOURCES[key] = obj = build()
    return obj


def drop_worker_resource(key: Hashable) -> None:
    """Close and forget `key`'s object (after a job left it in a state not worth reusing)."""
    if key in _RESOURCES:
        _close(_RESOURCES.pop(key))


def _close(obj) -> None:
    close = getattr(obj, "close", None)
    if close is not None:
        try:
            close()
        except Exception:
            pass


@atexit.register
def _close_all() -> None:
    while _RESOURCES:
        _close(_RESOURCES.pop(next(iter(_RESOURCES))))


def close_worker_resources(hold: float) -> int:
    """Close what this worker keeps (its FMUs and their extracted folders) after `hold`
    seconds (so that one such job lands on each worker); the number closed.  Ray ends its
    workers without running their atexit hooks, so `Workers.close` sends this first."""
    import time
    time.sleep(hold)
    n = len(_RESOURCES)
    _close_all()
    return n


def worker_identity(hold: float = 0.0) -> dict:
    """Where a job ran: host, process id and, on Ray, the node's id (a job function for
    checks); `hold`: seconds to keep the worker busy first (so that jobs spread out)."""
    import socket
    import time
    time.sleep(hold)
    node = None
    try:
        import ray
        if ray.is_initialized():
            node = ray.get_runtime_context().get_node_id()
    except ImportError:
        pass
    return {"host": socket.gethostname(), "pid": os.getpid(), "ray_node": node}


def call_job(fn: Callable, job: Any, index: int) -> Done:
    """`fn(job)` as a Done (runs in the worker)."""
    try:
        return Done(index, fn(job))
    except Exception as e:
        return Done(index, error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())


PARENT_WATCH_SECONDS = 0.5  # how often a worker without PR_SET_PDEATHSIG looks for its parent
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def init_worker(parent: int | None = None) -> None:
    """A local worker: in a process group of its own (a terminal's Ctrl-C goes to the parent
    only), and ended when its parent `parent` (a pid) ends."""
    try:
        os.setpgrp()
    except (AttributeError, OSError):
        pass
    if parent is not None:
        die_with_parent(parent)


def die_with_parent(parent: int) -> None:
    """End this process when the process `parent` ends (the module docstring says how)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent ended before the prctl call
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watch", daemon=True).start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_WATCH_SECONDS)
    os._exit(1)
