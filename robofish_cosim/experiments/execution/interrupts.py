"""Ctrl-C during a run, counted and raised only where the run can stop cleanly."""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class SigintGuard:
    """Ctrl-C during a run: counted; raised as KeyboardInterrupt only inside an
    `interruptible(n)` block once n of them have come.  A run stops at the end of the
    swimming period after the first one; stepping, the controller or the plots take a
    second (or one more) to be cut short; writing the outputs is never cut short.
    SIGTERM (`kill`, `timeout`) counts as two Ctrl-C at once: the run stops as soon as
    it can, closes its trace, writes its summary and removes its extracted FMUs.
    Installed in the main thread only (elsewhere a signal handler cannot be set)."""

    def __init__(self):
        self.count = 0
        self.threshold: int | None = None
        self._old: dict[int, object] = {}
        self._installed = False

    def install(self) -> "SigintGuard":
        if threading.current_thread() is threading.main_thread():
            self._old = {sig: signal.signal(sig, self._handler) for sig in (signal.SIGINT, signal.SIGTERM)}
            self._installed = True
        return self

    def __enter__(self) -> "SigintGuard":
        return self.install()

    def __exit__(self, *exc) -> None:
        self.uninstall()

    def uninstall(self) -> None:
        if self._installed:
            for sig, old in self._old.items():
                signal.signal(sig, old if old is not None else signal.SIG_DFL)
            self._installed = False

    def _handler(self, signum, frame) -> None:
        self.count += 2 if signum == signal.SIGTERM else 1
        if self.threshold is not None and self.count >= self.threshold:
            raise KeyboardInterrupt

    @contextmanager
    def interruptible(self, threshold: int):
        prev, self.threshold = self.threshold, threshold
        try:
            if self.count >= threshold:
                raise KeyboardInterrupt
            yield
        finally:
            self.threshold = prev
