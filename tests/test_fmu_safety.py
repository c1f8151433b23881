"""Both FMUs against hostile importers: FMU states, step sizes, parameter
ranges, non-finite outputs, and the warnings when a run leaves the validated envelope.

Checks that would be use-after-free or overflows run in tests/c/state_safety.c against
the sanitizer builds; the rest drive the release builds in this process."""
from __future__ import annotations

import ctypes
import math
import re
import struct
import sys

import pytest
from fmpy import read_model_description

from fmu_harness import build_driver, run_driver, sanitizer_binaries, sanitizer_clean
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.paths import fmu_path
from robofish_cosim.cosim.fish import PikeSystem
from robofish_cosim.task.command import CPGCommand

MODELS = ("NCPG", "Pike", "Servo", "Imu")
HEADER = 64                      # the serialized state's text header (magic, size, GUID)
MAX_INTERNAL_STEPS = 100_000     # per fmi2DoStep call (doc.md, "FMU states, steps and warnings")
fmi2LastSuccessfulTime = 2
DEG = math.pi / 180


@pytest.fixture(scope="module")
def unzipped(tmp_path_factory):
    """One extracted copy of each release FMU, shared by the instances of this module."""
    from fmpy import extract
    return {m: extract(str(fmu_path(m)), str(tmp_path_factory.mktemp(m))) for m in MODELS}


def open_fmu(model, unzipped, name=None):
    return FMU(fmu_path(model), instance_name=name, unzip_dir=unzipped[model])


def reals(f, causalities=("parameter", "input")):
    md = read_model_description(str(f.path))
    return [v for v in md.modelVariables if v.type == "Real" and v.causality in causalities]


def outputs(f):
    return [v.name for v in reals(f, ("output",))]


def last_successful_time(f) -> float:
    t = ctypes.c_double(-1.0)
    assert f._slave.dll.fmi2GetRealStatus(f._c, fmi2LastSuccessfulTime, ctypes.byref(t)) == 0
    return t.value


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def reseal(blob: bytes) -> bytes:
    """Recompute the checksum trailer (if the format has one), so that a test of content
    validation is not merely a test of the checksum."""
    return blob[:-8] + struct.pack("<Q", fnv1a64(blob[:-8]))


def has_checksum(blob: bytes) -> bool:
    return struct.unpack("<Q", blob[-8:])[0] == fnv1a64(blob[:-8])


def tamper(blob: bytes, at: int, new: bytes) -> bytes:
    out = blob[:at] + new + blob[at + len(new):]
    return reseal(out) if has_checksum(blob) else out


def positions(blob: bytes, value: float) -> list[int]:
    pat, out, i = struct.pack("<d", value), [], blob.find(struct.pack("<d", value), HEADER)
    while i >= 0:
        out.append(i)
        i = blob.find(pat, i + 1)
    return out


def accepted(f, blob: bytes) -> bool:
    try:
        s = f.deserialize_state(blob)
    except FMUError:
        return False
    f.free_state(s)
    return True


def stepped(model, unzipped, steps=30):
    """An instance after `steps` communication steps of 10 ms, and its serialized state."""
    f = open_fmu(model, unzipped)
    if model == "Pike":
        f.set({**{f"theta[{i}]": 0.2 for i in range(1, 5)}, **{f"dtheta[{i}]": 1.0 for i in range(1, 5)}})
    f.initialize()
    for _ in range(steps):
        f.do_step(0.01)
    s = f.get_state()
    blob = f.serialize_state(s)
    f.free_state(s)
    return f, blob


# ------------------------------------------------------------------ 1, 2: sanitizer cases

@pytest.fixture(scope="module")
def c_driver(tmp_path_factory):
    d = tmp_path_factory.mktemp("state_safety")
    return build_driver("state_safety", d), sanitizer_binaries(d)


def _run_case(c_driver, case):
    exe, bins = c_driver
    r = run_driver(exe, [case, str(bins["NCPG"].lib), str(bins["NCPG"].meta),
                         str(bins["Pike"].lib), str(bins["Pike"].meta)], timeout=120)
    assert r.returncode == 0 and sanitizer_clean(r), r.stdout + r.stderr[-4000:]
    assert f"{case} OK" in r.stdout


def test_refused_deserialize_leaves_the_callers_state_intact(c_driver):
    """Point 1: corrupt content after a valid header into an existing state: fmi2Error,
    the caller's state unchanged (same bytes), usable, and freeable (no use-after-free)."""
    _run_case(c_driver, "refused_deserialize_keeps_state")


def test_one_models_state_is_refused_by_the_other(c_driver):
    """Point 2: set, get into, size, serialize, free and deserialize into the other
    model's state: all refused, with no read or write past it."""
    _run_case(c_driver, "cross_model_states_are_refused")


# ------------------------------------------------------------------ 3: serialized content

@pytest.mark.parametrize("model", MODELS)
def test_every_single_byte_corruption_is_refused(model, unzipped):
    f, blob = stepped(model, unzipped)
    try:
        assert accepted(f, blob)
        taken = [at for at in range(len(blob)) if accepted(f, blob[:at] + bytes([blob[at] ^ 0xFF]) + blob[at + 1:])]
        assert taken == [], f"{len(taken)} of {len(blob)} single-byte corruptions accepted (first at {taken[:5]})"
    finally:
        f.close()


def _state_field(model, unzipped):
    """Offset of the FMU state-machine field: the only bytes that differ between the same
    state taken in 'step complete' and after fmi2Terminate."""
    f, blob = stepped(model, unzipped)
    f._check(f._slave.dll.fmi2Terminate(f._c), "fmi2Terminate")
    s = f.get_state()
    term = f.serialize_state(s)
    f.free_state(s)
    end = len(blob) - 8 if has_checksum(blob) else len(blob)
    diff = [i for i in range(end) if blob[i] != term[i]]
    assert diff and diff[-1] - diff[0] < 4, diff
    return f, blob, diff[0] - diff[0] % 4


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("value", [0, 3, 32, 64, -1, 0x7FFFFFFF])
def test_deserialized_state_machine_value_is_checked(model, value, unzipped):
    """A zero or garbage state field must be refused: accepted, it leaves an instance that
    refuses every call, Reset and FreeFMUstate included."""
    f, blob, at = _state_field(model, unzipped)
    try:
        assert accepted(f, tamper(blob, at, blob[at:at + 4]))         # unchanged: accepted
        assert not accepted(f, tamper(blob, at, struct.pack("<i", value)))
        f.reset()                                                      # the instance is fine
    finally:
        f.close()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("dt", [0.0, -0.001, float("nan"), float("inf"), 1.0, 1e-9])
def test_deserialized_internal_step_is_checked(model, dt, unzipped):
    f, blob = stepped(model, unzipped)
    try:
        where = positions(blob, float(f.variable("dt").start))
        assert len(where) == 1, where
        assert not accepted(f, tamper(blob, where[0], struct.pack("<d", dt)))
    finally:
        f.close()


@pytest.mark.parametrize("value", [float("nan"), float("-inf"), -0.1, 2.0])
def test_deserialized_ncpg_amplitude_is_checked_like_set_real(value, unzipped):
    f, blob = stepped("NCPG", unzipped)
    try:
        a1 = f.get(["amplitude[1]"])["amplitude[1]"]
        where = positions(blob, a1)          # the input, and the amplitude the state is scaled for
        assert len(where) == 2, where
        for at in where:
            assert not accepted(f, tamper(blob, at, struct.pack("<d", value))), at
        ok = struct.pack("<d", 0.5)          # a valid new command: a valid state
        assert accepted(f, tamper(blob, where[0], ok))
    finally:
        f.close()


def test_deserialized_pike_state_is_checked(unzipped):
    f, blob = stepped("Pike", unzipped)
    try:
        m = f.get(["head_mass"])["head_mass"]
        where = positions(blob, m)           # the parameter, and the geometry derived from it
        assert len(where) == 2, where
        for at in where:                     # either copy changed alone: inconsistent
            assert not accepted(f, tamper(blob, at, struct.pack("<d", 1.5 * m))), at
        x, u = f.get(["x", "u"]).values()
        for value in (x, u):
            where = positions(blob, value)   # the output, and the state it was computed from
            assert len(where) >= 2, where
            for bad in (float("nan"), float("inf")):
                assert not accepted(f, tamper(blob, where[-1], struct.pack("<d", bad)))
        where = positions(blob, u)
        assert not accepted(f, tamper(blob, where[-1], struct.pack("<d", 1e6)))   # past divergence
    finally:
        f.close()


def _history_state(unzipped):
    """A pike with the theta history as its joint rates' source (joint_rate_source = 3),
    theta held at 0.2 rad, after 30 steps of 10 ms: its serialized state and where the
    history's times 0.27, 0.28, 0.29 s start (then theta[j][k] of the three points)."""
    f = open_fmu("Pike", unzipped)
    f.set({**{f"theta[{i}]": 0.2 for i in range(1, 5)}, "joint_rate_source": 3})
    f.initialize()
    for _ in range(30):
        f.do_step(0.01)
    s = f.get_state()
    blob = f.serialize_state(s)
    f.free_state(s)
    at = blob.find(struct.pack("<3d", 0.27, 0.28, 0.29), HEADER)
    assert at > 0 and blob.find(struct.pack("<3d", 0.27, 0.28, 0.29), at + 1) < 0
    assert struct.unpack_from("<12d", blob, at + 24) == (0.2,) * 12
    return f, blob, at


def _history_tampered(blob, at, times=None, theta=None):
    """`blob` with some of the history's times ({point: t}) and thetas ({(point, joint): value})."""
    for j, t in (times or {}).items():
        blob = tamper(blob, at + 8 * j, struct.pack("<d", t))
    for (j, k), v in (theta or {}).items():
        blob = tamper(blob, at + 24 + 32 * j + 8 * k, struct.pack("<d", v))
    return blob


ULP_BELOW_029 = math.nextafter(0.29, 0.0)


@pytest.mark.parametrize("times, theta", [
    ({1: ULP_BELOW_029}, {}),                    # one ulp apart: below the shortest step
    ({1: ULP_BELOW_029}, {(1, 0): -1.0}),        # ... with a jump: ~2e16 rad/s (the reviewer's case)
    ({1: 0.29 - 1e-13}, {}),                     # below half of 1e-9 dt (dt = 5 ms)
    ({2: 0.31}, {}),                             # after the current time, 0.3 s
    ({0: -0.01}, {}),                            # before the start time
    ({}, {(2, 0): 1.5}),                         # 0.2 -> 1.5 rad in 10 ms: 130 rad/s > 100
    ({}, {(0, 3): 0.6, (1, 3): -0.4, (2, 3): -0.2}),  # -100 then 20 rad/s: 80 rad/s, 1.2e4 rad/s2 > 1e4
])
def test_deserialized_pike_theta_history_is_checked(times, theta, unzipped):
    """A restored theta history must be one the FMU could have recorded: communication
    points at least the shortest accepted step apart, between the start and the current
    time, implying rates inside the dtheta, ddtheta inputs' ranges.  Otherwise the next
    step would use a rate of ~1e16 rad/s (and end as 'state diverged ... 1e222')."""
    f, blob, at = _history_state(unzipped)
    try:
        assert accepted(f, blob)
        assert not accepted(f, _history_tampered(blob, at, times, theta))
    finally:
        f.close()


def test_deserialized_pike_theta_history_in_range_is_accepted_and_steps(unzipped):
    """The control: points 1 ms apart and a history that moves at rates inside the ranges
    (10.5 rad/s, 1000 rad/s2) are accepted, and the step after it succeeds."""
    f, blob, at = _history_state(unzipped)
    try:
        ok = _history_tampered(blob, at, {1: 0.289}, {(2, 0): 0.21})
        s = f.deserialize_state(ok)
        f.set_state(s, 0.3)
        f.free_state(s)
        f.do_step(0.01)
        assert all(math.isfinite(v) for v in f.get(["u", "x", "joint_speed[1]"]).values())
    finally:
        f.close()


def test_theta_jump_with_history_rates_is_refused_by_the_step(unzipped):
    """With the history as the source, a theta jump that implies a rate beyond dtheta's
    range is refused by fmi2DoStep with a message naming the joint, like an input dtheta
    beyond its range would be (and so every state the FMU produces restores)."""
    f = open_fmu("Pike", unzipped)
    try:
        f.set({**{f"theta[{i}]": 0.2 for i in range(1, 5)}, "joint_rate_source": 3})
        f.initialize()
        for _ in range(3):
            f.do_step(0.01)
        f.set({"theta[2]": 0.3})                 # 10 rad/s, 1000 rad/s2: fine
        f.do_step(0.01)
        f.set({"theta[2]": 1.5})                 # 10 then 120 rad/s: the quadratic's 175 rad/s, 11000 rad/s2
        with pytest.raises(FMUError, match=r"theta history .* implies dtheta\[2\] = 175 rad/s and ddtheta\[2\] = 11000"):
            f.do_step(0.01)
    finally:
        f.close()


# ------------------------------------------------------------------ 4: huge steps

@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("steps", [MAX_INTERNAL_STEPS + 1, 2.0 ** 64, 4 * 2.0 ** 64, 1e300 / 0.01])
def test_step_count_that_does_not_fit_is_refused(model, steps, unzipped):
    f = open_fmu(model, unzipped)
    try:
        f.initialize()
        f.do_step(0.01)
        h = steps * float(f.variable("dt").start)
        with pytest.raises(FMUError, match="internal steps"):
            f.do_step(h)
        assert last_successful_time(f) == pytest.approx(0.01)      # time did not move
        f.do_step(0.01)                                            # the instance still steps
        assert last_successful_time(f) == pytest.approx(0.02)
    finally:
        f.close()


def test_the_largest_accepted_step(unzipped):
    f = open_fmu("NCPG", unzipped)
    try:
        f.initialize()
        f.do_step(MAX_INTERNAL_STEPS * 0.001)
        assert last_successful_time(f) == pytest.approx(MAX_INTERNAL_STEPS * 0.001)
    finally:
        f.close()


def test_pike_divergence_is_caught_inside_the_step(unzipped):
    """A tail whipped at 1e4 rad/s2 for 5 s diverges within the first second: the error
    names that time, not the start of the step after 5000 futile internal steps."""
    f = open_fmu("Pike", unzipped)
    try:
        f.set({f"ddtheta[{i}]": 1e4 for i in range(1, 5)})
        f.initialize()
        before = f.get(outputs(f))
        with pytest.raises(FMUError, match="diverged") as e:
            f.do_step(5.0)
        t = float(re.search(r"at t = ([-0-9.e+]+) s", str(e.value)).group(1))
        assert 0.0 < t < 5.0, str(e.value)
        assert f.get(outputs(f)) == before              # the failed step left the outputs alone
    finally:
        f.close()


# ------------------------------------------------------------------ 5: ranges, finite outputs

@pytest.mark.parametrize("model", MODELS)
def test_every_parameter_and_input_has_a_finite_declared_range(model, unzipped):
    f = open_fmu(model, unzipped)
    try:
        missing = [v.name for v in reals(f) if v.min is None or v.max is None
                   or not (math.isfinite(float(v.min)) and math.isfinite(float(v.max)))]
        assert missing == []
    finally:
        f.close()


@pytest.mark.parametrize("model", MODELS)
def test_declared_range_is_exactly_what_the_binary_accepts(model, unzipped):
    """FMI min/max are inclusive: both ends are accepted, the next double outside is not."""
    f = open_fmu(model, unzipped)
    try:
        wrong = []
        for v in reals(f):
            lo = float(v.min) if v.min is not None else -sys.float_info.max
            hi = float(v.max) if v.max is not None else sys.float_info.max
            for value, ok in ((lo, True), (hi, True), (math.nextafter(lo, -math.inf), False),
                              (math.nextafter(hi, math.inf), False)):
                try:
                    f.set({v.name: value})
                    taken = True
                except FMUError:
                    taken = False
                if taken != ok:
                    wrong.append((v.name, value, "accepted" if taken else "refused"))
            f.set({v.name: float(v.start)})
        assert wrong == []
    finally:
        f.close()


def _drive(f, model):
    if model == "Pike":   # a moving tail, so that the extremes act
        f.set({**{f"theta[{i}]": 0.3 for i in range(1, 5)}, **{f"dtheta[{i}]": 3.0 for i in range(1, 5)},
               **{f"ddtheta[{i}]": -30.0 for i in range(1, 5)}})


UNSTEADY_FIN = {"fin_unsteady": True, "fin_dynamic_stall": True}


@pytest.mark.parametrize("model,switches", [(m, {}) for m in MODELS] + [("Pike", UNSTEADY_FIN)])
def test_no_extreme_parameter_gives_ok_with_a_non_finite_output(model, switches, unzipped):
    """Every parameter at each end of its declared range (or +-1e300 where none is declared):
    initialization and steps either return OK with finite outputs or refuse with fmi2Error.
    The pike also with its unsteady fin switched on (its states in the integration)."""
    f = open_fmu(model, unzipped)
    names = outputs(f)
    bad = []
    try:
        for v in reals(f, ("parameter",)):
            for value in (float(v.min) if v.min is not None else -1e300,
                          float(v.max) if v.max is not None else 1e300):
                f.reset()
                _drive(f, model)
                try:
                    f.initialize(parameters={**switches, v.name: value})
                    for k in range(5):
                        out = f.get(names)
                        if not all(map(math.isfinite, out.values())):
                            bad.append((v.name, value, k, [n for n, x in out.items() if not math.isfinite(x)][:3]))
                            break
                        f.do_step(0.01)
                except FMUError:
                    pass
        assert bad == []
    finally:
        f.close()


def test_deserialized_pike_fin_state_is_checked(unzipped):
    """The unsteady fin's attached fraction f is state: a non-finite or out-of-reach value
    in a serialized state is refused, an in-range one accepted."""
    f = open_fmu("Pike", unzipped)
    try:
        f.set({**{f"theta[{i}]": 0.6 for i in range(1, 5)}, **{f"dtheta[{i}]": 6.0 for i in range(1, 5)}})
        f.initialize(parameters={**UNSTEADY_FIN, "u0": 0.3})
        for _ in range(20):
            f.do_step(0.01)
        st = f.get_state()
        blob = f.serialize_state(st)
        f.free_state(st)
        a = f.get(["fin_attached"])["fin_attached"]
        assert 0.0 < a < 1.0
        where = positions(blob, a)           # the output, and the state it was computed from
        assert len(where) == 2, where
        for bad in (float("nan"), float("inf"), 7.0, -3.0):
            assert not accepted(f, tamper(blob, where[-1], struct.pack("<d", bad))), bad
        assert accepted(f, tamper(blob, where[-1], struct.pack("<d", 0.5)))
    finally:
        f.close()


@pytest.mark.parametrize("model,name,value", [
    ("NCPG", "offset_bandwidth", 1e154), ("NCPG", "alpha", sys.float_info.max),
    ("NCPG", "coupling", sys.float_info.max), ("Pike", "head_length", 1e300), ("Pike", "u0", 1e300)])
def test_the_issues_extremes_are_refused(model, name, value, unzipped):
    f = open_fmu(model, unzipped)
    try:
        with pytest.raises(FMUError, match=re.escape(name)):
            f.set({name: value})
    finally:
        f.close()


def test_unstable_offset_filter_is_refused_at_initialization(unzipped):
    """offset_bandwidth and dt each inside their ranges, but their product makes the offset
    filter's Euler step unstable: ExitInitializationMode says so."""
    f = open_fmu("NCPG", unzipped)
    try:
        hi = lambda n: float(next(v.max for v in reals(f, ("parameter",)) if v.name == n))
        with pytest.raises(FMUError, match="offset_bandwidth"):
            f.initialize(parameters={"offset_bandwidth": hi("offset_bandwidth"), "dt": hi("dt")})
    finally:
        f.close()


# ------------------------------------------------------------------ 6: validated envelope

def _warnings(fmu):
    return [(c, m) for s, c, m in fmu.messages if s == "fmi2Warning"]


def _fmus(system):
    return dict(zip(system.master.names, system.master.fmus))


def test_unphysical_gait_warns_once_per_quantity():
    """10 Hz at 60 deg is inside every input range but far outside what the model was
    validated for: one self-explanatory warning per quantity, not one per step."""
    with PikeSystem(cpg=CPGCommand((60.0,) * 4, (60.0, 60.0, 60.0), 10.0)) as s:
        s.run(3.0)
        fmus = _fmus(s)
        first = {n: _warnings(f) for n, f in fmus.items()}
        s.run(1.0)
        assert {n: _warnings(f) for n, f in fmus.items()} == first     # no repeats
    pike, ncpg = first["pike"], first["ncpg"]
    assert all(c == "logStatusWarning" for c, _ in pike + ncpg)
    for words in ("forward speed", "joint speed", "power"):
        hits = [m for _, m in pike if words in m]
        assert len(hits) == 1, (words, pike)
    assert len(pike) == 3, pike
    assert len(ncpg) == 1 and "frequency" in ncpg[0][1] and "10 Hz" in ncpg[0][1], ncpg
    for _, m in pike + ncpg:
        assert re.search(r"at t = [0-9.]+ s", m), m
        assert re.search(r"validated range \[[-0-9.e+]+, [-0-9.e+]+\] \S+", m), m


def test_paper_gait_and_optimised_gaits_do_not_warn():
    for cpg in (CPGCommand(), CPGCommand((56.4, 60.0, 60.0, 60.0), (60.0, 39.2, 60.0), 1.0)):
        with PikeSystem(cpg=cpg) as s:
            s.run(4.0)
            assert {n: _warnings(f) for n, f in _fmus(s).items()} == {"pike": [], "ncpg": []}


def test_reset_arms_the_warnings_again():
    with PikeSystem(cpg=CPGCommand((60.0,) * 4, (0.0, 0.0, 0.0), 1.0)) as s:
        s.run(2.0)
        pike = _fmus(s)["pike"]
        n = len(_warnings(pike))
        assert n >= 1
        s.reset()
        s.run(2.0)
        assert len(_warnings(pike)) == 2 * n


def test_first_excursion_returns_fmi2warning(unzipped):
    f = open_fmu("NCPG", unzipped)
    try:
        f.set({"frequency": 8.0})
        f.initialize()
        status = [f._do_step(f._c, k * 0.01, 0.01, 1) for k in range(3)]
        assert status == [1, 0, 0]
    finally:
        f.close()
