"""gcc: ``fmu_src/common/fmi2_wrapper.c`` (``fmi3_wrapper.c`` for the FMI 3.0 twin) and the
model's C files (``model.c``, the FMI glue, and any others in its folder, e.g. ncpg's
``ncpg_core.c``) into one shared library.

Compiled against the FMI 2.0 headers that the installed fmpy ships.  Any warning is an
error (``-Werror``, and anything gcc prints on stderr stops the build).  The sanitizer
variant adds ASan and UBSan (with ``float-cast-overflow``, which ``undefined`` leaves
out), stops at the first report and is built at ``-O1``.

``binaries/win64``: the same two files cross-compiled with Debian's MinGW-w64 gcc
(``x86_64-w64-mingw32-gcc``, package ``gcc-mingw-w64-x86-64``) into a DLL, where that
compiler is on PATH.  The flags differ from the native ones only where Windows does:

- no ``-fPIC``/``-fvisibility=hidden``: PE code is position independent, and what a DLL
  exports is what ``FMI2_Export`` marks ``__declspec(dllexport)`` (fmi2Functions.h does
  so on ``_WIN32``), nothing else;
- ``-D__USE_MINGW_ANSI_STDIO=1``: C99 ``printf`` (``%zu`` in the log messages) from
  MinGW's own stdio instead of msvcrt's; with it gcc's ``format(printf)`` check still
  applies msvcrt's rules, so ``-Wno-format`` (the native build checks the same format
  strings with ``-Werror``);
- ``-static-libgcc``: the DLL needs only KERNEL32.dll and msvcrt.dll, which every
  Windows has;
- ``-s``, ``--no-insert-timestamp``, ``--disable-auto-image-base``: no debug symbols, no
  link time and no path-derived image base, so a rebuild is byte-identical.

The sanitizer variant has no win64 binary (MinGW has no ASan/UBSan runtime).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from .errors import BuildError
from .schema import Model
from .sources import COMMON

CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-fvisibility=hidden"]
# GCC's -fsanitize=undefined does not include float-cast-overflow: a double too large for
# the integer it is converted to would pass unnoticed without it.
SANITIZE_FLAGS = ["-fsanitize=address,undefined,float-cast-overflow",
                  "-fno-sanitize-recover=undefined,float-cast-overflow",
                  "-fno-omit-frame-pointer", "-g"]

#: Debian's MinGW-w64 cross compiler for 64-bit Windows (gcc-mingw-w64-x86-64).
CROSS_CC = "x86_64-w64-mingw32-gcc"
WIN64_CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-Wno-format", "-D__USE_MINGW_ANSI_STDIO=1"]
WIN64_LDFLAGS = ["-shared", "-static-libgcc", "-s", "-Wl,--no-insert-timestamp,--disable-auto-image-base"]
#: ``$ROBOFISH_WIN64``: "0" never builds binaries/win64, "1" requires it, unset: where CROSS_CC is found.
ENV_WIN64 = "ROBOFISH_WIN64"


def fmpy_include_dir() -> Path:
    import fmpy
    d = Path(fmpy.__file__).parent / "c-code"
    if not (d / "fmi2Functions.h").exists():
        raise BuildError(f"the installed fmpy ({fmpy.__file__}) ships no FMI 2.0 headers in {d}")
    return d


def compile_flags(sanitize: bool) -> list[str]:
    if not sanitize:
        return list(CFLAGS)
    return [f for f in CFLAGS if f != "-O2"] + SANITIZE_FLAGS + ["-O1"]


def wrapper(fmi_version: int) -> Path:
    """The shared wrapper of FMI version 2 or 3 (``fmu_src/common/fmi<N>_wrapper.c``)."""
    return COMMON / f"fmi{fmi_version}_wrapper.c"


def _sources(model: Model, fmi_version: int = 2) -> list[Path]:
    return [wrapper(fmi_version), *sorted(model.folder.glob("*.c"))]


def _includes(model: Model, gen_dir: Path) -> list[str]:
    return [f"-I{gen_dir}", f"-I{COMMON}", f"-I{model.folder}", f"-I{fmpy_include_dir()}"]


def compile_command(model: Model, gen_dir: Path, out_lib: Path, sanitize: bool, fmi_version: int = 2) -> list[str]:
    return ["gcc", *compile_flags(sanitize), "-shared", *_includes(model, gen_dir),
            *map(str, _sources(model, fmi_version)), "-o", str(out_lib), "-lm"]


def win64_compile_command(model: Model, gen_dir: Path, out_dll: Path, cc: str = CROSS_CC,
                          fmi_version: int = 2) -> list[str]:
    return [cc, *WIN64_CFLAGS, *WIN64_LDFLAGS, *_includes(model, gen_dir),
            *map(str, _sources(model, fmi_version)), "-o", str(out_dll), "-lm"]


def cross_compiler() -> str | None:
    """The MinGW-w64 cross compiler's path, or None where it is not installed."""
    return shutil.which(CROSS_CC)


def win64_mode(mode: str | None = None) -> str:
    """"on", "off" or "auto": ``mode`` itself, else from ``$ROBOFISH_WIN64`` (1, 0, unset)."""
    if mode is None:
        env = os.environ.get(ENV_WIN64, "").strip()
        if env not in ("", "0", "1"):
            raise BuildError(f"${ENV_WIN64}={env!r}: expected 0 (no win64 binary), 1 (required) or unset "
                             f"(where {CROSS_CC} is found)")
        mode = {"": "auto", "0": "off", "1": "on"}[env]
    if mode not in ("on", "off", "auto"):
        raise BuildError(f"win64 mode {mode!r}: expected on, off or auto")
    return mode


def win64_wanted(sanitize: bool, mode: str | None = None) -> bool:
    """Whether this build makes binaries/win64 (`win64_mode`; "auto": where the cross
    compiler is found); never for the sanitizer build.  Raises `BuildError` for "on"
    without a cross compiler."""
    if sanitize:
        return False
    mode = win64_mode(mode)
    if mode == "off":
        return False
    found = cross_compiler() is not None
    if mode == "on" and not found:
        raise BuildError(f"binaries/win64 required but {CROSS_CC} is not on PATH: install Debian's "
                         "gcc-mingw-w64-x86-64 (`make win64-tools`)")
    return found


def _run(cmd: list[str], what: str, model: Model) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or r.stderr.strip():
        raise BuildError(f"{what} failed for {model.name} ({model.folder}):\n{r.stderr.strip()}\n"
                         f"command: {' '.join(cmd)}")


def compile_model(model: Model, gen_dir: Path, out_lib: Path, sanitize: bool, fmi_version: int = 2) -> None:
    """Compile ``model`` (its generated ``variables.h``, and ``variables3.h`` for FMI 3.0,
    in ``gen_dir``) on the wrapper of ``fmi_version`` into ``out_lib``."""
    _run(compile_command(model, gen_dir, out_lib, sanitize, fmi_version), "gcc", model)


def compile_win64(model: Model, gen_dir: Path, out_dll: Path, fmi_version: int = 2) -> None:
    """Cross-compile ``model`` on the wrapper of ``fmi_version`` into the Windows DLL
    ``out_dll`` (see the module doc)."""
    cc = cross_compiler()
    if cc is None:
        raise BuildError(f"{CROSS_CC} not found on PATH")
    _run(win64_compile_command(model, gen_dir, out_dll, cc, fmi_version), CROSS_CC, model)
