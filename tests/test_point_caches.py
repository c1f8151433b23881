"""What a sweep point reuses from the points before it (issue 24 item 3) never lets a changed
input through: the parsed [system] (scenario/system_table.py `parse_system`) is used again only
for the same input with every FMU file the version it was read from (an FMU file replaced by
another model is refused at the next point, a changed table or value is checked again), and a
reused system's start values (cosim/initialization.py) give the same state at every reset."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.paths import fmu_path
from robofish_cosim.scenario import ScenarioError, parse_scenario
from robofish_cosim.scenario import system_table
from robofish_cosim.task.command import CPGCommand


@pytest.fixture
def full_parses(monkeypatch):
    """How many times parse_system checked its input in full (its cache emptied first)."""
    system_table._PARSED.clear()
    seen = []
    real = system_table._parse_system

    def counting(*a, **k):
        seen.append(1)
        return real(*a, **k)
    monkeypatch.setattr(system_table, "_parse_system", counting)
    yield seen
    system_table._PARSED.clear()


def doc_with(pike, **more) -> dict:
    return {"name": "t", "duration": 3.0, "configuration": "paper", "fmus": {"pike": str(pike)}, **more}


def test_the_same_system_is_checked_once(full_parses, tmp_path):
    pike = shutil.copy(fmu_path("Pike"), tmp_path / "p.fmu")
    a = parse_scenario(doc_with(pike, cpg={"frequency": 1.0}), "a.toml")
    b = parse_scenario(doc_with(pike, cpg={"frequency": 1.5}), "b.toml")
    assert len(full_parses) == 1
    assert b.system == a.system and b.cpg.frequency == 1.5
    parse_scenario(doc_with(pike, system={"base": "pike_ncpg"}), "c.toml")  # another table: checked
    assert len(full_parses) == 2


def test_an_fmu_file_replaced_by_another_model_is_refused_at_the_next_point(full_parses, tmp_path):
    pike = tmp_path / "p.fmu"
    shutil.copy(fmu_path("Pike"), pike)
    parse_scenario(doc_with(pike), "a.toml")
    stamp = os.stat(pike).st_mtime_ns
    other = tmp_path / "other.fmu"
    shutil.copy(fmu_path("NCPG"), other)
    os.utime(other, ns=(stamp, stamp))  # the same mtime: the file's identity still differs
    os.replace(other, pike)
    with pytest.raises(ScenarioError, match=r"fmus\.pike = .*the Pike FMU"):
        parse_scenario(doc_with(pike), "b.toml")
    assert len(full_parses) == 2


def test_an_fmu_file_removed_after_a_point_is_refused(full_parses, tmp_path):
    pike = shutil.copy(fmu_path("Pike"), tmp_path / "p.fmu")
    parse_scenario(doc_with(pike), "a.toml")
    os.remove(pike)
    with pytest.raises(ScenarioError, match=r"fmus\.pike"):
        parse_scenario(doc_with(pike), "b.toml")


def test_bad_values_are_refused_after_a_cached_system(full_parses, tmp_path):
    pike = shutil.copy(fmu_path("Pike"), tmp_path / "p.fmu")
    parse_scenario(doc_with(pike), "a.toml")
    with pytest.raises(ScenarioError, match=r"cpg\.frequency"):
        parse_scenario(doc_with(pike, cpg={"frequency": -1.0}), "b.toml")
    with pytest.raises(ScenarioError, match=r"system\.bogus"):
        parse_scenario(doc_with(pike, system={"bogus": 1}), "c.toml")
    with pytest.raises(ScenarioError, match=r"parameters\.pike\.head_mass"):
        parse_scenario(doc_with(pike, parameters={"pike": {"head_mass": "heavy"}}), "d.toml")


def test_keys_tell_values_and_types_apart():
    f = system_table._frozen
    assert f({"a": 1}) != f({"a": 1.0}) != f({"a": True}) and f({"a": 0.0}) != f({"a": -0.0})
    assert f({"a": [1, "x"]}) == f({"a": [1, "x"]}) and f({"a": object()}) is None


def test_a_reused_system_starts_from_the_same_state_at_every_reset():
    with PikeSystem(0.01) as fish:
        m = fish.master
        first = m.signals.copy()
        fish.run(0.5, record=False)
        fish.reset()
        assert np.array_equal(m.signals, first)
        fish.reset(parameters={"pike": {"head_mass": 1.25}})
        fish.reset(parameters={})
        assert np.array_equal(m.signals, first)
        with pytest.raises(ValueError, match="head_mass"):  # a bad value is still checked
            fish.reset(parameters={"pike": {"head_mass": "heavy"}})
        fish.reset(CPGCommand(frequency=1.5), parameters={})  # the external inputs take each reset's values
        assert m.value("ncpg.frequency") == 1.5
        fish.reset(CPGCommand(), parameters={})
        assert m.value("ncpg.frequency") == CPGCommand().frequency and np.array_equal(m.signals, first)
