"""A run's output folder: no stale or mixed outputs, one run at a time, summary.json true
to what is on disk and to the trace's end record.  The killed run
(SIGKILL in a reused folder) is tests/test_trace.py."""
from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.experiments.single_run import controllers
from robofish_cosim.cli import main as cli
from robofish_cosim.paths import ROOT, SCENARIO_DIR
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.io.trace_reader import read_trace
from robofish_cosim.scenario import load_scenario

CALM = SCENARIO_DIR / "calm.toml"


def summary_of(out):
    return json.loads((out / "summary.json").read_text())


def consistent(out):
    """summary.json lists exactly the run's files on disk, and the trace ends with its status."""
    s = summary_of(out)
    on_disk = {p.name for p in out.iterdir() if p.is_file() and not p.name.startswith(".")} - {"summary.json"}
    assert set(s["files"]) == on_disk, (s["files"], on_disk)
    trace = [f for f in s["files"] if f.startswith("trace.mcap")]
    if trace:
        assert read_trace(out / trace[0]).metadata["run_end"]["status"] == s["status"]
    return s


def test_a_rerun_leaves_nothing_of_the_run_before(tmp_path):
    run_scenario(CALM, tmp_path, duration=1.0)
    first = (tmp_path / "trace.mcap").read_bytes()
    assert cli(["run", str(CALM), "--out", str(tmp_path), "--duration", "0.5", "--no-trace", "--quiet"]) == 0
    s = consistent(tmp_path)
    assert s["status"] == "complete" and set(s["files"]) == {"trajectory.png", "signals.png"}
    assert not (tmp_path / "trace.mcap").exists()  # the first run's trace is not left beside the second's summary
    assert (tmp_path / "previous" / "trace.mcap").read_bytes() == first
    assert summary_of(tmp_path / "previous")["simulated_time"] == pytest.approx(1.0)


def test_the_summary_says_running_while_the_run_runs(tmp_path, monkeypatch):
    seen = []

    class Peek(controllers.FixedController):
        def act(self, system, period):
            seen.append(summary_of(tmp_path)["status"])

    monkeypatch.setitem(controllers.CONTROLLERS, "fixed", Peek)
    run_scenario(CALM, tmp_path, duration=2.0, plots=False)
    assert seen and set(seen) == {"running"}
    assert consistent(tmp_path)["status"] == "complete"


def test_a_second_run_into_a_busy_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "robofish_cosim.cli", "run", str(CALM), "--out", str(out),
                             "--duration", "10000", "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not (out / "trace.mcap.part").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != "trace.mcap.part"}
        assert cli(["run", str(CALM), "--out", str(out), "--duration", "1", "--quiet"]) == 2
        printed = capsys.readouterr().err
        assert f"robofish run: --out {out}: the folder is in use by another run (pid {proc.pid})" in printed
        assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != "trace.mcap.part"} == before
        assert summary_of(out)["status"] == "running"
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
    assert consistent(out)["status"] == "interrupted"


def test_a_full_disk_when_the_summary_is_written(tmp_path, capsys, monkeypatch):
    """ENOSPC half-way through summary.json: no 0-byte or half summary, the earlier run's
    outputs kept in previous/, one line and status 2, the trace's end record says failed."""
    from robofish_cosim import outputs
    run_scenario(CALM, tmp_path, duration=0.5)
    earlier = (tmp_path / "summary.json").read_bytes()
    real = outputs._write_and_sync

    def full(f, data):
        if ".summary.json." in f.name and b'"running"' not in data:
            f.write(data[:len(data) // 2])
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(f, data)
    monkeypatch.setattr(outputs, "_write_and_sync", full)
    assert cli(["run", str(CALM), "--out", str(tmp_path), "--duration", "1", "--quiet"]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == \
        f"robofish run: {tmp_path / 'summary.json'}: No space left on device"
    s = summary_of(tmp_path)  # whole JSON: the one written at the start
    assert s["status"] == "running"
    assert (tmp_path / "previous" / "summary.json").read_bytes() == earlier
    assert not list(tmp_path.glob(".*.tmp"))
    end = read_trace(tmp_path / "trace.mcap").metadata["run_end"]
    assert end["status"] == "failed" and "summary.json" in end["error"]


def test_failed_plots_are_in_the_status(tmp_path, capsys, monkeypatch):
    from robofish_cosim import outputs
    real = outputs.save_figure

    def save_figure(fig, path, **kw):
        if Path(path).name == "signals.png":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(fig, path, **kw)
    monkeypatch.setattr(outputs, "save_figure", save_figure)
    assert cli(["run", str(CALM), "--out", str(tmp_path), "--duration", "1", "--quiet"]) == 2
    assert f"{tmp_path / 'signals.png'}: No space left on device" in capsys.readouterr().err
    s = consistent(tmp_path)
    assert s["status"] == "failed" and s["error"].startswith("writing the plots: OSError")
    assert set(s["files"]) == {"trace.mcap", "trajectory.png"}


def test_ctrl_c_while_plotting(tmp_path, capsys, monkeypatch):
    from robofish_cosim.figures import run_plots

    def interrupted(*a, **k):
        signal.raise_signal(signal.SIGINT)  # as if Ctrl-C were pressed now
        time.sleep(0.01)
        pytest.fail("Ctrl-C during the plots did not stop them")
    monkeypatch.setattr(run_plots, "write_run_plots", interrupted)
    try:
        rc = cli(["run", str(CALM), "--out", str(tmp_path), "--duration", "1", "--quiet"])
    except KeyboardInterrupt:  # (not to pytest: that would end the session)
        pytest.fail("KeyboardInterrupt came out of the command")
    assert rc == 130
    assert capsys.readouterr().err.startswith(f"robofish run: interrupted; {tmp_path / 'summary.json'} (interrupted)")
    s = consistent(tmp_path)
    assert s["status"] == "interrupted" and s["files"] == ["trace.mcap"]
    assert s["simulated_time"] == pytest.approx(1.0)


def test_ctrl_c_twice(tmp_path, monkeypatch):
    """The first Ctrl-C during the swim, the second while the trace is being closed: the
    outputs are still written, and the summary and the trace's end record agree."""
    from robofish_cosim.io import trace as trace_mod

    class CtrlC(controllers.FixedController):
        def act(self, system, period):
            if system.time > 0.95:
                signal.raise_signal(signal.SIGINT)
    real_close = trace_mod.TraceWriter.close

    def close(self, *a, **k):
        signal.raise_signal(signal.SIGINT)
        return real_close(self, *a, **k)
    monkeypatch.setitem(controllers.CONTROLLERS, "fixed", CtrlC)
    monkeypatch.setattr(trace_mod.TraceWriter, "close", close)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(CALM, tmp_path, duration=5.0)
    s = consistent(tmp_path)
    assert s["status"] == "interrupted" and s["simulated_time"] == pytest.approx(1.0)
    assert set(s["files"]) == {"trace.mcap", "trajectory.png", "signals.png"}
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_ctrl_c_while_the_fmus_load(tmp_path, capsys, monkeypatch):
    from robofish_cosim.experiments.single_run import run
    real = run.PikeSystem

    def slow_start(*a, **k):
        system = real(*a, **k)
        signal.raise_signal(signal.SIGINT)
        return system
    monkeypatch.setattr(run, "PikeSystem", slow_start)
    out = tmp_path / "out"
    try:
        rc = cli(["run", str(CALM), "--out", str(out), "--duration", "1", "--quiet"])
    except KeyboardInterrupt:
        pytest.fail("KeyboardInterrupt came out of the command")
    assert rc == 130 and capsys.readouterr().err.strip() == "robofish run: interrupted"
    assert not out.exists()


def test_the_calm_swim_is_unchanged(tmp_path):
    """The outputs' plumbing does not touch the numbers: the same signals as a bare PikeSystem."""
    from robofish_cosim.cosim.fish import PikeSystem
    run_scenario(CALM, tmp_path, duration=2.0, plots=False)
    head = read_trace(tmp_path / "trace.mcap").table("/head/state")
    with PikeSystem(**load_scenario(CALM).system_arguments()) as fish:
        swim = fish.run(2.0)
    assert np.array_equal(head["u"][1:], swim.u) and np.array_equal(head["v"][1:], swim.v)


@pytest.fixture
def small_disk(tmp_path):
    """A 200 kB tmpfs (root only; skipped where mount is refused)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_run_into_a_full_disk_says_so_and_leaves_a_readable_trace(small_disk, capsys):
    """200 kB: the trace fills the disk.  summary.json says failed (from the space the folder
    held back), no process holds the folder, and the .part reads as a truncated trace with
    its channels and the first step."""
    from robofish_cosim.io.trace_reader import read_trace
    from robofish_cosim.outputs import holder
    out = small_disk / "run"
    assert cli(["run", str(CALM), "--out", str(out), "--duration", "30", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err == f"robofish run: {out / 'trace.mcap.part'}: No space left on device\n"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "No space left on device" in s["error"]
    assert s["files"][0] == "trace.mcap.part" and not (out / "trace.mcap").exists()
    assert holder(out) is None and not (out / ".robofish.reserve").exists()
    tr = read_trace(out / "trace.mcap.part")
    assert not tr.complete and tr.table("/joints")["t"][0] == 0.0 and "/tf" in tr.topics()


def test_running_is_true_only_while_a_process_holds_the_folder(tmp_path):
    from robofish_cosim.outputs import OutputFolder, holder
    out = tmp_path / "o"
    assert holder(out) is None
    with OutputFolder(out):
        assert holder(out) == os.getpid()
        child = subprocess.run([sys.executable, "-c", "import sys; from robofish_cosim.outputs import holder; "
                                f"print(holder(sys.argv[1]))", str(out)], capture_output=True, text=True, cwd=ROOT)
        assert child.stdout.strip() == str(os.getpid())  # another process sees the holder's pid
    assert holder(out) is None  # the lock file stays, unheld: a "running" summary here is a dead run
    assert (out / ".robofish.lock").exists()
