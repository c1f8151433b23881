"""The example program `robofish export-firmware` writes (issue 25 item 8, docs/firmware.md):
main.c and a Makefile that build the library for the host and for the Cortex-M4F and run
the equivalence vectors (rf_vectors.h: torch's Q values, and the output layer of
agents/online.py's learner after some transitions); `make run-host` / `make run-qemu` print
PASS with the counts and exit 0, and a corrupted vector makes them print FAIL and exit
non-zero (so a program that always says PASS would fail here)."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_lib import ARM_FLAGS, HOST_FLAGS
from robofish_cosim.experiments.export.example import N_TRANSITIONS, N_VECTORS, TOL_ABS, TOL_REL
from robofish_cosim.experiments.export.firmware import export_firmware
from test_firmware import AGENT
from test_firmware_arm import needs_qemu, needs_toolchain

LAYER = 15 * 64 + 15   # the output layer's weights and biases
PASSED = (f"PASS: {N_VECTORS}/{N_VECTORS} Q-value vectors as torch's; {LAYER}/{LAYER} output-layer values as "
          f"agents/online.py's after {N_TRANSITIONS} transitions")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("firmware_example") / "fw"
    export_firmware(AGENT, out)
    return out


def make(folder: Path, *targets: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(folder), *targets], capture_output=True, text=True, timeout=timeout)


def verdict(r: subprocess.CompletedProcess) -> str:
    """The program's one PASS or FAIL line."""
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith(("PASS", "FAIL"))]
    return line


HEX_FLOAT = re.compile(r"-?0x[0-9a-f]+\.[0-9a-f]*p[+-]\d+f")
COLUMNS = {"rf_vector_obs": 8, "rf_vector_q": 15, "rf_vector_head_w": 64}


def array_body(text: str, name: str) -> tuple[int, int]:
    """Where the initializer of array `name` of rf_vectors.h is (from its '= {' to its '};')."""
    start = text.index("= {", text.index(f"{name}["))
    return start, text.index("};", start)


def vectors(folder: Path, name: str) -> np.ndarray:
    """An array of rf_vectors.h read back (its C99 hex floats), rows x COLUMNS[name]."""
    text = (folder / "rf_vectors.h").read_text()
    a, b = array_body(text, name)
    values = [float.fromhex(v.rstrip("f")) for v in HEX_FLOAT.findall(text[a:b])]
    return np.array(values, dtype=np.float32).reshape(-1, COLUMNS[name])


def corrupted_copy(exported: Path, tmp_path: Path, row: int, col: int, factor: float,
                   array: str = "rf_vector_q") -> Path:
    """A copy of the export whose `array` of rf_vectors.h has its value [row, col] scaled by `factor`."""
    out = tmp_path / "fw"
    shutil.copytree(exported, out, ignore=shutil.ignore_patterns("build", ".robofish.*"))
    text = (out / "rf_vectors.h").read_text()
    before = vectors(out, array)
    a, _ = array_body(text, array)
    m = list(HEX_FLOAT.finditer(text, a))[row * COLUMNS[array] + col]
    new = float(np.float32(before[row, col] * factor)).hex() + "f"
    (out / "rf_vectors.h").write_text(text[:m.start()] + new + text[m.end():])
    after = vectors(out, array)
    assert after[row, col] != before[row, col] and np.sum(after != before) == 1
    return out


def test_the_vectors_are_torchs_q_values_of_observations_in_the_observation_space(exported):
    from agents.dqn import load_agent
    from robofish_cosim.task.objective import OBS_HIGH, OBS_LOW
    obs, q = vectors(exported, "rf_vector_obs"), vectors(exported, "rf_vector_q")
    assert obs.shape == (N_VECTORS, 8) and q.shape == (N_VECTORS, 15)
    assert np.all(obs >= OBS_LOW) and np.all(obs <= OBS_HIGH) and len({tuple(o) for o in obs}) == N_VECTORS
    agent = load_agent(AGENT)
    for i in (0, 17, N_VECTORS - 1):
        assert np.array_equal(np.asarray(agent.q_values(obs[i]), dtype=np.float32), q[i])
    # the output layer after the transitions is one that learnt: not the agent's own
    from agents.online import load_agent as load_online
    head = vectors(exported, "rf_vector_head_w")
    start = load_online(AGENT).q.net[-1].weight.detach().numpy()
    assert head.shape == start.shape == (15, 64) and np.abs(head - start).max() > 1e-2
    header = (exported / "rf_vectors.h").read_text()
    assert f"#define RF_N_TRANSITIONS {N_TRANSITIONS}" in header
    assert f"#define RF_VECTOR_TOL_ABS {TOL_ABS:.0e}f" in header
    assert f"#define RF_VECTOR_TOL_REL {TOL_REL:.0e}f" in header


def test_the_makefile_uses_the_librarys_flags_and_takes_the_compilers_from_the_command_line(exported):
    text = (exported / "Makefile").read_text()
    flags = dict(re.findall(r"^(CFLAGS|ARM_CFLAGS) = (.*)$", text, re.M))
    assert flags["ARM_CFLAGS"].split() == ARM_FLAGS
    assert flags["CFLAGS"].split() == [f for f in HOST_FLAGS if f not in ("-fPIC", "-shared")]
    dry = make(exported, "-n", "-B", "CC=my-cc", "ARM_CC=my-arm-cc", "QEMU=my-qemu", "host", "arm", "run-qemu")
    assert dry.returncode == 0, dry.stderr
    assert "my-cc -std=c99" in dry.stdout and "my-arm-cc -std=c99 -mcpu=cortex-m4" in dry.stdout
    assert "my-qemu -M mps2-an386" in dry.stdout


def test_make_host_run_host_passes_and_clean_removes_the_build(exported, tmp_path):
    out = tmp_path / "fw"
    shutil.copytree(exported, out, ignore=shutil.ignore_patterns(".robofish.*"))
    r = make(out, "host", "run-host")
    assert r.returncode == 0 and verdict(r) == PASSED, r.stdout + r.stderr
    assert (out / "build" / "host" / "example").is_file()
    assert make(out, "clean").returncode == 0 and not (out / "build").exists()


@pytest.mark.parametrize("factor", [1.001, -1.0])
def test_a_corrupted_vector_makes_run_host_fail(exported, tmp_path, factor):
    """One expected Q value off by 0.1 % (beyond the tolerance, still the same greedy action
    mostly) or of the other sign: FAIL with the count and the vector, exit status non-zero."""
    out = corrupted_copy(exported, tmp_path, 5, 3, factor)
    r = make(out, "host", "run-host")
    assert r.returncode != 0, r.stdout
    assert f"FAIL: {N_VECTORS - 1}/{N_VECTORS} Q-value vectors as torch's; {LAYER}/{LAYER} " in r.stdout and \
        verdict(r).endswith("; first failing vector 5") and "PASS" not in r.stdout, r.stdout


def test_a_corrupted_output_layer_value_makes_run_host_fail(exported, tmp_path):
    out = corrupted_copy(exported, tmp_path, 2, 7, 1.01, "rf_vector_head_w")
    r = make(out, "host", "run-host")
    assert r.returncode != 0, r.stdout
    assert f"FAIL: {N_VECTORS}/{N_VECTORS} Q-value vectors as torch's; {LAYER - 1}/{LAYER} " in r.stdout and \
        verdict(r).endswith(f"; first failing output-layer value {2 * 64 + 7}"), r.stdout


@needs_toolchain
@needs_qemu
def test_make_arm_run_qemu_passes_on_the_cortex_m4f(exported, tmp_path):
    out = tmp_path / "fw"
    shutil.copytree(exported, out, ignore=shutil.ignore_patterns("build", ".robofish.*"))
    r = make(out, "arm", "run-qemu")
    assert r.returncode == 0 and verdict(r) == PASSED, r.stdout + r.stderr
    assert "-mcpu=cortex-m4" in r.stdout and "qemu-system-arm -M mps2-an386" in r.stdout


@needs_toolchain
@needs_qemu
def test_a_corrupted_vector_makes_run_qemu_fail(exported, tmp_path):
    out = corrupted_copy(exported, tmp_path, N_VECTORS - 1, 0, 1.001)
    r = make(out, "arm", "run-qemu")
    assert r.returncode != 0, r.stdout
    assert f"FAIL: {N_VECTORS - 1}/{N_VECTORS} Q-value vectors as torch's" in r.stdout and \
        verdict(r).endswith(f"; first failing vector {N_VECTORS - 1}"), r.stdout
