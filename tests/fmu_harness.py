"""Build and run the C drivers of tests/c/ (state_safety.c, fuzz.c) against the sanitizer
builds of the FMUs, loaded into one process."""
from __future__ import annotations

import os
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description

from fmi_checks import fmpy_headers
from robofish_cosim.paths import fmu_path

ROOT = Path(__file__).resolve().parent.parent
C_DIR = ROOT / "tests" / "c"
MODELS = ("NCPG", "Pike", "Servo", "Imu")
SANITIZERS = ["-fsanitize=address,undefined,float-cast-overflow", "-fno-sanitize-recover=all"]
ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:halt_on_error=1",
       "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}


@dataclass
class Binary:
    model: str
    lib: Path
    meta: Path


def build_driver(name: str, out_dir: Path) -> Path:
    """Compile tests/c/<name>.c with ASan + UBSan (float-cast-overflow included)."""
    exe = out_dir / name
    if not exe.exists():
        r = subprocess.run(["gcc", "-std=c99", "-D_GNU_SOURCE", "-Wall", "-Wextra", "-Werror", "-g", "-O1",
                            *SANITIZERS, f"-I{fmpy_headers()}", f"-I{C_DIR}", str(C_DIR / f"{name}.c"),
                            "-o", str(exe), "-ldl", "-lm"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    return exe


def _causality(v) -> str:
    return v.causality if v.causality in ("parameter", "input", "output") else "other"


def write_meta(fmu: Path, out: Path) -> None:
    """The metadata file tests/c/harness.h reads: the GUID, then one variable a line."""
    md = read_model_description(str(fmu))
    lines = [f"guid {md.guid}"]
    for v in md.modelVariables:
        if v.type not in ("Real", "Integer", "Boolean"):
            continue
        lo = "-inf" if v.min in (None, "") else repr(float(v.min))
        hi = "inf" if v.max in (None, "") else repr(float(v.max))
        if v.type == "Boolean":
            start = "1" if str(v.start).lower() == "true" else "0"
        elif v.type == "Integer":
            start = "0" if v.start in (None, "") else str(int(v.start))
        else:
            start = "0" if v.start in (None, "") else repr(float(v.start))
        lines.append(f"{v.valueReference} {v.type[0]} {_causality(v)} {v.variability} {lo} {hi} {start} {v.name}")
    out.write_text("\n".join(lines) + "\n")


def sanitizer_binaries(out_dir: Path) -> dict[str, Binary]:
    """Every model's sanitizer .so file, extracted, with its metadata file."""
    res = {}
    for m in MODELS:
        fmu = fmu_path(m, sanitize=True)
        d = out_dir / m
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
        meta = out_dir / f"{m}.meta"
        write_meta(fmu, meta)
        res[m] = Binary(m, d / "binaries" / "linux64" / f"{m}.so", meta)
    return res


def run_driver(exe: Path, args: list[str], timeout: float = 300, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, **ENV, **env))


def sanitizer_clean(r: subprocess.CompletedProcess) -> bool:
    text = r.stdout + r.stderr
    return "runtime error" not in text and "AddressSanitizer" not in text and "LeakSanitizer" not in text
