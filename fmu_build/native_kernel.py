"""The master's compiled stepping kernel (``robofish_cosim/cosim/native/stepping_kernel.c``)
built into ``<out>/native/stepping_kernel.so`` beside the FMUs, with the FMUs' gcc and
flags.

Not an FMU: the master loads it with ctypes (robofish_cosim/cosim/native_kernel.py) and
steps its FMUs through it.  The library carries the SHA-256 of the source it was built
from (``rf_kernel_source_sha256()``); the master uses it only when that is the checkout's
source, so a stale library is never run.  ``-ffp-contract=off``: the communication
points t0 + (k0 + k) h are computed exactly as Python computes them (no fused
multiply-add), so that the compiled stretch is bit-identical to the Python loop.
"""
from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

from .compile import CFLAGS, fmpy_include_dir
from .errors import BuildError
from .sources import ROOT

KERNEL_SOURCE = ROOT / "robofish_cosim" / "cosim" / "native" / "stepping_kernel.c"
KERNEL_FILE = Path("native") / "stepping_kernel.so"
KERNEL_FLAGS = [f for f in CFLAGS if f != "-fvisibility=hidden"] + ["-ffp-contract=off"]


def source_sha256(source: Path = KERNEL_SOURCE) -> str:
    return hashlib.sha256(source.read_bytes()).hexdigest()


def kernel_compile_command(out_lib: Path, source: Path = KERNEL_SOURCE) -> list[str]:
    return ["gcc", *KERNEL_FLAGS, "-shared", f"-I{fmpy_include_dir()}",
            f'-DRF_KERNEL_SOURCE_SHA256="{source_sha256(source)}"', str(source), "-o", str(out_lib)]


def build_kernel(out_dir: Path) -> Path:
    """Compile the kernel into ``out_dir/native/stepping_kernel.so`` (written beside it
    first, then moved in place) and return its path."""
    if not KERNEL_SOURCE.is_file():
        raise BuildError(f"no stepping kernel source {KERNEL_SOURCE}: build from a source checkout")
    lib = out_dir / KERNEL_FILE
    lib.parent.mkdir(parents=True, exist_ok=True)
    part = lib.with_name(lib.name + ".part")
    cmd = kernel_compile_command(part)
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or r.stderr.strip():
        part.unlink(missing_ok=True)
        raise BuildError(f"gcc failed for the stepping kernel ({KERNEL_SOURCE}):\n{r.stderr.strip()}\n"
                         f"command: {' '.join(cmd)}")
    os.replace(part, lib)
    return lib
