"""A run's plots drawn in a process of their own, started before the run (`prestart`), so that
matplotlib's import and its first drawing (together about as long as a short run's plots)
overlap the command's start-up and the simulation on another core.  Asked for with
`ROBOFISH_PLOT_WORKER=1`: on the project's 2-vCPU machines, whose two vCPUs slow each other,
it saved no wall time (BENCHMARKS.md, "Short runs", third pass), so commands draw in their own
process by default.

    prestart()                  # early: spawns `python -m robofish_cosim.figures.plot_worker`,
                                # which imports matplotlib and draws a warm-up figure
    ...                         # parse the scenario, build the FMUs, swim
    paths = draw_all([(write_trajectory_plot, args), (write_signals_plot, args)])

`draw_all` runs the calls in the prestarted worker, one after the other, and returns their
results in order; the first call that raises ends the job and its exception (with the worker's
traceback as a note) is raised here, as drawing here would raise it.  Or it runs them here:
with no worker waiting, one that died, an answer that does not unpickle, a function the worker
cannot import by its name (a test's stand-in), or without `ROBOFISH_PLOT_WORKER=1` in the
environment (and on a system without POSIX pipes and sessions).  The files are the same either way (each
written atomically by the function itself), so a caller lists what is on disk after `draw_all`
returns.  A worker is used once and ends; `discard` ends one not used.

The worker runs in a session of its own: the terminal's Ctrl-C reaches the command, not the
worker; a Ctrl-C while the command waits ends the worker (SIGTERM to its process group, which it
turns into an exception that removes a file it was writing, as the function's atomic write does
on an error; SIGKILL two seconds later), and it ends at the end of its standard input, so it
cannot outlive a command that died before sending it a job."""
from __future__ import annotations

import atexit
import importlib
import os
import pickle
import select
import signal
import subprocess
import sys
import threading
import traceback
from pathlib import Path

_PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder holding robofish_cosim
_waiting: list["PlotWorker"] = []  # the prestarted worker of this process (at most one)
_ended: list["PlotWorker"] = []  # workers that answered, ending by themselves, to be reaped


class PlotWorker:
    """A child process that imports matplotlib at once and then draws one job sent to it."""

    def __init__(self):
        self._ending = False
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(_PACKAGE_ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
        self.sent = False
        self.proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, close_fds=True, bufsize=0,
                                     start_new_session=True)

    def call_all(self, calls: list[tuple]) -> list[tuple[bool, object] | None]:
        """The calls (fn, args[, kwargs]) run in the worker one after the other: per call
        (True, result) or (False, exception), None for those after the first exception.
        ChildProcessError when the job could not be sent or no answer came back whole."""
        try:
            try:
                job = pickle.dumps([(c[0].__module__, c[0].__qualname__, *c[1:]) for c in calls],
                                   pickle.HIGHEST_PROTOCOL)
            except Exception as e:  # noqa: BLE001  (an argument that does not pickle: drawn here)
                raise ChildProcessError(f"the plot job does not pickle ({type(e).__name__}: {e})") from e
            try:
                self.sent = True
                view = memoryview(job)
                while view:  # (read at once by the worker's reader thread; a raw write may be partial)
                    view = view[self.proc.stdin.write(view):]
                self.proc.stdin.close()
                answer = self._answer()
                self._ending = True  # (it has answered: let it end by itself)
            except OSError as e:
                raise ChildProcessError(f"the plot worker ended before it answered ({type(e).__name__})") from e
            try:
                outcomes = pickle.loads(answer)
            except Exception as e:  # noqa: BLE001  (cut short, or a value that does not unpickle here)
                raise ChildProcessError(f"the plot worker's answer does not unpickle ({type(e).__name__})") from e
            return list(outcomes) + [None] * (len(calls) - len(outcomes))
        finally:
            self.close()

    def _answer(self) -> bytes:
        """The worker's whole answer, waited for in slices of 0.1 s, so that a Ctrl-C is
        seen at once even when the signal reaches another thread of this process."""
        return _read_all(self.proc.stdout.fileno(), 0.1)

    def close(self) -> None:
        """End the worker and reap it: one that was sent a job by SIGTERM (which it turns into
        an exception that removes a file it was writing) and SIGKILL two seconds later, one that
        was not (it holds no file) by SIGKILL at once; one that has answered ends by itself
        and is reaped by `discard`."""
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        if self._ending and self.proc.poll() is None:  # (reaped by `discard`, not waited for here)
            _ended.append(self)
            return
        interrupted = None
        for sig, wait in ((signal.SIGTERM, 2.0) if self.sent else (signal.SIGKILL, None), (signal.SIGKILL, None)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)  # (its session's group: whatever it started too)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                pass
            except KeyboardInterrupt as e:  # a second Ctrl-C: still ended and reaped, then raised
                interrupted = e
        while True:
            try:
                self.proc.wait()
                break
            except KeyboardInterrupt as e:
                interrupted = e
        if interrupted is not None:
            raise interrupted


def prestart() -> bool:
    """Start this process's plot worker unless one is waiting or matplotlib is already
    imported here (then drawing here costs no import), `ROBOFISH_PLOT_WORKER=1` is not in the
    environment or the system is not POSIX; False when none is waiting."""
    if _waiting or "matplotlib.pyplot" in sys.modules or os.environ.get("ROBOFISH_PLOT_WORKER") != "1" \
            or os.name != "posix":
        return bool(_waiting)
    try:
        _waiting.append(PlotWorker())
    except OSError:
        return False
    return True


def discard() -> None:
    """End the waiting worker, if any (the command ended without plots), and reap those that
    answered."""
    while _waiting:
        _waiting.pop().close()
    while _ended:
        worker = _ended.pop()
        worker._ending = False
        try:
            worker.proc.wait(2.0)
        except subprocess.TimeoutExpired:
            pass
        worker.close()


def draw_all(calls: list[tuple]) -> list:
    """The results of the calls (fn, args[, kwargs]), in the waiting worker side by side, or
    here (module docstring)."""
    outcomes: list = [None] * len(calls)
    if _waiting and all(_by_name(c[0]) is c[0] for c in calls):
        try:
            outcomes = _waiting.pop().call_all(calls)
        except ChildProcessError:
            pass  # (drawn here instead)
    results = []
    for call, outcome in zip(calls, outcomes):
        if outcome is None:  # here (one after the other, the first exception ending them, as in the worker)
            results.append(call[0](*call[1], **(call[2] if len(call) > 2 else {})))
        elif outcome[0]:
            results.append(outcome[1])
        else:
            raise outcome[1]
    return results


atexit.register(lambda: discard())  # (a process that prestarted and never drew or discarded)


def _by_name(fn):
    """What the worker finds under `fn`'s module and qualified name (None: nothing)."""
    try:
        return _resolve(fn.__module__, fn.__qualname__)
    except (AttributeError, ImportError, TypeError):
        return None


def _resolve(module: str, qualname: str):
    found = importlib.import_module(module)
    for part in qualname.split("."):
        found = getattr(found, part)
    return found


def _read_all(fd: int, slice_seconds: float) -> bytes:
    """All that comes from `fd` until its end, waited for in slices."""
    chunks = []
    while True:
        if select.select([fd], [], [], slice_seconds)[0]:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                return b"".join(chunks)
            chunks.append(chunk)


def _stop(signum, frame):
    raise SystemExit(128 + signum)


def _warm_up() -> None:
    """What the first figure of a process pays beyond later ones: matplotlib, the font and
    its glyph cache, a legend, Pillow's PNG writer."""
    import io

    from PIL import PngImagePlugin  # noqa: F401  (outputs.quick_png's)

    from . import pyplot
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0.0, 1.0], [0.0, 1.0], label="u (forward)")
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title("warm-up: 0123456789", fontsize=10, y=1.0)
    ax.set_xlabel("t (s)")
    fig.savefig(io.BytesIO(), format="rgba", dpi=120)
    plt.close(fig)


def _outcome(call: tuple) -> tuple[bool, object]:
    module, name, args, *kwargs = call
    try:
        return True, _resolve(module, name)(*args, **(kwargs[0] if kwargs else {}))
    except Exception as e:  # noqa: BLE001  (handed to the parent, which raises it)
        e.add_note("raised in the plot worker:\n" + "".join(traceback.format_exception(e)).rstrip())
        try:
            pickle.loads(pickle.dumps(e))  # (one that pickles but does not unpickle: its text instead)
            return False, e
        except Exception:  # noqa: BLE001
            stand_in = RuntimeError(f"{type(e).__name__}: {e}")
            stand_in.__notes__ = list(getattr(e, "__notes__", []))
            return False, stand_in


def _one_after_the_other(calls: list[tuple]) -> list[tuple[bool, object]]:
    """Each call's outcome until the first exception (included)."""
    outcomes = []
    for call in calls:
        outcomes.append(_outcome(call))
        if not outcomes[-1][0]:
            break
    return outcomes


def _serve() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop)
    status = 1
    try:
        answer = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
        os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # a print in a plot goes to stderr, not into the answer
        job: list[bytes] = []
        reader = threading.Thread(target=lambda: job.append(sys.stdin.buffer.read()), daemon=True)
        reader.start()  # the parent's job read while matplotlib imports: its write never waits for that
        _warm_up()
        reader.join()
        if job[0]:  # (empty: discarded)
            answer.write(pickle.dumps(_one_after_the_other(pickle.loads(job[0])), pickle.HIGHEST_PROTOCOL))
        answer.close()
        status = 0
    except Exception:  # noqa: BLE001  (no answer: the parent draws in its own process, and reports there)
        pass
    finally:
        sys.stderr.flush()
        os._exit(status)  # (nothing left to tear down: the parent does not wait for matplotlib's)


if __name__ == "__main__":
    _serve()
