"""Checks before a packed FMU replaces the previous one: ``fmpy.validate_fmu`` on the
archive, and the export and import tables of the ``binaries/win64`` DLL."""
from __future__ import annotations

from pathlib import Path

from .pe import IMAGE_FILE_MACHINE_AMD64, PEError, read_pe
from .errors import BuildError

#: The FMI 2.0 functions a co-simulation FMU provides: the common ones (FMI 2.0.x
#: section 2.1) and those for co-simulation (section 4.2), as fmi2Functions.h names them.
FMI2_COMMON_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative")
FMI2_CS_FUNCTIONS = (
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus")
FMI2_FUNCTIONS = frozenset(FMI2_COMMON_FUNCTIONS + FMI2_CS_FUNCTIONS)
#: DLLs every 64-bit Windows has (MinGW-w64 links its C runtime against msvcrt.dll).
WINDOWS_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})


def validate_archive(fmu: Path, name: str) -> None:
    """Raise `BuildError` listing what fmpy found wrong with the archive ``fmu``."""
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(fmu))
    if problems:
        raise BuildError(f"fmpy.validate_fmu found problems in {name}.fmu:\n  " + "\n  ".join(problems))


def win64_problems(dll: Path | bytes) -> list[str]:
    """What is wrong with a win64 FMU binary: not an x86-64 DLL, exports other than
    exactly the FMI 2.0 common and co-simulation functions, imports beyond Windows' own."""
    try:
        pe = read_pe(dll)
    except PEError as e:
        return [f"not a Windows DLL: {e}"]
    problems = []
    if pe.machine != IMAGE_FILE_MACHINE_AMD64 or not pe.is_dll:
        problems.append(f"not an x86-64 DLL (machine {pe.machine:#x}, DLL flag {pe.is_dll})")
    exports = set(pe.exports)
    if extra := sorted(exports - FMI2_FUNCTIONS):
        problems.append(f"exports more than the FMI 2.0 functions: {extra}")
    if missing := sorted(FMI2_FUNCTIONS - exports):
        problems.append(f"does not export {missing}")
    if foreign := [d for d in pe.imports if d.lower() not in WINDOWS_DLLS]:
        problems.append(f"needs DLLs that Windows does not ship: {foreign}")
    return problems


def check_win64_binary(dll: Path, name: str) -> None:
    """Raise `BuildError` if the cross-compiled DLL fails `win64_problems`."""
    problems = win64_problems(dll)
    if problems:
        raise BuildError(f"binaries/win64/{name}.dll:\n  " + "\n  ".join(problems))
