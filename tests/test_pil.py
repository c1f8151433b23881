"""Processor in the loop (docs/console_link.md, "Processor in the loop"): the exported firmware,
cross-compiled for the Cortex-M4F with the link's simulation mode, runs under QEMU's
mps2-an386 with its UART on a pty, lock-stepped with the co-simulated pike over SIM_STEP
frames, and makes the decisions Controller.fmu (SIL) makes in the same swim, on the paper's
kinematic system with a current and on the servo system through a servo fault; its joint
commands stay within the servo's travel and speed; bad frames on the link meanwhile are
refused and change nothing; a flight build (no RF_LINK_SIMULATION) knows no simulation
commands."""
from __future__ import annotations

import os
import struct
import subprocess

import numpy as np
import pytest

from firmware_lib import FW_SOURCES, HOST_FLAGS
from robofish_cosim.cli import main as cli_main
from robofish_cosim.io import console_link as L
from test_console_link import ROOT, SANITIZER_ENV, SANITIZERS, Robot, _frame_with
from test_firmware_arm import needs_qemu, needs_toolchain
from test_firmware_fmu import AGENT, PAPER, _scenarios

pytest.importorskip("cobs", reason="the console link needs the cobs package (the console extra)")
pytest.importorskip("serial", reason="the console link needs pyserial (the console extra)")

#: 13 decisions (periods 10, 13, ..., 46), online updates from the 9th on (test_firmware_fmu.py)
DURATION, DECISIONS = 46.01, 13
#: The servo system through a fault (scenarios/servo_fault.toml's two, from 10.5 s): three
#: decisions, at 10 s healthy, at 13 and 16 s with the tail servo stuck and joint 3 weak
SERVO_FAULT = ('servo = "standard"\n'
               '\n[[disturbance]]\ntype = "servo_fault"\nlabel = "tail servo stuck"\njoint = 4\nstuck = true\n'
               'start = 10.5\nramp = 0.2\n'
               '\n[[disturbance]]\ntype = "servo_fault"\nlabel = "joint 3 weak"\njoint = 3\n'
               'stall_torque_factor = 0.5\nstart = 10.5\n')
SERVO_DURATION = 16.01
BAD_AT = (300, 2500, 4200)   # steps before which bad frames are sent (4200: after online updates began)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("pil") / "fw"
    assert cli_main(["export-firmware", "--agent", str(AGENT), "--out", str(out), "--fmu"]) == 0
    return out


def _host_lib(fw, out, simulation: bool):
    flags = [*HOST_FLAGS, *(["-DRF_LINK_SIMULATION=1"] if simulation else [])]
    r = subprocess.run(["gcc", *flags, *(str(fw / s) for s in (*FW_SOURCES, "rf_link.c")), "-o", str(out), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return out


def _step(u=0.4, v=0.01, ticks=10) -> bytes:
    return L.sim_step_payload(u, v, ticks)


def test_a_flight_build_knows_no_simulation_commands(exported, tmp_path):
    robot = Robot(_host_lib(exported, tmp_path / "flight.so", simulation=False))
    for t in (L.SIM_RESET, L.SIM_STEP):
        r = robot.ask(t, _step() if t == L.SIM_STEP else b"")
        assert (r["status"], r["command_type"]) == ("unknown command", t)


def test_sim_step_is_refused_until_reset_and_a_refused_one_moves_nothing(exported, tmp_path):
    robot = Robot(_host_lib(exported, tmp_path / "sim.so", simulation=True))
    assert robot.ask(L.SIM_STEP, _step())["status"] == "not ready"
    reset = robot.ask(L.SIM_RESET, L.sim_reset_payload(PAPER[:4], PAPER[4:]))   # SIM_JOINTS: the command at tick 0
    assert (reset["tick"], reset["decisions"], reset["updates"]) == (0, 0, 0)
    assert 0 < max(map(abs, reset["theta_rad"])) < np.radians(30)   # the N-CPG's start at the paper's gait
    assert robot.ask(L.SIM_RESET, L.sim_reset_payload([20, 10, 30, 40], PAPER[4:]))["detail"] == 1  # decreasing
    (reply,) = robot.feed(L.encode_frame(L.SIM_STEP, 5, _step()))
    first = L.parse_sim_joints(reply)
    assert reply.seq == 5 and first["tick"] == 10 and first["decisions"] == 0
    assert first["theta_rad"] != reset["theta_rad"]   # ticked on from it
    before = robot.controller_bytes()
    bad = {"out of range": [_frame_with(L.SIM_STEP, _step(u=float("nan"))), _frame_with(L.SIM_STEP, _step(v=11.0)),
                            _frame_with(L.SIM_STEP, _step(ticks=20)), _frame_with(L.SIM_STEP, _step(ticks=0))],
           "bad length": [_frame_with(L.SIM_STEP, _step()[:-1]), _frame_with(L.SIM_STEP, _step(), length=17)],
           "bad CRC": [_frame_with(L.SIM_STEP, _step(), crc_delta=1)],
           "wrong version": [_frame_with(L.SIM_STEP, _step(), version=2)]}
    for status, frames in bad.items():
        for fr in frames:
            (r,) = robot.feed(fr)
            assert L.parse_status(r)["status"] == status, (status, fr)
    assert robot.controller_bytes() == before  # no tick, no command, nothing of the controller changed
    (reply,) = robot.feed(L.encode_frame(L.SIM_STEP, 6, _step()))
    assert L.parse_sim_joints(reply)["tick"] == 20


def test_simulation_streams_under_asan_and_ubsan(exported, tmp_path):
    """tests/c/pil_feed.c on the simulation build with the sanitizers: 1 400 good steps
    (two decisions), then 300 rounds of hostile SIM_STEPs, torn frames and noise, each
    followed by a good step and a ping; every one answered."""
    exe = tmp_path / "console_feed_sim"
    r = subprocess.run(["gcc", "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", "-DNCPG_FLOAT=1",
                        "-DRF_LINK_SIMULATION=1", *SANITIZERS, f"-I{exported}",
                        str(ROOT / "tests" / "c" / "pil_feed.c"),
                        *(str(exported / s) for s in (*FW_SOURCES, "rf_link.c")), "-o", str(exe), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rng = np.random.default_rng(5)
    stream = bytearray(L.encode_frame(L.SIM_RESET, 60000, L.sim_reset_payload(PAPER[:4], PAPER[4:])))
    for k in range(1400):
        stream += L.encode_frame(L.SIM_STEP, k, _step(0.4 + 0.01 * np.sin(k), 0.1 * np.sin(0.0628 * k)))
    for k in range(300):
        u, v = (float(x) for x in rng.choice([0.3, -9.9, 10.5, np.nan, np.inf, 1e300, -0.0], 2))
        bad = _frame_with(L.SIM_STEP, struct.pack("<ddH", u, v, int(rng.integers(0, 65536))))
        noise = rng.integers(0, 256, int(rng.integers(0, 300)), dtype=np.uint8).tobytes()
        stream += bad + bad[:int(rng.integers(1, len(bad)))] + noise
        stream += L.encode_frame(L.SIM_STEP, 5000 + k, _step()) + L.encode_frame(L.PING, 1000 + k)
    r = subprocess.run([str(exe)], input=bytes(stream), capture_output=True, env=dict(os.environ, **SANITIZER_ENV))
    err = r.stderr.decode()
    assert r.returncode == 0 and "runtime error" not in err and "Sanitizer" not in err, err[-3000:]
    frames = [f for f in L.FrameDecoder().feed(r.stdout) if isinstance(f, L.Frame)]
    assert sorted(f.seq for f in frames if f.type == L.INFO) == list(range(1000, 1300))
    steps = sorted(f.seq for f in frames if f.type == L.SIM_JOINTS and f.seq != 60000)
    assert [L.parse_sim_joints(f)["tick"] for f in frames if f.type == L.SIM_JOINTS and f.seq == 60000] == [0]
    assert steps[:1400] == list(range(1400)) and set(range(5000, 5300)) <= set(steps)
    assert sum(f.type == L.DECISION for f in frames) >= 2


def _joint_commands_within_the_servo(r) -> dict[str, float]:
    """The robot's joint commands of a PIL run (every SIM_STEP's reply) within the limits it
    declares in INFO, the exported RF_JOINT_LIMIT_RAD (the pike's joint travel) and
    RF_JOINT_SPEED_LIMIT_RAD_S (the standard servo's no-load speed, which rf_cpg_tick holds
    each tick's move to): |theta|, |dtheta| and the move between replies (10 ticks).  The
    peaks as fractions of the limits."""
    from robofish_cosim.cosim.servo_system import SERVO_PRESETS
    travel, speed = r.info["joint_limit_rad"], r.info["joint_speed_limit_rad_s"]
    assert travel == pytest.approx(np.pi / 2, rel=1e-6) and travel <= np.pi / 2
    assert speed == pytest.approx(SERVO_PRESETS["standard"]["no_load_speed"], rel=1e-6)
    assert speed <= SERVO_PRESETS["standard"]["no_load_speed"]
    theta, dtheta = r.joints[:, :4], r.joints[:, 4:8]
    assert len(theta) >= r.steps and np.isfinite(r.joints).all()
    ticks = 10   # the tests' steps: 10 ms of 1 ms ticks
    step = np.float32(speed) * np.float32(r.info["servo_period_s"])
    move = np.abs(np.diff(theta, axis=0)).max()
    assert np.abs(theta).max() <= travel
    assert np.abs(dtheta).max() <= speed * (1 + 1e-6)
    assert move <= ticks * step * (1 + 1e-5)
    assert np.ptp(theta[len(theta) // 2:], axis=0).min() > np.radians(10)   # the joints do swing
    return {"theta": float(np.abs(theta).max() / travel), "dtheta": float(np.abs(dtheta).max() / speed),
            "move": float(move / (ticks * step))}


@needs_toolchain
@needs_qemu
def test_pil_under_qemu_makes_the_decisions_of_the_sil_fmu(exported, tmp_path):
    from robofish_cosim.experiments.console.pil import build_pil_image, decision_table, run_fmu, run_pil
    from robofish_cosim.io.trace_reader import read_trace
    elf = build_pil_image(exported, tmp_path / "pil.elf")
    sil, ref = _scenarios(tmp_path, exported / "Controller.fmu", False, DURATION)
    # SIL: Controller.fmu in the [system], as tests/test_firmware_fmu.py runs it
    assert cli_main(["run", str(sil), "--out", str(tmp_path / "out_sil"), "--no-plots", "--quiet"]) == 0
    tab = read_trace(tmp_path / "out_sil" / "trace.mcap").table("/fmu/values")
    n = np.asarray(tab["controller.decisions"])
    at = np.nonzero(np.diff(n))[0] + 1
    fmu = {k: np.asarray(tab[f"controller.{k}"])[at] for k in ("action", "reward", "mean_u", "v_range",
                                                                 "online_updates")}
    fmu["t"] = np.asarray(tab["t"])[at] - 0.01

    refusals = []

    def bad_frames(link, k):
        if k not in BAD_AT:
            return
        ticks = link.info()["ticks"]
        assert ticks == 10 * k
        good = L.encode_frame(L.SIM_STEP, 999, _step())
        i = next(j for j in range(8, len(good)) if good[j] not in (0, 0x10))
        wires = [good[:12] + b"\0",                                          # torn: half a frame, then the next 0x00
                 good[:i] + bytes([good[i] ^ 0x10]) + good[i + 1:],       # a flipped bit: bad CRC
                 _frame_with(L.SIM_STEP, _step(u=float("inf"))), _frame_with(L.SIM_STEP, _step(ticks=11)),
                 _frame_with(L.SIM_STEP, _step()[:10]), _frame_with(L.SIM_STEP, _step(), version=0),
                 _frame_with(0x7F, b"")]
        for w in wires:
            link.port.write(w)
            link.port.flush()
            got = []
            for _ in range(200):
                got += [p for f, p in link._frames() if f.type == L.STATUS]
                if got:
                    break
            assert len(got) == 1, (w, got)
            refusals.append(got[0]["status"])
        assert link.info()["ticks"] == ticks  # none of them ticked

    r = run_pil(ref, elf, before_step=bad_frames)
    pil = decision_table(r.decisions)
    loop = decision_table(run_fmu(ref, exported / "Controller.fmu").decisions)   # Controller.fmu in the same loop
    print(f"PIL: {r.steps} steps in {r.wall_s:.1f} s, SIM_STEP round trip median "
          f"{1e3 * np.median(r.round_trip_s):.2f} ms, max {1e3 * max(r.round_trip_s):.0f} ms, "
          f"QEMU CPU {r.qemu_cpu_s:.1f} s")
    assert r.steps == int(round(DURATION / 0.01)) and len(r.joints) == r.steps + 1
    print("joint commands' peaks, of the limits:", _joint_commands_within_the_servo(r))
    for ref_name, other, bounds in (("Controller.fmu in the same loop", loop, (1e-6, 1e-5, 2e-3)),
                                    ("Controller.fmu in the [system] (robofish run)", fmu, (5e-5, 5e-5, 1e-2))):
        assert len(pil["t"]) == len(other["t"]) == DECISIONS, ref_name
        assert np.allclose(pil["t"], other["t"]), ref_name                            # the same moments
        assert pil["action"].tolist() == other["action"].tolist(), ref_name            # the same actions
        assert pil["online_updates"].tolist() == other["online_updates"].tolist(), ref_name
        err = {k: float(np.abs(pil[k] - other[k]).max()) for k in ("mean_u", "v_range", "reward")}
        print(f"PIL - {ref_name}, max:", err)
        assert [err[k] < b for k, b in zip(("mean_u", "v_range", "reward"), bounds)] == [True] * 3, (ref_name, err)
    assert pil["online_updates"][-1] == 20   # 4 gradient steps a decision from the 9th
    assert refusals == ["bad CRC", "bad CRC", "out of range", "out of range", "bad length", "wrong version",
                        "unknown command"] * len(BAD_AT)


@needs_toolchain
@needs_qemu
def test_robofish_pil_runs_and_compares_with_the_fmu_and_bad_input_is_one_line(exported, tmp_path, capsys,
                                                                                 monkeypatch):
    sc = tmp_path / "swim.toml"
    sc.write_text('name = "pil"\nconfiguration = "paper"\nduration = 10.01\n')
    assert cli_main(["pil", str(sc), "--firmware", str(exported), "--compare-fmu"]) == 0
    out = capsys.readouterr().out
    assert "decision 1 at 10.00 s: action " in out and "1001 steps in " in out
    assert "Controller.fmu in the same loop: 1 decisions, the same actions and updates" in out
    fault = tmp_path / "fault.toml"
    fault.write_text('name = "pil"\nconfiguration = "paper"\nduration = 1.0\n\n[[disturbance]]\n'
                     'type = "actuator_fault"\njoint = 4\nefficiency = 0.4\n')
    for args, expected in ((["pil", str(fault), "--firmware", str(exported)], "expected a servo_fault (with a servo)"),
                           (["pil", str(sc), "--firmware", str(tmp_path)], "expected the folder of `robofish export-firmware`"),
                           (["pil", str(sc), "--firmware", str(exported), "--duration", "-1"], "--duration -1")):
        assert cli_main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expected in err, err
    # a flight image (no RF_LINK_SIMULATION) under QEMU: the PIL run says so in one line
    from robofish_cosim.errors import InputError
    from robofish_cosim.experiments.console import pil as pil_module
    monkeypatch.setattr(pil_module, "ARM_FLAGS", tuple(f for f in pil_module.ARM_FLAGS if "SIMULATION" not in f))
    flight = pil_module.build_pil_image(exported, tmp_path / "flight.elf")
    with pytest.raises(InputError, match="the firmware has no simulation mode"):
        pil_module.run_pil(sc, flight)


@pytest.fixture(scope="module")
def servo_fault_run(exported, tmp_path_factory):
    """The PIL run on the servo system through the fault (one QEMU run for the module's tests),
    the scenario and the export's folder."""
    from robofish_cosim.experiments.console.pil import build_pil_image, run_pil
    tmp = tmp_path_factory.mktemp("pil_servo")
    ref = tmp / "servo_fault.toml"
    ref.write_text(f'name = "pil_servo"\nconfiguration = "paper"\nduration = {SERVO_DURATION}\n' + SERVO_FAULT)
    return run_pil(ref, build_pil_image(exported, tmp / "pil.elf")), ref, tmp


def _sil_servo_system(tmp, fmu, fault: str, duration: float):
    """The SIL servo system with Controller.fmu in the loop, as test_firmware_fmu.py runs it
    (`order = ["pike", "servo", "ncpg", "controller"]`, input_timing = 1), through `fault`."""
    import shutil
    shutil.copy(fmu, tmp / "Controller.fmu")
    conn = [("pike.u", "controller.u"), ("pike.v", "controller.v")] + \
        [(f"controller.{s}[{i}]", f"pike.{s}[{i}]") for s in ("theta", "dtheta", "ddtheta") for i in range(1, 5)]
    text = (f'name = "sil_servo"\nconfiguration = "paper"\nduration = {duration}\n' + fault
            + '\n[system]\norder = ["pike", "servo", "ncpg", "controller"]\n\n[[system.fmu]]\nname = "controller"\n'
            'path = "Controller.fmu"\nmodel = "Controller"\n'
            + "".join(f'\n[[system.connection]]\nfrom = "{a}"\nto = "{b}"\n' for a, b in conn)
            + "\n[parameters.controller]\n"
            + "".join(f'"cpg_amplitude_deg[{i + 1}]" = {v}\n' for i, v in enumerate(PAPER[:4]))
            + "".join(f'"cpg_phase_lag_deg[{i + 1}]" = {v}\n' for i, v in enumerate(PAPER[4:]))
            + "input_timing = 1\n")
    (tmp / "sil_servo.toml").write_text(text)
    return tmp / "sil_servo.toml"


@needs_toolchain
@needs_qemu
def test_pil_on_the_servo_system_through_a_servo_fault_makes_the_decisions_of_the_sil_fmu(exported, servo_fault_run,
                                                                                           monkeypatch):
    """Standard servos between the robot's joint commands and the torque-driven pike; from
    10.5 s the tail servo jams and joint 3's loses half its torque.  The robot decides as
    Controller.fmu does in the same loop and in the SIL `[system]`, and the fault changes
    the decisions: without it the 13 and 16 s decisions are the 10 s one's (action 0, the
    same speed); with it the speed falls by a third and the agent picks another action."""
    from robofish_cosim.experiments.console.pil import decision_table, run_fmu
    from robofish_cosim.io.trace_reader import read_trace
    r, ref, tmp = servo_fault_run
    pil = decision_table(r.decisions)
    loop = decision_table(run_fmu(ref, exported / "Controller.fmu").decisions)
    sil = _sil_servo_system(tmp, exported / "Controller.fmu", SERVO_FAULT, SERVO_DURATION)
    assert cli_main(["run", str(sil), "--out", str(tmp / "out_sil"), "--no-plots", "--quiet"]) == 0
    tab = read_trace(tmp / "out_sil" / "trace.mcap").table("/fmu/values")
    at = np.nonzero(np.diff(np.asarray(tab["controller.decisions"])))[0] + 1
    system = {k: np.asarray(tab[f"controller.{k}"])[at] for k in ("action", "reward", "mean_u", "v_range",
                                                                   "online_updates")}
    system["t"] = np.asarray(tab["t"])[at] - 0.01
    print(f"PIL (servo system, fault): {r.steps} steps in {r.wall_s:.1f} s, SIM_STEP round trip median "
          f"{1e3 * np.median(r.round_trip_s):.2f} ms, QEMU CPU {r.qemu_cpu_s:.1f} s")
    assert r.steps == int(round(SERVO_DURATION / 0.01)) and len(r.joints) == r.steps + 1
    for ref_name, other, bounds in (("Controller.fmu in the same loop", loop, (1e-3, 1e-3, 0.1)),
                                    ("Controller.fmu in the [system] (robofish run)", system, (1e-3, 1e-3, 0.1))):
        assert np.allclose(pil["t"], [10.0, 13.0, 16.0]) and np.allclose(other["t"], pil["t"]), ref_name
        assert pil["action"].tolist() == other["action"].tolist(), ref_name
        assert pil["online_updates"].tolist() == other["online_updates"].tolist() == [0, 0, 0], ref_name
        err = {k: float(np.abs(pil[k] - other[k]).max()) for k in ("mean_u", "v_range", "reward")}
        print(f"PIL - {ref_name}, max:", err, "before the fault:",
              {k: float(abs(pil[k][0] - other[k][0])) for k in ("mean_u", "v_range", "reward")})
        assert [err[k] < b for k, b in zip(("mean_u", "v_range", "reward"), bounds)] == [True] * 3, (ref_name, err)
    assert abs(pil["mean_u"][0] - loop["mean_u"][0]) < 1e-6   # healthy: the kinematic test's agreement
    # the loop is the [system]'s data flow: Controller.fmu decides the same to the last bit in both
    assert all(np.array_equal(loop[k], system[k]) for k in ("action", "mean_u", "v_range", "reward"))
    # the fault's effect: the same swim without it (Controller.fmu in the same loop; the faults
    # start at the last decision, 16 s, so that the pike keeps the faulty servos' 1 ms RK4 step)
    healthy = tmp / "healthy.toml"
    healthy.write_text(f'name = "healthy"\nconfiguration = "paper"\nduration = {SERVO_DURATION}\n'
                       + SERVO_FAULT.replace("start = 10.5", "start = 16.0"))
    ok = decision_table(run_fmu(healthy, exported / "Controller.fmu").decisions)
    print("healthy:", ok["action"].tolist(), ok["mean_u"].tolist(), "faulty:", pil["action"].tolist(),
          pil["mean_u"].tolist())
    assert ok["mean_u"][0] == loop["mean_u"][0] and ok["action"][0] == pil["action"][0]   # before the fault
    assert (ok["action"][1:] == ok["action"][0]).all() and np.ptp(ok["mean_u"]) < 1e-4
    assert (pil["action"][1:] != ok["action"][1:]).all()
    assert (pil["mean_u"][1:] < 0.8 * ok["mean_u"][1:]).all() and (pil["reward"][1:] < 0).all()
    # the measurements' spread under the fault is the jammed servo's, not the robot's: Controller.fmu's
    # ddtheta commands moved by 1e-7 of themselves (the float32 rounding) move its mean speeds by as much
    from robofish_cosim.experiments.console import pil as pil_module
    rng, lockstep = np.random.default_rng(1), pil_module.lockstep

    def nudged(sc, step, duration=None, first=None):
        return lockstep(sc, lambda t, u, v: [x * (1 + 1e-7 * rng.standard_normal()) if i >= 8 else x
                                             for i, x in enumerate(step(t, u, v))], duration, first)
    monkeypatch.setattr(pil_module, "lockstep", nudged)
    near = decision_table(pil_module.run_fmu(ref, exported / "Controller.fmu").decisions)
    spread = np.abs(near["mean_u"] - loop["mean_u"])
    print("Controller.fmu, ddtheta nudged by 1e-7: mean u moved by", spread.tolist())
    assert near["action"].tolist() == loop["action"].tolist()
    assert spread[0] < 1e-9 and spread[1:].max() > 1e-5   # healthy: nothing; jammed: tens of um/s


@needs_toolchain
@needs_qemu
def test_pil_joint_commands_stay_within_the_servo_travel_and_speed(servo_fault_run):
    """Through the servo fault (the stuck tail servo does not slow the commands: the firmware
    has no feedback of the joints) every command is within the travel and the servo's
    no-load speed, as on the kinematic system (test above)."""
    r, _, _ = servo_fault_run
    peaks = _joint_commands_within_the_servo(r)
    print("joint commands' peaks, of the limits:", peaks)
    assert peaks["dtheta"] > 0.5   # the agent's gait moves the joints at more than half the servo's speed
