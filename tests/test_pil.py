"""Processor in the loop (docs/console_link.md, "Processor in the loop"): the exported firmware,
cross-compiled for the Cortex-M4F with the link's simulation mode, runs under QEMU's
mps2-an386 with its UART on a pty, lock-stepped with the co-simulated pike over SIM_STEP
frames, and makes the decisions Controller.fmu (SIL) makes in the same swim; bad frames on the
link meanwhile are refused and change nothing; a flight build (no RF_LINK_SIMULATION) knows no
simulation commands."""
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
    assert robot.ask(L.SIM_RESET, L.sim_reset_payload(PAPER[:4], PAPER[4:]))["status"] == "ok"
    assert robot.ask(L.SIM_RESET, L.sim_reset_payload([20, 10, 30, 40], PAPER[4:]))["detail"] == 1  # decreasing
    (reply,) = robot.feed(L.encode_frame(L.SIM_STEP, 5, _step()))
    first = L.parse_sim_joints(reply)
    assert reply.seq == 5 and first["tick"] == 10 and first["decisions"] == 0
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
    stream = bytearray(L.encode_frame(L.SIM_RESET, 1, L.sim_reset_payload(PAPER[:4], PAPER[4:])))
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
    steps = sorted(f.seq for f in frames if f.type == L.SIM_JOINTS)
    assert steps[:1400] == list(range(1400)) and set(range(5000, 5300)) <= set(steps)
    assert sum(f.type == L.DECISION for f in frames) >= 2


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
    assert r.steps == int(round(DURATION / 0.01))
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
    servo = tmp_path / "servo.toml"
    servo.write_text('name = "pil"\nconfiguration = "paper"\nduration = 1.0\nservo = "standard"\n')
    for args, expected in ((["pil", str(servo), "--firmware", str(exported)], "the paper's kinematic system"),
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
