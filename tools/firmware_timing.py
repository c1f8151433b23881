"""Timing budget of the exported firmware on paper (docs/firmware.md): executed instructions
per N-CPG tick and per decision on a Cortex-M4F, turned into cycles at 168 MHz.

    PYTHONPATH=. python tools/firmware_timing.py [--agent agents/trained/seed0/agent.pt] [--stack]

--stack: the stack table of docs/firmware.md instead (quick): gcc's -fstack-usage frames
along the deepest call chains, and the depths firmware/cortex_m/stack.c measures on a
painted stack under QEMU (a decision with the online update; the SysTick interrupt
preempting it, its exception frame apart).

Runs firmware/cortex_m/timing.c under QEMU's mps2-an386 (Cortex-M4 with FPU) with
`-d in_asm,exec,nochain`: every translated block's instructions and every execution of a
block, so the count is the instructions that ran (libm's cosf, sqrtf included), split at
the calls of mark().  QEMU does not model cycles; each executed instruction is given its
Cortex-M4 cycle count from the Technical Reference Manual (r0p1, chapter 3 and the FPU
chapter): a range, because the TRM's own figures are ranges (loads 1-2 cycles depending
on pipelining, a taken branch 1 + 1..3 for the pipeline refill, UDIV 2-12, IT 0-1).  Not
modelled: flash wait states (5 at 168 MHz on the STM32F4, hidden by its ART accelerator
for loops that fit its cache) and interrupts.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

CLOCK_HZ = 168e6
SERVO_PERIOD_S = 1e-3
PHASES = {1: "N-CPG tick, steady gait", 2: "decision, nothing to learn yet", 4: "decision with online update",
          5: "command + the tick taking it", 7: "N-CPG tick, amplitudes ramping"}

BRANCH = re.compile(r"^(b|bl|blx|bx|cbz|cbnz|tbb|tbh)(\.w|\.n)?$|^b(eq|ne|cs|cc|hs|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le)(\.w|\.n)?$")


def cycles(mnemonic: str, operands: str, taken: bool) -> tuple[int, int]:
    """(fewest, most) cycles of one Cortex-M4 instruction (TRM ranges, module doc)."""
    m = mnemonic.split(".")[0]
    regs = lambda: operands.count(",") + 1 if "{" in operands else 1  # noqa: E731
    if m.startswith("v"):
        base = m[1:]
        if base.startswith(("div", "sqrt")):
            return 14, 14
        if base.startswith(("fma", "fms", "fnma", "fnms", "mla", "mls", "nmla", "nmls")):
            return 3, 3
        if base.startswith(("ldm", "stm", "push", "pop")):
            n = regs()
            return 1 + n, 1 + n
        if base.startswith(("ldr", "str")):
            return 1, 2
        return 1, 1
    if BRANCH.match(mnemonic) or m in ("bl", "blx", "bx"):
        return (2, 4) if taken or m in ("bl", "blx", "bx") else (1, 1)
    if m.startswith(("push", "pop", "ldm", "stm")):
        n = regs()
        pc = "pc" in operands
        return 1 + n + (1 if pc else 0), 1 + n + (3 if pc else 0)
    if m.startswith(("ldr", "ldrd", "strd")):
        return (1, 2) if not m.endswith("d") else (2, 3)
    if m.startswith("str"):
        return 1, 1
    if m in ("udiv", "sdiv"):
        return 2, 12
    if m == "it" or (m.startswith("it") and len(m) <= 5):
        return 0, 1
    return 1, 1


def parse(log: Path, mark_addr: int) -> dict[int, tuple[int, int, int, Counter]]:
    """phase -> (instructions, fewest cycles, most cycles, mnemonic counts) between marks.
    A block's last instruction, if a branch, counts as taken when the next block executed
    does not start right after it."""
    blocks: dict[int, list[tuple[int, str, str, int]]] = {}  # start pc -> (addr, mnemonic, operands, bytes)
    out: dict[int, list] = {}
    phase = 0
    current: list | None = None
    pending: tuple[list, int] | None = None

    def settle(next_pc: int | None) -> None:
        if pending is None:
            return
        insns, ph = pending
        acc = out.setdefault(ph, [0, 0, 0, Counter()])
        for k, (addr, mn, ops, size) in enumerate(insns):
            taken = k == len(insns) - 1 and next_pc is not None and next_pc != addr + size
            lo, hi = cycles(mn, ops, taken)
            acc[0] += 1
            acc[1] += lo
            acc[2] += hi
            acc[3][mn.split(".")[0]] += 1

    insn_line = re.compile(r"^0x([0-9a-f]{8}):\s+((?:[0-9a-f]{4} ?)+)\s+(\S+)\s*(.*)$")
    with open(log, errors="replace") as f:
        for line in f:
            if line.startswith("IN:"):
                current = []
                continue
            if current is not None:
                m = insn_line.match(line)
                if m:
                    current.append((int(m.group(1), 16), m.group(3), m.group(4), 2 * len(m.group(2).split())))
                    continue
                if current:
                    blocks[current[0][0]] = current
                current = None
            if line.startswith("Trace "):
                pc = int(line.split("[")[1].split("/")[1], 16)
                settle(pc)
                if pc == mark_addr:
                    phase += 1
                pending = (blocks[pc], phase) if pc in blocks else None
    settle(None)
    return {k: tuple(v) for k, v in out.items()}


def stack_report(agent: str) -> int:
    """The stack table of docs/firmware.md (see the module doc)."""
    from firmware_lib import CORTEX_M, build_arm_image, deepest_chain, qemu_command, stack_frames
    from robofish_cosim.experiments.export.firmware import export_firmware
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_firmware(agent, tmp / "fw")
        frames, calls = stack_frames(tmp / "fw", tmp)
        elf = build_arm_image(tmp / "fw", tmp, tmp / "stack.elf", CORTEX_M / "stack.c")
        out = subprocess.run(qemu_command(elf), capture_output=True, text=True, check=True, timeout=600).stdout
    measured = {tag: int(v) for tag, v in (line.split() for line in out.splitlines())}
    for root in ("rf_decide", "rf_cpg_tick"):
        total, chain = deepest_chain(frames, calls, root)
        print(f"-fstack-usage {root}: {' + '.join(f'{f} {frames.get(f, 0)}' for f in chain if f in frames)} = {total} bytes")
    print(f"QEMU painted stack: rf_decide with the online update {measured['D']} bytes; the tick interrupt "
          f"{measured['I']} bytes, of them the exception frame {measured['F']}; status {measured['E']}")
    print(f"sum with a 4-byte frame alignment: {measured['D'] + measured['I'] + 4} bytes")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", default=str(ROOT / "agents" / "trained" / "seed0" / "agent.pt"))
    ap.add_argument("--stack", action="store_true", help="the stack depths instead of the cycle counts")
    args = ap.parse_args(argv)
    if args.stack:
        return stack_report(args.agent)
    from firmware_lib import CORTEX_M, build_arm_image
    from robofish_cosim.experiments.export.firmware import export_firmware
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_firmware(args.agent, tmp / "fw")
        elf = build_arm_image(tmp / "fw", tmp, tmp / "timing.elf", CORTEX_M / "timing.c")
        nm = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True, check=True).stdout
        mark = next(int(line.split()[0], 16) for line in nm.splitlines() if line.endswith(" mark"))
        log = tmp / "qemu.log"
        from firmware_lib import qemu_command
        subprocess.run(qemu_command(elf) + ["-d", "in_asm,exec,nochain", "-D", str(log)], check=True, timeout=900)
        phases = parse(log, mark & ~1)
    print(f"Cortex-M4F at {CLOCK_HZ / 1e6:.0f} MHz, servo period {SERVO_PERIOD_S * 1e3:.0f} ms "
          f"({CLOCK_HZ * SERVO_PERIOD_S:.0f} cycles)")
    for ph, name in PHASES.items():
        n, lo, hi, counter = phases[ph]
        fp = sum(v for k, v in counter.items() if k.startswith("v"))
        divsqrt = sum(v for k, v in counter.items() if k.startswith(("vdiv", "vsqrt")))
        print(f"{name:34s} {n:9d} instructions ({fp} FP, {divsqrt} vdiv/vsqrt), {lo:9d}-{hi:9d} cycles = "
              f"{lo / CLOCK_HZ * 1e6:8.1f}-{hi / CLOCK_HZ * 1e6:8.1f} us = "
              f"{lo / (CLOCK_HZ * SERVO_PERIOD_S):6.1%}-{hi / (CLOCK_HZ * SERVO_PERIOD_S):6.1%} of a servo period")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
