"""Several systems stepped together (robofish_cosim/cosim/batch.py): the same rows as each
on its own; a failing system, a Ctrl-C and a failing thread leave every master counting
exactly the steps its FMUs took; only the project's FMUs step on several threads."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.cosim import batch
from robofish_cosim.cosim.batch import SwimRequest, project_fmus_only, run_requests
from robofish_cosim.cosim.fish import PikeSystem, recorded_swim
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.master import Master
from test_native_kernel import _flagcheck_variant, _fmus_agree_with_the_master


class _System:
    """What run_requests needs of a system: its master, and `run` for one on its own."""

    def __init__(self, master):
        self.master = master

    def run(self, steps, record=True):
        rows = np.empty((steps, len(self.master.signals)))
        k0 = self.master.step_index
        done = self.master.step(steps, record=rows)
        return recorded_swim(self.master, k0, rows[:done]) if record else None


def _systems(tmp_path, codes):
    out = []
    for n, code in enumerate(codes):
        path = _flagcheck_variant(tmp_path, f"v{n}", code)
        m = Master({"a": FMU(path, "a"), "b": FMU(path, "b")}, [("a.y", "b.u")], 0.001,
                   parameters={"a": {"u": 1.0 + n}}, kernel="native")
        m.initialize()
        out.append(_System(m))
    return out


@pytest.mark.parametrize("threads", [1, 2])
def test_together_equals_each_on_its_own(tmp_path, threads):
    alone = [s.run(300) for s in _systems(tmp_path / "a", ["", "", ""])]
    together = run_requests([SwimRequest(s, 300) for s in _systems(tmp_path / "b", ["", "", ""])], threads)
    for a, b in zip(alone, together):
        assert np.array_equal(a.rows, b.rows) and np.array_equal(a.t, b.t)


def test_a_failing_system_leaves_the_others_counted(tmp_path):
    systems = _systems(tmp_path, ["", "if (t >= 0.0095) return fmi2Error;", ""])
    with pytest.raises(FMUError, match="fmi2DoStep at t = 0.01 s returned fmi2Error"):
        run_requests([SwimRequest(s, 50) for s in systems], 2)
    assert [s.master.step_index for s in systems] == [50, 10, 50]
    assert _fmus_agree_with_the_master(systems[0].master) and _fmus_agree_with_the_master(systems[2].master)
    assert systems[1].master._inconsistent  # cut off, as its own step leaves it


@pytest.mark.parametrize("threads", [1, 2])
def test_a_ctrl_c_is_raised_after_the_masters_counted_their_steps(tmp_path, monkeypatch, threads):
    systems = _systems(tmp_path, ["", "", ""])
    real, calls = batch.step_systems, []

    def interrupted(kernels, stretches, failures=None):
        got = real(kernels, stretches, failures)
        calls.append(len(kernels))
        if len(calls) == 1:
            raise KeyboardInterrupt  # as the first call returns
        return got
    monkeypatch.setattr(batch, "step_systems", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_requests([SwimRequest(s, 40) for s in systems], threads)
    for s in systems:
        assert s.master.step_index == 40 and _fmus_agree_with_the_master(s.master)


def test_an_error_in_a_thread_is_raised_not_lost(tmp_path, monkeypatch):
    systems = _systems(tmp_path, ["", ""])
    real = batch.step_systems

    def fails_on_the_second_share(kernels, stretches, failures=None):
        if kernels[0] is systems[1].master.native_kernel:
            raise MemoryError("no room")
        return real(kernels, stretches, failures)
    monkeypatch.setattr(batch, "step_systems", fails_on_the_second_share)
    with pytest.raises(MemoryError, match="no room"):
        run_requests([SwimRequest(s, 30) for s in systems], 2)
    assert [s.master.step_index for s in systems] == [30, 0]  # the second never stepped
    assert all(_fmus_agree_with_the_master(s.master) for s in systems)


def test_only_the_projects_fmus_step_on_several_threads(tmp_path):
    with PikeSystem() as fish:
        assert project_fmus_only([fish])
    assert not project_fmus_only(_systems(tmp_path, [""]))
