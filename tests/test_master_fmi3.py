"""FMI 3.0 co-simulation FMUs in the master (cosim/fmu3.py): the project's FMI 3.0 twins of
NCPG, Pike and Servo give bit for bit the signals of their FMI 2.0 builds, alone, together
and mixed with FMI 2.0 FMUs; the typed FMI 3.0 test FMU (tests/testfmus/typed3: Float64,
Int32, Boolean, String, Binary, arrays) gives through the master what a direct fmpy
FMU3Slave loop and fmpy.simulate_fmu give; 2.0 and 3.0 variables connect; snapshots,
fmi3Discard and the refusals (other FMI 3.0 types, no co-simulation, the compiled kernel)."""
from __future__ import annotations

import ctypes
import math
import re
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi3 import FMU3Slave

from fmi3_builds import fmi_builds  # noqa: F401 (the fixture)
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu3 import FMU3, open_fmu
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.master import Master
from robofish_cosim.cosim.model_description import read_fmu
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.cosim.system import PIKE_NCPG
from test_fmi3_twins import inputs as twin_inputs
from testfmus import TYPED3, build_test_fmu, typed3_fmu, typed_fmu

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

STEP = 0.01


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


def _run_pike_ncpg(files, n1=120, n2=80, scheme="gauss-seidel"):
    """PIKE_NCPG on these files: n1 steps, a change of the CPG's command and a current, n2
    more; (record by "instance.variable", kernel_reason)."""
    with PIKE_NCPG.with_files(files).build(STEP, scheme=scheme) as m:
        m.initialize()
        m.set_inputs({"ncpg.frequency": 1.2, "ncpg.amplitude[1]": 0.3, "pike.current_x": 0.05})
        rec = np.zeros((n1 + n2, len(m.signals)))
        assert m.step(n1, rec[:n1]) == n1
        m.set_inputs({"ncpg.frequency": 1.7, "ncpg.amplitude[3]": 0.4, "pike.current_y": -0.03})
        assert m.step(n2, rec[n1:]) == n2
        return {ref: rec[:, i] for ref, i in m.signal_index.items()}, m.kernel_reason


def _same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    diff = [r for r in a if not np.array_equal(_bits(a[r]), _bits(b[r]))]
    assert not diff, [(r, np.max(np.abs(a[r] - b[r]))) for r in diff[:5]]


@pytest.mark.parametrize("scheme", ["gauss-seidel", "jacobi"])
def test_fmi3_pike_ncpg_bit_identical_to_fmi2(fmi_builds, scheme):
    two = {"pike": fmi_builds["Pike"][0], "ncpg": fmi_builds["NCPG"][0]}
    three = {"pike": fmi_builds["Pike"][1], "ncpg": fmi_builds["NCPG"][1]}
    a, _ = _run_pike_ncpg(two, scheme=scheme)
    b, why = _run_pike_ncpg(three, scheme=scheme)
    _same(a, b)
    assert "pike, ncpg are FMI 3.0 FMUs" in why
    # the run moved: the swim and the CPG's joint angles are not constants
    assert np.ptp(a["pike.x"]) > 1e-3 and np.ptp(a["ncpg.theta[2]"]) > 1e-2 and np.ptp(a["pike.torque[4]"]) > 0


@pytest.mark.parametrize("three", ["pike", "ncpg"])
def test_mixed_fmi2_and_fmi3_bit_identical(fmi_builds, three):
    two = {"pike": fmi_builds["Pike"][0], "ncpg": fmi_builds["NCPG"][0]}
    mixed = dict(two, **{three: fmi_builds["Pike" if three == "pike" else "NCPG"][1]})
    a, _ = _run_pike_ncpg(two)
    b, why = _run_pike_ncpg(mixed)
    _same(a, b)
    assert why == f"{three} is an FMI 3.0 FMU (the compiled kernel makes FMI 2.0 calls)"


def test_servo_twin_in_the_master(fmi_builds):
    out = []
    for fmu in fmi_builds["Servo"]:
        with Master({"servo": open_fmu(fmu, "servo")}, [], STEP) as m:
            m.initialize()
            rec = np.zeros((150, len(m.signals)))
            for k in range(150):
                m.set_inputs({f"servo.{n}": x for n, x in twin_inputs("Servo", k * STEP).items()})
                m.step(1, rec[k:k + 1])
            out.append({r: rec[:, i] for r, i in m.signal_index.items()})
    _same(*out)
    moving = [r for r, x in out[0].items() if np.ptp(x) > 0 and "command" not in r]
    assert len(moving) > 8


# ---------------------------------------------------------------------- the typed FMI 3.0 FMU

def _typed_inputs(k: int) -> dict:
    return {"r_in": 0.1 * k - 0.7, "i_in": k - 5, "b_in": k % 3 == 0, "s_in": f"s{k}é",
            "x_in": bytes([k % 256, 0, 255 - k % 256]), "a_in": [float(k), -k / 3, 0.5 * k]}


def _flat(values: dict) -> dict:
    out = {}
    for n, x in values.items():
        if isinstance(x, list):
            out.update({f"{n}[{i + 1}]": v for i, v in enumerate(x)})
        else:
            out[n] = x
    return out


OUTPUTS = {"r_sum": "Float64", "r_echo": "Float64", "count": "Int32", "i_echo": "Int32", "odd": "Boolean",
           "b_echo": "Boolean", "s_echo": "String", "x_echo": "Binary", "a_out": ("Float64", 3), "pair": ("Int32", 2)}


def _fmpy_loop(path, n: int, h: float, tmp_path) -> list[dict]:
    """typed3 stepped by fmpy's FMU3Slave directly: the outputs after each step, by element name."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(str(path), unzipdir=str(tmp_path / "x")),
                  modelIdentifier="typed3", instanceName="direct")
    s.instantiate()
    s.setString([vr["label"]], ["L3"])
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    rows, t = [], 0.0
    set_ = {"r_in": s.setFloat64, "i_in": s.setInt32, "b_in": s.setBoolean, "s_in": s.setString,
            "x_in": s.setBinary, "a_in": s.setFloat64}
    for k in range(n):
        for name, x in _typed_inputs(k).items():
            set_[name]([vr[name]], x if isinstance(x, list) else [x])
        s.doStep(t, h)
        t += h
        row = {}
        for name, kind in OUTPUTS.items():
            kind, size = kind if isinstance(kind, tuple) else (kind, 1)
            got = getattr(s, f"get{kind}")([vr[name]], size)
            row.update({f"{name}[{i + 1}]": x for i, x in enumerate(got)} if size > 1 else {name: got[0]})
        rows.append(row)
    s.terminate()
    s.freeInstance()
    return rows


def test_typed3_through_the_master_equals_fmpy(tmp_path):
    path = typed3_fmu(tmp_path)
    n, h = 25, 0.1
    with Master({"t": open_fmu(path, "t")}, [], h, parameters={"t": {"label": "L3"}}) as m:
        assert m.kernel == "python" and "FMI 3.0" in m.kernel_reason
        assert m.types["t.x_echo"] == "Binary" and m.types["t.a_out[2]"] == "Real" and m.types["t.pair[1]"] == "Integer"
        m.initialize()
        rec = np.zeros((n, len(m.signals)))
        for k in range(n):
            m.set_inputs({f"t.{r}": x for r, x in _flat(_typed_inputs(k)).items()})
            m.step(1, rec[k:k + 1])
        ours = {r.split(".", 1)[1]: m.decode(r, rec[:, i]) for r, i in m.signal_index.items()}
    theirs = _fmpy_loop(path, n, h, tmp_path)
    assert set(theirs[0]) <= set(ours)
    for k, row in enumerate(theirs):
        for name, x in row.items():
            got = ours[name][k]
            if isinstance(x, float):
                assert _bits(got) == _bits(x), (k, name, got, x)
            else:
                assert got == x and isinstance(got, (bytes, str)) == isinstance(x, (bytes, str)), (k, name, got, x)
    # the values are not trivial: every type moved, Binary kept its NUL byte
    assert ours["count"][-1] == n and ours["s_echo"][-1] == f"L3:s{n - 1}é:{n}"
    assert ours["x_echo"][3] == bytes([252, 0, 3, 4]) and len(set(ours["odd"])) == 2
    assert ours["a_out[3]"][4] == 0.5 * 4 * 6 + 2 and ours["pair[2]"][0] == 5


def test_typed3_float_signals_equal_simulate_fmu(tmp_path):
    path = typed3_fmu(tmp_path)
    start = {"r_in": 0.25, "i_in": 2, "a_in": [1.0, 2.0, -1.0]}
    res = simulate_fmu(str(path), stop_time=1.0, output_interval=0.1, start_values=start,
                       output=["r_sum", "r_echo", "a_out", "count"])
    with Master({"t": open_fmu(path, "t")}, [], 0.1) as m:
        m.initialize()
        m.set_inputs({"t.r_in": 0.25, "t.i_in": 2, "t.a_in[1]": 1.0, "t.a_in[2]": 2.0, "t.a_in[3]": -1.0})
        rec = np.zeros((10, len(m.signals)))
        m.step(10, rec)
        col = {r: rec[:, i] for r, i in m.signal_index.items()}
    # simulate_fmu's rows are at 0, 0.1, ..., 1.0; the master's after each step.  fmpy's
    # step sizes are differences of its output times (the last bits of h differ), hence
    # r_sum (the integral of r_in) to rounding, the rest exactly
    assert len(res) == 11
    for name in ("r_echo", "count"):
        assert np.array_equal(_bits(res[name][1:]), _bits(col[f"t.{name}"])), name
    assert np.allclose(res["r_sum"][1:], col["t.r_sum"], rtol=1e-14, atol=0)
    for i in range(3):
        assert np.array_equal(_bits(res["a_out"][1:, i]), _bits(col[f"t.a_out[{i + 1}]"]))
    assert col["t.r_sum"][-1] == pytest.approx(0.25)


def test_fmi2_and_fmi3_variables_connect(tmp_path):
    two, three = typed_fmu(tmp_path / "2"), typed3_fmu(tmp_path / "3")
    conns = [("two.r_echo", "three.r_in"), ("three.i_echo", "two.i_in"), ("two.s_echo", "three.s_in"),
             ("three.odd", "two.b_in"), ("two.r_sum", "three.a_in[2]")]
    with Master({"two": open_fmu(two, "two"), "three": open_fmu(three, "three")}, conns, 0.1) as m:
        assert isinstance(m.fmus[0], FMU) and not isinstance(m.fmus[0], FMU3) and isinstance(m.fmus[1], FMU3)
        m.initialize()
        m.set_inputs({"two.r_in": 1.0, "three.i_in": 4, "two.s_in": "a"})
        m.step(5)
        # the inputs each FMU holds now (connected inputs are not in `signals`)
        a, b = m.fmus[0].get(["r_echo", "r_sum", "s_echo", "b_in", "i_in"]), \
            m.fmus[1].get(["r_in", "a_in[2]", "s_in", "odd", "i_echo", "count", "a_in[1]"])
        # Gauss-Seidel: two steps first, from three's outputs of the step before (count 4)
        assert b["count"] == 5 and b["a_in[1]"] == 0.0
        assert a["i_in"] == 4 + 4 and a["b_in"] is False and b["odd"] is True        # 3.0 Int32, Boolean -> 2.0
        assert b["r_in"] == 2 * 1.0 + 8 and b["a_in[2]"] == pytest.approx(5 * 0.1)  # 2.0 Real -> 3.0 Float64
        assert b["s_in"] == a["s_echo"] == "typed:a:5"                                # 2.0 String -> 3.0 String
    with pytest.raises(MasterError, match=r"'three.x_echo' \(Binary\) cannot feed 'two.s_in' \(String\)"):
        Master({"two": open_fmu(two, "two"), "three": open_fmu(three, "three")}, [("three.x_echo", "two.s_in")], 0.1)


def test_fmi3_snapshots_serialized_states_and_reset(fmi_builds, tmp_path):
    files = {"pike": fmi_builds["Pike"][1], "ncpg": fmi_builds["NCPG"][1]}
    with PIKE_NCPG.with_files(files).build(STEP) as m:
        m.initialize()
        m.step(50)
        snap = m.snapshot()
        ahead = np.zeros((30, len(m.signals)))
        m.step(30, ahead)
        m.restore(snap)
        again = np.zeros_like(ahead)
        m.step(30, again)
        assert np.array_equal(_bits(ahead), _bits(again)) and np.ptp(ahead[:, m.index("pike.x")]) > 0
        snap.free()
        pike = m.fmus[m.names.index("pike")]
        state = pike.get_state()
        data = pike.serialize_state(state)
        back = pike.deserialize_state(data)
        assert pike.serialize_state(back) == data and pike.live_states == 2
        with pytest.raises(FMUError, match="fmi3DeserializeFMUState returned fmi3Error"):
            pike.deserialize_state(data[:-3])
        # a value the FMU refuses: named as the FMI 3.0 call, with the FMU's message
        m.set_inputs({"ncpg.amplitude[1]": 5.0})
        with pytest.raises(FMUError, match=r"ncpg \(NCPG.fmu\): fmi3SetFloat64 returned fmi3Error: .*outside its range"):
            m.step(1)
        m.reset()
        m.step(50)
        t = read_fmu(files["pike"], fmi3=True).fmiVersion
        assert t == "3.0" and m.time == pytest.approx(0.5)


def test_fmi3_discard_ends_the_run(tmp_path):
    with Master({"t": open_fmu(typed3_fmu(tmp_path), "t")}, [], 0.1, parameters={"t": {"discard_at": 0.55}}) as m:
        m.initialize()
        m.set_inputs({"t.r_in": 1.0})
        assert m.step(10) == 5
        end = m.end
        assert end is not None and end.fmu == "t" and end.terminated is True
        assert end.last_successful_time == pytest.approx(0.55) and "fmi3Discard" in end.message
        with pytest.raises(MasterError, match="restore a snapshot or reset"):
            m.step(1)
    # a discard after a whole step (lastSuccessfulTime = t + h): the step is kept
    with Master({"t": open_fmu(typed3_fmu(tmp_path / "w"), "t")}, [], 0.1, parameters={"t": {"discard_at": 0.5}}) as m:
        m.initialize()
        assert m.step(10) == 5 and m.value("t.count") == 5 and m.end.time == pytest.approx(0.5)


def test_fmi3_refusals(tmp_path):
    xml = (TYPED3 / "modelDescription.xml").read_text()
    c = TYPED3 / "typed3.c"
    me = tmp_path / "me.fmu"
    with zipfile.ZipFile(typed3_fmu(tmp_path / "x")) as z, zipfile.ZipFile(me, "w") as out:
        for name in z.namelist():
            data = z.read(name)
            if name == "modelDescription.xml":
                data = xml.replace("<CoSimulation", "<ModelExchange").replace(
                    'canGetAndSetFMUState="true" canSerializeFMUState="true"/>', "/>").encode()
            out.writestr(name, data)
    with pytest.raises(FMUError, match="not a co-simulation FMU"):
        read_fmu(me)
    f32 = xml.replace('<Float64 name="r_in" valueReference="1" causality="input" variability="continuous" start="0"/>',
                      '<Float32 name="r_in" valueReference="1" causality="input" variability="continuous" start="0"/>')
    with pytest.raises(FMUError, match=re.escape("r_in (Float32 input)")):
        open_fmu(build_test_fmu(c, f32, tmp_path / "f32"))
    huge = xml.replace('<Dimension start="3"/>', '<Dimension start="5000000"/>', 1)
    with pytest.raises(FMUError, match=r"a_in: dimensions \[5000000\]: expected whole numbers >= 0, at most"):
        open_fmu(build_test_fmu(c, huge, tmp_path / "huge"))
    path = typed3_fmu(tmp_path)
    with pytest.raises(MasterError, match="kernel = 'native', but t is an FMI 3.0 FMU"):
        Master({"t": open_fmu(path, "t")}, [], 0.1, kernel="native")
    with FMU3(path) as f:
        with pytest.raises(ValueError, match="x_in is a Binary: value 'ab', expected bytes"):
            f.set({"x_in": "ab"})
        f.initialize()
        with pytest.raises(FMUError, match="fmi3SetString.*cannot be set now"):
            f.set({"label": "late"})
        with pytest.raises(FMUError, match=r"fmi3GetInt32\(i_in\) returned fmi3Error"):
            f.check(3, "fmi2GetInteger(i_in)")
        f.set({"a_in[3]": 2.5})  # one element of an array: the others are kept
        assert f.get(["a_in[1]", "a_in[3]", "a_out[3]"]) == {"a_in[1]": 0.0, "a_in[3]": 2.5, "a_out[3]": 4.5}
    with pytest.raises(FMUError, match="expected FMI 3.0"):
        FMU3(typed_fmu(tmp_path / "2"))
    # readers of FMI 2.0 only (FMU, sweeps) refuse an FMI 3.0 file clearly
    with pytest.raises(FMUError, match="an FMI 3.0 FMU: expected FMI 2.0 here"):
        FMU(path)
    with pytest.raises(FMUError, match="an FMI 3.0 FMU: expected FMI 2.0 here"):
        read_fmu(path)
    assert read_fmu(path, fmi3=True).fmiVersion == "3.0"
    with zipfile.ZipFile(path) as z:
        assert "binaries/x86_64-linux/typed3.so" in z.namelist()
    assert math.isfinite(0.0)


@pytest.mark.parametrize("three", [("pike", "ncpg"), ("pike",)])
def test_a_scenario_may_name_fmi3_fmus(fmi_builds, three, tmp_path):
    from robofish_cosim.cosim.fish import PikeSystem
    from robofish_cosim.scenario import load_scenario
    swims = []
    for files in ({"pike": fmi_builds["Pike"][0], "ncpg": fmi_builds["NCPG"][0]},
                  {"pike": fmi_builds["Pike"][1 if "pike" in three else 0],
                   "ncpg": fmi_builds["NCPG"][1 if "ncpg" in three else 0]}):
        p = tmp_path / f"s{len(swims)}.toml"
        p.write_text('name = "s"\nduration = 0.5\n[cpg]\nfrequency = 1.5\n[fmus]\n'
                     + "".join(f'{k} = "{v}"\n' for k, v in files.items()))
        sc = load_scenario(p)
        system = PikeSystem(**sc.system_arguments())
        try:
            swim = system.run(0.5)
            swims.append((swim.t, swim.rows, system.master.kernel))
        finally:
            system.close()
    (t0, a, k0), (t1, b, k1) = swims
    assert np.array_equal(t0, t1) and np.array_equal(_bits(a), _bits(b)) and np.ptp(a) > 0
    assert k1 == "python"


def test_a_string_that_is_not_utf8_is_read_with_replacement_characters(tmp_path):
    """An FMI 3.0 String output of bytes that are not UTF-8 is read as FMI 2.0 Strings are
    (U+FFFD for each bad byte), never a UnicodeDecodeError out of fmpy's strict getString."""
    with Master({"t": open_fmu(typed3_fmu(tmp_path), "t")}, [], 0.1) as m:
        t = m.fmus[0]   # the label (vr 20), set past the master's own decoding of what it sets
        t._slave.fmi3SetString(t._c, (ctypes.c_uint32 * 1)(20), 1, (ctypes.c_char_p * 1)(b"a\xff\xfeb"), 1)
        m.initialize()
        rec = np.zeros((1, len(m.signals)))
        m.step(1, rec)
        echo = m.decode("t.s_echo", rec[:, m.signal_index["t.s_echo"]])[0]
    assert echo == "a\ufffd\ufffdb::1"


def test_the_scenario_checks_read_an_fmi3_twins_declared_constraints(fmi_builds, tmp_path):
    """The constraints an FMI 3.0 twin declares (Annotations, type "RoboFish") are the FMI
    2.0 build's (VendorAnnotations), and a scenario breaking one is refused before the run
    naming the key and the constraint, as with the FMI 2.0 FMU."""
    from robofish_cosim.scenario import load_scenario
    from robofish_cosim.scenario.checks import ScenarioError
    from robofish_cosim.scenario.fmu_checks import declared_constraints
    two, three = (declared_constraints(p) for p in fmi_builds["NCPG"])
    assert two and three == two
    for version, ncpg in zip((2, 3), fmi_builds["NCPG"]):
        p = tmp_path / f"bad{version}.toml"
        p.write_text(f'name = "s"\nduration = 0.5\n[fmus]\nncpg = "{ncpg}"\n'
                     '[parameters.ncpg]\noffset_bandwidth = 100.0\ndt = 0.01\n')
        with pytest.raises(ScenarioError, match=r"parameters\.ncpg\.(offset_bandwidth|dt) = .*a constraint"):
            load_scenario(p)
