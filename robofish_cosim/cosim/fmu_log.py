"""An FMU's log messages, kept formatted with their arguments (FMI 2.0 section 2.1.5:
printf directives in the message, the values after it), through fmpy's native logger
proxy: "stopped at %g" with 0.5 is kept as "stopped at 0.5" (`claim_logger`).
"""
from __future__ import annotations

import ctypes
import itertools
import weakref

from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from .fmu_errors import FMI2_STATUS


class FMULog:
    """The FMU's logger callback: keeps the messages (no reference to the FMU object,
    so that an FMU nobody closes can still be collected)."""

    def __init__(self):
        self.messages: list[tuple[str, str, str]] = []

    def __call__(self, env, instance_name, status, category, message):
        self.messages.append((FMI2_STATUS[status] if 0 <= status < len(FMI2_STATUS) else str(status),
                              (category or b"").decode(errors="replace"),
                              (message or b"").decode(errors="replace")))
        if len(self.messages) > 1000:
            del self.messages[:500]


# FMI 2.0 section 2.1.5: an FMU's log message may hold printf directives for arguments
# that follow it; the importer's logger formats them.  A ctypes callback cannot read C
# varargs, so the message goes through fmpy's native proxy (fmpy.logging.addLoggerProxy),
# which formats it with vsnprintf and calls one Python logger per process: `_route`,
# which hands it to the `FMULog` of the instance it came from (its componentEnvironment,
# a key of `_ROUTES`).  fmpy's own simulate_fmu points that proxy at its logger; every
# FMU object and Master.step point it back (`claim_logger`).
try:
    from fmpy.logging import addLoggerProxy as _add_logger_proxy
except Exception:  # noqa: BLE001 - fmpy without its native logging library: messages unformatted
    _add_logger_proxy = None

_ROUTES: "weakref.WeakValueDictionary[int, FMULog]" = weakref.WeakValueDictionary()
_ROUTE_KEYS = itertools.count(1)


def _route(env, instance_name, status, category, message):
    log = _ROUTES.get(env or 0)
    if log is not None:
        log(env, instance_name, status, category, message)


_ROUTER = fmi2CallbackLoggerTYPE(_route)


def claim_logger() -> None:
    """Point fmpy's formatting proxy at `_route` (again, if fmpy's simulate_fmu took it)."""
    if _add_logger_proxy is not None:
        probe = fmi2CallbackFunctions()
        probe.logger = _ROUTER
        _add_logger_proxy(ctypes.byref(probe))


def logger_callbacks(log: "FMULog") -> fmi2CallbackFunctions:
    """Callbacks whose logger reaches `log` with each message formatted."""
    cb = fmi2CallbackFunctions()
    if _add_logger_proxy is None:
        cb.logger = fmi2CallbackLoggerTYPE(log)
        return cb
    key = next(_ROUTE_KEYS)
    _ROUTES[key] = log
    cb.componentEnvironment = key
    cb.logger = _ROUTER
    _add_logger_proxy(ctypes.byref(cb))  # cb.logger is now the proxy, which calls _route
    return cb
