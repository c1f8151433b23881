"""Processor in the loop (docs/console_link.md, "Processor in the loop"): the exported firmware
built for the Cortex-M4F runs under QEMU (mps2-an386) with its UART on a pty, the co-simulated
pike runs here, and the two are lock-stepped over the console link's simulation commands.

    elf = build_pil_image("out/firmware", "out/pil.elf")
    result = run_pil("scenario.toml", elf)        # result.decisions: the robot's DECISION frames

Each communication step the pike's u, v at the step's start go to the robot in a SIM_STEP; the
robot samples them, decides when a swimming period has ended (the rhythm and the averaging of
Controller.fmu), ticks its N-CPG for the step and answers with the joint commands at its end.
In the paper's kinematic system they drive the pike across the step: the data flow of the
SIL system `[system] order = ["controller", "ncpg", "pike"]`.  In the servo system (a
scenario's `servo`) they are the servos' targets across the next step, the pike and servos
stepping first (the command at tick 0, SIM_RESET's reply, across the first step): the data
flow of `order = ["pike", "servo", "ncpg", "controller"]` with Controller.fmu's
`input_timing = 1`.  QEMU is not real time; the robot has no timer and ticks only on
SIM_STEP, so the loop is exact whatever QEMU's speed.
"""
from __future__ import annotations

import re
import resource
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ...cosim.fish import PikeSystem
from ...cosim.servo_system import SERVO_SYSTEM
from ...cosim.system import CPG_INPUTS, CURRENT_INPUTS, JOINT_SIGNALS, PIKE_NCPG, SystemDescription
from ...errors import InputError
from ...io import console_link as proto
from ...scenario import load_scenario
from ..export.firmware import sources
from .link import ConsoleLink, LinkTimeout, RobotRefused, open_port

ARM_CC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"
ARM_FLAGS = ("-std=c99", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os", "-Wall",
             "-Wextra", "-Werror", "-Wdouble-promotion", "-DNCPG_FLOAT=1", "-DRF_LINK_SIMULATION=1")
LIBRARY = ("rf_link.c", "robofish_fw.c", "ncpg_core.c", "rf_agent.c")
PTY_LINE = re.compile(r"char device redirected to (\S+)")


def build_pil_image(firmware_dir: str | Path, out: str | Path) -> Path:
    """The PIL program (firmware/cortex_m/pil_main.c) with an export's library, for mps2-an386."""
    fw, out = Path(firmware_dir), Path(out)
    if shutil.which(ARM_CC) is None:
        raise InputError(f"processor in the loop needs {ARM_CC} (Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi)")
    missing = [s for s in LIBRARY if not (fw / s).is_file()]
    if missing:
        raise InputError(f"{fw}: no {', '.join(missing)}: expected the folder of `robofish export-firmware`")
    cortex_m = sources()[1] / "cortex_m"
    cmd = [ARM_CC, *ARM_FLAGS, f"-I{fw}", f"-I{cortex_m}", "-nostartfiles", "-T", str(cortex_m / "mps2_an386.ld"),
           *(str(fw / s) for s in LIBRARY), str(cortex_m / "startup.c"), str(cortex_m / "pil_main.c"),
           "-o", str(out), "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise InputError(f"{ARM_CC} failed on the PIL program: {r.stderr.strip()[:2000]}")
    return out


class Qemu:
    """qemu-system-arm running `elf` on mps2-an386, UART0 on a new pty (`port`); ended on close.

    A pty rather than a socket: the robot's link is a serial line, and the console opens a
    pty as it opens a USB serial adapter (pyserial), so the host side is `robofish console`'s."""

    def __init__(self, elf: str | Path, start_timeout: float = 10.0, qemu: str = QEMU):
        if shutil.which(qemu) is None:
            raise InputError(f"processor in the loop needs {qemu} (Debian's qemu-system-arm)")
        self.command = [qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "pty",
                        "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
        self.proc = subprocess.Popen(self.command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.port = None
        end = time.monotonic() + start_timeout
        seen = []
        while time.monotonic() < end and self.proc.poll() is None:
            line = self.proc.stdout.readline()   # QEMU prints the pty's path first
            seen.append(line)
            m = PTY_LINE.search(line)
            if m:
                self.port = m.group(1)
                break
        if self.port is None:
            self.close()
            raise InputError(f"{qemu} gave no pty within {start_timeout:g} s: {''.join(seen).strip()[:500]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout:
            self.proc.stdout.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class PilResult:
    """What a PIL run gave: the robot's decisions (parsed DECISION frames, each with the time
    `t` of the period's end), the steps, the wall time, the SIM_STEP round trips (s)."""
    decisions: list[dict[str, Any]] = field(default_factory=list)
    steps: int = 0
    wall_s: float = 0.0
    round_trip_s: list[float] = field(default_factory=list)
    updates: int = 0
    info: dict[str, Any] = field(default_factory=dict)
    qemu_cpu_s: float = 0.0
    """CPU time QEMU used (user + system; 0 for run_fmu)."""
    joints: np.ndarray = field(default_factory=lambda: np.zeros((0, 12)))
    """The controller's joint commands (theta, dtheta, ddtheta [1..4], rad, rad/s, rad/s^2),
    a row per reply: the command at tick 0 first (servo system), then each step's."""


def servo_loop(sc) -> bool:
    """Whether the scenario's system is the servo system (else the paper's kinematic one)."""
    d, ref = sc.system, SERVO_SYSTEM
    return ([(f.name, f.model) for f in d.fmus] == [(f.name, f.model) for f in ref.fmus]
            and d.connections == ref.connections and d.inputs == ref.inputs)


def pil_description(sc) -> SystemDescription:
    """The scenario's system with the pike's joint inputs driven from outside (by the robot)
    and the N-CPG instance kept, unconnected, as the SIL system keeps it: the paper's
    kinematic system, or the servo system with its servo-pike coupling as it is."""
    joints = tuple(f"pike.{s}" for s in JOINT_SIGNALS)
    if servo_loop(sc):
        return SystemDescription(fmus=sc.system.fmus, connections=tuple(c for c in sc.system.connections
                                                                        if c[1] not in joints),
                                 inputs=sc.system.inputs + joints, record=sc.system.record)
    if sc.system != PIKE_NCPG and sc.system.with_files({"pike": None, "ncpg": None}) != PIKE_NCPG:
        raise InputError(f"{sc.source}: processor in the loop runs the paper's kinematic system or the servo system "
                         "(no [system]): the robot's joint commands drive the pike's joints or its servos")
    return SystemDescription(fmus=sc.system.fmus, connections=(),
                             inputs=tuple(f"ncpg.{v}" for v in CPG_INPUTS) + tuple(f"pike.{v}" for v in CURRENT_INPUTS)
                             + joints, record=PIKE_NCPG.record)


def pil_scenario(scenario: str | Path):
    """The scenario, checked for processor in the loop: the paper's kinematic system, no
    controller or schedule of its own (the robot decides), a step of whole 1 ms ticks."""
    sc = load_scenario(scenario)
    if sc.controller.type != "fixed" or sc.controller.options or sc.schedule:
        raise InputError(f"{sc.source}: processor in the loop: the robot is the controller; "
                         "expected no [controller] and no [[schedule]]")
    if sc.disturbances.faults:
        raise InputError(f"{sc.source}: processor in the loop: an actuator_fault acts on NCPG.fmu's efficiency "
                         "inputs, which the robot's N-CPG does not have; expected a servo_fault (with a servo)")
    ticks = int(round(sc.comm_step / 1e-3))
    if ticks < 1 or abs(ticks * 1e-3 - sc.comm_step) > 1e-12 or ticks > 1000:
        raise InputError(f"{sc.source}: comm_step = {sc.comm_step:g}: expected a whole number of 1 ms ticks, "
                         "at most 1000")
    pil_description(sc)
    return sc


def lockstep(sc, step: Callable[[float, float, float], list[float]], duration: float | None = None,
             first: Callable[[], list[float]] | None = None) -> int:
    """The scenario's pike (its disturbances on) with `step(t, u, v)` as its controller: called
    before each communication step with the pike's u, v at its start t, it returns the 12
    joint inputs (theta, dtheta, ddtheta [1..4]) at the step's end.  The kinematic pike takes
    them across the step; the servo system across the next one, and `first()` (the
    controller's command at t = 0) across the first.  The steps run."""
    n_steps = int(round((duration if duration is not None else sc.duration) / sc.comm_step))
    servo = servo_loop(sc)
    if servo and first is None:
        raise ValueError("the servo system's loop needs the controller's command at t = 0 (first)")
    with PikeSystem(**dict(sc.system_arguments(), description=pil_description(sc))) as system:
        sc.disturbances.attach(system)
        m = system.master
        uv = m.indices(["pike.u", "pike.v"])
        joints = m.input_port("pike", list(JOINT_SIGNALS))
        held = [list(first()) if servo else None]

        def exchange(_master=None) -> None:
            if m.step_index >= n_steps:   # the master's hooks also fire after the last step: no step follows
                return
            u, v = m.signals[uv]
            command = step(float(system.time), float(u), float(v))
            if servo:
                command, held[0] = held[0], command
            joints.set(command)

        exchange()
        system.add_hook(exchange, every=1)
        system.run(steps=n_steps, record=False)
    return n_steps


def run_pil(scenario: str | Path, elf: str | Path, duration: float | None = None, timeout: float = 30.0,
            before_step: Callable[[ConsoleLink, int], None] | None = None) -> PilResult:
    """The scenario's swim with the firmware under QEMU as its controller.

    The robot starts as Controller.fmu does in the SIL system: its N-CPG at the scenario's
    `[cpg]`, commanded to the agent's start.  `before_step(link, k)` is called before the
    SIM_STEP of step k (a test sends bad frames there).  `timeout`: the wait for each reply
    (a decision with online updates takes QEMU a fraction of a second)."""
    sc = pil_scenario(scenario)
    ticks = int(round(sc.comm_step / 1e-3))
    result = PilResult()
    wall0 = time.perf_counter()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with Qemu(elf) as qemu:
        port = open_port(qemu.port, 115200)
        try:
            now = [0.0]
            link = ConsoleLink(port, timeout=timeout, name=f"the robot under QEMU on {qemu.port}",
                               on_frame=lambda f, parsed: _on_frame(f, parsed, result, now[0]))
            result.info = link.info()
            try:
                f, r = link.request(proto.SIM_RESET, proto.sim_reset_payload(sc.cpg.amplitudes_deg,
                                                                               sc.cpg.phase_lags_deg))
            except RobotRefused as e:
                if e.status["code"] != proto.UNKNOWN_COMMAND:
                    raise
                raise InputError(f"{elf}: the firmware has no simulation mode (built without "
                                 "-DRF_LINK_SIMULATION=1; build_pil_image builds it with)") from None
            if f.type != proto.SIM_JOINTS or r["tick"] != 0:
                raise InputError(f"{link.name}: a {proto.TYPE_NAMES.get(f.type, f.type)} reply to sim_reset: "
                                 "expected sim_joints at tick 0")
            commands = [r["theta_rad"] + r["dtheta_rad_s"] + r["ddtheta_rad_s2"]]

            def step(t: float, u: float, v: float) -> list[float]:
                if before_step:
                    before_step(link, result.steps)
                now[0] = t
                t0 = time.perf_counter()
                try:
                    f, r = link.request(proto.SIM_STEP, proto.sim_step_payload(u, v, ticks))
                except LinkTimeout:
                    if qemu.proc.poll() is not None:   # the guest faulted (startup.c exits through semihosting)
                        raise InputError(f"{elf}: QEMU ended (status {qemu.proc.returncode}) at step "
                                         f"{result.steps}, t = {t:g} s") from None
                    raise
                result.round_trip_s.append(time.perf_counter() - t0)
                if f.type != proto.SIM_JOINTS:
                    raise InputError(f"{link.name}: a {proto.TYPE_NAMES.get(f.type, f.type)} reply to sim_step")
                result.updates = r["updates"]
                result.steps += 1
                commands.append(r["theta_rad"] + r["dtheta_rad_s"] + r["ddtheta_rad_s2"])
                return commands[-1]

            lockstep(sc, step, duration, first=lambda: commands[0])
            result.joints = np.array(commands)
        finally:
            port.close()
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    result.qemu_cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    result.wall_s = time.perf_counter() - wall0
    return result


def run_fmu(scenario: str | Path, fmu: str | Path, duration: float | None = None) -> PilResult:
    """The same loop with Controller.fmu (fmpy) in the robot's place: the SIL reference of a
    PIL run, the pike coupled to its controller exactly as `run_pil` couples it."""
    import tempfile
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    sc = pil_scenario(scenario)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    result = PilResult()
    wall0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as unzipped:
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), unzipped), modelIdentifier="Controller",
                      instanceName="controller")
        s.instantiate()
        try:
            s.setupExperiment(startTime=0.0)
            s.setReal([vr[f"cpg_amplitude_deg[{i + 1}]"] for i in range(4)] + [vr[f"cpg_phase_lag_deg[{i + 1}]"]
                                                                               for i in range(3)],
                      list(sc.cpg.amplitudes_deg) + list(sc.cpg.phase_lags_deg))
            s.enterInitializationMode()
            s.exitInitializationMode()
            joints = [vr[n] for n in JOINT_SIGNALS]
            commands = [s.getReal(joints)]
            ints = [vr[n] for n in ("decisions", "action", "online_updates", "reverted")]
            reals = [vr[n] for n in ("mean_u", "v_range", "reward")]

            def step(t: float, u: float, v: float) -> list[float]:
                s.setReal([vr["u"], vr["v"]], [u, v])
                s.doStep(t, sc.comm_step)
                n, action, updates, reverted = s.getInteger(ints)
                if n != len(result.decisions):
                    mean_u, v_range, reward = s.getReal(reals)
                    result.decisions.append({"t": t, "greedy_action": action, "reverted": bool(reverted),
                                             "updates": updates, "mean_u_m_s": mean_u, "v_range_m_s": v_range,
                                             "reward": reward})
                result.steps += 1
                result.updates = updates
                commands.append(s.getReal(joints))
                return commands[-1]

            lockstep(sc, step, duration, first=lambda: commands[0])
            result.joints = np.array(commands)
            s.terminate()
        finally:
            s.freeInstance()
    result.wall_s = time.perf_counter() - wall0
    return result


def _on_frame(frame, parsed, result: PilResult, t: float) -> None:
    if frame.type == proto.DECISION and parsed is not None:
        # made at the start of the step that begins at the period's end, t
        result.decisions.append(dict(parsed, t=t))


def decision_table(decisions: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The decisions as Controller.fmu's outputs name them (action: -1 a revert)."""
    return {"t": np.array([d["t"] for d in decisions]),
            "action": np.array([-1 if d["reverted"] else d["greedy_action"] for d in decisions]),
            "online_updates": np.array([d["updates"] for d in decisions]),
            "mean_u": np.array([d["mean_u_m_s"] for d in decisions]),
            "v_range": np.array([d["v_range_m_s"] for d in decisions]),
            "reward": np.array([d["reward"] for d in decisions])}
