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
#: Every function fmi3Functions.h declares (FMI 3.0 section 2.3): the FMI 3.0 twins export
#: them all, those of model exchange and scheduled execution refusing (fmi3_wrapper.c).
FMI3_FUNCTIONS = frozenset("""
    fmi3GetVersion fmi3SetDebugLogging fmi3InstantiateModelExchange fmi3InstantiateCoSimulation
    fmi3InstantiateScheduledExecution fmi3FreeInstance fmi3EnterInitializationMode fmi3ExitInitializationMode
    fmi3EnterEventMode fmi3Terminate fmi3Reset fmi3GetFloat32 fmi3GetFloat64 fmi3GetInt8 fmi3GetUInt8
    fmi3GetInt16 fmi3GetUInt16 fmi3GetInt32 fmi3GetUInt32 fmi3GetInt64 fmi3GetUInt64 fmi3GetBoolean
    fmi3GetString fmi3GetBinary fmi3GetClock fmi3SetFloat32 fmi3SetFloat64 fmi3SetInt8 fmi3SetUInt8
    fmi3SetInt16 fmi3SetUInt16 fmi3SetInt32 fmi3SetUInt32 fmi3SetInt64 fmi3SetUInt64 fmi3SetBoolean
    fmi3SetString fmi3SetBinary fmi3SetClock fmi3GetNumberOfVariableDependencies fmi3GetVariableDependencies
    fmi3GetFMUState fmi3SetFMUState fmi3FreeFMUState fmi3SerializedFMUStateSize fmi3SerializeFMUState
    fmi3DeserializeFMUState fmi3GetDirectionalDerivative fmi3GetAdjointDerivative fmi3EnterConfigurationMode
    fmi3ExitConfigurationMode fmi3GetIntervalDecimal fmi3GetIntervalFraction fmi3GetShiftDecimal
    fmi3GetShiftFraction fmi3SetIntervalDecimal fmi3SetIntervalFraction fmi3SetShiftDecimal
    fmi3SetShiftFraction fmi3EvaluateDiscreteStates fmi3UpdateDiscreteStates fmi3EnterContinuousTimeMode
    fmi3CompletedIntegratorStep fmi3SetTime fmi3SetContinuousStates fmi3GetContinuousStateDerivatives
    fmi3GetEventIndicators fmi3GetContinuousStates fmi3GetNominalsOfContinuousStates
    fmi3GetNumberOfEventIndicators fmi3GetNumberOfContinuousStates fmi3EnterStepMode fmi3GetOutputDerivatives
    fmi3DoStep fmi3ActivateModelPartition
""".split())
#: DLLs every 64-bit Windows has (MinGW-w64 links its C runtime against msvcrt.dll).
WINDOWS_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})


def validate_archive(fmu: Path, name: str) -> None:
    """Raise `BuildError` listing what fmpy found wrong with the archive ``fmu``."""
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(fmu))
    if problems:
        raise BuildError(f"fmpy.validate_fmu found problems in {name}.fmu:\n  " + "\n  ".join(problems))


def win64_problems(dll: Path | bytes, fmi_version: int = 2) -> list[str]:
    """What is wrong with a win64 FMU binary: not an x86-64 DLL, exports other than
    exactly the FMI 2.0 common and co-simulation functions (every FMI 3.0 function for
    ``fmi_version`` 3), imports beyond Windows' own."""
    functions, version = (FMI3_FUNCTIONS, "3.0") if fmi_version == 3 else (FMI2_FUNCTIONS, "2.0")
    try:
        pe = read_pe(dll)
    except PEError as e:
        return [f"not a Windows DLL: {e}"]
    problems = []
    if pe.machine != IMAGE_FILE_MACHINE_AMD64 or not pe.is_dll:
        problems.append(f"not an x86-64 DLL (machine {pe.machine:#x}, DLL flag {pe.is_dll})")
    exports = set(pe.exports)
    if extra := sorted(exports - functions):
        problems.append(f"exports more than the FMI {version} functions: {extra}")
    if missing := sorted(functions - exports):
        problems.append(f"does not export {missing}")
    if foreign := [d for d in pe.imports if d.lower() not in WINDOWS_DLLS]:
        problems.append(f"needs DLLs that Windows does not ship: {foreign}")
    return problems


def check_win64_binary(dll: Path, name: str, fmi_version: int = 2) -> None:
    """Raise `BuildError` if the cross-compiled DLL fails `win64_problems`."""
    problems = win64_problems(dll, fmi_version)
    if problems:
        raise BuildError(f"binaries/win64/{name}.dll:\n  " + "\n  ".join(problems))
