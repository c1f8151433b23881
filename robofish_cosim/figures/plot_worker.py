"""A run's plots drawn in a process of their own, started before the run (`prestart`), so that
matplotlib's import and its first drawing (together about as long as a short run's plots)
overlap the command's start-up and the simulation on the machine's other core.

    prestart()                  # early: spawns `python -m robofish_cosim.figures.plot_worker`,
                                # which imports matplotlib and draws a warm-up figure
    ...                         # parse the scenario, build the FMUs, swim
    paths = draw_all([(write_trajectory_plot, args), (write_signals_plot, args)])

`draw_all` runs the calls in the prestarted worker, side by side (the worker forks one child
per call after the first, each starting from the warmed-up matplotlib), and returns their
results in order (the first call's exception, in order, is raised again here); or it runs them
here, one after the other: with no worker waiting, one that died, a function the worker cannot
import by its name (a test's stand-in), or `ROBOFISH_PLOT_WORKER=0` in the environment.  The
files are the same either way (each written atomically by the function itself), so a caller
lists what is on disk after `draw_all` returns.  A worker is used once and ends; `discard` ends
one not used.

The worker ignores Ctrl-C (its parent owns the terminal's interrupt: a Ctrl-C while the parent
waits stops the worker and its children, whose half-written files are removed as the
functions' own atomic writes remove them on an error) and ends at the end of its standard
input, so it cannot outlive a parent that died before sending it a job."""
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
        self.proc = subprocess.Popen([sys.executable, "-m", __name__], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, close_fds=True, bufsize=0)

    def call_all(self, calls: list[tuple]) -> list[tuple[bool, object] | None]:
        """Each (fn, args[, kwargs]) of `calls` run in the worker: per call (True, result),
        (False, exception) or None (its process ended before it answered).
        ChildProcessError when the job could not be sent or the worker answered nothing."""
        try:
            try:
                job = pickle.dumps([(c[0].__module__, c[0].__qualname__, *c[1:]) for c in calls],
                                   pickle.HIGHEST_PROTOCOL)
            except Exception as e:  # noqa: BLE001  (an argument that does not pickle: drawn here)
                raise ChildProcessError(f"the plot job does not pickle ({type(e).__name__}: {e})") from e
            try:
                view = memoryview(job)
                while view:  # (read at once by the worker's reader thread; a raw write may be partial)
                    view = view[self.proc.stdin.write(view):]
                self.proc.stdin.close()
                answer = self._answer()
                self._ending = True  # (it has answered: let it end by itself)
                return pickle.loads(answer)
            except (OSError, EOFError, pickle.UnpicklingError) as e:
                raise ChildProcessError(f"the plot worker ended before it answered ({type(e).__name__})") from e
        finally:
            self.close()

    def _answer(self) -> bytes:
        """The worker's whole answer, waited for in slices of 0.1 s, so that a Ctrl-C is
        seen at once even when the signal reaches another thread of this process."""
        return _read_all(self.proc.stdout.fileno(), 0.1)

    def close(self) -> None:
        """End the worker (SIGTERM, which it turns into an exception that removes a file it
        was writing and ends its children; SIGKILL if it is still there after two seconds) and
        reap it; one that has answered ends by itself and is reaped by `discard`."""
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        if self._ending and self.proc.poll() is None:  # (reaped by `discard`, not waited for here)
            _ended.append(self)
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.proc.wait()


def prestart() -> bool:
    """Start this process's plot worker unless one is waiting or matplotlib is already
    imported here (then drawing here costs no import) or `ROBOFISH_PLOT_WORKER=0`; False
    when none is waiting."""
    if _waiting or "matplotlib.pyplot" in sys.modules or os.environ.get("ROBOFISH_PLOT_WORKER") == "0":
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
        if outcome is None:  # here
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


def _read_all(fd: int, slice_seconds: float | None = None) -> bytes:
    chunks = []
    while True:
        if slice_seconds is None or select.select([fd], [], [], slice_seconds)[0]:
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
        try:
            pickle.dumps(e)
            return False, e
        except Exception:  # noqa: BLE001
            return False, RuntimeError(f"{type(e).__name__}: {e}")


def _side_by_side(calls: list[tuple]) -> list:
    """Each call's outcome, calls[1:] each in a forked child, calls[0] here; the children
    are ended (SIGTERM) and reaped whatever happens here."""
    if not hasattr(os, "fork"):  # (one after the other)
        return [_outcome(call) for call in calls]
    children = []
    try:
        for call in calls[1:]:
            r, w = os.pipe()
            pid = os.fork()
            if pid == 0:  # the child: one call, its outcome on the pipe, and out
                status = 1
                try:
                    os.close(r)
                    with os.fdopen(w, "wb") as f:
                        f.write(pickle.dumps(_outcome(call), pickle.HIGHEST_PROTOCOL))
                    status = 0
                finally:
                    os._exit(status)
            os.close(w)
            children.append((pid, r))
        outcomes = [_outcome(calls[0])]
        for pid, r in children:
            data = _read_all(r)
            outcomes.append(pickle.loads(data) if data else None)
        return outcomes
    finally:
        for pid, r in children:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            os.waitpid(pid, 0)
            os.close(r)


def _serve() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop)
    answer = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # a print in a plot goes to stderr, not into the answer
    job: list[bytes] = []
    reader = threading.Thread(target=lambda: job.append(sys.stdin.buffer.read()), daemon=True)
    reader.start()  # the parent's job read while matplotlib imports: its write never waits for that
    _warm_up()
    reader.join()
    if not job[0]:  # (discarded)
        return 0
    outcomes = _side_by_side(pickle.loads(job[0]))
    answer.write(pickle.dumps(outcomes, pickle.HIGHEST_PROTOCOL))
    answer.close()
    sys.stderr.flush()
    os._exit(0)  # (nothing left to tear down: the parent does not wait for matplotlib's)


if __name__ == "__main__":
    sys.exit(_serve())
