"""Checks every FMU of the project must pass: validation, the sanitizer call sequence."""
from __future__ import annotations

import os
import subprocess
import zipfile
from pathlib import Path

from fmpy import read_model_description

ROOT = Path(__file__).resolve().parent.parent


def fmpy_headers() -> Path:
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def build_call_sequence(tmp: Path) -> Path:
    exe = tmp / "call_sequence"
    if not exe.exists():
        subprocess.run(["gcc", "-std=c99", "-D_GNU_SOURCE", "-Wall", "-Wextra", "-Werror", "-g",
                        "-fsanitize=address,undefined", "-fno-sanitize-recover=undefined",
                        f"-I{fmpy_headers()}", str(ROOT / "tests/c/call_sequence.c"), "-o", str(exe), "-ldl"],
                       check=True, capture_output=True, text=True)
    return exe


def run_call_sequence(fmu: Path, tmp: Path, input_name: str, steps: int = 100) -> subprocess.CompletedProcess:
    """Run tests/c/call_sequence.c against the FMU's binary (a sanitizer build)."""
    md = read_model_description(str(fmu))
    n_real = sum(v.type == "Real" for v in md.modelVariables)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = tmp / fmu.stem
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unz)
    lib = unz / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    return subprocess.run([str(build_call_sequence(tmp)), str(lib), md.guid, str(n_real), str(vr["dt"]),
                           str(vr[input_name]), str(steps)], capture_output=True, text=True, env=env, timeout=300)
