"""The example program `robofish export-firmware` writes (issue 25 item 8, docs/firmware.md):
main.c and a Makefile that build the library for the host and for the Cortex-M4F and run
the equivalence vectors (rf_vectors.h: torch's Q values); `make run-host` / `make run-qemu`
print PASS with the count and exit 0, and a corrupted vector makes them print FAIL and
exit non-zero (so a program that always says PASS would fail here)."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_lib import ARM_FLAGS, HOST_FLAGS
from robofish_cosim.experiments.export.example import N_VECTORS, TOL_ABS, TOL_REL
from robofish_cosim.experiments.export.firmware import export_firmware
from test_firmware import AGENT
from test_firmware_arm import needs_qemu, needs_toolchain

PASSED = f"PASS: {N_VECTORS}/{N_VECTORS} equivalence vectors"


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("firmware_example") / "fw"
    export_firmware(AGENT, out)
    return out


def make(folder: Path, *targets: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["make", "-C", str(folder), *targets], capture_output=True, text=True, timeout=timeout)


def vectors(folder: Path, name: str) -> np.ndarray:
    """An array of rf_vectors.h read back (rows of C99 hex floats)."""
    text = (folder / "rf_vectors.h").read_text()
    body = text[text.index(name):]
    body = body[body.index("{") + 1:body.index("};")]
    return np.array([[float.fromhex(v.strip().rstrip("f")) for v in row.split(",") if v.strip()]
                     for row in re.findall(r"\{([^{}]*)\}", body)], dtype=np.float32)


def corrupted_copy(exported: Path, tmp_path: Path, row: int, col: int, factor: float) -> Path:
    """A copy of the export whose vector `row` expects Q value `col` scaled by `factor`."""
    out = tmp_path / "fw"
    shutil.copytree(exported, out, ignore=shutil.ignore_patterns("build", ".robofish.*"))
    text = (out / "rf_vectors.h").read_text()
    q = vectors(out, "rf_vector_q")
    start = text.index("rf_vector_q")
    rows = list(re.finditer(r"\{([^{}]*)\}", text[start:]))
    m = rows[row]
    values = m.group(1).split(", ")
    values[col] = float(np.float32(q[row, col] * factor)).hex() + "f"
    a, b = start + m.start(1), start + m.end(1)
    (out / "rf_vectors.h").write_text(text[:a] + ", ".join(values) + text[b:])
    assert vectors(out, "rf_vector_q")[row, col] != q[row, col]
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
    header = (exported / "rf_vectors.h").read_text()
    assert f"#define RF_VECTOR_TOL_ABS {TOL_ABS:.0e}f" in header and f"#define RF_VECTOR_TOL_REL {TOL_REL:.0e}f" in header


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
    assert r.returncode == 0 and PASSED in r.stdout, r.stdout + r.stderr
    assert (out / "build" / "host" / "example").is_file()
    assert make(out, "clean").returncode == 0 and not (out / "build").exists()


@pytest.mark.parametrize("factor", [1.001, -1.0])
def test_a_corrupted_vector_makes_run_host_fail(exported, tmp_path, factor):
    """One expected Q value off by 0.1 % (beyond the tolerance, still the same greedy action
    mostly) or of the other sign: FAIL with the count and the vector, exit status non-zero."""
    out = corrupted_copy(exported, tmp_path, 5, 3, factor)
    r = make(out, "host", "run-host")
    assert r.returncode != 0, r.stdout
    assert f"FAIL: {N_VECTORS - 1}/{N_VECTORS} equivalence vectors" in r.stdout and \
        "first failing: vector 5" in r.stdout and "PASS" not in r.stdout, r.stdout


@needs_toolchain
@needs_qemu
def test_make_arm_run_qemu_passes_on_the_cortex_m4f(exported, tmp_path):
    out = tmp_path / "fw"
    shutil.copytree(exported, out, ignore=shutil.ignore_patterns("build", ".robofish.*"))
    r = make(out, "arm", "run-qemu")
    assert r.returncode == 0 and PASSED in r.stdout, r.stdout + r.stderr
    assert "-mcpu=cortex-m4" in r.stdout and "qemu-system-arm -M mps2-an386" in r.stdout


@needs_toolchain
@needs_qemu
def test_a_corrupted_vector_makes_run_qemu_fail(exported, tmp_path):
    out = corrupted_copy(exported, tmp_path, N_VECTORS - 1, 0, 1.001)
    r = make(out, "arm", "run-qemu")
    assert r.returncode != 0, r.stdout
    assert f"FAIL: {N_VECTORS - 1}/{N_VECTORS} equivalence vectors" in r.stdout and \
        f"first failing: vector {N_VECTORS - 1}" in r.stdout, r.stdout
