"""Scenario files: every shipped one loads and runs; disturbances act as physics says;
malformed files get a clear ScenarioError (file, key, value, expected)."""
from __future__ import annotations

import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from robofish_cosim.scenario.disturbances import (ActuatorFault, CrossCurrent, Disturbances, Envelope, Gust, Turbulence,
                                         UniformCurrent)
from robofish_cosim.paths import SCENARIO_DIR, fmu_path
from robofish_cosim.scenario import ScenarioError, load_scenario, parse_scenario
from robofish_cosim.cosim.fish import PikeSystem

SHIPPED = sorted(SCENARIO_DIR.glob("*.toml"))
REQUIRED = {"calm", "fig5_sequence", "head_on_current", "cross_current", "gusts", "turbulence", "actuator_fault"}


@pytest.fixture(scope="module")
def fish():
    with PikeSystem(0.01, pike_fmu=fmu_path("Pike")) as f:
        yield f


def test_the_required_scenarios_ship():
    assert REQUIRED <= {p.stem for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads_and_runs(path, tmp_path):
    from robofish_cosim.experiments.single_run.run import run_scenario
    sc = load_scenario(path)
    assert sc.name == path.stem
    # run the interesting part: a few seconds around the first disturbance or change
    starts = [d.envelope.start for d in sc.disturbances.items] + [c.time for c in sc.schedule]
    res = run_scenario(sc, tmp_path, duration=min(sc.duration, (min(starts) if starts else 0) + 3.0),
                       trace=False, plots=False)
    assert res.status == "complete"
    assert all(np.isfinite(p["mean_forward_speed"]) for p in res.summary["phases"])


def swim_with(fish, disturbances, t_on=3.0, t_meas=(7.0, 10.0)):
    fish.reset()
    handle = Disturbances(disturbances).attach(fish)
    try:
        fish.run(t_meas[0], record=False)
        return fish.run(t_meas[1] - t_meas[0])
    finally:
        if handle is not None:
            fish.remove_hook(handle)


def test_head_on_current_lowers_ground_speed(fish):
    calm = swim_with(fish, [])
    head_on = swim_with(fish, [UniformCurrent(Envelope(3.0), velocity=(-0.1, 0.0))])
    assert np.mean(head_on.vx) < np.mean(calm.vx) - 0.05
    following = swim_with(fish, [UniformCurrent(Envelope(3.0), velocity=(0.1, 0.0))])
    assert np.mean(following.vx) > np.mean(calm.vx) + 0.05


def test_cross_current_drifts_the_fish_sideways(fish):
    calm = swim_with(fish, [])
    cross = swim_with(fish, [CrossCurrent(Envelope(3.0, ramp=1.0), speed=0.08)])
    assert np.mean(cross.vy) - np.mean(calm.vy) > 0.04
    assert cross.y[-1] - calm.y[-1] > 0.1
    starboard = swim_with(fish, [CrossCurrent(Envelope(3.0, ramp=1.0), speed=-0.08)])
    assert np.mean(starboard.vy) < np.mean(calm.vy) - 0.04


def test_actuator_fault_lowers_speed(fish):
    calm = swim_with(fish, [])
    fault = swim_with(fish, [ActuatorFault(Envelope(3.0, ramp=0.5), joint=4, efficiency=0.4)])
    assert np.mean(fault.u) < np.mean(calm.u) - 0.03
    # the fault shows in the joint angle: joint 4 swings at about 40 % of its amplitude
    assert np.ptp(fault.theta[:, 3]) == pytest.approx(0.4 * np.ptp(calm.theta[:, 3]), rel=0.1)


def test_gusts_modulate_ground_velocity(fish):
    calm = swim_with(fish, [])
    gust = swim_with(fish, [Gust(Envelope(3.0, ramp=1.0), amplitude=(0.08, 0.0), frequency=0.25)])
    # the head's world velocity follows the gust: its deviation from calm correlates with it
    dev = gust.vx - calm.vx
    c, _, _ = Disturbances([Gust(Envelope(3.0, ramp=1.0), amplitude=(0.08, 0.0), frequency=0.25)]).current(gust.t)
    assert np.corrcoef(dev, c[:, 0])[0, 1] > 0.7


def test_turbulence_is_seeded_and_a_pure_function_of_time():
    a = Turbulence(Envelope(0.0), sigma=0.05, correlation_time=0.5, seed=3)
    b = Turbulence(Envelope(0.0), sigma=0.05, correlation_time=0.5, seed=3)
    t = np.linspace(0, 60, 6001)
    ca = a.current(t)[0]
    cb = np.vstack([b.current(t[::-1][i:i + 100])[0] for i in range(0, len(t), 100)])[::-1]  # other query order
    assert np.array_equal(ca, cb)
    assert not np.array_equal(ca, Turbulence(Envelope(0.0), sigma=0.05, correlation_time=0.5, seed=4).current(t)[0])
    assert np.std(ca, axis=0) == pytest.approx([0.05, 0.05], rel=0.35)
    # correlation time: autocorrelation at tau is about 1/e
    x = ca[:, 0] - ca[:, 0].mean()
    lag = 50  # 0.5 s
    assert 0.15 < np.dot(x[:-lag], x[lag:]) / np.dot(x, x) < 0.6


def test_turbulence_changes_the_swim(fish):
    calm = swim_with(fish, [])
    turb = swim_with(fish, [Turbulence(Envelope(3.0), sigma=0.05, correlation_time=0.5, seed=1)])
    assert np.max(np.abs(turb.vx - calm.vx)) > 0.01


def test_envelope_derivatives_are_consistent():
    g = Gust(Envelope(1.0, 0.5, 3.0), amplitude=(0.1, 0.05), frequency=0.7, phase=0.3)
    t = np.linspace(0, 5, 50001)
    c, dc, ddc = g.current(t)
    smooth = np.all([np.abs(t - b) > 1e-3 for b in (1.0, 1.5, 3.0, 3.5)], axis=0)  # away from the corners
    assert np.allclose(np.gradient(c[:, 0], t)[smooth], dc[smooth, 0], atol=2e-3)
    assert np.allclose(np.gradient(dc[:, 0], t)[(t > 1.6) & (t < 2.9)], ddc[(t > 1.6) & (t < 2.9), 0], atol=2e-3)


# ---------------------------------------------------------------------- errors

BASE = {"name": "t", "duration": 5.0}


def err(doc) -> str:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc, "scen.toml")
    return str(e.value)


@pytest.mark.parametrize("doc, key, value, expected", [
    ({"duration": 5.0}, "name", "missing", "scenario name"),
    ({**BASE, "duration": "long"}, "duration", "'long'", "finite number"),
    ({**BASE, "comm_step": 0.0}, "comm_step", "0.0", "> 0"),
    ({**BASE, "colour": "red"}, "colour", "'red'", "known key"),
    ({**BASE, "scheme": "newton"}, "scheme", "'newton'", "'gauss-seidel'"),
    ({**BASE, "cpg": {"amplitudes_deg": [10, 15, 20, 99]}}, "cpg.amplitudes_deg[3]", "99", "[0, 60]"),
    ({**BASE, "cpg": {"frequency": 0}}, "cpg.frequency", "0", "NCPG.fmu's frequency"),
    ({**BASE, "parameters": {"pike": {"rho": -1.0}}}, "parameters.pike.rho", "-1.0", "[0, 2000] (kg/m3)"),
    ({**BASE, "parameters": {"pike": {"rhoo": 1.0}}}, "parameters.pike.rhoo", "1.0", "rho"),
    ({**BASE, "parameters": {"ncpg": {"amplitude[1]": 0.1}}}, "parameters.ncpg.amplitude[1]", "0.1", "[cpg]"),
    ({**BASE, "fmus": {"pike": "missing/Pike.fmu"}}, "fmus.pike", "'missing/Pike.fmu'", "existing .fmu file"),
    ({**BASE, "controller": {"type": "pid"}}, "controller.type", "'pid'", "'fixed'"),
    ({**BASE, "disturbance": [{"type": "current"}]}, "disturbance[0].velocity", "missing", "[vx, vy]"),
    ({**BASE, "disturbance": [{"type": "current", "velocity": [0, 9]}]}, "disturbance[0].velocity[1]", "9", "[-2, 2]"),
    ({**BASE, "disturbance": [{"type": "actuator_fault", "joint": 5, "efficiency": 0.5}]}, "disturbance[0].joint",
     "5", "[1, 4]"),
    ({**BASE, "disturbance": [{"type": "turbulence", "sigma": 0.1, "correlation_time": 1, "seed": 1.5}]},
     "disturbance[0].seed", "1.5", "whole number"),
    ({**BASE, "disturbance": [{"type": "gust", "amplitude": [0.1, 0], "frequency": 1, "start": 9}]},
     "disturbance[0].start", "9", "before the end"),
    ({**BASE, "cpg": {"schedule": [{"time": 2.0}]}}, "cpg.schedule[0]", "", "at least one"),
    ({**BASE, "configuration": "plausible"}, "configuration", "'plausible'", "'paper', 'bounded'"),
])
def test_errors_name_file_key_value_and_expectation(doc, key, value, expected):
    msg = err(doc)
    assert msg.startswith("scen.toml: ")
    assert f"{key} = " in msg and value in msg and expected in msg, msg


def test_bad_toml_syntax_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('name = "x"\nduration = \n')
    with pytest.raises(ScenarioError, match="broken.toml: not valid TOML"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_fmu_paths_are_relative_to_the_file(tmp_path):
    import shutil
    shutil.copy(fmu_path("Pike"), tmp_path / "MyPike.fmu")
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\nduration = 1.0\n[fmus]\npike = "MyPike.fmu"\n')
    assert load_scenario(p).fmus["pike"] == tmp_path / "MyPike.fmu"


# ---------------------------------------------------------------------- property tests

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=8), st.lists(st.floats(-100, 100), max_size=5))
values = st.recursive(scalars, lambda c: st.one_of(st.lists(c, max_size=3),
                                                    st.dictionaries(st.text(string.ascii_lowercase + "_[]1", max_size=8), c, max_size=3)),
                      max_leaves=8)
VALID = {"name": "p", "duration": 3.0, "comm_step": 0.01, "cpg": {"amplitudes_deg": [10, 15, 20, 25], "frequency": 1.0,
         "schedule": [{"time": 1.0, "frequency": 0.8}]},
         "parameters": {"pike": {"rho": 1000.0}},
         "disturbance": [{"type": "current", "velocity": [-0.1, 0.0], "start": 1.0, "ramp": 0.5},
                         {"type": "turbulence", "sigma": 0.05, "correlation_time": 1.0, "seed": 2}],
         "controller": {"type": "fixed"}, "trace": {"decimation": 2}}


def _paths(doc, prefix=()):
    for k, v in doc.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                if isinstance(x, dict):
                    yield from _paths(x, prefix + (k, i))


PATHS = list(_paths(VALID))


def _mutate(doc, path, value):
    import copy
    d = copy.deepcopy(doc)
    cur = d
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value
    return d


def _check(doc):
    try:
        parse_scenario(doc, "prop.toml")
    except ScenarioError as e:
        assert str(e).startswith("prop.toml: ") and "expected" in str(e)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PATHS), values)
def test_any_mutated_value_gives_a_clear_error_or_loads(path, value):
    _check(_mutate(VALID, path, value))


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(st.text(max_size=10), values, max_size=6))
def test_any_random_document_gives_a_clear_error(doc):
    _check(doc)


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_any_text_file_gives_a_clear_error(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("h") / "any.toml"
    p.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        load_scenario(p)
    except ScenarioError as e:
        assert str(e).startswith(str(p))


# ---------------------------------------------------------------------- what the FMUs accept

from fmu_files import private_tempdir, repack, with_limits  # noqa: E402
from robofish_cosim.cosim.fmu_errors import FMUError  # noqa: E402
from robofish_cosim.cosim.fish import MAX_COMM_STEP  # noqa: E402
from robofish_cosim.task.command import CPGCommand  # noqa: E402


def cur(vx, vy=0.0, **kw):
    return {"type": "current", "velocity": [vx, vy], **kw}


@pytest.mark.parametrize("doc, key, value, expected", [
    # the validator allowed 30 deg, the N-CPG 25: now its declared range is the limit
    ({**BASE, "cpg": {"offsets_deg": [28, 0, 0, 0]}}, "cpg.offsets_deg[0]", "28", "[-25, 25] (deg"),
    ({**BASE, "cpg": {"schedule": [{"time": 1.0, "offsets_deg": [0, -28, 0, 0]}]}},
     "cpg.schedule[0].offsets_deg[1]", "-28", "[-25, 25] (deg"),
    ({**BASE, "cpg": {"frequency": 10.5}}, "cpg.frequency", "10.5", "10] (Hz; NCPG.fmu's frequency"),
    # each current within the typo guard of 2 m/s, together beyond the pike's 5 m/s
    ({**BASE, "disturbance": [cur(-2.0), cur(-2.0), cur(-2.0)]}, "disturbance[2].velocity", "[-2.0, 0.0]",
     "within Pike.fmu's current_x range [-5, 5] (m/s)"),
    ({**BASE, "disturbance": [cur(0.0, 2.0), {"type": "cross_current", "speed": 2.0},
                              {"type": "gust", "amplitude": [0.0, -1.5], "frequency": 1.0}]},
     "disturbance[2].amplitude", "[0.0, -1.5]", "current_y range [-5, 5]"),
    ({**BASE, "disturbance": [cur(1.9, start=0.0, end=1.0), cur(1.9, start=2.0), cur(1.9, start=3.0)]},
     "disturbance[2].velocity", "[1.9, 0.0]", "worst case"),  # envelopes summed whatever their times
    # the step beyond the accuracy study: u = -0.084 m/s at 1 s
    ({**BASE, "comm_step": 1.0}, "comm_step", "1.0", "<= 0.05 s, the largest the accuracy study supports"),
])
def test_values_the_fmus_would_refuse_mid_run_are_refused_before(doc, key, value, expected):
    msg = err(doc)
    assert msg.startswith("scen.toml: ")
    assert f"{key} = " in msg and value in msg and expected in msg, msg


def test_the_comm_step_limit_is_the_largest_step_of_the_accuracy_study():
    import re
    text = (SCENARIO_DIR.parent / "docs" / "accuracy.md").read_text()
    steps_ms = [float(m) for m in re.findall(r"^\| \**([0-9.]+)\** \|", text, re.M)]
    assert steps_ms and max(steps_ms) / 1e3 == MAX_COMM_STEP
    assert "docs/accuracy.md" in err({**BASE, "comm_step": 0.06})
    parse_scenario({**BASE, "comm_step": MAX_COMM_STEP})  # the largest studied step itself is fine


def test_currents_that_sum_within_the_pike_range_load():
    sc = parse_scenario({**BASE, "disturbance": [cur(-2.0), cur(-2.0), cur(-1.0), cur(2.0, 2.0)]})
    assert len(sc.disturbances.currents) == 4  # -5 m/s at worst: exactly the pike's limit


def test_turbulence_counts_with_its_seeded_path():
    # seed 1's path dips to -1.41 m/s in x within these 5 s: -2 - 2 - 1.41 is beyond -5, -1 - 2 - 1.41 is not
    turb = {"type": "turbulence", "sigma": 0.5, "correlation_time": 1.0, "seed": 1, "mean": [-2.0, 0.0]}
    msg = err({**BASE, "disturbance": [cur(-2.0), turb]})
    assert "disturbance[1].mean = [-2.0, 0.0]" in msg and "current_x range [-5, 5]" in msg, msg
    assert "-5.41" in msg and "seeded path" in msg, msg
    sc = parse_scenario({**BASE, "disturbance": [cur(-1.0), turb]})
    # and what the validator computed is what the run uses: the same path as a fresh object
    t = np.arange(0, 5.0, 0.01)
    fresh = Turbulence(Envelope(0.0), sigma=0.5, correlation_time=1.0, seed=1, mean=(-2.0, 0.0))
    assert np.array_equal(sc.disturbances.currents[1].current(t)[0], fresh.current(t)[0])


def test_a_turbulence_too_long_to_trace_is_bounded_by_ten_sigma():
    long = {"name": "long", "duration": 5e5, "comm_step": 0.05}  # within a run's budget of steps
    sc = parse_scenario({**long, "disturbance": [
        {"type": "turbulence", "sigma": 0.1, "correlation_time": 1.0, "seed": 3, "resolution": 1e-4}]})
    assert sc.disturbances.currents[0]._knots is None  # not 5e9 knots: mean +- 10 sigma is well inside
    msg = err({**long, "disturbance": [
        cur(-2.0), {"type": "turbulence", "sigma": 0.4, "correlation_time": 1.0, "seed": 3, "resolution": 1e-4}]})
    assert "10 sigma" in msg, msg


@pytest.fixture(scope="module")
def doctored(tmp_path_factory):
    """Copies of the built FMUs that declare other ranges, as an FMU's author might."""
    d = tmp_path_factory.mktemp("doctored")
    ncpg = with_limits(fmu_path("NCPG"), d / "NCPG.fmu", {
        "offset_bandwidth": {"min": 0.0, "max": 1000.0}, "offset[1]": {"min": -0.1, "max": 0.1},
        "offset[2]": {"min": -0.5, "max": 0.5},
        **{f"amplitude[{i}]": {"min": float(np.deg2rad(5.0)), "max": float(np.deg2rad(60.0))} for i in range(1, 5)}})
    pike = with_limits(fmu_path("Pike"), d / "Pike.fmu", {
        "head_length": {"min": 0.0, "max": 2.0}, "ct": {"min": 0.0, "max": 10.0},
        "current_x": {"min": -1.0, "max": 1.5}, "current_y": {"min": -5.0, "max": 5.0}})
    return {"ncpg": ncpg, "pike": pike}


def _with(doctored, **doc):
    return {**BASE, "fmus": {k: str(v) for k, v in doctored.items()}, **doc}


@pytest.mark.parametrize("which, name, value, expected", [
    ("ncpg", "offset_bandwidth", 1e200, "[0, 1000] (rad/s)"),
    ("pike", "head_length", 1e300, "[0, 2] (m)"),
    ("pike", "ct", 1e6, "[0, 10] (1)"),
])
def test_parameter_limits_are_what_the_fmu_declares(doctored, which, name, value, expected):
    msg = err(_with(doctored, parameters={which: {name: value}}))
    assert f"parameters.{which}.{name} = {value!r}" in msg and expected in msg, msg


def test_cpg_and_current_limits_are_what_the_fmus_declare(doctored):
    msg = err(_with(doctored, cpg={"offsets_deg": [6.0, 0, 0, 0]}))
    assert "cpg.offsets_deg[0] = 6.0" in msg and "[-5.72958, 5.72958] (deg" in msg and "offset[1]" in msg, msg
    parse_scenario(_with(doctored, cpg={"offsets_deg": [0, 28.0, 0, 0]}))  # offset[2] accepts 28.6 deg
    msg = err(_with(doctored, disturbance=[cur(1.2), cur(0.5)]))
    assert "disturbance[1].velocity" in msg and "current_x range [-1, 1.5]" in msg, msg
    msg = err(_with(doctored, disturbance=[cur(-1.2)]))  # one current alone, inside the 2 m/s typo guard
    assert "disturbance[0].velocity" in msg and "[-1, 1.5]" in msg, msg


def test_actuator_fault_products_stay_within_the_amplitude_range(doctored):
    fault = lambda e: {"type": "actuator_fault", "joint": 4, "efficiency": e}  # noqa: E731
    # doctored N-CPG: amplitudes of at least 5 deg; joint 4 commanded 25 deg
    parse_scenario(_with(doctored, disturbance=[fault(0.5), fault(0.5)]))           # 6.25 deg
    msg = err(_with(doctored, disturbance=[fault(0.5), fault(0.5), fault(0.5)]))   # 3.125 deg
    assert "disturbance[2].efficiency = 0.5" in msg and "amplitude[4]" in msg and "0.125" in msg, msg
    msg = err(_with(doctored, cpg={"schedule": [{"time": 1.0, "amplitudes_deg": [10, 15, 20, 9]}]},
                    disturbance=[fault(0.5)]))                                       # 9 deg * 0.5
    assert "disturbance[0].efficiency" in msg and "cpg.schedule[0].amplitudes_deg[3] = 9" in msg, msg


def test_the_validator_and_the_fmu_agree_on_the_boundary():
    """Right at the N-CPG's declared limit both accept; just beyond it both refuse."""
    parse_scenario({**BASE, "cpg": {"offsets_deg": [25.0, -25.0, 0, 0]}})
    with PikeSystem(cpg=CPGCommand(offsets_deg=(25.0, -25.0, 0.0, 0.0))) as fish:
        fish.run(0.05, record=False)
    beyond = 25.0 * (1 + 1e-12)
    assert "cpg.offsets_deg[0]" in err({**BASE, "cpg": {"offsets_deg": [beyond, 0, 0, 0]}})
    with pytest.raises(FMUError, match=r"offset\[1\]"):
        PikeSystem(cpg=CPGCommand(offsets_deg=(beyond, 0.0, 0.0, 0.0)))


ISSUE_VALUES = [("ncpg", "offset_bandwidth", 1e200), ("pike", "head_length", 1e300), ("pike", "ct", 1e6)]


def _declares_max(which, name):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path({"pike": "Pike", "ncpg": "NCPG"}[which])))
    return next(v for v in md.modelVariables if v.name == name).max is not None


@pytest.mark.parametrize("which, name, value", ISSUE_VALUES)
def test_the_issue_values_are_refused_with_the_built_fmus(which, name, value):
    if not _declares_max(which, name):
        pytest.xfail(f"the built {which} FMU declares no max for {name} yet (the FMU sources' ranges are "
                     "being changed in parallel; the validator takes whatever they declare)")
    msg = err({**BASE, "parameters": {which: {name: value}}})
    assert f"parameters.{which}.{name} = {value!r}" in msg, msg


# ---------------------------------------------------------------------- the FMU files of [fmus]

def _scenario_file(tmp_path, fmus: dict) -> Path:
    p = tmp_path / "s.toml"
    p.write_text('name = "s"\nduration = 1.0\n[fmus]\n' + "".join(f'{k} = "{v}"\n' for k, v in fmus.items()))
    return p


def test_swapped_fmus_are_named_with_their_model(tmp_path):
    p = _scenario_file(tmp_path, {"pike": fmu_path("NCPG"), "ncpg": fmu_path("Pike")})
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: fmus.pike = '{fmu_path('NCPG')}'"), msg
    assert "modelName 'NCPG'" in msg and "expected the Pike FMU" in msg and "swapped" in msg, msg


@pytest.mark.parametrize("kind, what", [("not_a_zip", "not a zip archive"), ("truncated", "truncated or damaged"),
                                        ("no_binary", "no binary for this platform")])
def test_a_broken_fmu_file_in_a_scenario_is_a_scenario_error(kind, what, tmp_path, monkeypatch):
    folders = private_tempdir(monkeypatch, tmp_path)
    bad = tmp_path / "Bad.fmu"
    data = fmu_path("NCPG").read_bytes()
    if kind == "not_a_zip":
        bad.write_text("hello")
    elif kind == "truncated":
        bad.write_bytes(data[: len(data) // 3])
    else:
        repack(fmu_path("NCPG"), bad, drop=lambda n: n.startswith("binaries/"))
    p = _scenario_file(tmp_path, {"ncpg": "Bad.fmu"})
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}: fmus.ncpg = 'Bad.fmu': expected an FMI 2.0 or 3.0 co-simulation FMU") and what in msg, msg
    assert folders.count() == 0


# ---------------------------------------------------------------------- configurations

def test_configuration_key_selects_the_model():
    """paper: kinematic joints and the FMU's defaults; bounded: its coefficients and unsteady
    fin under the scenario's own [parameters.pike], the standard servo unless `servo` says
    otherwise."""
    from robofish_cosim.cosim.configurations import BOUNDED_COEFFICIENTS
    paper = parse_scenario({**BASE, "configuration": "paper"}, "scen.toml")
    assert paper.servo is None and list(paper.system.names) == ["pike", "ncpg"] and paper.parameters["pike"] == {}
    b = parse_scenario({**BASE, "configuration": "bounded"}, "scen.toml")
    assert b.configuration == "bounded" and b.servo == "standard" and list(b.system.names) == ["pike", "servo", "ncpg"]
    assert b.parameters["pike"]["fin_unsteady"] is True and b.parameters["pike"]["ct"] == BOUNDED_COEFFICIENTS["ct"]
    assert b.settings()["configuration"] == "bounded"
    own = parse_scenario({**BASE, "configuration": "bounded", "servo": "high_torque",
                          "parameters": {"pike": {"ct": 0.02, "fin_unsteady": False}}}, "scen.toml")
    assert own.servo == "high_torque" and own.parameters["pike"]["ct"] == 0.02
    assert own.parameters["pike"]["fin_unsteady"] is False and own.parameters["pike"]["fin_dynamic_stall"] is True
    ideal = parse_scenario({**BASE, "configuration": "bounded", "servo": "ideal"}, "scen.toml")
    assert ideal.servo == "ideal"
