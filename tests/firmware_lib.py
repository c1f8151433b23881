"""The exported firmware (`robofish export-firmware`) compiled for the host and loaded with
ctypes, for tests/test_firmware.py."""
from __future__ import annotations

import ctypes
import re
import subprocess
from pathlib import Path

import numpy as np

from robofish_cosim.experiments.export.host_library import FLAGS as HOST_FLAGS  # noqa: F401 (the export's flags)
from robofish_cosim.experiments.adaptation.imu_loop import F, I32, Decision  # noqa: F401 (the firmware's RfDecision)
FW_SOURCES = ("robofish_fw.c", "ncpg_core.c", "rf_agent.c")


def export_once(tmp_path_factory, name: str) -> Path:
    """The shipped agent's firmware exported into a new folder `name` (a module fixture's body)."""
    from robofish_cosim.experiments.export.firmware import export_firmware
    from test_firmware import AGENT
    out = tmp_path_factory.mktemp(name)
    export_firmware(AGENT, out)
    return out

#: (t, command) over 60 s: every input of the N-CPG changes, amplitudes up, down and to 0
SCHEDULE = [(0.0, dict(a=[10, 15, 20, 25], p=[30, 15, 15], f=1.0, o=[0, 0, 0, 0])),
            (10.0, dict(a=[15, 20, 30, 40], p=[30, 15, 15], f=1.0, o=[0, 0, 0, 0])),
            (20.0, dict(a=[15, 20, 30, 40], p=[30, 15, 15], f=1.7, o=[0, 0, 0, 0])),
            (30.0, dict(a=[15, 20, 30, 40], p=[45, 10, 35], f=1.7, o=[0, 0, 0, 0])),
            (40.0, dict(a=[15, 20, 30, 40], p=[45, 10, 35], f=1.7, o=[5, -10, 20, 0])),
            (50.0, dict(a=[0, 5, 10, 55], p=[45, 10, 35], f=0.6, o=[0, 0, 0, 0]))]


def random_schedule(seed: int, seconds: float, hold=(4.0, 12.0)):
    """A random command schedule like SCHEDULE: every hold[0]..hold[1] s new amplitudes and
    lags (0-55 deg), a frequency (0.5-2 Hz) and offsets (+-20 deg), on a 5 deg grid (60 and
    25 deg, rounded to float32, are just outside NCPG.fmu's ranges)."""
    rng = np.random.default_rng(seed)
    out, t = [], 0.0
    while t < seconds:
        out.append((t, dict(a=list(rng.integers(0, 12, 4) * 5.0), p=list(rng.integers(0, 12, 3) * 5.0),
                            f=float(np.round(rng.uniform(0.5, 2.0), 2)), o=list(rng.integers(-4, 5, 4) * 5.0))))
        t += float(np.round(rng.uniform(*hold), 3))
    return out


def farray(values, n: int):
    vals = list(np.asarray(values, dtype=np.float32).ravel())
    assert len(vals) == n
    return (F * n)(*vals)


class Firmware:
    """One RfController in a ctypes buffer of the host-compiled library."""

    def __init__(self, lib_path: Path, amplitudes_deg=None, lags_deg=None):
        self.lib = lib = ctypes.CDLL(str(lib_path))
        self.src_dir = Path(lib_path).parent   # build_host_library writes it beside the sources
        lib.rf_controller_size.restype = ctypes.c_size_t
        for name in ("rf_init", "rf_cpg_tick", "rf_cpg_command", "rf_decide", "rf_q_values", "rf_learn",
                     "rf_get_output_layer", "rf_set_output_layer"):
            getattr(lib, name).restype = ctypes.c_int
        lib.rf_cpg_command.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, F, ctypes.c_void_p]
        lib.rf_decide.argtypes = [ctypes.c_void_p, F, F, ctypes.c_void_p]
        lib.rf_q_values.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.rf_learn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, I32, F, ctypes.c_void_p, ctypes.c_int,
                                 ctypes.c_void_p, ctypes.c_void_p]
        lib.rf_get_output_layer.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                                            ctypes.c_size_t, ctypes.c_void_p]
        lib.rf_set_output_layer.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                                            ctypes.c_size_t, ctypes.c_uint32]
        lib.rf_joint_limits.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.rf_joint_limits.restype = ctypes.c_uint32
        self.buf = ctypes.create_string_buffer(lib.rf_controller_size())
        a = farray(amplitudes_deg, 4) if amplitudes_deg is not None else None
        p = farray(lags_deg, 3) if lags_deg is not None else None
        assert lib.rf_init(self.buf, a, p) == 0

    def command(self, amplitudes_deg, lags_deg, frequency_hz, offsets_rad=None) -> int:
        off = farray(offsets_rad, 4) if offsets_rad is not None else None
        return self.lib.rf_cpg_command(self.buf, farray(amplitudes_deg, 4), farray(lags_deg, 3),
                                       float(frequency_hz), off)

    def tick(self) -> tuple[np.ndarray, np.ndarray]:
        theta, dtheta = (F * 4)(), (F * 4)()
        assert self.lib.rf_cpg_tick(self.buf, theta, dtheta) == 0
        return np.array(theta, dtype=np.float64), np.array(dtheta, dtype=np.float64)

    def limits(self) -> tuple[int, int]:
        """(RF_LIMIT_* bits of the last tick, ticks limited so far): rf_joint_limits."""
        ticks = ctypes.c_uint32()
        bits = self.lib.rf_joint_limits(self.buf, ctypes.byref(ticks))
        return int(bits), int(ticks.value)

    def q_status(self, obs) -> tuple[int, np.ndarray]:
        """rf_q_values: (status, the values it wrote)."""
        q = (F * 15)()
        status = self.lib.rf_q_values(self.buf, farray(obs, 8), q)
        return status, np.array(q, dtype=np.float32)

    def q_values(self, obs) -> np.ndarray:
        status, q = self.q_status(obs)
        assert status == 0, status
        return q

    def learn_status(self, obs, action, reward, next_obs, terminated) -> tuple[int, float | None]:
        """rf_learn: (status, the mean loss if it learned, else None)."""
        loss, learned = F(), I32(-1)
        status = self.lib.rf_learn(self.buf, farray(obs, 8), int(action), float(reward), farray(next_obs, 8),
                                   int(bool(terminated)), ctypes.byref(learned), ctypes.byref(loss))
        return status, (float(loss.value) if status == 0 and learned.value == 1 else None)

    def learn(self, obs, action, reward, next_obs, terminated) -> float | None:
        status, loss = self.learn_status(obs, action, reward, next_obs, terminated)
        assert status == 0, status
        return loss

    def decide(self, mean_u: float, v_range: float) -> Decision:
        d = Decision()
        status = self.lib.rf_decide(self.buf, float(mean_u), float(v_range), ctypes.byref(d))
        assert status == 0, status
        return d

    def parameters(self) -> tuple[list[float], list[float]]:
        """The agent's commanded amplitudes and lags (deg)."""
        a, p = (F * 4)(), (F * 3)()
        self.lib.rf_agent_parameters(self.buf, a, p)
        return [float(x) for x in a], [float(x) for x in p]

    def head(self) -> tuple[np.ndarray, np.ndarray]:
        """The learner's output layer (weights 15 x features, biases), read with the
        library's own accessor."""
        w, b, _ = self.saved_head()
        return w, b

    def saved_head(self) -> tuple[np.ndarray, np.ndarray, int]:
        """rf_get_output_layer: (weights 15 x features, biases, check value)."""
        n = self.lib.rf_features_count()
        w, b, crc = (F * (15 * n))(), (F * 15)(), ctypes.c_uint32()
        assert self.lib.rf_get_output_layer(self.buf, w, 15 * n, b, 15, ctypes.byref(crc)) == 0
        return np.array(w, dtype=np.float32).reshape(15, n), np.array(b, dtype=np.float32), int(crc.value)

    def restore_head(self, w, b, crc: int, n_w: int | None = None, n_b: int = 15) -> int:
        """rf_set_output_layer with the arrays as given (n_w, n_b: the sizes claimed)."""
        w32, b32 = np.ascontiguousarray(w, dtype=np.float32).ravel(), np.ascontiguousarray(b, dtype=np.float32)
        return self.lib.rf_set_output_layer(self.buf, (F * len(w32))(*w32), len(w32) if n_w is None else n_w,
                                            (F * len(b32))(*b32), n_b, crc)


def agent_define(src_dir: Path, name: str) -> float:
    """A number #defined in the exported rf_agent.h (a float literal, an integer or hex)."""
    for line in (src_dir / "rf_agent.h").read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[:2] == ["#define", name]:
            v = parts[2].strip("()").rstrip("uUlLfF")
            return float(int(v, 16)) if v.startswith("0x") else float(v)
    raise KeyError(name)


def servo_limited(theta: np.ndarray, travel: float, step: float) -> np.ndarray:
    """What rf_cpg_tick makes of the N-CPG's angles theta (ticks x joints), in double:
    clamped to +-travel and moved by at most step from the previous tick's (the first
    tick as it is, as the firmware's starts from the N-CPG's own start)."""
    out = np.empty_like(theta)
    prev = np.clip(theta[0], -travel, travel)
    for k, row in enumerate(theta):
        prev = prev + np.clip(np.clip(row, -travel, travel) - prev, -step, step)
        out[k] = prev
    return out


def build_host_library(src_dir: Path, out: Path) -> Path:
    r = subprocess.run(["gcc", *HOST_FLAGS, *(str(src_dir / s) for s in FW_SOURCES), "-o", str(out), "-lm"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    return out


def random_transitions(n: int, seed: int = 2):
    """Transitions as the controller sees them: parameters on the 5 deg grid, speeds and
    rewards of the swimming pike's order, now and then a negative speed (terminal)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        obs = np.append(rng.integers(0, 13, size=7) * 5.0, rng.uniform(-0.05, 0.4)).astype(np.float32)
        nxt = np.append(rng.integers(0, 13, size=7) * 5.0, rng.uniform(-0.05, 0.4)).astype(np.float32)
        terminated = bool(nxt[7] < 0)
        reward = -100.0 if terminated else float(200 * nxt[7] ** 2 - 100 * rng.uniform(0, 0.2))
        out.append((obs, int(rng.integers(15)), np.float32(reward), nxt, terminated))
    return out


# ---------------------------------------------------------------- Cortex-M4F (arm-none-eabi-gcc, QEMU)

ARM_CC = "arm-none-eabi-gcc"
#: the issue's flags; -mthumb is what a Cortex-M runs anyway (gcc's default for -mcpu=cortex-m4)
ARM_FLAGS = ["-std=c99", "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os",
             "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-DNCPG_FLOAT=1"]
CORTEX_M = Path(__file__).resolve().parent.parent / "firmware" / "cortex_m"
DEG32 = np.float32(0.017453292519943295)


def _c_floats(values) -> str:
    return ", ".join(f"{float(np.float32(v)).hex()}f" for v in np.ravel(values))  # C99 hex floats: exact


def vectors_header(obs: np.ndarray, transitions, n_ticks: int, tick_every: int, dt: float = 1e-3) -> str:
    """vectors.h of firmware/cortex_m/equivalence.c: SCHEDULE, the observations, the transitions."""
    lines = ["#include <stdint.h>", f"#define N_TICKS {n_ticks}", f"#define TICK_EVERY {tick_every}",
             f"#define N_EVENTS {len(SCHEDULE)}", f"#define N_OBS {len(obs)}", f"#define N_TRANSITIONS {len(transitions)}",
             "typedef struct { int32_t tick; float amplitudes_deg[4], lags_deg[3], frequency_hz, offsets_rad[4]; } ScheduleEvent;",
             "typedef struct { float obs[8]; int32_t action; float reward; float next_obs[8]; int terminated; } Transition;",
             "static const ScheduleEvent schedule[N_EVENTS] = {"]
    for t, c in SCHEDULE:
        lines.append(f"    {{{int(round(t / dt))}, {{{_c_floats(c['a'])}}}, {{{_c_floats(c['p'])}}}, {_c_floats([c['f']])}, "
                     f"{{{_c_floats(np.float32(c['o']) * DEG32)}}}}},")
    lines.append("};")
    lines.append("static const float obs_vectors[N_OBS][8] = {")
    lines += [f"    {{{_c_floats(o)}}}," for o in obs]
    lines.append("};")
    lines.append("static const Transition transitions[N_TRANSITIONS] = {")
    for o, a, r, nx, term in transitions:
        lines.append(f"    {{{{{_c_floats(o)}}}, {a}, {_c_floats([r])}, {{{_c_floats(nx)}}}, {int(term)}}},")
    lines.append("};")
    return "\n".join(lines) + "\n"


def arm_run(cmd: list[str], what: str) -> str:
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), f"{what}: {r.stderr}\ncommand: {' '.join(cmd)}"
    return r.stdout


def build_arm_library(src_dir: Path, out_dir: Path) -> list[Path]:
    """The library's three objects, compiled with ARM_FLAGS."""
    objs = []
    for s in FW_SOURCES:
        o = out_dir / (Path(s).stem + ".o")
        arm_run([ARM_CC, *ARM_FLAGS, "-c", str(src_dir / s), "-o", str(o)], ARM_CC)
        objs.append(o)
    return objs


def stack_frames(src_dir: Path, out_dir: Path) -> tuple[dict[str, int], dict[str, set[str]]]:
    """gcc's static stack usage of the library on the Cortex-M4F (ARM_FLAGS with
    -fstack-usage -fcallgraph-info=su): (bytes per function, callees per function); a
    function of libm or a builtin (memcpy, sqrtf, cosf) has no frame here."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    for s in FW_SOURCES:
        arm_run([ARM_CC, *ARM_FLAGS, "-fstack-usage", "-fcallgraph-info=su", "-c", str(src_dir / s),
                 "-o", str(out_dir / (Path(s).stem + ".o"))], ARM_CC)
        text = (out_dir / (Path(s).stem + ".ci")).read_text()
        for title, label in re.findall(r'node: \{ title: "([^"]+)" label: "([^"]*)"', text):
            m = re.search(r"\\n(\d+) bytes \(static\)", label)
            if m:
                frames[title.split(":")[-1]] = int(m.group(1))
        for src, dst in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            calls.setdefault(src.split(":")[-1], set()).add(dst.split(":")[-1])
    return frames, calls


def deepest_chain(frames: dict[str, int], calls: dict[str, set[str]], root: str) -> tuple[int, list[str]]:
    """The call chain from `root` with the most stack (bytes, functions); functions without
    a frame (libm, builtins) count 0."""
    def walk(f: str, seen: frozenset) -> tuple[int, list[str]]:
        best = (0, [])
        for g in calls.get(f, ()):
            if g not in seen:
                best = max(best, walk(g, seen | {g}))
        return frames.get(f, 0) + best[0], [f] + best[1]
    return walk(root, frozenset({root}))


def build_arm_image(src_dir: Path, vectors_dir: Path, out: Path, main_c: Path | None = None) -> Path:
    """An mps2-an386 image: the library, the start-up code and equivalence.c (or main_c)."""
    files = [src_dir / s for s in FW_SOURCES] + [CORTEX_M / "startup.c", main_c or CORTEX_M / "equivalence.c"]
    arm_run([ARM_CC, *ARM_FLAGS, f"-I{src_dir}", f"-I{CORTEX_M}", f"-I{vectors_dir}", "-nostartfiles",
             "-T", str(CORTEX_M / "mps2_an386.ld"), *map(str, files), "-o", str(out), "-lm"], ARM_CC)
    return out


def qemu_command(elf: Path) -> list[str]:
    return ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
            "-semihosting-config", "enable=on,target=native", "-kernel", str(elf)]
