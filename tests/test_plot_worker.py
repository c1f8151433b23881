"""The run's plots drawn in a prestarted worker process (figures/plot_worker.py): the same
pixels as drawn in the command's own process, errors raised in the parent as they would be
there, a dead worker or an unimportable function drawn here, Ctrl-C while it draws stops it
without a half-written file, and `robofish run` and `sweep` leave matplotlib out of their own
process.  (tests/conftest.py has every other test draw in its own process.)"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from robofish_cosim.figures import plot_worker
from robofish_cosim.figures.phase_marks import phase_marks
from robofish_cosim.figures.run_plots import write_run_plots
from robofish_cosim.paths import ROOT, SCENARIO_DIR

HERE = Path(__file__).resolve().parent


def _signals(n: int = 600) -> tuple[np.ndarray, dict]:
    """A servo run's signals (with the command beside the joint angles) over 3 s."""
    t = np.linspace(0.0, 3.0, n)
    sig = {k: np.sin(t * (i + 1)) * 0.1 for i, k in enumerate(
        ("x", "y", "com_x", "com_y", "u", "v", "power", "current_x", "current_y"))}
    sig["x"] = 0.4 * t
    sig["theta"] = 0.3 * np.sin(np.outer(t, [6.0, 6.3, 6.6, 6.9]))
    sig["command"] = 0.9 * sig["theta"]
    for k in ("saturation", "thermal_load", "electrical_power"):
        sig[k] = np.abs(np.cos(np.outer(t, [1.0, 2.0, 3.0, 4.0])))
    return t, sig


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"))


@pytest.fixture
def jobs_importable(monkeypatch):
    """A worker started in this test finds tests/plot_jobs.py."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    sys.path.insert(0, str(HERE))
    yield
    sys.path.remove(str(HERE))


@pytest.fixture
def waiting(monkeypatch):
    """This process's waiting worker list, emptied after the test."""
    monkeypatch.setattr(plot_worker, "_waiting", [])
    yield plot_worker._waiting
    plot_worker.discard()


def test_the_worker_draws_the_pixels_drawn_here(tmp_path, waiting):
    t, sig = _signals()
    marks = phase_marks({"disturbances": [{"type": "uniform", "start": 1.0, "end": 2.0, "ramp": 0.2, "speed": 0.1,
                                           "direction_deg": 90.0}]})
    (tmp_path / "here").mkdir()
    (tmp_path / "there").mkdir()
    here = write_run_plots(tmp_path / "here", t, sig, "calm", [0.5], marks=marks)
    waiting.append(worker := plot_worker.PlotWorker())
    there = write_run_plots(tmp_path / "there", t, sig, "calm", [0.5], marks=marks)  # (side by side in it)
    plot_worker.discard()
    assert waiting == [] and worker.proc.returncode == 0  # used once, ended by itself, reaped
    assert [p.name for p in there] == [p.name for p in here] == ["trajectory.png", "signals.png"]
    assert all(p.parent == tmp_path / "there" for p in there)
    for a, b in zip(here, there):
        assert np.array_equal(_pixels(a), _pixels(b)), a.name


def test_the_workers_errors_are_raised_here_as_here(tmp_path, jobs_importable):
    """The first call that raises ends the job (the next is not run, as here); its exception
    comes back with the worker's traceback as a note; one that does not unpickle comes back as
    its text."""
    import plot_jobs
    t, sig = _signals(50)
    blocked = tmp_path / "a file"
    blocked.write_text("not a folder\n")
    with pytest.raises(OSError) as here:
        write_run_plots(blocked, t, sig, "calm")
    (ok, there), second = plot_worker.PlotWorker().call_all([(write_run_plots, (blocked, t, sig, "calm")),
                                                             (plot_jobs.process_id, ())])
    assert not ok and (type(there), there.errno) == (type(here.value), here.value.errno) and second is None
    assert str(blocked) in str(there) and str(blocked) in str(here.value)
    assert "raised in the plot worker" in there.__notes__[-1] and "write_signals_plot" not in there.__notes__[-1]
    (ok, odd), = plot_worker.PlotWorker().call_all([(plot_jobs.fail_oddly, ("x.png",))])
    assert not ok and type(odd) is RuntimeError and str(odd) == "OddError: x.png: refused"
    assert "fail_oddly" in odd.__notes__[-1]
    with pytest.raises(FileNotFoundError, match="y.png"):
        plot_worker.draw_all([(plot_jobs.fail_plainly, ("y.png",))])  # (no worker waiting: here)


def test_a_dead_worker_or_a_stand_in_is_drawn_here(waiting, jobs_importable):
    import plot_jobs
    waiting.append(worker := plot_worker.PlotWorker())
    assert os.getsid(worker.proc.pid) == worker.proc.pid  # a session of its own: the terminal's Ctrl-C is ours
    first, second = plot_worker.draw_all([(plot_jobs.process_id, ()), (plot_jobs.process_id, ())])
    assert first == second != os.getpid()  # the worker's
    plot_worker.discard()
    assert waiting == [] and worker.proc.returncode == 0

    waiting.append(dead := plot_worker.PlotWorker())
    dead.proc.kill()
    dead.proc.wait()
    assert plot_worker.draw_all([(plot_jobs.process_id, ())]) == [os.getpid()]

    def stand_in():  # a test's replacement, not importable by its name: never sent
        return os.getpid()
    waiting.append(spare := plot_worker.PlotWorker())
    assert plot_worker.draw_all([(plot_jobs.process_id, ()), (stand_in, ())]) == [os.getpid()] * 2
    assert waiting == [spare]  # (left waiting for a job it can take)
    plot_worker.discard()
    assert waiting == [] and spare.proc.returncode == -signal.SIGKILL  # (never sent a job: holds no file)


def test_ctrl_c_while_the_worker_writes_leaves_no_half_file(tmp_path, jobs_importable):
    """Ctrl-C while the worker writes a file: it is stopped at once, its temporary file
    removed, nothing renamed into place, the next call not started."""
    import plot_jobs
    worker = plot_worker.PlotWorker()
    main = threading.get_ident()

    def press_ctrl_c_once_it_writes():
        deadline = time.monotonic() + 60
        while not list(tmp_path.iterdir()) and time.monotonic() < deadline:
            time.sleep(0.02)
        signal.pthread_kill(main, signal.SIGINT)  # Ctrl-C, to the thread that waits
    threading.Thread(target=press_ctrl_c_once_it_writes, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        worker.call_all([(plot_jobs.write_slowly, (str(tmp_path / "a.png"), 30.0)),
                         (plot_jobs.write_slowly, (str(tmp_path / "b.png"), 30.0))])
    assert time.monotonic() - t0 < 25  # stopped, not waited for
    assert worker.proc.returncode is not None
    assert list(tmp_path.iterdir()) == []


def test_robofish_run_draws_its_plots_in_the_worker(tmp_path):
    """The command's process never imports matplotlib (the worker draws), its summary lists
    the plots, and they are the pixels of the run drawn in the command's own process
    (the default, ROBOFISH_PLOT_WORKER=0 here)."""
    for in_worker in (True, False):
        out = tmp_path / ("worker" if in_worker else "here")
        script = ("import sys; from robofish_cosim.cli import main; "
                  f"rc = main(['run', {str(SCENARIO_DIR / 'calm.toml')!r}, '--duration', '1.5', '--quiet', "
                  f"'--no-trace', '--out', {str(out)!r}]); print(rc, 'matplotlib.pyplot' in sys.modules)")
        env = dict(os.environ, PYTHONPATH=str(ROOT), ROBOFISH_PLOT_WORKER="1" if in_worker else "0")
        res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
        assert res.stdout.split()[-2:] == ["0", "False" if in_worker else "True"], res.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "complete" and set(summary["files"]) == {"trajectory.png", "signals.png"}
    for name in summary["files"]:
        assert np.array_equal(_pixels(tmp_path / "here" / name), _pixels(tmp_path / "worker" / name)), name


def test_robofish_sweep_draws_its_plots_in_the_worker(tmp_path):
    """A sweep's plots too: drawn in the worker, the command's process without matplotlib."""
    (tmp_path / "s.toml").write_text(
        f'name = "s"\nscenario = {str(SCENARIO_DIR / "calm.toml")!r}\nmethod = "grid"\n[set]\nduration = 1.0\n'
        '[[axis]]\nkey = "cpg.frequency"\nrange = [0.8, 1.2]\nsteps = 3\n')
    out = tmp_path / "out"
    script = ("import sys; from robofish_cosim.cli import main; "
              f"rc = main(['sweep', {str(tmp_path / 's.toml')!r}, '--quiet', '--out', {str(out)!r}]); "
              "print(rc, 'matplotlib.pyplot' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT), ROBOFISH_PLOT_WORKER="1"))
    assert res.stdout.split()[-2:] == ["0", "False"], res.stderr
    state = json.loads((out / "sweep.json").read_text())
    plots = [f for f in state["files"] if f.endswith(".png")]
    assert plots and all((out / f).stat().st_size > 1000 for f in plots)
