"""Master edges of issue 22: an FMU's log message is formatted with its arguments (FMI 2.0
section 2.1.5) before it reaches summary.json, the console and RunEnd.message; a step
size changed after stepping is refused where an FMU cannot take it; run_until's rounding."""
from __future__ import annotations

import json

import pytest

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.master import Master
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.scenario import parse_scenario
from testfmus import typed_fmu


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("typed"))


@pytest.fixture(scope="module")
def fixed_step(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("fixed_step"), variable_step=False)


def test_a_discard_message_reaches_summary_json_formatted(tmp_path, typed):
    """typed logs "reached discard_at = %g s (100%% of the run): the model stopped at %g s"
    with the two numbers as arguments: summary.json's end message holds them, not %g."""
    data = {"name": "typed", "duration": 1.0, "parameters": {"typed": {"discard_at": 0.505}},
            "system": {"fmu": [{"name": "typed", "path": str(typed)}],
                       "connection": [{"from": "pike.u", "to": "typed.r_in"}]}}
    res = run_scenario(parse_scenario(data, str(tmp_path / "typed.toml"), tmp_path), tmp_path / "out", plots=False)
    message = json.loads((tmp_path / "out" / "summary.json").read_text())["end"]["message"]
    assert res.status == "stopped"
    assert "reached discard_at = 0.505 s (100% of the run): the model stopped at 0.505 s" in message, message
    assert "%" not in message.replace("100%", "")


def _single(path, step=0.1) -> Master:
    return Master({"a": FMU(path, "a")}, [], step)


def test_another_step_size_after_stepping_needs_variable_step_support(fixed_step, typed):
    with _single(fixed_step) as m:
        m.initialize()
        m.step_size = 0.05          # before any step: any step size
        m.step(2)
        with pytest.raises(MasterError, match=r"communication step 0.1 s after 0.05 s, but a \(typed.fmu\) declares "
                                              r"canHandleVariableCommunicationStepSize = false"):
            m.step_size = 0.1
        assert m.step_size == 0.05 and m.step(1) == 1 and m.time == pytest.approx(0.15)
        m.reset()                   # a new run: a new step
        m.step_size = 0.1
        m.step(1)
        assert m.time == pytest.approx(0.1)
    with _single(typed) as m:       # an FMU that can: the steps count on from the change
        m.initialize()
        m.step(2)
        m.step_size = 0.025
        m.step(4)
        assert m.time == pytest.approx(0.3) and m.fmus[0].get(["count"])["count"] == 6
        snap = m.snapshot()
        m.step_size = 0.2
        m.step(1)
        m.restore(snap)             # the step size and the time it counts from come back too
        assert m.step_size == 0.025 and m.time == pytest.approx(0.3)
        snap.free()


@pytest.mark.parametrize("t,steps", [(1.005, 101), (1.0, 100), (1.0 - 1e-12, 100), (1.0 + 1e-12, 100),
                                     (0.995, 100), (0.0, 0), (-1.0, 0)])
def test_run_until_stops_at_the_first_communication_point_at_or_after_t(typed, t, steps):
    with _single(typed, 0.01) as m:
        m.initialize()
        assert m.run_until(t) == steps
        assert m.step_index == steps


@pytest.mark.parametrize("duration,nearest", [(1.007, "1 s or 1.01 s"), (0.015, "0.01 s or 0.02 s"),
                                              (2.0000001, "2 s or 2.01 s")])
def test_a_duration_that_is_not_whole_steps_is_refused_with_the_nearest_valid_ones(tmp_path, duration, nearest):
    """A run is a whole number of communication steps: 1.007 s with 10 ms steps would end
    at 1.01 s; it is refused, in a scenario file and with --duration alike, saying which
    durations are valid.  Within 1e-9 of a step a duration is whole (1.0 / 0.01 is not 100)."""
    from robofish_cosim.errors import InputError
    from robofish_cosim.experiments.single_run.run import check_duration
    from robofish_cosim.scenario.checks import ScenarioError
    with pytest.raises(ScenarioError, match=rf"duration = {duration}: expected a whole number of communication "
                                            rf"steps of 0.01 s .*: {nearest}$"):
        parse_scenario({"name": "s", "duration": duration}, str(tmp_path / "s.toml"), tmp_path)
    with pytest.raises(InputError, match=rf"--duration {duration}: expected a whole number .*: {nearest}$"):
        check_duration(duration, 0.01)
    for whole in (1.0, 0.3, 60.0, 1.0 + 1e-13):
        assert check_duration(whole, 0.01) == whole
        assert parse_scenario({"name": "s", "duration": whole}, str(tmp_path / "s.toml"), tmp_path).duration == whole
