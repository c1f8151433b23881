"""What `PikeNCPGEnv.reset(options=...)` takes (`RESET_OPTIONS`), checked (`reset_settings`)."""
from __future__ import annotations

from typing import Mapping

import numpy as np

#: The keys `reset(options=...)` knows, and what they take.
RESET_OPTIONS = {"to": "'best' or 'initial'", "rest_seconds": "seconds of rest before the episode (protocol 'robot')"}


def reset_settings(options, reset_to: str, rest_seconds: float, protocol: str) -> tuple[str, float]:
    """(to, rest_seconds) of a reset's `options` over the env's defaults; TypeError or
    ValueError naming the key, the value and what it takes."""
    if options is not None and not isinstance(options, Mapping):
        raise TypeError(f"reset(options = {options!r}): expected a dict (or None) with the known keys: "
                        + ", ".join(f"{k!r} ({v})" for k, v in RESET_OPTIONS.items())
                        + ", e.g. options={'to': 'initial'}")
    unknown = [k for k in (options or {}) if k not in RESET_OPTIONS]
    if unknown:
        raise ValueError(f"reset options: unknown key{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(repr(k) for k in unknown)} (known keys: "
                         + ", ".join(f"{k!r} ({v})" for k, v in RESET_OPTIONS.items()) + ")")
    to = (options or {}).get("to", reset_to)
    if to not in ("best", "initial"):
        raise ValueError(f"reset options['to'] = {to!r}: expected 'best' or 'initial'")
    rest = (options or {}).get("rest_seconds", rest_seconds)
    if isinstance(rest, bool) or not isinstance(rest, (int, float)) or not rest >= 0 or not np.isfinite(rest):
        raise ValueError(f"reset options['rest_seconds'] = {rest!r}: expected a finite number of seconds >= 0")
    if rest > 0 and protocol == "paper":
        raise ValueError(f"reset options['rest_seconds'] = {rest!r} with protocol 'paper': a rest needs the "
                         "'robot' protocol")
    return to, rest
