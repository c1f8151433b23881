"""`robofish export-firmware` (issue 16, docs/firmware.md): the exported C library, compiled
for the host, held to what it was made from: the N-CPG FMU, torch, the Python online
learner and `robofish adapt`; the FMU's own outputs unchanged by the physics split."""
from __future__ import annotations

import ctypes
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from firmware_lib import (SCHEDULE, Decision, Firmware, agent_define, build_host_library, export_once, farray,
                          random_schedule, random_transitions, servo_limited)
from robofish_cosim.experiments.export.firmware import FIRMWARE_OUTPUTS, export_firmware
from robofish_cosim.paths import SCENARIO_DIR
from robofish_cosim.task.objective import OBS_HIGH, OBS_LOW

ROOT = Path(__file__).resolve().parent.parent
AGENT = SCENARIO_DIR.parent / "agents" / "trained" / "seed0" / "agent.pt"  # `robofish train --seed 0`
#: the last commit before the N-CPG physics moved into fmu_src/ncpg/ncpg_core.c
PRE_SPLIT_COMMIT = "053db3f"
DEG = np.float32(0.017453292519943295)  # DEG_TO_RAD of robofish_fw.c
DT = 1e-3
RF_OK, RF_BAD_ARGUMENT, RF_NOT_FINITE, RF_BAD_CHECKSUM = 0, 1, 3, 4
RF_LAYER_FORMAT = 1
@pytest.fixture(scope="module")
def firmware_dir(tmp_path_factory) -> Path:
    return export_once(tmp_path_factory, "firmware")


@pytest.fixture(scope="module")
def host_lib(firmware_dir) -> Path:
    return build_host_library(firmware_dir, firmware_dir / "librobofish_fw.so")


class NcpgFmu:
    """NCPG.fmu stepped at dt through fmpy, inputs as the firmware holds them (float32)."""

    def __init__(self, fmu: Path, name: str = "ncpg"):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                           modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.s.instantiate()
        self.s.setupExperiment(startTime=0.0)
        self.s.enterInitializationMode()
        self.s.exitInitializationMode()
        self.outputs = [self.vr[f"{n}[{i}]"] for n in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]

    def set(self, name: str, values) -> None:
        values = [float(v) for v in np.atleast_1d(values)]
        refs = [self.vr[f"{name}[{i + 1}]"] for i in range(len(values))] if len(values) > 1 else [self.vr[name]]
        self.s.setReal(refs, values)

    def command(self, c: dict) -> None:
        self.set("amplitude", np.float32(c["a"]) * DEG)   # what rf_cpg_command computes, bit for bit
        self.set("phase_lag", np.float32(c["p"]) * DEG)
        self.set("frequency", np.float32(c["f"]))
        self.set("offset", np.float32(c["o"]) * DEG)

    def step(self, t: float) -> np.ndarray:
        self.s.doStep(t, DT)
        return np.array(self.s.getReal(self.outputs))

    def close(self) -> None:
        self.s.terminate()
        self.s.freeInstance()


def run_schedule(step_fmu=None, firmware: Firmware | None = None, seconds: float = 60.0, schedule=SCHEDULE):
    """theta (and the FMU's 12 outputs) after every step of `schedule`."""
    n = int(round(seconds / DT))
    fmu_out, fw_theta = np.zeros((n, 12)), np.zeros((n, 4))
    events = list(schedule)
    for k in range(n):
        t = k * DT
        while events and events[0][0] <= t + 1e-9:
            c = events.pop(0)[1]
            if step_fmu is not None:
                step_fmu.command(c)
            if firmware is not None:
                assert firmware.command(c["a"], c["p"], c["f"], np.float32(c["o"]) * DEG) == 0
        if step_fmu is not None:
            fmu_out[k] = step_fmu.step(t)
        if firmware is not None:
            fw_theta[k] = firmware.tick()[0]
    return fmu_out, fw_theta


# ---------------------------------------------------------------- the FMU after the split

def test_ncpg_fmu_outputs_are_bit_identical_to_the_pre_split_build(ncpg_fmu, tmp_path):
    """The physics split (ncpg_core.c) changed no bit of NCPG.fmu's outputs: the FMU built
    from the sources of the commit before it, stepped through the same 60 s, agrees exactly."""
    if shutil.which("git") is None or subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", PRE_SPLIT_COMMIT],
                                                    capture_output=True).returncode != 0:
        pytest.skip(f"no git history with commit {PRE_SPLIT_COMMIT} to build the pre-split NCPG.fmu from")
    old = tmp_path / "old"
    old.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", PRE_SPLIT_COMMIT, "fmu_src", "fmu_build", "build_fmus.py"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    r = subprocess.run([sys.executable, "build_fmus.py", "NCPG", "--win64", "off", "--out", str(old / "fmus")],
                       cwd=old, capture_output=True, text=True, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(old)})
    assert r.returncode == 0, r.stderr
    a, b = NcpgFmu(old / "fmus" / "NCPG.fmu", "old"), NcpgFmu(ncpg_fmu, "new")
    try:
        before, _ = run_schedule(a)
        after, _ = run_schedule(b)
    finally:
        a.close()
        b.close()
    assert np.abs(before).max() > 0.5
    assert np.array_equal(before.view(np.uint64), after.view(np.uint64))


# ---------------------------------------------------------------- equivalence

def test_firmware_cpg_follows_the_fmu_within_1e5_rad_over_60_s(ncpg_fmu, host_lib, firmware_dir):
    """The float32 N-CPG of the firmware (the same ncpg_core.c) against NCPG.fmu in double,
    one tick per 1 ms step, through amplitude, lag, frequency and offset changes; the
    firmware's servo limits applied to the FMU's angles (the 40 deg tail at 1.7 Hz asks
    for 7.5 rad/s, more than the standard servo's 7.0)."""
    fmu = NcpgFmu(ncpg_fmu)
    try:
        start = SCHEDULE[0][1]  # NCPG.fmu's start values (model.toml): the oscillators start on their lags
        ref, theta = run_schedule(fmu, Firmware(host_lib, start["a"], start["p"]))
    finally:
        fmu.close()
    limited = servo_limited(ref[:, :4], agent_define(firmware_dir, "RF_JOINT_LIMIT_RAD"),
                            agent_define(firmware_dir, "RF_JOINT_STEP_MAX_RAD"))
    err = np.abs(theta - limited)
    assert np.abs(ref[:, 3]).max() > 0.9            # the tail swings up to 55 deg: the test is not idle
    assert np.abs(limited - ref[:, :4]).max() > 1e-3  # the slew limit acted: the comparison covers it
    assert err.max() < 1e-5, (err.max(), np.unravel_index(err.argmax(), err.shape))


#: docs/firmware.md, "Equivalence, measured": the float32 N-CPG's distance from NCPG.fmu on
#: random schedules grows about linearly with time (the oscillators' phase): (horizon s, bound rad)
DRIFT_BOUNDS = ((30.0, 1e-5), (60.0, 2e-5), (120.0, 4e-5))


@pytest.mark.parametrize("seed", [1, 2])
def test_firmware_cpg_drift_over_120_s_of_random_schedules_is_as_documented(ncpg_fmu, tmp_path, seed):
    """120 s of random commands (tests/firmware_lib.py random_schedule): the firmware's N-CPG
    stays within the documented bound of each horizon.  Exported with an unreachable joint
    speed limit, so that what is compared is the integration, not the servo's slew."""
    export_firmware(AGENT, tmp_path, joint_speed_limit=1e4)
    lib = build_host_library(tmp_path, tmp_path / "librobofish_fw.so")
    start = SCHEDULE[0][1]
    fw = Firmware(lib, start["a"], start["p"])
    fmu = NcpgFmu(ncpg_fmu)
    try:
        ref, theta = run_schedule(fmu, fw, 120.0, random_schedule(seed, 120.0))
    finally:
        fmu.close()
    assert fw.limits() == (0, 0)
    stated = ", ".join(f"{b:.0e} rad within {h:.0f} s".replace("e-05", "e-5") for h, b in DRIFT_BOUNDS)
    assert stated in (ROOT / "docs" / "firmware.md").read_text(), f"docs/firmware.md does not state: {stated}"
    worst = np.maximum.accumulate(np.abs(theta - ref[:, :4]).max(axis=1))
    for horizon, bound in DRIFT_BOUNDS:
        assert worst[int(round(horizon / DT)) - 1] < bound, (horizon, worst[int(round(horizon / DT)) - 1])
    assert np.abs(ref[:, :4]).max() > 0.7


def test_q_values_match_torch_on_10000_observations(host_lib):
    """Against the agent as it acts (DQNAgent.q_values, one observation at a time; torch's
    batched forward differs from that by up to 1.1e-5 itself, docs/firmware.md)."""
    from agents.dqn import load_agent
    agent = load_agent(AGENT)
    rng = np.random.default_rng(1)
    obs = rng.uniform(OBS_LOW, OBS_HIGH, size=(10000, len(OBS_LOW))).astype(np.float32)
    q_torch = np.array([agent.q_values(o) for o in obs])
    fw = Firmware(host_lib)
    q_c = np.array([fw.q_values(o) for o in obs])
    assert np.abs(q_c - q_torch).max() < 1e-5
    assert np.array_equal(q_c.argmax(axis=1), q_torch.argmax(axis=1))
    assert len(set(q_torch.argmax(axis=1))) > 1     # the observations reach more than one greedy action


def test_online_update_matches_the_python_learner(host_lib):
    """100 observed transitions (372 gradient steps of the output layer, the minibatches drawn
    by the same PCG64 stream) leave the firmware's output layer within 1e-5 of agents/online.py's."""
    import torch
    from agents.online import OnlineConfig, load_agent
    torch.set_num_threads(1)
    agent = load_agent(AGENT, online=OnlineConfig())
    w0 = agent.q.net[-1].weight.detach().numpy().copy()
    fw = Firmware(host_lib)
    losses = []
    for obs, a, r, nxt, term in random_transitions(100):
        lp = agent.observe(obs, a, float(r), nxt, term)
        lc = fw.learn(obs, a, r, nxt, term)
        assert (lp is None) == (lc is None)
        if lp is not None:
            losses.append((lp, lc))
    assert agent.online_updates == 4 * (100 - 7)
    w, b = fw.head()
    w_py, b_py = agent.q.net[-1].weight.detach().numpy(), agent.q.net[-1].bias.detach().numpy()
    assert np.abs(w_py - w0).max() > 1e-2                 # the layer did learn
    assert np.abs(w - w_py).max() < 1e-5 and np.abs(b - b_py).max() < 1e-5
    lp, lc = np.array(losses).T
    assert np.allclose(lc, lp, rtol=1e-4, atol=1e-6)


def test_hostile_arguments_change_nothing(host_lib):
    """Out-of-range or non-finite commands and measurements are refused (RF_BAD_ARGUMENT)
    and leave the controller byte for byte as it was."""
    fw = Firmware(host_lib)
    before = bytes(fw.buf)
    nan, inf = float("nan"), float("inf")
    assert fw.command([10, 15, 20, 25], [30, 15, 15], nan) == RF_BAD_ARGUMENT
    assert fw.command([10, 15, 20, 25], [30, 15, 15], 20.0) == RF_BAD_ARGUMENT
    assert fw.command([10, 15, 20, 61], [30, 15, 15], 1.0) == RF_BAD_ARGUMENT
    assert fw.command([10, 15, 20, 25], [30, -1, 15], 1.0) == RF_BAD_ARGUMENT
    assert fw.command([10, 15, 20, 25], [30, 15, 15], 1.0, [0, 0, 0, 0.5]) == RF_BAD_ARGUMENT
    for u, v in ((nan, 0.1), (0.2, nan), (0.2, -0.1), (inf, 0.1), (11.0, 0.1), (0.2, 10.5)):
        assert fw.lib.rf_decide(fw.buf, u, v, ctypes.byref(Decision())) == RF_BAD_ARGUMENT
    ok = [10, 15, 20, 25, 30, 15, 15, 0.2]
    assert fw.learn_status([10, 15, 20, 25, 30, 15, 15, nan], 3, 1.0, ok, False) == (RF_BAD_ARGUMENT, None)
    assert fw.learn_status(ok, 15, 1.0, ok, False) == (RF_BAD_ARGUMENT, None)
    assert fw.learn_status(ok, 3, inf, ok, False) == (RF_BAD_ARGUMENT, None)
    assert bytes(fw.buf) == before
    fresh = ctypes.create_string_buffer(fw.lib.rf_controller_size())
    assert fw.lib.rf_init(fresh, farray([20, 15, 20, 25], 4), None) == RF_BAD_ARGUMENT  # amplitudes decrease
    assert fw.lib.rf_init(None, None, None) == RF_BAD_ARGUMENT
    assert fw.lib.rf_init(fresh, farray([20, 25, 30, 35], 4), farray([0, 60, 5], 3)) == 0


def test_learn_refuses_observations_outside_the_observation_space(host_lib):
    """rf_learn stores only transitions inside the env's observation space (OBS_LOW,
    OBS_HIGH of task/objective.py): just outside, RF_BAD_ARGUMENT and no byte changed;
    the bounds themselves are accepted."""
    fw = Firmware(host_lib)
    before = bytes(fw.buf)
    inside = np.array([10, 15, 20, 25, 30, 15, 15, 0.2], dtype=np.float32)
    for k, (lo, hi) in enumerate(zip(OBS_LOW, OBS_HIGH)):
        for bad in (np.nextafter(lo, np.float32(-np.inf)), np.nextafter(hi, np.float32(np.inf))):
            obs = inside.copy()
            obs[k] = bad
            assert fw.learn_status(obs, 3, 1.0, inside, False) == (RF_BAD_ARGUMENT, None), (k, bad)
            assert fw.learn_status(inside, 3, 1.0, obs, False) == (RF_BAD_ARGUMENT, None), (k, bad)
    assert bytes(fw.buf) == before
    assert fw.learn_status(OBS_LOW, 3, 1.0, OBS_HIGH, False) == (RF_OK, None)   # stored: nothing to learn yet
    assert bytes(fw.buf) != before


def test_q_values_refuse_nan_and_report_an_overflowing_layer(host_lib):
    """rf_q_values returns a status: a NaN, inf or out-of-space observation is refused with
    q all NaN (not the finite values a ReLU turning NaN into 0 gave); a layer whose values
    overflow gives RF_NOT_FINITE, and rf_decide then keeps its parameters."""
    fw = Firmware(host_lib)
    inside = np.array([10, 15, 20, 25, 30, 15, 15, 0.2], dtype=np.float32)
    for k, bad in ((0, np.nan), (7, np.nan), (3, np.inf), (7, -np.inf), (7, 2.5), (5, 61.0)):
        obs = inside.copy()
        obs[k] = bad
        status, q = fw.q_status(obs)
        assert status == RF_BAD_ARGUMENT and np.isnan(q).all(), (k, bad, status, q)
    assert fw.q_status(inside)[0] == RF_OK and np.isfinite(fw.q_status(inside)[1]).all()
    w, b, _ = fw.saved_head()
    huge_w, huge_b = np.where(w >= 0, 3e38, -3e38).astype(np.float32), np.full(15, 3e38, dtype=np.float32)
    assert fw.restore_head(huge_w, huge_b, layer_crc(huge_w, huge_b, network(fw))) == RF_OK
    status, q = fw.q_status(inside)
    assert status == RF_NOT_FINITE and not np.isfinite(q).all()
    params = fw.parameters()
    d = Decision()
    assert fw.lib.rf_decide(fw.buf, 0.2, 0.05, ctypes.byref(d)) == RF_NOT_FINITE
    assert fw.parameters() == params and not d.reverted


def network(fw: Firmware) -> int:
    return int(agent_define(fw.src_dir, "RF_NETWORK_ID"))


def layer_crc(w, b, network_id: int, fmt: int = RF_LAYER_FORMAT) -> int:
    """The check value robofish_fw.h defines, computed with zlib."""
    data = struct.pack("<II", fmt, network_id) + np.asarray(w, dtype="<f4").tobytes() + np.asarray(b, dtype="<f4").tobytes()
    return zlib.crc32(data)


def test_output_layer_survives_a_reboot_and_bad_data_is_refused(host_lib):
    """rf_get_output_layer / rf_set_output_layer: a learned layer saved with its CRC-32 and
    restored into a fresh controller gives the same Q values; a wrong size, a non-finite
    value, a flipped bit, another format or another network's id are refused, changing
    nothing."""
    trained = Firmware(host_lib)
    for obs, a, r, nxt, term in random_transitions(30):
        trained.learn(obs, a, r, nxt, term)
    w, b, crc = trained.saved_head()
    assert crc == layer_crc(w, b, network(trained))
    rebooted = Firmware(host_lib)
    probe = np.array([20, 25, 30, 35, 30, 15, 15, 0.25], dtype=np.float32)
    assert not np.array_equal(rebooted.q_values(probe), trained.q_values(probe))  # it did learn
    before = bytes(rebooted.buf)
    bad_value = w.copy()
    bad_value[3, 7] = np.nan
    flipped = w.copy()
    flipped.view(np.uint32)[0, 0] ^= 1
    refusals = [(rebooted.restore_head(w, b, crc, n_w=w.size - 1), RF_BAD_ARGUMENT),
                (rebooted.restore_head(w, b, crc, n_b=14), RF_BAD_ARGUMENT),
                (rebooted.restore_head(bad_value, b, layer_crc(bad_value, b, network(trained))), RF_BAD_ARGUMENT),
                (rebooted.restore_head(flipped, b, crc), RF_BAD_CHECKSUM),
                (rebooted.restore_head(w, b, crc ^ 0x80000000), RF_BAD_CHECKSUM),
                (rebooted.restore_head(w, b, layer_crc(w, b, network(trained), fmt=2)), RF_BAD_CHECKSUM),
                (rebooted.restore_head(w, b, layer_crc(w, b, network(trained) ^ 1)), RF_BAD_CHECKSUM)]
    assert [got for got, _ in refusals] == [want for _, want in refusals]
    assert bytes(rebooted.buf) == before
    assert rebooted.restore_head(w, b, crc) == RF_OK
    assert np.array_equal(rebooted.q_values(probe), trained.q_values(probe))
    w2, b2, crc2 = rebooted.saved_head()
    assert np.array_equal(w2, w) and np.array_equal(b2, b) and crc2 == crc


def test_joint_commands_stay_within_the_servo_travel_and_speed_at_10_hz(host_lib, firmware_dir):
    """The stress command (10 Hz, 60 deg amplitudes, 25 deg offsets) asks for far more than
    a servo does; what rf_cpg_tick writes stays within +-90 deg and moves at most the
    standard servo's no-load speed per tick, and rf_joint_limits says so."""
    from robofish_cosim.cosim.servo_system import SERVO_PRESETS
    travel = agent_define(firmware_dir, "RF_JOINT_LIMIT_RAD")
    step = agent_define(firmware_dir, "RF_JOINT_STEP_MAX_RAD")
    assert travel <= np.pi / 2 and np.isclose(travel, np.pi / 2)
    assert np.isclose(step, SERVO_PRESETS["standard"]["no_load_speed"] * DT, rtol=1e-6)
    fw = Firmware(host_lib)
    assert fw.command([60, 60, 60, 60], [0, 0, 0], 10.0, np.full(4, 25.0) * DEG) == 0
    theta = np.array([fw.tick()[0] for _ in range(3000)])
    bits, ticks = fw.limits()
    assert np.abs(theta).max() <= travel
    assert np.abs(np.diff(theta, axis=0)).max() <= step + np.spacing(np.float32(travel))  # to float32 rounding
    assert np.ptp(theta[1000:], axis=0).min() > np.radians(15)   # the joints do swing: not stuck
    assert ticks > 1000 and bits & 0xf0                     # the speed limit acted, and is reported


def test_paper_gait_is_not_limited(host_lib):
    """At the paper's gait (its initial and, once swimming, the agent's optimised parameters,
    1 Hz) no limit acts: the joint commands are the N-CPG's, held to the FMU by the
    equivalence tests."""
    from robofish_cosim.task.paper import PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG
    initial = Firmware(host_lib, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG)
    theta = np.array([initial.tick()[0] for _ in range(5000)])
    assert initial.limits() == (0, 0)
    assert np.abs(theta).max() > np.radians(20)
    # the optimised gait: its start from rest may ask the front joints for more than the
    # servo's speed for a few ticks (the oscillators' growth to their limit cycle); once
    # swimming, nothing is limited
    optimised = Firmware(host_lib)
    for _ in range(2000):
        optimised.tick()
    _, start_up = optimised.limits()
    assert start_up < 100
    theta = np.array([optimised.tick()[0] for _ in range(3000)])
    assert optimised.limits() == (0, start_up)
    assert np.abs(theta).max() > np.radians(20)


# ---------------------------------------------------------------- closed loop

class FirmwareController:
    """The exported controller (C, through ctypes) on the co-simulated pike, in the rhythm of
    AgentController (first decision after RF_FIRST_DECISION periods, then every RF_EVERY):
    the period's mean forward speed and lateral-velocity range go in, the CPG command the
    firmware decides goes to the co-simulation."""

    type = "firmware"

    def __init__(self, lib: Path, every: int = 3, first_decision: int = 10):
        self.fw = Firmware(lib)
        self.every, self.first_decision = every, first_decision
        self.periods = 0
        self.decisions: list[Decision] = []

    def start(self, system) -> None:
        amps, lags = self.fw.parameters()  # the exported start parameters (best_params.json)
        system.set_cpg(amplitudes_deg=amps, phase_lags_deg=lags)

    def act(self, system, period):
        self.periods += 1
        if self.periods < self.first_decision or (self.periods - self.first_decision) % self.every:
            return None
        d = self.fw.decide(float(np.mean(period.u)), float(np.ptp(period.v)))
        amps, lags = [float(x) for x in d.amplitudes_deg], [float(x) for x in d.lags_deg]
        if (amps, lags) != (list(system.command.amplitudes_deg), list(system.command.phase_lags_deg)):
            system.set_cpg(amplitudes_deg=amps, phase_lags_deg=lags)
        self.decisions.append(d)
        return None


def short_fault_scenario(tmp_path, duration: float = 60.0) -> Path:
    p = tmp_path / "short_fault.toml"
    p.write_text(f'name = "short_fault"\nduration = {duration}\n'
                 '[[disturbance]]\ntype = "actuator_fault"\njoint = 4\nefficiency = 0.4\nstart = 20.0\n')
    return p


def test_closed_loop_decisions_match_robofish_adapt(host_lib, tmp_path):
    """The C controller on the co-simulated pike (actuator fault at 20 s) decides what
    `robofish adapt` with the same agent and seed decides, decision for decision: the same
    greedy actions and reverts, the same parameters, rewards and Q values to float32."""
    from robofish_cosim.experiments.adaptation.adapt import adapt
    from robofish_cosim.experiments.single_run.run import run_scenario
    from robofish_cosim.scenario import load_scenario
    sc_file = short_fault_scenario(tmp_path)
    py = adapt(sc_file, AGENT, tmp_path / "adapt", seed=0).controller.decisions
    ctl = FirmwareController(host_lib)
    run_scenario(load_scenario(sc_file), tmp_path / "firmware", controller=ctl, trace=False, plots=False)
    c = ctl.decisions
    assert len(c) == len(py) == 17
    assert [d.greedy_action for d in c] == [d["action_index"] for d in py]
    assert [bool(d.reverted) for d in c] == [d["reverted"] for d in py]
    assert [list(d.amplitudes_deg) for d in c] == [d["amplitudes_deg"] for d in py]
    assert [list(d.lags_deg) for d in c] == [d["phase_lags_deg"] for d in py]
    reward_py = np.array([d["reward"] for d in py])
    assert np.allclose([d.reward for d in c], reward_py, rtol=1e-5, atol=1e-5)
    assert np.abs(np.array([list(d.q) for d in c]) - np.array([d["q_values"] for d in py])).max() < 1e-4
    assert [d.updates for d in c] == [d["online_updates"] for d in py] and c[-1].updates > 0
    # the run exercised what the firmware has to get right: learning, and a change of parameters
    assert len({tuple(d["amplitudes_deg"] + d["phase_lags_deg"]) for d in py}) > 1


# ---------------------------------------------------------------- the verb

def test_export_firmware_verb_writes_the_library_and_names_bad_input(tmp_path, capsys):
    from robofish_cosim.cli import main as cli
    out = tmp_path / "fw"
    assert cli(["export-firmware", "--agent", str(AGENT), "--out", str(out), "--start", "initial", "--seed", "3"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(FIRMWARE_OUTPUTS)
    header = (out / "rf_agent.h").read_text()
    import numpy as np_
    state = np_.random.default_rng(3).bit_generator.state["state"]["state"]
    assert f"#define RF_PCG_STATE_LO {state & ((1 << 64) - 1)}ull" in header     # --seed reaches the sampler
    assert "1.0e+01f, 1.5e+01f, 2.0e+01f, 2.5e+01f" in (out / "rf_agent.c").read_text()  # --start initial
    assert (out / "ncpg_core.c").read_text() == (ROOT / "fmu_src" / "ncpg" / "ncpg_core.c").read_text()
    capsys.readouterr()
    assert cli(["export-firmware", "--agent", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "o")]) == 2
    msg = capsys.readouterr().err
    assert "missing.pt" in msg and "Traceback" not in msg
    assert not (tmp_path / "o").exists()


def test_joint_speed_limit_is_read_at_export_and_checked(tmp_path, capsys, monkeypatch):
    """The default joint speed limit is the standard servo preset's no-load speed as it is
    when exporting (not a copy of it); --joint-speed-limit overrides it; a bad one is one
    line and exit 2."""
    from robofish_cosim.cli import main as cli
    from robofish_cosim.cosim import servo_system
    presets = {**servo_system.SERVO_PRESETS, "standard": {**servo_system.SERVO_PRESETS["standard"], "no_load_speed": 5.0}}
    monkeypatch.setattr(servo_system, "SERVO_PRESETS", presets)
    export_firmware(AGENT, tmp_path / "default", start="initial")
    assert agent_define(tmp_path / "default", "RF_JOINT_SPEED_LIMIT_RAD_S") == 5.0
    assert np.isclose(agent_define(tmp_path / "default", "RF_JOINT_STEP_MAX_RAD"), 5.0 * DT)
    assert cli(["export-firmware", "--agent", str(AGENT), "--out", str(tmp_path / "given"), "--start", "initial",
                "--joint-speed-limit", "3.5"]) == 0
    assert agent_define(tmp_path / "given", "RF_JOINT_SPEED_LIMIT_RAD_S") == 3.5
    for bad in ("0", "-1", "nan", "inf"):
        capsys.readouterr()
        assert cli(["export-firmware", "--agent", str(AGENT), "--out", str(tmp_path / "bad"), "--start", "initial",
                    "--joint-speed-limit", bad]) == 2
        msg = capsys.readouterr()
        text = msg.out + msg.err
        assert "joint speed limit" in text and "Traceback" not in text, text
        assert not (tmp_path / "bad").exists()


def test_hostile_call_sequences_under_asan_and_ubsan(firmware_dir, tmp_path):
    """tests/c/firmware_fuzz.c: 20 000 random calls with NaN, inf, huge and edge values
    against the library built with ASan + UBSan: no report, refused calls change nothing."""
    from fmu_harness import ENV, SANITIZERS
    import os
    exe = tmp_path / "firmware_fuzz"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1", "-DNCPG_FLOAT=1", *SANITIZERS,
                        f"-I{firmware_dir}", str(ROOT / "tests" / "c" / "firmware_fuzz.c"),
                        *(str(firmware_dir / s) for s in ("robofish_fw.c", "ncpg_core.c", "rf_agent.c")),
                        "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(exe), "20240613", "20000"], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, **ENV))
    assert r.returncode == 0 and "runtime error" not in r.stderr and "Sanitizer" not in r.stderr, r.stdout + r.stderr
    accepted = int(r.stdout.split()[-2])
    assert "firmware fuzz OK" in r.stdout and 2000 < accepted < 20000, r.stdout
