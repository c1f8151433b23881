"""`robofish export-firmware --fmu`: the firmware as Controller.fmu (docs/firmware.md, "The
firmware as an FMU"): it validates and runs in fmpy, its joint commands are the N-CPG's, its
FMU state round-trips, hostile ones (also crafted with a right checksum) are refused, the phases and the counters' bound hold, only fmi2* is exported, a failing gcc changes nothing on disk, and a scenario with it in the loop
(`[system]`: Controller + N-CPG (unconnected) + Pike) makes `robofish adapt`'s decisions."""
from __future__ import annotations

import shutil
import struct
import zlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from robofish_cosim.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "agents" / "trained" / "seed0" / "agent.pt"
START = [45.0, 45.0, 50.0, 50.0, 40.0, 60.0, 30.0]  # agents/trained/seed0/best_params.json
PAPER = [10.0, 15.0, 20.0, 25.0, 30.0, 15.0, 15.0]
#: 13 decisions (periods 10, 13, ..., 46), online updates from the 9th on; one step more than
#: 46 s, for the FMU makes the decision of the period ending at 46 s in the step that starts then
DURATION = 46.01


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fw_fmu") / "fw"
    assert cli_main(["export-firmware", "--agent", str(AGENT), "--out", str(out), "--fmu"]) == 0
    from robofish_cosim.experiments.export.firmware import FIRMWARE_OUTPUTS
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == \
        sorted(FIRMWARE_OUTPUTS + ("Controller.fmu",))
    return out / "Controller.fmu"


def test_fmu_is_valid_and_runs_in_fmpy(controller_fmu):
    assert validate_fmu(str(controller_fmu)) == []
    md = read_model_description(str(controller_fmu))
    names = {v.name: v for v in md.modelVariables}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert [names[n].causality for n in ("u", "v", "theta[1]", "ddtheta[4]", "decisions")] == \
        ["input", "input", "output", "output", "output"]
    assert [float(names[f"cpg_amplitude_deg[{i}]"].start) for i in range(1, 5)] == START[:4]
    with zipfile.ZipFile(controller_fmu) as z:  # the firmware's own sources are in it
        assert {"sources/robofish_fw.c", "sources/ncpg_core.c", "sources/rf_agent.c", "sources/rf_fmu.c",
                "binaries/linux64/Controller.so"} <= set(z.namelist())
    r = simulate_fmu(str(controller_fmu), stop_time=12.0, step_size=0.01, output=["theta[4]", "decisions"])
    assert np.all(np.isfinite(r["theta[4]"])) and np.ptp(r["theta[4]"][500:]) > 1.5  # +-50 deg tail
    assert r["decisions"][-1] == 1  # the first decision after 10 periods (u = 0: a still pike)


def test_joint_commands_are_the_ncpg_in_float32(controller_fmu, ncpg_fmu):
    """The firmware's float32 N-CPG against NCPG.fmu (double) from the same start, up to the
    first decision (10 s: after it the agent commands other parameters)."""
    out = [f"{s}[{i}]" for s in ("theta", "dtheta") for i in range(1, 5)]
    d = np.pi / 180
    sv = {**{f"amplitude[{i + 1}]": a * d for i, a in enumerate(START[:4])},
          **{f"phase_lag[{i + 1}]": a * d for i, a in enumerate(START[4:])}}
    ref = simulate_fmu(str(ncpg_fmu), stop_time=9.99, step_size=0.01, start_values=sv, output=out)
    fw = simulate_fmu(str(controller_fmu), stop_time=9.99, step_size=0.01, output=out)
    # the first 0.3 s the firmware's joint speed limit (6.98 rad/s, docs/firmware.md) holds joints
    # 1 and 2 back while the oscillators grow from r0; from then on it writes the N-CPG's angles
    late = fw["time"] >= 0.5
    for i in range(1, 5):
        err = np.abs(fw[f"theta[{i}]"] - ref[f"theta[{i}]"])
        assert err[late].max() < 1e-5, (i, err[late].max())
        assert np.abs(fw[f"dtheta[{i}]"] - ref[f"dtheta[{i}]"])[late].max() < 1e-4
    for i in (3, 4):  # never limited
        assert np.abs(fw[f"theta[{i}]"] - ref[f"theta[{i}]"]).max() < 1e-5
    assert np.abs(fw["theta[1]"] - ref["theta[1]"])[~late].max() > 1e-3  # the limit did act at the start


def _slave(fmu: Path, tmp: Path, name: str = "c") -> FMU2Slave:
    md = read_model_description(str(fmu))
    d = tmp / name
    if not d.exists():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(d), modelIdentifier="Controller", instanceName=name)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def _run(s: FMU2Slave, k0: int, k1: int) -> np.ndarray:
    """Steps k0..k1-1 at 10 ms with a synthetic swim (u, v), every output after each."""
    rows = []
    for k in range(k0, k1):
        t = k * 0.01
        s.setReal([0, 1], [0.45 + 0.03 * np.sin(0.3 * t), 0.12 * np.sin(2 * np.pi * t) + 0.01 * np.cos(0.7 * t)])
        s.doStep(t, 0.01)
        rows.append(s.getReal(list(range(25))) + s.getInteger([0, 1, 2, 3]))
    return np.array(rows)


def test_fmu_state_round_trips_and_hostile_states_are_refused(controller_fmu, tmp_path):
    s = _slave(controller_fmu, tmp_path)
    _run(s, 0, 3000)  # 30 s: 7 decisions, 6 transitions stored
    state = s.getFMUstate()
    blob = bytes(s.serializeFMUstate(state))
    future = _run(s, 3000, 4200)  # to 42 s: online updates happen in here
    assert (future[0, 25], future[-1, 25]) == (7, 11) and future[0, 27] == 0 < future[-1, 27]
    s.setFMUstate(state)
    assert np.array_equal(_run(s, 3000, 4200), future)
    other = _slave(controller_fmu, tmp_path, "c")
    _run(other, 0, 10)
    restored = other.deSerializeFMUstate(blob)
    other.setFMUstate(restored)
    assert np.array_equal(_run(other, 3000, 4200), future)
    bad = [blob[:-1], blob[:100], blob[:-4] + bytes([blob[-4] ^ 1]) + blob[-3:],  # checksum
           blob[:200] + bytes([blob[200] ^ 0x40]) + blob[201:], b"", b"\0" * len(blob)]
    # well formed, checksum right, content wrong: the N-CPG's frequency (the first RfController
    # field after 4 amplitudes and 3 lags, behind the 80-byte header) at 1e30 Hz
    body = bytearray(blob[:-4])
    assert struct.unpack_from("<f", body, 80 + 28)[0] == pytest.approx(1.0)
    struct.pack_into("<f", body, 80 + 28, 1e30)
    bad.append(bytes(body) + struct.pack("<I", zlib.crc32(bytes(body))))
    for b in bad:
        with pytest.raises(FMICallException):
            other.deSerializeFMUstate(b)
    # the refusals changed nothing: the instance goes on as before
    other.setFMUstate(restored)
    assert np.array_equal(_run(other, 3000, 3100), future[:100])
    with pytest.raises(FMICallException):
        s.setReal([0], [float("nan")])
    with pytest.raises(FMICallException):
        s.setReal([2], [0.0])  # an output
    with pytest.raises(FMICallException):
        s.doStep(42.0, 0.0105)  # not a whole number of 1 ms ticks
    # a period whose lateral velocity range is beyond a sensor's (19.8 m/s > 10): the decision
    # refuses it, the step fails and changes nothing
    wild = _slave(controller_fmu, tmp_path, "c")
    for k in range(1000):
        wild.setReal([0, 1], [0.4, 9.9 * (-1) ** k])
        wild.doStep(k * 0.01, 0.01)
    before = wild.getReal(list(range(25))) + wild.getInteger([0, 1, 2, 3])
    for _ in range(2):
        with pytest.raises(FMICallException):
            wild.doStep(10.0, 0.01)
        assert wild.getReal(list(range(25))) + wild.getInteger([0, 1, 2, 3]) == before
    for x in (s, other, wild):
        x.terminate()
        x.freeInstance()


OFFSETS = r"""
#include <stddef.h>
#include "rf_fmu.c"
int main(void) {
    printf("%zu %zu %zu %zu %zu %zu %zu\n", offsetof(SimState, c.record.count), offsetof(SimState, c.record.params),
           offsetof(SimState, c.cpg.b), offsetof(SimState, c.cpg.db), offsetof(SimState, steps),
           offsetof(SimState, periods), sizeof(SimState));
    return 0;
}
"""


@pytest.fixture(scope="module")
def offsets(controller_fmu, tmp_path_factory) -> dict[str, int]:
    """Where SimState (rf_fmu.c) keeps the fields the crafted states change, from the compiler."""
    import subprocess
    from robofish_cosim.experiments.export.fmu import fmi_headers
    d, fw = tmp_path_factory.mktemp("offsets"), controller_fmu.parent
    (d / "off.c").write_text(OFFSETS)
    subprocess.run(["gcc", "-std=c99", "-DNCPG_FLOAT=1", '-DRF_FMU_GUID="x"', f"-I{ROOT / 'firmware' / 'fmu'}",
                    f"-I{fmi_headers()}", f"-I{fw}", str(d / "off.c"), *(str(fw / n) for n in
                    ("robofish_fw.c", "ncpg_core.c", "rf_agent.c", "rf_estimator.c")), "-lm", "-o", str(d / "off")], check=True)
    v = [int(x) for x in subprocess.run([str(d / "off")], capture_output=True, text=True, check=True).stdout.split()]
    return dict(zip(("count", "params", "b", "db", "steps", "periods", "size"), v))


def _crafted(blob: bytes, changes) -> bytes:
    """`blob` with (format, SimState offset, value) packed into its state, the checksum made right."""
    body = bytearray(blob[:-4])
    for fmt, off, value in changes:
        struct.pack_into(fmt, body, 80 + off, value)
    return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))


def test_crafted_states_with_a_right_checksum_are_refused(controller_fmu, offsets, tmp_path):
    """States well formed, checksum right, content no run can leave: a best-record entry
    outside [0, 60] deg or with amplitudes decreasing, filtered offsets at 3e38, counters
    beyond 2^30.  And a state at the counters' bound is taken, its step refused (error phase),
    what the FMU then holds still a state it takes: an accepted state never leads to a refused one."""
    s = _slave(controller_fmu, tmp_path)
    _run(s, 0, 3000)
    blob = bytes(s.serializeFMUstate(s.getFMUstate()))
    assert len(blob) == 80 + offsets["size"] + 4
    o = offsets
    assert struct.unpack_from("<i", blob, 80 + o["count"])[0] >= 1  # 7 decisions: the record holds some
    a0, a1 = struct.unpack_from("<2f", blob, 80 + o["params"])
    assert 0 <= a0 <= a1 <= 60
    s.deSerializeFMUstate(_crafted(blob, [("<f", o["params"], a0)]))  # the crafting itself is harmless
    big = 2 ** 30
    for changes in ([("<f", o["params"], 61.0)], [("<f", o["params"], -1.0)],
                    [("<f", o["params"], a1 + 1.0)] if a1 < 59 else [("<2f", o["params"], 50.0, 40.0)],
                    [("<f", o["b"], 3e38)], [("<f", o["db"], 3e38)], [("<f", o["db"] + 12, -3e38)],
                    [("<i", o["steps"], big + 1)], [("<i", o["periods"], big + 1)], [("<i", o["steps"], -1)]):
        with pytest.raises(FMICallException):
            s.deSerializeFMUstate(_crafted(blob, changes))
    # at the bound: one step to it, then fmi2DoStep refuses with fmi2Error instead of leaving a state
    near = s.deSerializeFMUstate(_crafted(blob, [("<i", o["steps"], big - 1)]))
    s.setFMUstate(near)
    s.setReal([0, 1], [0.45, 0.05])
    s.doStep(30.0, 0.01)
    at_bound = s.getFMUstate()
    assert struct.unpack_from("<i", bytes(s.serializeFMUstate(at_bound)), 80 + o["steps"])[0] == big
    before = s.getReal(list(range(25))) + s.getInteger([0, 1, 2, 3])
    with pytest.raises(FMICallException):
        s.doStep(30.01, 0.01)
    # the error phase: getters and the state functions still work, the values are the step's before
    assert s.getReal(list(range(25))) + s.getInteger([0, 1, 2, 3]) == before
    st = s.getFMUstate()
    again = s.deSerializeFMUstate(bytes(s.serializeFMUstate(st)))  # what it holds is a state it takes
    s.freeFMUstate(st)
    s.freeFMUstate(again)
    with pytest.raises(FMICallException):
        s.doStep(30.01, 0.01)  # no step in the error phase
    s.reset()  # and back to work
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setFMUstate(at_bound)
    s.exitInitializationMode()
    with pytest.raises(FMICallException):
        s.doStep(30.01, 0.01)
    s.freeInstance()


def test_a_state_set_in_initialisation_mode_survives_exit_initialization_mode(controller_fmu, tmp_path):
    s = _slave(controller_fmu, tmp_path)
    _run(s, 0, 3000)
    blob = bytes(s.serializeFMUstate(s.getFMUstate()))
    future = _run(s, 3000, 3600)
    md = read_model_description(str(controller_fmu))
    o = FMU2Slave(guid=md.guid, unzipDirectory=str(tmp_path / "c"), modelIdentifier="Controller", instanceName="o")
    o.instantiate()
    o.setupExperiment(startTime=0.0)
    o.enterInitializationMode()
    o.setFMUstate(o.deSerializeFMUstate(blob))
    o.exitInitializationMode()  # keeps the state: the replay buffer, the decisions go on from 30 s
    assert np.array_equal(_run(o, 3000, 3600), future)
    for x in (s, o):
        x.terminate()
        x.freeInstance()


def test_only_the_fmi_functions_are_exported(controller_fmu, tmp_path):
    """-fvisibility=hidden: two Controller.fmu builds loaded RTLD_GLOBAL in one process cannot
    bind to each other's firmware (rf_*, ncpg_*): only fmi2* is exported."""
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("no nm")
    import subprocess
    with zipfile.ZipFile(controller_fmu) as z:
        so = tmp_path / "Controller.so"
        so.write_bytes(z.read("binaries/linux64/Controller.so"))
    out = subprocess.run([nm, "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    names = [line.split()[-1] for line in out.splitlines() if line.split() and line.split()[-2] in "TtDdBbRr"]
    assert "fmi2DoStep" in names and "fmi2Instantiate" in names
    assert [n for n in names if not n.startswith("fmi2")] == []


def test_instantiate_says_why_it_refuses_an_instance_name(controller_fmu, tmp_path):
    from fmpy import calloc, free
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
        fmi2CallbackFreeMemoryTYPE
    md = read_model_description(str(controller_fmu))
    d = tmp_path / "c"
    with zipfile.ZipFile(controller_fmu) as z:
        z.extractall(d)
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(d), modelIdentifier="Controller", instanceName="x")
    logged = []

    def logger(env, name, status, category, message, *args):
        logged.append(message.decode())
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    for name in (b"", b"n" * 1025):
        assert not s.fmi2Instantiate(name, 1, md.guid.encode(), b"", cb, 0, 0)
    assert len(logged) == 2 and all("instance name" in m for m in logged), logged
    c = s.fmi2Instantiate(b"n" * 1024, 1, md.guid.encode(), b"", cb, 0, 0)
    assert c and logged == logged[:2]
    s.fmi2FreeInstance(c)


def _scenarios(tmp: Path, fmu: Path, servo: bool, duration: float) -> tuple[Path, Path]:
    """(the [system] scenario with Controller.fmu in the loop, the same swim for `robofish adapt`).
    servo: the standard servos between the commands and the torque-driven pike (SERVO_SYSTEM,
    which steps the N-CPG, here the controller, after the pike: input_timing = 1)."""
    shutil.copy(fmu, tmp / "Controller.fmu")
    common = (f'name = "sil"\nconfiguration = "paper"\nduration = {duration}\n'
              + ('servo = "standard"\n' if servo else "") +
              '\n[[disturbance]]\ntype = "current"\nvelocity = [-0.1, 0.0]\nstart = 10.0\n')
    order = '["pike", "servo", "ncpg", "controller"]' if servo else '["controller", "ncpg", "pike"]'
    conn = [("pike.u", "controller.u"), ("pike.v", "controller.v")] + \
        [(f"controller.{s}[{i}]", f"pike.{s}[{i}]") for s in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]
    system = (f'\n[system]\norder = {order}\n\n[[system.fmu]]\nname = "controller"\n'
              'path = "Controller.fmu"\nmodel = "Controller"\n'
              + "".join(f'\n[[system.connection]]\nfrom = "{a}"\nto = "{b}"\n' for a, b in conn)
              + "\n[parameters.controller]\n"  # the N-CPG starts at the [cpg] default, as the co-simulation's
              + "".join(f'"cpg_amplitude_deg[{i + 1}]" = {v}\n' for i, v in enumerate(PAPER[:4]))
              + "".join(f'"cpg_phase_lag_deg[{i + 1}]" = {v}\n' for i, v in enumerate(PAPER[4:]))
              + f"input_timing = {int(servo)}\n")
    (tmp / "sil.toml").write_text(common + system)
    (tmp / "ref.toml").write_text(common)
    return tmp / "sil.toml", tmp / "ref.toml"


@pytest.mark.parametrize("servo, duration, decisions, bounds", [
    (False, DURATION, 13, (5e-5, 1e-5, 1e-2)),  # measured: 2.7e-5 m/s, 2.1e-6 m/s, 5.1e-3
    (True, 22.01, 5, (1e-4, 1e-4, 3e-2))])       # measured: 3.6e-5 m/s, 5.7e-5 m/s, see docs
def test_closed_loop_makes_the_decisions_of_robofish_adapt(controller_fmu, tmp_path, servo, duration, decisions,
                                                           bounds):
    from robofish_cosim.experiments.adaptation.adapt import adapt
    from robofish_cosim.io.trace_reader import read_trace
    sil, ref = _scenarios(tmp_path, controller_fmu, servo, duration)
    assert cli_main(["run", str(sil), "--out", str(tmp_path / "out_sil"), "--no-plots", "--quiet"]) == 0
    tab = read_trace(tmp_path / "out_sil" / "trace.mcap").table("/fmu/values")
    n = np.asarray(tab["controller.decisions"])
    at = np.nonzero(np.diff(n))[0] + 1  # the samples just after each decision
    fw = {k: np.asarray(tab[f"controller.{k}"])[at] for k in ("action", "reward", "mean_u", "v_range",
                                                                "online_updates", "reverted")}
    py = adapt(ref, AGENT, tmp_path / "out_ref", seed=0).controller.decisions
    assert len(at) == len(py) == decisions
    # the same moments: the FMU decides at the start of the step that begins at the period's end
    assert np.allclose(np.asarray(tab["t"])[at] - 0.01, [d["t"] for d in py])
    assert fw["action"].tolist() == [-1 if d["reverted"] else d["action_index"] for d in py]
    assert fw["online_updates"].tolist() == [d["online_updates"] for d in py]
    print("online updates", fw["online_updates"].tolist())
    assert fw["online_updates"][-1] == (0 if servo else 20)  # 4 gradient steps a decision from the 9th
    # the measurements the decisions were made on: the float32 N-CPG's phase drift (docs/firmware.md)
    # moves the pike's speeds a little, and a range (max - min of v) sampled at 10 ms moves most
    err = {k: np.abs(fw[k] - np.array([d[k] for d in py])) for k in ("mean_u", "v_range", "reward")}
    print({k: float(e.max()) for k, e in err.items()})
    assert [err[k].max() < b for k, b in zip(("mean_u", "v_range", "reward"), bounds)] == [True] * 3, err
    # the system exports as SSP with the firmware FMU in it
    ssp = tmp_path / "sil.ssp"
    assert cli_main(["export-ssp", str(ssp), "--scenario", str(sil)]) == 0
    with zipfile.ZipFile(ssp) as z:
        assert any(n.endswith("Controller.fmu") for n in z.namelist())
        ssd = z.read("SystemStructure.ssd").decode()
    assert 'name="controller"' in ssd and "theta[4]" in ssd
    if not servo:  # another tool runs it: fmpy.ssp (Jacobi), the firmware's first decision at 10 s
        from fmpy.ssp.simulation import simulate_ssp
        from fmpy.ssp.ssd import read_ssv
        from robofish_cosim.io.ssp import SSV_RESOURCE
        res = simulate_ssp(str(ssp), stop_time=10.1, step_size=0.01, parameter_set=read_ssv(str(ssp), SSV_RESOURCE))
        assert res["controller.decisions"][-1] == 1 and res["controller.action"][-1] == fw["action"][0]
        assert abs(res["controller.mean_u"][-1] - fw["mean_u"][0]) < 1e-3


SANITIZED_SESSION = r'''
import sys, zipfile, numpy as np
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
fmu, d = sys.argv[1], sys.argv[2]
zipfile.ZipFile(fmu).extractall(d)
md = read_model_description(fmu)
s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Controller", instanceName="asan")
s.instantiate(); s.setupExperiment(startTime=0.0); s.setInteger([4], [0]); s.enterInitializationMode()
s.exitInitializationMode()
for k in range(4000):
    t = k * 0.01
    s.setReal([0, 1], [0.45 + 0.03 * np.sin(0.3 * t), 0.12 * np.sin(2 * np.pi * t)])
    s.doStep(t, 0.01)
st = s.getFMUstate()
blob = bytes(s.serializeFMUstate(st))
refused = 0
for bad in (blob[:-1], blob[:8], blob[:-4] + bytes([blob[-4] ^ 1]) + blob[-3:], b"\0" * len(blob)):
    try:
        s.deSerializeFMUstate(bad)
    except FMICallException:
        refused += 1
for call in (lambda: s.setReal([0], [float("nan")]), lambda: s.setReal([99], [0.0]), lambda: s.getReal([99]),
             lambda: s.getInteger([99]), lambda: s.setInteger([4], [1]), lambda: s.doStep(40.0, 0.0105),
             lambda: s.doStep(41.0, 0.01), lambda: s.enterInitializationMode()):
    try:
        call()
    except FMICallException:
        refused += 1
s.setFMUstate(s.deSerializeFMUstate(blob))
s.doStep(40.0, 0.01)
s.freeFMUstate(st)
s.reset(); s.freeInstance()
print("refused", refused, "done", flush=True)
'''


def test_sanitized_fmu_survives_wrong_calls_and_hostile_states(controller_fmu, tmp_path):
    """ASan and UBSan (no recovery) on the wrapper and the firmware through a session with
    online learning, state round trips, hostile states and wrong calls."""
    import os
    import subprocess
    import sys
    from robofish_cosim.experiments.export.fmu import build_fmu
    libs = [subprocess.run(["gcc", f"-print-file-name={n}"], capture_output=True, text=True).stdout.strip()
            for n in ("libasan.so", "libubsan.so")]
    if not all(Path(p).is_absolute() for p in libs):
        pytest.skip("gcc has no libasan/libubsan")
    fmu = build_fmu(controller_fmu.parent, tmp_path / "Controller.fmu", "agent.pt", 0, START,
                    extra_flags=("-fsanitize=address,undefined,float-cast-overflow",
                                 "-fno-sanitize-recover=undefined,float-cast-overflow", "-fno-omit-frame-pointer",
                                 "-g", "-O1"))
    env = dict(os.environ, LD_PRELOAD=":".join(libs), ASAN_OPTIONS="detect_leaks=0:halt_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    r = subprocess.run([sys.executable, "-c", SANITIZED_SESSION, str(fmu), str(tmp_path / "unz")], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr, \
        r.stderr[-3000:]
    assert "refused 12 " in r.stdout, (r.stdout, r.stderr[-2000:])


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_a_missing_or_failing_gcc_changes_nothing_on_disk(controller_fmu, tmp_path, monkeypatch, capsys):
    """export-firmware --fmu compiles before it opens the output folder: the previous export
    stays as it was (nothing moved to previous/, no temporary file), a new folder is not made;
    the error names gcc's first "error:" line."""
    out = tmp_path / "fw"
    shutil.copytree(controller_fmu.parent, out)
    before = _tree(out)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake = bin_dir / "gcc"
    fake.write_text("#!/bin/sh\necho 'In file included from rf_fmu.c:1:' >&2\n"
                    "echo 'rf_fmu.c:7:3: error: the fake compiler refuses' >&2\nexit 1\n")
    fake.chmod(0o755)
    args = ["export-firmware", "--agent", str(AGENT), "--fmu", "--out"]
    monkeypatch.setenv("PATH", str(bin_dir))
    for where in (out, tmp_path / "new"):
        capsys.readouterr()
        assert cli_main(args + [str(where)]) != 0
        err = capsys.readouterr().err
        assert "gcc failed: rf_fmu.c:7:3: error: the fake compiler refuses" in err and "Traceback" not in err, err
    fake.unlink()  # no gcc at all
    assert cli_main(args + [str(out)]) != 0
    assert "gcc not found" in capsys.readouterr().err
    assert _tree(out) == before and not (tmp_path / "new").exists()


def test_a_refused_fmu_leaves_no_staged_zip(controller_fmu, tmp_path, monkeypatch):
    """The zip is staged under the project's temporary name (outputs.atomic_path) and
    removed when fmpy refuses it."""
    import fmpy.validation
    from robofish_cosim.errors import InputError
    from robofish_cosim.experiments.export.fmu import build_fmu
    seen = []

    def refuse(path):
        seen.append(Path(path).name)
        return ["a made-up problem"]
    monkeypatch.setattr(fmpy.validation, "validate_fmu", refuse)
    out = tmp_path / "o"
    out.mkdir()
    with pytest.raises(InputError, match="fmpy refused Controller.fmu: a made-up problem"):
        build_fmu(controller_fmu.parent, out / "Controller.fmu", "agent.pt", 0, START)
    assert len(seen) == 1 and seen[0].startswith(".Controller.fmu.") and seen[0].endswith(".tmp")
    assert list(out.iterdir()) == []
