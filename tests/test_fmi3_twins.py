"""The FMI 3.0 twins of NCPG, Pike, Servo and Imu (fmu_src/common/fmi3_wrapper.c) against their
FMI 2.0 builds from the same sources: bit for bit the same at every step with the same
inputs, fmpy's FMI 3.0 validation, fmpy.simulate_fmu, the description's arrays, and the
wrapper's refusals of wrong calls and hostile FMU states (through fmpy here; through a C
importer in test_fmi3_importer.py)."""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmi3_builds import MODELS, fmi_builds  # noqa: F401 (the fixture)

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

STEP = 0.01
# whole communication steps, then ones that are no multiple of dt (the shorter last internal step)
STEPS = [STEP] * 150 + [0.0137] * 40 + [STEP] * 60


def _wave(t: float, i: int, amplitude: float, w: float = 2 * math.pi) -> tuple[float, float, float]:
    """a sin(w t + i), its first and second time derivatives."""
    p = w * t + i
    return amplitude * math.sin(p), amplitude * w * math.cos(p), -amplitude * w * w * math.sin(p)


def inputs(model: str, t: float) -> dict[str, float]:
    """Inputs of `model` at time t by FMI 2.0 scalar name: a swimming pattern inside every
    declared range (a parameter change of the N-CPG at 1 s, a servo command and its load)."""
    u: dict[str, float] = {}
    for i in range(1, 5):
        q, dq, ddq = _wave(t, i, 0.3)
        if model == "Pike":
            u[f"theta[{i}]"], u[f"dtheta[{i}]"], u[f"ddtheta[{i}]"] = q, dq, ddq
        elif model == "Servo":
            u[f"command[{i}]"], u[f"dcommand[{i}]"] = q, dq
            u[f"joint_angle[{i}]"], u[f"joint_speed[{i}]"] = 0.9 * q, 0.9 * dq
            u[f"speed_rms[{i}]"], u[f"drive_torque_rms[{i}]"] = abs(0.9 * dq), 0.05 + 0.02 * abs(q)
            u[f"drive_power[{i}]"], u[f"saturation[{i}]"] = 0.05 * q * dq, 0.0
        elif model == "NCPG" and t >= 1.0:
            u[f"amplitude[{i}]"] = 0.2 + 0.05 * i
    if model == "NCPG":
        u["frequency"] = 1.0 if t < 1.0 else 1.6
    if model == "Imu":   # the head of a swimming pike: forward speed, sway and yaw
        u["u"], u["v"], u["r"] = 0.3 + 0.02 * math.sin(2 * math.pi * t), 0.1 * math.sin(2 * math.pi * t), \
            1.5 * math.cos(2 * math.pi * t)
    return u


class Twin:
    """One FMU of either version driven by FMI 2.0 scalar names."""

    def __init__(self, fmu, version: int, tmp):
        self.md = read_model_description(str(fmu))
        self.dir = extract(str(fmu), unzipdir=str(tmp / f"{fmu.stem}_{version}"))
        ident = self.md.coSimulation.modelIdentifier
        self.version = version
        self.vars = {v.name: v for v in self.md.modelVariables}
        if version == 2:
            self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=ident,
                                   instanceName="twin")
        else:
            self.slave = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=self.dir, modelIdentifier=ident,
                                   instanceName="twin")

    def start(self):
        s = self.slave
        s.instantiate()
        if self.version == 2:
            s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()

    def _array(self, name: str) -> tuple[str, int]:
        base, _, rest = name.partition("[")
        return base, int(rest[:-1]) - 1 if rest else 0

    def set(self, values: dict[str, float]):
        if self.version == 2:
            self.slave.setReal([self.vars[n].valueReference for n in values], list(values.values()))
            return
        arrays: dict[str, list[float]] = {}
        for name, x in values.items():
            base, i = self._array(name)
            v = self.vars[base]
            if base not in arrays:
                arrays[base] = list(self.get_fmi3(v))
            arrays[base][i] = x
        for base, xs in arrays.items():
            self.slave.setFloat64([self.vars[base].valueReference], xs)

    def get_fmi3(self, v) -> list:
        n = int(v.dimensions[0].start) if v.dimensions else 1
        getter = {"Float64": self.slave.getFloat64, "Int32": self.slave.getInt32, "Boolean": self.slave.getBoolean}
        return list(getter[v.type]([v.valueReference], n))

    def values(self) -> dict[str, float | int | bool]:
        """Every variable by FMI 2.0 scalar name."""
        out: dict[str, float | int | bool] = {}
        if self.version == 2:
            for v in self.md.modelVariables:
                get = {"Real": self.slave.getReal, "Integer": self.slave.getInteger,
                       "Boolean": self.slave.getBoolean}[v.type]
                out[v.name] = get([v.valueReference])[0]
            return out
        for v in self.md.modelVariables:
            if v.causality == "independent":
                continue
            xs = self.get_fmi3(v)
            if v.dimensions:
                out.update({f"{v.name}[{i + 1}]": x for i, x in enumerate(xs)})
            else:
                out[v.name] = xs[0]
        return out

    def step(self, t: float, h: float):
        self.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()


def _bits(x) -> int | bool:
    """A value's exact identity: a double's bit pattern (so -0.0 != 0.0, NaN payloads count)."""
    return np.float64(x).view(np.uint64).item() if isinstance(x, float) else x


@pytest.mark.parametrize("model", MODELS)
def test_twins_agree_bit_for_bit(model, fmi_builds, tmp_path):
    fmu2, fmu3 = fmi_builds[model]
    twins = [Twin(fmu2, 2, tmp_path), Twin(fmu3, 3, tmp_path)]
    for tw in twins:
        tw.start()
    names = None
    t = 0.0
    compared = 0
    for k, h in enumerate([0.0] + STEPS):
        if k:
            for tw in twins:
                tw.step(t, h)
            t += h
        u = inputs(model, t)
        for tw in twins:
            tw.set(u)
        a, b = (tw.values() for tw in twins)
        if names is None:
            names = sorted(a)
            assert sorted(b) == names, "the FMI 3.0 arrays do not expand to the FMI 2.0 scalars"
        diff = [n for n in names if _bits(a[n]) != _bits(b[n])]
        assert not diff, f"{model} at t = {t!r}: {[(n, a[n], b[n]) for n in diff[:5]]}"
        compared += len(names)
    outputs = [v.name for v in twins[0].md.modelVariables if v.causality == "output"]
    assert compared >= len(STEPS) * len(outputs)
    # the run moved: the comparison is not of constants
    assert any(_bits(twins[0].values()[n]) != _bits(float(twins[0].vars[n].start or 0.0))
               for n in outputs if twins[0].vars[n].type == "Real")
    for tw in twins:
        tw.close()


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validates_the_fmi3_twin(model, fmi_builds):
    fmu3 = fmi_builds[model][1]
    assert validate_fmu(str(fmu3)) == []
    md = read_model_description(str(fmu3))
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is None
    with zipfile.ZipFile(fmu3) as z:
        assert f"binaries/x86_64-linux/{model}.so" in z.namelist()


@pytest.mark.parametrize("model", MODELS)
def test_arrays_and_types_match_model_toml(model, fmi_builds):
    md2, md3 = (read_model_description(str(f)) for f in fmi_builds[model])
    scalars2 = {v.name: v for v in md2.modelVariables}
    kinds = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    n_arrays = 0
    for v in md3.modelVariables:
        if v.causality == "independent":
            assert (v.name, v.valueReference, v.type) == ("time", 0, "Float64")
            continue
        size = int(v.dimensions[0].start) if v.dimensions else 1
        elements = [f"{v.name}[{i + 1}]" for i in range(size)] if v.dimensions else [v.name]
        n_arrays += bool(v.dimensions)
        for e in elements:
            s = scalars2[e]
            assert (kinds[s.type], s.causality, s.variability) == (v.type, v.causality, v.variability), e
            assert (s.min, s.max, s.unit) == (v.min, v.max, v.unit), e
    assert sum(len(v.dimensions and range(int(v.dimensions[0].start)) or [0]) for v in md3.modelVariables
               if v.causality != "independent") == len(md2.modelVariables)
    assert n_arrays >= 3   # the per-joint variables are arrays
    assert md3.instantiationToken != md2.guid


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_simulates_the_fmi3_twin(model, fmi_builds):
    fmu2, fmu3 = fmi_builds[model]
    r3 = simulate_fmu(str(fmu3), stop_time=1.0, output_interval=STEP, fmi_type="CoSimulation")
    r2 = simulate_fmu(str(fmu2), stop_time=1.0, output_interval=STEP, fmi_type="CoSimulation")
    assert len(r3) == len(r2) >= 100 and r3["time"][-1] == pytest.approx(1.0)
    # the outputs fmpy records by default agree with the FMI 2.0 run bit for bit
    common = [n for n in r3.dtype.names if n != "time"]
    assert common
    for n in common:
        a = r3[n]
        b = np.stack([r2[f"{n}[{i + 1}]"] for i in range(a.shape[1])], axis=1) if a.ndim == 2 else r2[n]
        if a.dtype.kind == "f":
            assert np.array_equal(a.view(np.uint64), np.ascontiguousarray(b).view(np.uint64)), n
        else:   # Integer outputs (Imu's samples)
            assert np.array_equal(a, b), n


def _started(fmu3, tmp_path) -> Twin:
    tw = Twin(fmu3, 3, tmp_path)
    tw.start()
    return tw


def test_refused_values_change_nothing(fmi_builds, tmp_path):
    tw = _started(fmi_builds["NCPG"][1], tmp_path)
    amp = tw.vars["amplitude"]
    before = tw.get_fmi3(amp)
    for bad in ([0.1, 0.1, 0.1, 5.0], [0.1, float("nan"), 0.1, 0.1]):
        with pytest.raises(Exception, match="fmi3SetFloat64"):
            tw.slave.setFloat64([amp.valueReference], bad)
        assert tw.get_fmi3(amp) == before
    # the wrong number of values for the array, a value reference of another type, time
    with pytest.raises(Exception):
        tw.slave.setFloat64([amp.valueReference], [0.1, 0.1])
    with pytest.raises(Exception):
        tw.slave.setFloat64([0], [1.0])
    with pytest.raises(Exception):
        tw.slave.getFloat64([len(tw.md.modelVariables) + 5])
    assert tw.get_fmi3(amp) == before
    tw.step(0.0, STEP)    # still usable
    assert tw.slave.getFloat64([0])[0] == STEP
    tw.close()


def test_no_event_mode(fmi_builds, tmp_path):
    tw = Twin(fmi_builds["Pike"][1], 3, tmp_path)
    with pytest.raises(Exception):
        tw.slave.instantiate(eventModeUsed=True)
    tw.slave.instantiate()
    tw.slave.enterInitializationMode()
    tw.slave.exitInitializationMode()
    with pytest.raises(Exception):
        tw.slave.enterEventMode()
    tw.close()


def test_states_restore_and_refuse_hostile_bytes(fmi_builds, tmp_path):
    pike, ncpg = (_started(fmi_builds[m][1], tmp_path / m) for m in ("Pike", "NCPG"))
    t = 0.0
    for _ in range(20):
        pike.set(inputs("Pike", t))
        pike.step(t, STEP)
        t += STEP
    state = pike.slave.getFMUState()
    data = pike.slave.serializeFMUState(state)
    ahead = []
    for k in range(10):
        pike.set(inputs("Pike", t + k * STEP))
        pike.step(t + k * STEP, STEP)
        ahead.append(pike.values())
    restored = pike.slave.deserializeFMUState(data)
    pike.slave.setFMUState(restored)
    for k in range(10):
        pike.set(inputs("Pike", t + k * STEP))
        pike.step(t + k * STEP, STEP)
        assert {n: _bits(x) for n, x in pike.values().items()} == {n: _bits(x) for n, x in ahead[k].items()}
    flipped = bytearray(data)
    flipped[200] ^= 0x01
    other = ncpg.slave.serializeFMUState(ncpg.slave.getFMUState())
    for hostile in (bytes(flipped), data[:-1], data[:64], other, data.replace(b"RFMU3", b"RFMU2", 1)):
        with pytest.raises(Exception, match="fmi3DeserializeFMUState"):
            pike.slave.deserializeFMUState(hostile)
    with pytest.raises(Exception):
        ncpg.slave.setFMUState(restored)   # another model's state
    pike.close()
    ncpg.close()
