"""What a run's trace records besides the fish's own Real signals: the typed fields of
/fmu/values, the fields the system's record table names for /signals, and fmpy's version for
the trace's package metadata."""
from __future__ import annotations

from ...io.channels import TypedField

#: the fish's own instances: their Real signals are for the trace's signal channels, not /fmu/values
_FISH_INSTANCES = ("pike", "ncpg", "servo")


def typed_fields(m) -> list[TypedField]:
    """What /fmu/values carries: every signal of another FMU than the fish's own, and every
    signal of a type other than Real, each with its FMI type and unit."""
    fields = []
    for ref in m.signal_index:
        inst, var = ref.split(".", 1)
        typ = m.types[ref]
        if inst not in _FISH_INSTANCES or typ != "Real":
            unit = m.fmus[m.names.index(inst)].variables[var].unit or ""
            fields.append(TypedField(ref, typ, unit))
    return fields


def recorded_fields(m, record) -> list[TypedField]:
    """The Real signals of the fish's own instances that the system's record table names
    (the base's and `[system.record]`'s): /signals carries each, in its group or in the
    instance's /record group (those of other FMUs and of other types are on /fmu/values)."""
    fields = []
    for inst, names in record.items():
        if inst not in _FISH_INSTANCES or inst not in m.names:
            continue
        variables = m.fmus[m.names.index(inst)].variables
        for var in names:
            ref = f"{inst}.{var}"
            if ref in m.signal_index and m.types[ref] == "Real":
                fields.append(TypedField(ref, "Real", variables[var].unit or ""))
    return fields


def fmpy_version() -> str:
    try:
        import fmpy
        return fmpy.__version__
    except Exception:
        return "unknown"
