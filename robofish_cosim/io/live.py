"""The live view of a run (`LiveView`): the trace's channels served to Foxglove / Lichtblick
over the Foxglove WebSocket protocol by foxglove-sdk's server, and the run paced to
wall-clock time (`Pacer`).

The server has a foxglove-sdk Context of its own; the trace writer (io/trace.py) creates
its channels in that context and opens its MCAP writer on it too, so that one `log` call
of a channel reaches both sinks: the file and the live view cannot differ by a byte.
A viewer that connects late gets the body and the current's arrow within a second of
simulated time (the scene repeats them, io/scene.py `repeat_every`; the trace has the
repeats too).  The channels of a run stay advertised after its end, until the next run
opens (`compare` swims four) or the server stops (after `hold` seconds): a viewer keeps
the last state.
The server listens on 127.0.0.1 unless another host is asked for, which is then said on
stderr.  Message times are simulation time (ns), as in the trace, and the server
publishes the simulated time as the viewer's clock (the protocol's "time" capability).
"""
from __future__ import annotations

import math
import sys
import time as _time
from typing import Callable

import foxglove
from foxglove.websocket import Capability

from ..errors import InputError

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
REALTIME_RANGE = (1e-3, 1e3)  # simulated seconds per wall-clock second accepted by --realtime
MAX_HOLD = 3600.0  # s, --live-hold
FLUSH_SECONDS = 0.1  # wall time between the writer's flushes when live (the view's update rate, 10 Hz)
PACE_SECONDS = 0.05  # simulated time between two pacing waits (the swim is stepped in pieces this long)
SLEEP_SLICE = 0.1  # s: the longest sleep between two looks at whether to stop waiting
MAX_LAG = 0.5  # s of wall time the pacing may fall behind before it stops trying to catch up
REPEAT_FRAMES = 20  # scene frames between repeats of /scene/body and /scene/current (1 s at 20 Hz)
BACKLOG = 65536  # messages queued per client before the oldest is dropped (foxglove-sdk's default: 1024)


def check_live_options(realtime: float | None, hold: float, port: int, host: str) -> None:
    """InputError (one line, naming the flag) unless the live-view flags are usable."""
    lo, hi = REALTIME_RANGE
    if realtime is not None and (not math.isfinite(realtime) or not lo <= realtime <= hi):
        raise InputError(f"--realtime {realtime!r}: expected a factor of simulated to wall-clock time "
                         f"in [{lo:g}, {hi:g}] (1 = real time)")
    if not math.isfinite(hold) or not 0 <= hold <= MAX_HOLD:
        raise InputError(f"--live-hold {hold!r}: expected seconds in [0, {MAX_HOLD:g}]")
    if not 0 <= port <= 65535:
        raise InputError(f"--live-port {port!r}: expected a TCP port in [0, 65535] (0: a free one)")
    if not host or any(c.isspace() for c in host):
        raise InputError(f"--live-host {host!r}: expected a host name or address, e.g. {DEFAULT_HOST}")


class Pacer:
    """Sleeps so that simulated time runs `factor` times as fast as wall-clock time from
    `start(t)` on.  A stretch that computes slower than that is not made up by a burst
    afterwards: the pacing never falls more than MAX_LAG behind."""

    def __init__(self, factor: float, clock: Callable[[], float] = _time.monotonic,
                 sleep: Callable[[float], None] = _time.sleep):
        self.factor, self._clock, self._sleep = float(factor), clock, sleep
        self._wall0 = self._t0 = 0.0

    def start(self, t: float) -> None:
        self._wall0, self._t0 = self._clock(), t

    def wait(self, t: float, stop: Callable[[], bool] = lambda: False) -> None:
        """Return when simulated time `t` is due on the wall clock, or soon after `stop()`
        turns true (a Ctrl-C: the wait is slept in slices of at most SLEEP_SLICE)."""
        now = self._clock()
        due = self._wall0 + (t - self._t0) / self.factor
        if now - due > MAX_LAG:
            self._wall0 += now - due - MAX_LAG
        while due > now and not stop():
            self._sleep(min(due - now, SLEEP_SLICE))
            now = self._clock()


class LiveView:
    """A foxglove-sdk WebSocket server on its own Context, for the runs of one command.

    Args:
        host, port: where to listen (port 0: a free one); the URL goes to stderr as
            "live view: ws://HOST:PORT".
        realtime: simulated seconds per wall-clock second (None: as fast as it computes).
        hold: seconds to keep serving the last state when the command ends.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, realtime: float | None = None,
                 hold: float = 0.0, stderr=None):
        check_live_options(realtime, hold, port, host)
        self.realtime, self.hold = realtime, hold
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="robofish", host=host, port=port, context=self.context,
                                                capabilities=[Capability.Time], message_backlog_size=BACKLOG)
        except Exception as e:  # (foxglove-sdk raises its own error type: e.g. the port is taken)
            raise InputError(f"--live-host {host} --live-port {port}: cannot listen there ({e}): expected a free "
                             "port on an address of this machine (--live-port 0 picks a free one)") from None
        self.url = f"ws://{'[' + host + ']' if ':' in host else host}:{self.server.port}"
        out = sys.stderr if stderr is None else stderr
        print(f"live view: {self.url}", file=out, flush=True)
        if host not in LOOPBACK_HOSTS:
            print(f"live view: listening on {host}, not only on this machine: anyone who reaches this port "
                  "sees the run", file=out, flush=True)
        self._retired: list[Callable[[], None]] = []
        self.closed = False

    def clock(self, ns: int) -> None:
        """The viewer's clock to simulated time `ns` (the writer's, before it hands over the rows
        up to then): a viewer stamps what it receives with it, so that its plots count
        simulated seconds, as with the file, and a new run's t = 0 restarts its view."""
        self.server.broadcast_time(int(ns))

    def pacer(self) -> Pacer | None:
        """A new run's pacing (None when not paced)."""
        return None if self.realtime is None else Pacer(self.realtime)

    def open_run(self) -> None:
        """A writer is about to create its channels: the last run's are closed (unadvertised) now."""
        while self._retired:
            self._retired.pop(0)()

    def retire(self, close_channels: Callable[[], None]) -> None:
        """A finished run's channels: kept advertised until the next run opens or the server stops."""
        self._retired.append(close_channels)

    def close(self, hold: bool = True) -> None:
        """Keep serving for `hold` seconds (if `hold`), then close the channels and stop the server."""
        if self.closed:
            return
        self.closed = True
        try:
            if hold and self.hold > 0:
                _time.sleep(self.hold)
        finally:
            try:
                self.open_run()
            finally:
                self.server.stop()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(hold=exc_type is None)


__all__ = ["LiveView", "Pacer", "check_live_options"]
