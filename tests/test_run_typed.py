"""A scenario run with another FMU coupled in (issue 13, point 5): its signals of every
type in the trace's /fmu/values with their FMI types, and an fmi2Discard from its doStep a
clean end of the run ("stopped", the time and the FMU in summary.json and the trace)."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.io.channels import VALUES_TOPIC
from robofish_cosim.io.trace_reader import read_trace
from robofish_cosim.io.trace_text import to_csv
from robofish_cosim.scenario import parse_scenario
from testfmus import typed_fmu


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    return typed_fmu(tmp_path_factory.mktemp("typed"))


def _scenario(tmp_path, typed, discard_at: float | None):
    data = {"name": "typed", "duration": 1.0, "system": {"fmu": [{"name": "typed", "path": str(typed)}],
                                                         "connection": [{"from": "pike.u", "to": "typed.r_in"}]}}
    if discard_at is not None:
        data["parameters"] = {"typed": {"discard_at": discard_at}}
    return parse_scenario(data, str(tmp_path / "typed.toml"), tmp_path)


def test_an_fmu_that_discards_stops_the_run_cleanly(tmp_path, typed):
    res = run_scenario(_scenario(tmp_path, typed, 0.505), tmp_path / "out", plots=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert res.status == summary["status"] == "stopped"
    end = summary["end"]
    assert (end["fmu"], end["status"], end["terminated"]) == ("typed", "fmi2Discard", True)
    assert end["time"] == pytest.approx(0.5) and end["last_successful_time"] == pytest.approx(0.505)
    assert summary["simulated_time"] == pytest.approx(0.5) and summary["steps"] == 50  # 10 ms steps
    tr = read_trace(tmp_path / "out" / "trace.mcap")
    assert tr.complete and tr.metadata["run_end"]["status"] == "stopped"
    assert tr.table("/head/state")["t"][-1] == pytest.approx(0.5)


def test_the_trace_carries_every_type_of_another_fmu(tmp_path, typed):
    res = run_scenario(_scenario(tmp_path, typed, None), tmp_path / "out", plots=False, duration=0.2)
    assert res.status == "complete" and "end" not in res.summary
    path = tmp_path / "out" / "trace.mcap"
    tab = read_trace(path).table(VALUES_TOPIC)
    n = len(tab["t"])
    assert n == 21  # t0 and 20 steps
    assert tab["typed.count"].dtype == np.int64 and tab["typed.count"].tolist() == list(range(n))
    assert tab["typed.odd"].dtype == bool and tab["typed.odd"].tolist() == [k % 2 == 1 for k in range(n)]
    assert tab["typed.s_echo"].tolist() == [f"typed::{k}" for k in range(n)]
    assert tab["typed.e_echo"].tolist() == [2] * n
    u = read_trace(path).table("/head/state")["u"]
    assert tab["typed.r_sum"][1:] == pytest.approx(0.01 * np.cumsum(u[1:]), rel=1e-12, abs=1e-15)
    assert "ncpg.theta[1]" not in tab  # the fish's own Real signals stay on their channels
    csv = io.StringIO()
    to_csv(path, VALUES_TOPIC, csv)
    header, first, second = csv.getvalue().splitlines()[:3]
    row = dict(zip(header.split(","), second.split(",")))
    assert (row["typed.count"], row["typed.odd"], row["typed.s_echo"]) == ("1", "True", "typed::1")


def test_a_scenario_connects_typed_variables_and_names_a_type_mismatch(tmp_path, typed):
    from robofish_cosim.cosim.fish import PikeSystem
    from robofish_cosim.scenario import ScenarioError
    fmus = [{"name": "t1", "path": str(typed)}, {"name": "t2", "path": str(typed)}]
    conns = [{"from": "t1.s_echo", "to": "t2.s_in"}, {"from": "t1.count", "to": "t2.i_in"},
             {"from": "t1.e_echo", "to": "t2.e_in"}, {"from": "t1.odd", "to": "t2.r_in"}]
    sc = parse_scenario({"name": "s", "duration": 0.1, "system": {"fmu": fmus, "connection": conns}},
                        str(tmp_path / "s.toml"), tmp_path)
    with PikeSystem(**sc.system_arguments()) as fish:
        swim = fish.run(0.05)
        m = fish.master
        assert m.value("t2.s_echo") == "typed:typed::5:5" and m.value("t2.i_echo") == 5 + 5
        assert m.value("t2.e_echo") == 3  # t1: off -> slow, t2: slow -> fast
        # a Boolean into a Real input: t1.odd after steps 1..5 is 1, 0, 1, 0, 1
        assert swim.signal("t2.r_sum")[-1] == pytest.approx(0.01 * 3)
    bad = [{"from": "t1.s_echo", "to": "t2.r_in"}]
    with pytest.raises(ScenarioError, match=r"system.connection\[0\].to = 't2.r_in'.*an input that t1.s_echo "
                                            r"\(String\) can feed: of type String"):
        parse_scenario({"name": "s", "duration": 0.1, "system": {"fmu": fmus, "connection": bad}},
                       str(tmp_path / "s.toml"), tmp_path)


def test_a_scenario_sets_string_parameters_and_checks_them(tmp_path, typed):
    from robofish_cosim.cosim.fish import PikeSystem
    from robofish_cosim.scenario import ScenarioError
    system = {"fmu": [{"name": "typed", "path": str(typed)}]}
    sc = parse_scenario({"name": "s", "duration": 0.1, "system": system, "parameters": {"typed": {"label": "L"}}},
                        str(tmp_path / "s.toml"), tmp_path)
    with PikeSystem(**sc.system_arguments()) as fish:
        fish.run(0.02)
        assert fish.master.value("typed.s_echo") == "L::2"
    with pytest.raises(ScenarioError, match=r"parameters.typed.label = 3: expected a string"):
        parse_scenario({"name": "s", "duration": 0.1, "system": system, "parameters": {"typed": {"label": 3}}},
                       str(tmp_path / "s.toml"), tmp_path)
