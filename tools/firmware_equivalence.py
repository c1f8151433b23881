"""The equivalence figures of docs/firmware.md: the exported firmware against NCPG.fmu,
torch and agents/online.py, on the host and (where the toolchain and QEMU are installed)
on a Cortex-M4F under QEMU; the same vectors the tests bound (tests/test_firmware.py,
tests/test_firmware_arm.py).

    PYTHONPATH=. python tools/firmware_equivalence.py
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    from agents.dqn import load_agent
    from agents.online import OnlineConfig, load_agent as load_online
    from firmware_lib import (SCHEDULE, Firmware, agent_define, build_arm_image, build_host_library, qemu_command,
                              random_transitions, servo_limited, vectors_header)
    from robofish_cosim.experiments.export.firmware import export_firmware
    from robofish_cosim.paths import fmu_path
    from test_firmware import AGENT, NcpgFmu, run_schedule
    from test_firmware_arm import N_TICKS, TICK_EVERY, observations, toolchain_found
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_firmware(AGENT, tmp / "fw")
        lib = build_host_library(tmp / "fw", tmp / "librobofish_fw.so")
        fmu = NcpgFmu(fmu_path("NCPG"))
        start = SCHEDULE[0][1]
        ref, theta = run_schedule(fmu, Firmware(lib, start["a"], start["p"]))
        fmu.close()
        # the FMU's angles through the firmware's servo limits (docs/firmware.md)
        ref[:, :4] = servo_limited(ref[:, :4], agent_define(tmp / "fw", "RF_JOINT_LIMIT_RAD"),
                                   agent_define(tmp / "fw", "RF_JOINT_STEP_MAX_RAD"))
        err = np.abs(theta - ref[:, :4])
        for t in (10, 30, 60):
            print(f"host  N-CPG vs NCPG.fmu: max |theta error| over the first {t:2d} s: "
                  f"{err[:int(t / 1e-3)].max():.2e} rad")
        agent = load_agent(AGENT)
        obs = observations()
        q_torch = np.array([agent.q_values(o) for o in obs])
        fw = Firmware(lib)
        q = np.array([fw.q_values(o) for o in obs])
        print(f"host  Q vs torch on {len(obs)} observations: max |dQ| {np.abs(q - q_torch).max():.2e} "
              f"(|Q| up to {np.abs(q_torch).max():.1f}), greedy actions equal: "
              f"{int((q.argmax(1) == q_torch.argmax(1)).sum())}/{len(obs)}")
        learner = load_online(AGENT, online=OnlineConfig())
        transitions = random_transitions(100)
        for o, a, r, nxt, term in transitions:
            learner.observe(o, a, float(r), nxt, term)
            fw.learn(o, a, r, nxt, term)
        w, b = fw.head()
        head = learner.q.net[-1]
        print(f"host  online update, 100 transitions = {learner.online_updates} gradient steps: max |dw| "
              f"{np.abs(w - head.weight.detach().numpy()).max():.2e}, max |db| {np.abs(b - head.bias.detach().numpy()).max():.2e}")
        from robofish_cosim.experiments.adaptation.adapt import adapt
        from robofish_cosim.experiments.single_run.run import run_scenario
        from robofish_cosim.scenario import load_scenario
        from test_firmware import FirmwareController, short_fault_scenario
        sc = short_fault_scenario(tmp)
        py = adapt(sc, AGENT, tmp / "adapt", seed=0).controller.decisions
        ctl = FirmwareController(lib)
        run_scenario(load_scenario(sc), tmp / "firmware_run", controller=ctl, trace=False, plots=False)
        same = sum(d.greedy_action == p["action_index"] and bool(d.reverted) == p["reverted"]
                   and list(d.amplitudes_deg) == p["amplitudes_deg"] and list(d.lags_deg) == p["phase_lags_deg"]
                   for d, p in zip(ctl.decisions, py))
        print(f"closed loop ({sc.name}, 60 s, actuator fault at 20 s): {same}/{len(py)} decisions identical "
              f"(action, revert, parameters); {sum(p['reverted'] for p in py)} reverts, "
              f"{py[-1]['online_updates']} online updates; max |reward difference| "
              f"{max(abs(d.reward - p['reward']) for d, p in zip(ctl.decisions, py)):.1e}, max |dQ| "
              f"{max(np.abs(np.array(list(d.q)) - p['q_values']).max() for d, p in zip(ctl.decisions, py)):.1e}")
        if not (toolchain_found() and shutil.which("qemu-system-arm")):
            print("qemu: arm-none-eabi-gcc, newlib or qemu-system-arm missing (make firmware-tools)")
            return 0
        (tmp / "vectors.h").write_text(vectors_header(obs, transitions, N_TICKS, TICK_EVERY))
        elf = build_arm_image(tmp / "fw", tmp, tmp / "equivalence.elf")
        r = subprocess.run(qemu_command(elf), capture_output=True, text=True, timeout=900, check=True)
    rows: dict[str, list] = {}
    for line in r.stdout.splitlines():
        tag, *fields = line.split()
        rows.setdefault(tag, []).append([int(f, 16) for f in fields])
    f32 = lambda x: np.array(x, dtype=np.uint32).view(np.float32)  # noqa: E731
    ticks = np.array([row[0] for row in rows["T"]])
    th = f32([row[1:] for row in rows["T"]])
    qq = f32([row[1:] for row in rows["Q"]])
    wb = f32([row[1:] for row in rows["W"]])
    print(f"qemu  sizeof(RfController) = {rows['S'][0][0]} bytes")
    print(f"qemu  N-CPG vs NCPG.fmu (every {TICK_EVERY}th tick of 60 s): max {np.abs(th - ref[ticks, :4]).max():.2e} rad; "
          f"vs the host build: max {np.abs(th - theta[ticks]).max():.2e} rad")
    print(f"qemu  Q vs torch: max |dQ| {np.abs(qq - q_torch).max():.2e}, greedy actions equal: "
          f"{int((qq.argmax(1) == q_torch.argmax(1)).sum())}/{len(obs)}; vs the host build: max {np.abs(qq - q).max():.2e}")
    print(f"qemu  online update: max |dw| {np.abs(wb[:, :-1] - head.weight.detach().numpy()).max():.2e}, "
          f"max |db| {np.abs(wb[:, -1] - head.bias.detach().numpy()).max():.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
