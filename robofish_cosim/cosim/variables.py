"""FMI 2.0 variables: their types, the fmi2Get/fmi2Set family each is accessed with, and a
value checked against its variable's type (`coerce`: an Integer within int32, an
Enumeration one of its items, a Boolean true or false, a String without NUL, a Binary
bytes) before it reaches the FMU.  An FMI 3.0 FMU's scalars and array elements (fmu3.py)
are Variables of the same types: Float64 is Real, Int32 Integer, and Binary (FMI 3.0
only) is its own type.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the FMI 2.0 variable types, and the fmi2Get/fmi2Set family each is accessed with
FMI2_TYPES = ("Real", "Integer", "Enumeration", "Boolean", "String")
ACCESS = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer", "Boolean": "Boolean", "String": "String",
          "Binary": "Binary"}
_INT32 = (-2 ** 31, 2 ** 31 - 1)


@dataclass(frozen=True)
class Variable:
    name: str
    vr: int
    type: str  # one of FMI2_TYPES, or Binary (FMI 3.0)
    causality: str
    variability: str
    unit: str | None
    start: str | None
    description: str
    items: tuple[int, ...] = ()  # an Enumeration's item values (1, 2, ... in the order declared)

    @property
    def access(self) -> str:
        """The fmi2Get/fmi2Set family of this variable: Real, Integer, Boolean or String."""
        return ACCESS[self.type]

    def start_value(self):
        """The declared start value as a Python value of its type (None: none declared)."""
        if self.start in (None, ""):
            if self.start == "" and self.type in ("String", "Binary"):
                return "" if self.type == "String" else b""
            return None
        if self.type == "Real":
            return float(self.start)
        if self.type == "Boolean":
            return self.start in ("true", "1")
        if self.type == "String":
            return self.start
        if self.type == "Binary":
            return bytes.fromhex(self.start.replace(" ", ""))
        return int(self.start)


def coerce(v: Variable, value, where: str = ""):
    """`value` as the Python value FMI expects for variable `v` (float, int, bool, str or bytes);
    a value of the wrong kind, outside int32 or not an item of an Enumeration raises
    ValueError naming the variable, the value and what was expected."""
    def bad(expected: str):
        return ValueError(f"{where}{v.name} is {'an' if v.type[0] in 'IE' else 'a'} {v.type}: "
                          f"value {value!r}, expected {expected}")
    if type(value) is float and v.type == "Real":  # (the common case, as the last line has it)
        return value
    if v.type == "String":
        if not isinstance(value, str):
            raise bad("a string (str)")
        if "\0" in value:
            raise bad("a string without NUL characters")
        return value
    if v.type == "Binary":
        if not isinstance(value, (bytes, bytearray)):
            raise bad("bytes")
        return bytes(value)
    if v.type == "Boolean":
        if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, np.integer)) and value in (0, 1)):
            return bool(value)
        if isinstance(value, (float, np.floating)) and value in (0.0, 1.0):
            return bool(value)
        raise bad("true or false (or 0 / 1)")
    if v.type in ("Integer", "Enumeration"):
        if isinstance(value, (bool, np.bool_)):
            raise bad("a whole number, not a Boolean")
        if isinstance(value, (float, np.floating)) and math.isfinite(value) and value == int(value):
            value = int(value)
        if not isinstance(value, (int, np.integer)):
            raise bad("a whole number")
        value = int(value)
        if not _INT32[0] <= value <= _INT32[1]:
            raise bad(f"a 32-bit integer in [{_INT32[0]}, {_INT32[1]}]")
        if v.type == "Enumeration" and v.items and value not in v.items:
            raise bad(f"one of its items {list(v.items)}")
        return value
    if isinstance(value, (bool, np.bool_, str)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise bad("a number")
    return float(value)
