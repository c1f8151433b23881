"""`robofish run`: outputs, summary contents, failures that keep what was computed."""
from __future__ import annotations

import errno
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.experiments.single_run import controllers
from robofish_cosim.cli import main as cli
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.io.trace_reader import read_trace


def test_run_writes_trace_summary_and_plots(tmp_path):
    assert cli(["run", str(SCENARIO_DIR / "head_on_current.toml"), "--out", str(tmp_path), "--duration", "14",
                "--quiet"]) == 0
    for f in ("trace.mcap", "summary.json", "trajectory.png", "signals.png"):
        assert (tmp_path / f).stat().st_size > 1000, f
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "complete" and s["comm_step"] == 0.01 and s["simulated_time"] == pytest.approx(14.0)
    before, after = s["phases"]
    assert before["end"] == 10.0 and after["label"] == "head-on step"
    for key in ("mean_forward_speed", "lateral_velocity_range", "mean_power", "cost_of_transport", "distance"):
        assert np.isfinite(before[key]) and np.isfinite(after[key]), key
    assert after["mean_forward_speed"] < before["mean_forward_speed"] - 0.05  # the current slows the fish
    assert before["cost_of_transport"] > 0
    tr = read_trace(tmp_path / "trace.mcap")
    assert tr.complete and len(tr.table("/head/state")["t"]) == 1401
    assert json.loads(tr.metadata["scenario"]["settings"])["name"] == "head_on_current"
    assert tr.table("/current")["current_x"][-1] == pytest.approx(-0.1)


def test_schedule_changes_are_applied_and_logged(tmp_path):
    res = run_scenario(SCENARIO_DIR / "fig5_sequence.toml", tmp_path, duration=8.0, plots=False)
    tr = read_trace(tmp_path / "trace.mcap")
    ev = tr.table("/controller")
    assert list(ev["source"]) == ["fixed", "schedule", "schedule"]
    assert ev["t"][1] == pytest.approx(4.0) and ev["command"][1]["frequency"] == 0.7
    cmd = tr.table("/cpg/command")
    assert cmd["frequency"][cmd["t"] < 4.0 - 1e-9].max() == 1.0 and cmd["frequency"][-1] == 0.7
    th = tr.table("/joints")["theta"]
    assert np.max(np.abs(np.diff(th, axis=0))) < 0.05  # no jump in any joint angle at the changes
    assert res.summary["phases"][1]["start"] == 4.0 and res.summary["phases"][2]["start"] == 7.0


def test_no_trace_option(tmp_path):
    assert cli(["run", str(SCENARIO_DIR / "calm.toml"), "--out", str(tmp_path), "--duration", "2", "--no-trace",
                "--quiet"]) == 0
    assert not (tmp_path / "trace.mcap").exists() and (tmp_path / "summary.json").exists()


def test_a_missing_agent_file_is_named_and_nothing_is_written(tmp_path, capsys):
    p = tmp_path / "agent.toml"
    p.write_text('name = "agent"\nduration = 5\n[controller]\ntype = "agent"\nagent = "no/such/agent.pt"\n')
    assert cli(["run", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    out = capsys.readouterr().err
    assert "agent.toml: controller.agent = 'no/such/agent.pt'" in out and str(tmp_path / "no/such/agent.pt") in out
    assert not (tmp_path / "o").exists()


def test_bad_scenario_is_reported_not_raised(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\nduration = 5\ncomm_step = "fast"\n')
    assert cli(["run", str(p), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    out = capsys.readouterr().err
    assert "bad.toml: comm_step = 'fast': expected a finite number" in out


def test_a_failing_run_keeps_its_trace_and_summary(tmp_path, monkeypatch):
    class Exploding(controllers.FixedController):
        def act(self, system, period):
            if system.time > 2.5:
                raise RuntimeError("controller exploded")

    monkeypatch.setitem(controllers.CONTROLLERS, "fixed", Exploding)
    with pytest.raises(RuntimeError, match="exploded"):
        run_scenario(SCENARIO_DIR / "calm.toml", tmp_path, duration=10.0, plots=False)
    tr = read_trace(tmp_path / "trace.mcap")
    assert tr.complete and tr.metadata["run_end"]["status"] == "failed"
    assert "controller exploded" in tr.metadata["run_end"]["error"]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and s["simulated_time"] == pytest.approx(3.0)
    assert tr.table("/head/state")["t"][-1] == pytest.approx(3.0)


def _extracted_fmus():
    tmp = Path(tempfile.gettempdir())
    return sorted(p.name for p in tmp.iterdir() if p.is_dir() and p.name.startswith("tmp"))


class _StartFails(controllers.FixedController):
    def start(self, system):
        raise RuntimeError("controller start failed")


@pytest.mark.parametrize("where", ["controller start", "trace open", "plots", "output folder", "interrupted"])
def test_a_failing_run_removes_the_extracted_fmus(tmp_path, monkeypatch, where):
    """fmpy extracts each FMU into a tmp* folder of the temp dir; a run closes its FMUs (and
    so removes those folders) on every path, also when it fails while starting up."""
    from robofish_cosim.experiments.single_run import run
    from robofish_cosim.figures import run_plots
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "temp"))  # a temp dir of our own: nobody else's files
    (tmp_path / "temp").mkdir()
    out = tmp_path / "out"
    expected: type[BaseException] = RuntimeError
    if where == "controller start":
        monkeypatch.setitem(controllers.CONTROLLERS, "fixed", _StartFails)
    elif where == "trace open":
        def no_space(*a, **k):
            raise OSError(errno.ENOSPC, "No space left on device", str(out / "trace.mcap.part"))
        monkeypatch.setattr(run, "TraceWriter", no_space)
        expected = OSError
    elif where == "plots":
        def broken(*a, **k):
            raise OSError(errno.ENOSPC, "No space left on device", str(out / "trajectory.png"))
        monkeypatch.setattr(run_plots, "write_run_plots", broken)
        expected = OSError
    elif where == "output folder":
        out.write_text("a file, not a folder\n")
        from robofish_cosim.errors import InputError
        expected = InputError
    else:
        class Interrupted(controllers.FixedController):
            def act(self, system, period):
                raise KeyboardInterrupt
        monkeypatch.setitem(controllers.CONTROLLERS, "fixed", Interrupted)
        expected = KeyboardInterrupt
    with pytest.raises(expected):
        run_scenario(SCENARIO_DIR / "calm.toml", out, duration=2.0)
    assert _extracted_fmus() == []
    if where != "output folder":
        s = json.loads((out / "summary.json").read_text())
        assert s["status"] == ("interrupted" if where == "interrupted" else "failed")


def test_fmu_warnings_go_into_the_summary_and_the_console(tmp_path, capsys, monkeypatch):
    """What the FMUs log with a status other than fmi2OK (e.g. the pike's logStatusWarning
    when the swim leaves the validated range) is copied into summary.json, deduplicated."""
    message = "u = 0.91 m/s is outside the range the model was validated for (0..0.6 m/s)"

    class Logs(controllers.FixedController):  # stands in for the FMU's logger callback
        def act(self, system, period):
            m = system.master
            m.fmus[m.names.index("pike")].messages += [("fmi2Warning", "logStatusWarning", message),
                                                       ("fmi2OK", "logAll", "step done")]
    monkeypatch.setitem(controllers.CONTROLLERS, "fixed", Logs)
    assert cli(["run", str(SCENARIO_DIR / "calm.toml"), "--out", str(tmp_path), "--duration", "3", "--no-trace",
                "--quiet"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["warnings"] == [{"source": "pike", "status": "fmi2Warning", "category": "logStatusWarning",
                              "message": message, "count": 3, "time": pytest.approx(2.0)}]
    assert f"warning: pike: {message} [logStatusWarning] (3 times)" in capsys.readouterr().out.splitlines()


def test_events_after_the_end_of_the_run_are_warned(tmp_path, capsys):
    assert cli(["run", str(SCENARIO_DIR / "actuator_fault.toml"), "--out", str(tmp_path), "--duration", "5",
                "--no-trace", "--quiet"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    (w,) = s["warnings"]
    assert w["source"] == "scenario" and w["category"] == "after_end"
    assert "disturbance[0] (joint 4 at 40 %) starts at 10 s, at or after the end of the run (5 s)" in w["message"]
    assert f"warning: scenario: {w['message']} [after_end]" in capsys.readouterr().out.splitlines()
    run_scenario(SCENARIO_DIR / "fig5_sequence.toml", tmp_path / "f", duration=8.0, plots=False,
                 trace=False)
    msgs = [w["message"] for w in json.loads((tmp_path / "f" / "summary.json").read_text())["warnings"]]
    assert [m.split(": ", 1)[1].split(" (")[0] for m in msgs] == ["cpg.schedule[2]", "cpg.schedule[3]"]
    assert "is at 10 s, at or after the end of the run (8 s)" in msgs[0]
