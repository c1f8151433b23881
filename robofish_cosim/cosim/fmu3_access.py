"""An FMI 3.0 FMU's values as the master addresses them: one scalar per array element
("theta[1]" ... "theta[4]" of an FMI 3.0 array `theta`, 1-based, "a[1,2]" for more
dimensions, as FMI 2.0's structured names), each with an element value reference of its
own (`Elements`), and calls with fmi2Get/fmi2Set's signature over those element value
references, made as the FMI 3.0 calls of the whole variables they belong to (`Routes`).

A call whose elements are whole arrays in order (the usual case: a master sets and reads
every element of an array together) passes its buffer straight to fmi3Get/SetFloat64 or
Int32; any other order goes through a buffer of the whole variables; a set that covers
only part of an array first takes the rest (`fill`: from the FMU once initialized, else
the values set since or the start values).  The Float64 calls are fmpy's ctypes
functions (FMU3Slave's DLL, the argtypes fmpy declares); the other types go through
FMU3Slave's getInt32 / setInt32 / getBoolean / ... / getBinary / setBinary, whose failures
(fmpy's FMICallException) come back as the status, as fmi2 calls return theirs.
"""
from __future__ import annotations

import ctypes
import itertools
import math
from dataclasses import dataclass
from typing import Callable, Sequence

from fmpy.fmi1 import FMICallException

from .fmu_errors import FMUError
from .variables import Variable

#: FMI 3.0 types the master handles, as the Variable type each element has
TYPES = {"Float64": "Real", "Int32": "Integer", "Boolean": "Boolean", "String": "String", "Binary": "Binary"}
#: the fmpy FMU3Slave methods of each access family: (get, set)
_METHODS = {"Integer": ("getInt32", "setInt32"), "Boolean": ("getBoolean", "setBoolean"),
            "String": ("getString", "setString"), "Binary": ("getBinary", "setBinary")}
_CACHE_LIMIT = 256
#: the most elements an FMU's variables may have together (a hostile description's
#: dimensions must not make the master allocate without bound)
MAX_ELEMENTS = 1 << 20


def _shape(v, by_vr) -> tuple[int, ...]:
    """The array's dimensions (fmpy's `shape`, else from the Dimension elements); FMUError
    for one that is not a whole number >= 0 or holds more than MAX_ELEMENTS."""
    try:
        shape = getattr(v, "shape", None)
        if shape is None:
            shape = [d.start if d.start is not None else by_vr[d.valueReference].start for d in v.dimensions]
        out = tuple(int(n) for n in shape)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise FMUError(f"variable {v.name}: its <Dimension> is not a whole number (nor a variable that has one)") \
            from None
    if any(n < 0 for n in out) or math.prod(out) > MAX_ELEMENTS:
        raise FMUError(f"variable {v.name}: dimensions {list(out)}: expected whole numbers >= 0, "
                       f"at most {MAX_ELEMENTS} elements")
    return out


def _starts(v, size: int) -> list:
    if v.start is None:
        return [None] * size
    if v.type in ("String", "Binary") or size == 1:
        return [v.start] * size
    parts = str(v.start).split()
    return parts if len(parts) == size else [parts[0] if parts else None] * size


def expand(v, by_vr) -> tuple[list[str], list]:
    """The element names ("theta[1]" ...; the variable's own name for a scalar) and start
    values (strings, as fmpy reads them) of FMI 3.0 variable `v`."""
    shape = _shape(v, by_vr) if v.dimensions else ()
    size = math.prod(shape) if shape else 1
    names = [v.name] if not shape else \
        [f"{v.name}[{','.join(map(str, idx))}]" for idx in itertools.product(*(range(1, n + 1) for n in shape))]
    return names, _starts(v, size)


def scalar_variables(md) -> dict:
    """A model description's variables by scalar name: an FMI 2.0 one's as they are; an FMI
    3.0 one's (of the types the master handles) one per array element, copies of fmpy's
    variable with the element's name and start and the master's type (Float64: Real,
    Int32: Integer), so that checks written for FMI 2.0 read either."""
    if md.fmiVersion != "3.0":
        return {v.name: v for v in md.modelVariables}
    import attrs
    by_vr = {v.valueReference: v for v in md.modelVariables}
    out = {}
    for v in md.modelVariables:
        if v.causality == "independent" or v.type not in TYPES:
            continue
        names, starts = expand(v, by_vr)
        if len(out) + len(names) > MAX_ELEMENTS:
            raise FMUError(f"more than {MAX_ELEMENTS} variable elements")
        for name, start in zip(names, starts):
            out[name] = attrs.evolve(v, name=name, start=start, type=TYPES[v.type], dimensions=[])
    return out


class Elements:
    """An FMI 3.0 model description's variables as scalars: `variables` (name -> Variable,
    its vr the element's own), and per element vr its variable's (vr3, element, size)."""

    def __init__(self, md, where: str):
        by_vr = {v.valueReference: v for v in md.modelVariables}
        self.variables: dict[str, Variable] = {}
        self.vr3: list[int] = []
        self.element: list[int] = []
        self.size: dict[int, int] = {}
        self.type3: dict[int, str] = {}
        unsupported = []
        for v in md.modelVariables:
            if v.causality == "independent":
                continue
            kind = TYPES.get(v.type)
            if kind is None:
                if v.causality in ("input", "output"):
                    unsupported.append(f"{v.name} ({v.type} {v.causality})")
                continue
            try:
                names, starts = expand(v, by_vr)
            except FMUError as e:
                raise FMUError(f"{where}: {e}") from None
            if len(self.vr3) + len(names) > MAX_ELEMENTS:
                raise FMUError(f"{where}: more than {MAX_ELEMENTS} variable elements")
            self.size[v.valueReference], self.type3[v.valueReference] = len(names), v.type
            for k, (name, start) in enumerate(zip(names, starts)):
                self.variables[name] = Variable(name, len(self.vr3), kind, v.causality, v.variability or "continuous",
                                                v.unit, start, v.description or "")
                self.vr3.append(v.valueReference)
                self.element.append(k)
        if unsupported:
            raise FMUError(f"{where}: inputs and outputs of FMI 3.0 types the master does not handle: "
                           f"{', '.join(unsupported[:6])} (it handles {', '.join(TYPES)})")
        self.by_vr = [None] * len(self.vr3)
        for var in self.variables.values():
            self.by_vr[var.vr] = var


@dataclass(frozen=True, eq=False)
class Route:
    """n element vrs as FMI 3.0 calls: the variables (vr3, nvr3, n3 values) and where each
    element sits among their values (`pos`); `direct`: the elements are the variables'
    values in order; `whole`: every value of the variables is among them."""

    vr3: ctypes.Array
    vr3_list: tuple[int, ...]
    nvr3: int
    n3: int
    pos: tuple[int, ...]
    direct: bool
    whole: bool
    keep: object  # the element vr array the route was made for (keeps its id unique while cached)


class Routes:
    """Calls with fmi2Get/fmi2Set's signature (component, vr[], n, values) over element vrs
    (`Elements`), made as FMI 3.0 calls on `slave`; `fill(access, elements)` gives the
    current values of elements a partial set does not cover."""

    def __init__(self, slave, elements: Elements, fill: Callable[[str, list[int]], list]):
        self.slave, self.el, self.fill = slave, elements, fill
        self._routes: dict[int, Route] = {}
        self._get64 = slave.dll.fmi3GetFloat64
        self._set64 = slave.dll.fmi3SetFloat64

    def route(self, vr, n: int) -> Route:
        r = self._routes.get(id(vr))
        if r is not None and r.keep is vr and len(r.pos) == n:
            return r
        return self._make(vr, n)

    def _make(self, vr, n: int) -> Route:
        el = self.el
        elems = [int(vr[k]) for k in range(n)]
        order: list[int] = []
        offset: dict[int, int] = {}
        for e in elems:
            if not 0 <= e < len(el.vr3):
                raise ValueError(f"element value reference {e} out of range")
            v3 = el.vr3[e]
            if v3 not in offset:
                offset[v3] = sum(el.size[x] for x in order)
                order.append(v3)
        n3 = sum(el.size[x] for x in order)
        pos = tuple(offset[el.vr3[e]] + el.element[e] for e in elems)
        r = Route((ctypes.c_uint * len(order))(*order), tuple(order), len(order), n3, pos,
                  pos == tuple(range(n3)), len(set(pos)) == n3, vr)
        if isinstance(vr, ctypes.Array):
            if len(self._routes) >= _CACHE_LIMIT:
                self._routes.clear()
            self._routes[id(vr)] = r
        return r

    def elements_of(self, r: Route) -> list[int]:
        """The element vrs of every value of the route's variables, in FMI 3.0 order."""
        first = {}
        for e, v3 in enumerate(self.el.vr3):
            first.setdefault(v3, e)
        return [first[v3] + k for v3 in r.vr3_list for k in range(self.el.size[v3])]

    # ------------------------------------------------------------------ Float64

    def get_real(self, c, vr, n, values) -> int:
        r = self.route(vr, n)
        if r.direct:
            return self._get64(c, r.vr3, r.nvr3, values, n)
        buf = (ctypes.c_double * r.n3)()
        st = self._get64(c, r.vr3, r.nvr3, buf, r.n3)
        if st <= 1:
            for k, p in enumerate(r.pos):
                values[k] = buf[p]
        return st

    def set_real(self, c, vr, n, values) -> int:
        r = self.route(vr, n)
        if r.direct:
            return self._set64(c, r.vr3, r.nvr3, values, n)
        if r.whole:
            buf = (ctypes.c_double * r.n3)()
        else:
            buf = (ctypes.c_double * r.n3)(*self.fill("Real", self.elements_of(r)))
        for k, p in enumerate(r.pos):
            buf[p] = values[k]
        return self._set64(c, r.vr3, r.nvr3, buf, r.n3)

    # ------------------------------------------------------------------ the other types

    def get_values(self, access: str, r: Route) -> tuple[int, list]:
        """(status, the values of the route's elements) as Python values fit for the master's
        buffers: int, 0 / 1, bytes (String: UTF-8, Binary: as given)."""
        try:
            if access == "String":  # fmpy's getString decodes strictly: any bytes an FMU returns are read
                vrs, got = (ctypes.c_uint32 * len(r.vr3_list))(*r.vr3_list), (ctypes.c_char_p * r.n3)()
                self.slave.fmi3GetString(self.slave.component, vrs, len(r.vr3_list), got, r.n3)
            else:
                got = getattr(self.slave, _METHODS[access][0])(list(r.vr3_list), r.n3)
        except FMICallException as e:
            return e.status, []
        if access == "String":
            got = [(x or b"").decode(errors="replace").encode() for x in got]
        elif access == "Binary":
            got = [x or b"" for x in got]
        elif access == "Boolean":
            got = [int(bool(x)) for x in got]
        return 0, [got[p] for p in r.pos]

    def set_values(self, access: str, r: Route, values: Sequence) -> int:
        full = [None] * r.n3 if r.whole else list(self.fill(access, self.elements_of(r)))
        for k, p in enumerate(r.pos):
            full[p] = values[k]
        if access == "String":
            full = [x.decode(errors="replace") if isinstance(x, bytes) else x for x in full]
        elif access == "Boolean":
            full = [bool(x) for x in full]
        elif access == "Binary":
            full = [bytes(x) for x in full]
        try:
            getattr(self.slave, _METHODS[access][1])(list(r.vr3_list), full)
        except FMICallException as e:
            return e.status
        return 0

    def typed(self, access: str, setting: bool) -> Callable[..., int]:
        """fn(component, vr[], n, values) of the access family, as a fmi2 call: `values` a
        ctypes array of c_int (Integer, Boolean) or c_char_p (String), or a list of bytes
        (Binary); a getter writes into it."""
        if setting:
            def set_(c, vr, n, values):
                return self.set_values(access, self.route(vr, n), [values[k] for k in range(n)])
            return set_

        def get(c, vr, n, values):
            st, got = self.get_values(access, self.route(vr, n))
            if st <= 1:
                for k in range(n):
                    values[k] = got[k]
            return st
        return get
