"""The exported firmware cross-compiled for the Cortex-M4F (issue 16, docs/firmware.md):
compiles with the issue's flags and -Werror, fits the STM32F4, and, under QEMU's
mps2-an386 (a Cortex-M4 with FPU), runs the equivalence vectors of tests/test_firmware.py
to the same bounds: the N-CPG against NCPG.fmu, Q values against torch, the online update
against agents/online.py.  `make test` installs the toolchain first (`make firmware-tools`)."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_lib import (ARM_CC, CORTEX_M, agent_define, arm_run, build_arm_image, build_arm_library, deepest_chain,
                          export_once, random_transitions, qemu_command, servo_limited, stack_frames, vectors_header)
from robofish_cosim.task.objective import OBS_HIGH, OBS_LOW
from test_firmware import AGENT, NcpgFmu, run_schedule

N_TICKS, TICK_EVERY = 60000, 10
#: STM32F407: 1 MB flash, 128 KB SRAM (+ 64 KB CCM)
STM32F4_FLASH, STM32F4_RAM = 1024 * 1024, 128 * 1024

def toolchain_found() -> bool:
    """arm-none-eabi-gcc and newlib's math.h (libnewlib-arm-none-eabi)."""
    if shutil.which(ARM_CC) is None:
        return False
    probe = subprocess.run([ARM_CC, "-E", "-x", "c", "-"], input="#include <math.h>\n", capture_output=True, text=True)
    return probe.returncode == 0


needs_toolchain = pytest.mark.skipif(
    not toolchain_found(),
    reason=f"{ARM_CC} or newlib's math.h not found: install Debian's gcc-arm-none-eabi and libnewlib-arm-none-eabi "
           "(`make firmware-tools`, which apt cannot do here)")
needs_qemu = pytest.mark.skipif(shutil.which("qemu-system-arm") is None,
                                reason="qemu-system-arm not found: install Debian's qemu-system-arm "
                                       "(`make firmware-tools`, which apt cannot do here)")


@pytest.fixture(scope="module")
def firmware_dir(tmp_path_factory):
    return export_once(tmp_path_factory, "firmware_arm")


def observations() -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.uniform(OBS_LOW, OBS_HIGH, size=(10000, len(OBS_LOW))).astype(np.float32)


@needs_toolchain
def test_cross_compiles_for_cortex_m4f_and_fits_the_stm32f4(firmware_dir, tmp_path):
    objs = build_arm_library(firmware_dir, tmp_path)
    sizes = arm_run(["arm-none-eabi-size", *map(str, objs)], "arm-none-eabi-size").splitlines()[1:]
    text, data, bss = (sum(int(line.split()[k]) for line in sizes) for k in range(3))
    assert data == 0 and bss == 0                 # no globals: all state is the caller's RfController
    assert 50_000 < text < STM32F4_FLASH // 4     # the weights (73 kB of them) and the code
    # hard-float code only: no soft-float or double helpers pulled in
    undefined = arm_run(["arm-none-eabi-nm", "-u", *map(str, objs)], "nm")
    assert not any(s in undefined for s in ("__aeabi_d", "__adddf3", "__muldf3", "malloc", "printf")), undefined


@needs_toolchain
@needs_qemu
def test_equivalence_vectors_on_qemu_cortex_m4(firmware_dir, tmp_path, ncpg_fmu):
    from agents.dqn import load_agent
    from agents.online import OnlineConfig, load_agent as load_online
    obs, transitions = observations(), random_transitions(100)
    (tmp_path / "vectors.h").write_text(vectors_header(obs, transitions, N_TICKS, TICK_EVERY))
    elf = build_arm_image(firmware_dir, tmp_path, tmp_path / "equivalence.elf")
    r = subprocess.run(qemu_command(elf), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows: dict[str, list] = {}
    for line in r.stdout.splitlines():
        tag, *fields = line.split()
        rows.setdefault(tag, []).append([int(f, 16) for f in fields])
    as_float = lambda rows: np.array(rows, dtype=np.uint32).view(np.float32)  # noqa: E731
    assert rows["E"] == [[0]]
    assert 0 < rows["S"][0][0] < STM32F4_RAM // 2  # sizeof(RfController) on the target
    # the N-CPG: every TICK_EVERY-th tick against NCPG.fmu
    fmu = NcpgFmu(ncpg_fmu)
    try:
        ref, _ = run_schedule(fmu)
    finally:
        fmu.close()
    ticks = np.array([row[0] for row in rows["T"]])
    theta = as_float([row[1:] for row in rows["T"]])
    assert len(ticks) == N_TICKS // TICK_EVERY
    limited = servo_limited(ref[:, :4], agent_define(firmware_dir, "RF_JOINT_LIMIT_RAD"),
                            agent_define(firmware_dir, "RF_JOINT_STEP_MAX_RAD"))
    assert np.abs(theta - limited[ticks]).max() < 1e-5
    # Q values against torch
    agent = load_agent(AGENT)
    q_torch = np.array([agent.q_values(o) for o in obs])
    q = as_float([row[1:] for row in rows["Q"]])
    assert np.abs(q - q_torch).max() < 1e-5 and np.array_equal(q.argmax(axis=1), q_torch.argmax(axis=1))
    # the online update against the Python learner
    learner = load_online(AGENT, online=OnlineConfig())
    for o, a, rwd, nxt, term in transitions:
        learner.observe(o, a, float(rwd), nxt, term)
    wb = as_float([row[1:] for row in rows["W"]])
    head = learner.q.net[-1]
    assert len(rows["L"]) == 100 - 7
    assert np.abs(wb[:, :-1] - head.weight.detach().numpy()).max() < 1e-5
    assert np.abs(wb[:, -1] - head.bias.detach().numpy()).max() < 1e-5


#: ARMv7-M: an exception taken with an active FP context stacks 26 words (r0-r3, r12, lr,
#: pc, xPSR, s0-s15, FPSCR, a reserved word), plus 4 bytes when sp was not 8-byte aligned
EXCEPTION_FRAME_FP, FRAME_ALIGNMENT = 104, 4
DOCS = Path(__file__).resolve().parent.parent / "docs" / "firmware.md"


def documented_stack_budget() -> int:
    m = re.search(r"Stack budget: ([\d ]+) bytes", DOCS.read_text())
    assert m, f"{DOCS}: no 'Stack budget: N bytes'"
    return int(m.group(1).replace(" ", ""))


@needs_toolchain
@needs_qemu
def test_stack_budget_covers_a_decision_preempted_by_the_tick_interrupt(firmware_dir, tmp_path):
    """docs/firmware.md's stack budget holds the deepest decision (rf_decide with the online
    update) plus the 1 ms tick interrupt taken at its deepest point: the exception frame
    with the FP context, the handler and rf_cpg_tick taking a command.  Measured on the
    painted stack under QEMU (firmware/cortex_m/stack.c) and from gcc's -fstack-usage."""
    elf = build_arm_image(firmware_dir, tmp_path, tmp_path / "stack.elf", CORTEX_M / "stack.c")
    r = subprocess.run(qemu_command(elf), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    measured = {tag: int(v) for tag, v in (line.split() for line in r.stdout.splitlines())}
    assert measured["E"] == 0
    assert measured["F"] == EXCEPTION_FRAME_FP         # the interrupt stacked the FP context
    frames, calls = stack_frames(firmware_dir, tmp_path)
    decide, decide_chain = deepest_chain(frames, calls, "rf_decide")
    tick, tick_chain = deepest_chain(frames, calls, "rf_cpg_tick")
    assert "gradient_step" in decide_chain and "ncpgf_outputs" in tick_chain
    assert decide <= measured["D"] and tick <= measured["I"] - measured["F"]   # gcc's frames are in what ran
    budget = documented_stack_budget()
    assert budget >= measured["D"] + measured["I"] + FRAME_ALIGNMENT, (budget, measured)
    assert budget >= decide + EXCEPTION_FRAME_FP + FRAME_ALIGNMENT + tick
