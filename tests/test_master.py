"""The generic master against hand-written fmpy loops, snapshots, hooks, step checks."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.master import Master
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.paths import fmu_path
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.cosim.system import JOINT_SIGNALS

H = 0.01
N = 150
CURRENT = (-0.05, 0.02)


@pytest.fixture(scope="module")
def pike_fmu():
    return fmu_path("Pike")


class Plain:
    """fmpy's FMU2Slave driven by hand: its own high-level get/set/doStep."""

    def __init__(self, path, name):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate()

    def init(self, values=None):
        self.s.setupExperiment(startTime=0.0)
        if values:
            self.set(values)
        self.s.enterInitializationMode()
        self.s.exitInitializationMode()

    def set(self, values):
        self.s.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, names):
        return dict(zip(names, self.s.getReal([self.vr[n] for n in names])))


def hand_loop(pike_fmu, scheme):
    ncpg, pike = Plain(fmu_path("NCPG"), "ncpg"), Plain(pike_fmu, "pike")
    ncpg.init()
    pike.init({**ncpg.get(JOINT_SIGNALS), "current_x": CURRENT[0], "current_y": CURRENT[1]})
    cpg_out = ncpg.get(JOINT_SIGNALS)
    xs = []
    for k in range(N):
        t = k * H
        if scheme == "jacobi":
            pike.set(cpg_out)
            ncpg.s.doStep(t, H)
            pike.s.doStep(t, H)
            cpg_out = ncpg.get(JOINT_SIGNALS)
        else:  # Gauss-Seidel, NCPG first: the pike gets the CPG's end-of-step values
            ncpg.s.doStep(t, H)
            cpg_out = ncpg.get(JOINT_SIGNALS)
            pike.set(cpg_out)
            pike.s.doStep(t, H)
        xs.append(list(pike.get(["x", "y", "psi", "u", "v", "r"]).values()))
    for f in (ncpg, pike):
        f.s.terminate()
        f.s.freeInstance()
    return np.array(xs)


def master_run(pike_fmu, scheme, order):
    current = {"current_x": CURRENT[0], "current_y": CURRENT[1]}  # at initialization, as the hand loop
    with PikeSystem(H, scheme=scheme, order=order, pike_fmu=pike_fmu, pike_parameters=current) as fish:
        swim = fish.run(steps=N)
        return np.column_stack([swim.x, swim.y, swim.psi, swim.u, swim.v, swim.r])


def test_master_matches_hand_written_jacobi_loop(pike_fmu):
    assert np.array_equal(master_run(pike_fmu, "jacobi", ("ncpg", "pike")), hand_loop(pike_fmu, "jacobi"))


def test_master_matches_hand_written_gauss_seidel_loop(pike_fmu):
    ref = hand_loop(pike_fmu, "gauss-seidel")
    assert np.array_equal(master_run(pike_fmu, "gauss-seidel", ("ncpg", "pike")), ref)
    # and the two schemes really differ with this order (the pike sees t + h values)
    assert not np.allclose(ref, hand_loop(pike_fmu, "jacobi"), atol=1e-6)


def test_pike_first_gauss_seidel_equals_jacobi(pike_fmu):
    """The system's default order steps the pike first: it sees the CPG at t, as in Jacobi."""
    assert np.array_equal(master_run(pike_fmu, "gauss-seidel", ("pike", "ncpg")),
                          master_run(pike_fmu, "jacobi", ("ncpg", "pike")))


def test_generic_master_gathers_from_two_sources():
    """Three NCPGs: c's offsets come from a's and b's joint angles (the copying path)."""
    names = ("a", "b", "c")
    fmus = {n: FMU(fmu_path("NCPG"), n) for n in names}
    conns = [("a.theta[1]", "c.offset[1]"), ("b.theta[2]", "c.offset[2]")]
    m = Master(fmus, conns, 0.005, scheme="jacobi", parameters={"b": {"frequency": 1.7}})
    assert 2 not in m.layout.alias_of and m.plans[2].gather is not None  # c reads from two sources: gathered
    m.initialize()
    rows = np.empty((200, len(m.signals)))
    m.step(200, record=rows)
    got = rows[:, m.indices(["c.theta[1]", "c.theta[2]"])]
    m.close()

    p = {n: Plain(fmu_path("NCPG"), n) for n in names}
    p["a"].init()
    p["b"].init({"frequency": 1.7})
    out = {"a": p["a"].get(["theta[1]"]), "b": p["b"].get(["theta[2]"])}
    p["c"].init({"offset[1]": out["a"]["theta[1]"], "offset[2]": out["b"]["theta[2]"]})
    ref = []
    for k in range(200):
        p["c"].set({"offset[1]": out["a"]["theta[1]"], "offset[2]": out["b"]["theta[2]"]})
        for n in names:
            p[n].s.doStep(k * 0.005, 0.005)
        out = {"a": p["a"].get(["theta[1]"]), "b": p["b"].get(["theta[2]"])}
        ref.append(list(p["c"].get(["theta[1]", "theta[2]"]).values()))
    assert np.array_equal(got, np.array(ref))
    assert np.ptp(got[:, 0]) > 0.1  # the offsets really moved c's joints


def test_snapshot_restore_gives_identical_trajectories(pike_fmu):
    with PikeSystem(H, pike_fmu=pike_fmu) as fish:
        fish.run(1.0, record=False)
        snap = fish.snapshot()
        t_snap = fish.time
        fish.set_current(-0.1, 0.0, -0.05, 0.0)
        fish.set_cpg(frequency=1.3)
        first = fish.run(2.0)
        fish.restore(snap)
        assert fish.time == t_snap
        fish.set_current(-0.1, 0.0, -0.05, 0.0)
        fish.set_cpg(frequency=1.3)
        second = fish.run(2.0)
        assert np.array_equal(first.rows, second.rows)
        assert np.array_equal(first.t, second.t)
        fish.restore(snap)  # a snapshot stays valid after use
        fish.set_current(-0.1, 0.0, -0.05, 0.0)
        fish.set_cpg(frequency=1.3)
        assert np.array_equal(fish.run(0.5).rows, first.rows[:50])
        snap.free()


def test_reset_reuses_instances_and_repeats(pike_fmu):
    with PikeSystem(H, pike_fmu=pike_fmu) as fish:
        comps = [f.fmi2.component for f in fish.master.fmus]
        a = fish.run(1.0)
        fish.reset()
        assert fish.time == 0.0
        b = fish.run(1.0)
        assert np.array_equal(a.rows, b.rows)
        assert [f.fmi2.component for f in fish.master.fmus] == comps


def test_any_comm_step_runs_close_to_the_regular_one(pike_fmu):
    """The FMUs end a communication step that is not a multiple of their dt in a shorter
    internal step, so the master takes any h: 2.5 ms and 7.5 ms (half and one and a half
    of the pike's 5 ms) swim as 5 ms does, within the O(h) coupling error."""
    means = {}
    for h in (0.0025, 0.005, 0.0075):
        with PikeSystem(h, pike_fmu=pike_fmu) as fish:
            fish.run(2.0, record=False)
            means[h] = float(np.mean(fish.run(2.0).u))
    assert means[0.005] > 0.25
    for h in (0.0025, 0.0075):
        assert means[h] == pytest.approx(means[0.005], rel=0.01), means
    with pytest.raises(MasterError, match="internal step dt"):
        PikeSystem(0.01, pike_fmu=pike_fmu, ncpg_parameters={"dt": 0.0})


def test_bad_connections_are_named():
    fmus = {"a": FMU(fmu_path("NCPG"), "a"), "b": FMU(fmu_path("NCPG"), "b")}
    try:
        with pytest.raises(MasterError, match="'a.nope'"):
            Master(fmus, [("a.nope", "b.offset[1]")], 0.01)
        with pytest.raises(MasterError, match=r"^'a.offset\[1\]' is an input, expected an output$"):
            Master(fmus, [("a.offset[1]", "b.offset[1]")], 0.01)
        with pytest.raises(MasterError, match=r"^'b.theta\[1\]' is an output, expected an input$"):
            Master(fmus, [("a.theta[1]", "b.theta[1]")], 0.01)
        with pytest.raises(MasterError, match=r"^'b.dt' is a parameter, expected an input$"):
            Master(fmus, [("a.theta[1]", "b.dt")], 0.01)
        with pytest.raises(MasterError, match="fed twice"):
            Master(fmus, [("a.theta[1]", "b.offset[1]"), ("a.theta[2]", "b.offset[1]")], 0.01)
    finally:
        for f in fmus.values():
            f.close()


def test_hooks_fire_between_steps_and_after_restore(pike_fmu):
    with PikeSystem(H, pike_fmu=pike_fmu) as fish:
        m = fish.master
        seen = []
        m.add_hook(lambda mm: seen.append(mm.step_index), every=25)
        once = []
        m.add_hook(lambda mm: once.append(mm.step_index), every=0, first=30)
        m.step(10)
        snap = m.snapshot()
        m.step(90)
        assert seen == [25, 50, 75, 100] and once == [30]
        m.restore(snap)
        m.step(40)
        assert seen == [25, 50, 75, 100, 25, 50] and once == [30, 30]


def _count_kernel_calls(m):
    """Wrap the master's kernel: the list receives the n of each kernel call."""
    calls = []
    kernel = m._kernel
    m._kernel = lambda k0, n, *a: calls.append(n) or kernel(k0, n, *a)
    return calls


def test_without_hooks_the_kernel_runs_all_steps_in_one_call(pike_fmu):
    with PikeSystem(H, pike_fmu=pike_fmu) as fish:
        m = fish.master
        calls = _count_kernel_calls(m)
        fish.run(steps=200, record=False)
        fish.run(steps=150)
        assert calls == [200, 150]
        hook = m.add_hook(lambda _m: None, every=100)  # due at 450 and 550: the run is cut there
        fish.run(steps=250)
        assert calls == [200, 150, 100, 100, 50]
        m.remove_hook(hook)
        fish.run(steps=300)
        assert calls[-1] == 300 and m.step_index == 900


def _counting(fmu, counts, name):
    """Replace the FMU's raw setReal with one that counts its calls in counts[name]."""
    real = fmu.fmi2.setReal
    counts[name] = 0

    def set_real(*args):
        counts[name] += 1
        return real(*args)
    fmu.fmi2 = dataclasses.replace(fmu.fmi2, setReal=set_real)


def test_external_only_inputs_are_set_only_when_they_change(pike_fmu):
    """The NCPG's inputs are all external: set once per change, not every step; the pike's every step."""
    fmus = {"pike": FMU(pike_fmu, "pike"), "ncpg": FMU(fmu_path("NCPG"), "ncpg")}
    counts: dict[str, int] = {}
    for name, f in fmus.items():
        _counting(f, counts, name)
    with Master(fmus, [(f"ncpg.{s}", f"pike.{s}") for s in JOINT_SIGNALS], H) as m:
        m.initialize()
        m.step(100)
        assert counts == {"pike": 100, "ncpg": 1}
        port = m.input_port("ncpg", ["frequency"])
        port.set([1.2])
        m.step(50)
        port.set([1.3])
        port.set([1.4])  # two changes between the same steps: one call
        m.step(50)
        assert counts == {"pike": 200, "ncpg": 3}
        assert m.value("ncpg.frequency") == 1.4


def test_input_derivatives_follow_a_current_ramp(pike_fmu):
    """A current ramping linearly: with its derivative the pike sees the ramp inside each
    step and matches a fine-step run much better than with the current held per step."""
    slope = -0.2  # m/s per s

    def run(h, derivs):
        with PikeSystem(h, input_derivatives=derivs, pike_fmu=pike_fmu, pike_parameters={"dt": 0.001}) as fish:
            port = fish.current_port
            fish.add_hook(lambda f: port.set((slope * f.time, 0.0), (slope, 0.0), (0.0, 0.0)), every=1)
            port.set((0.0, 0.0), (slope, 0.0), (0.0, 0.0))
            fish.run(1.0, record=False)
            return fish.master.value("pike.x"), fish.master.value("pike.u")

    ref = np.array(run(0.001, True))
    with_d = np.abs(np.array(run(0.05, True)) - ref)
    without = np.abs(np.array(run(0.05, False)) - ref)
    assert with_d[0] < 0.5 * without[0]


def test_failed_step_names_fmu_and_time(pike_fmu):
    with PikeSystem(H, pike_fmu=pike_fmu) as fish:
        fish.run(0.2, record=False)
        with pytest.raises(FMUError, match=r"pike .*current_x"):
            fish.set_current(50.0, 0.0)  # beyond the pike's declared range
            fish.run(0.1, record=False)
        assert fish.time == pytest.approx(0.2)
