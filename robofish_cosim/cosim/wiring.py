"""Setting up a master's system (`Wiring`, a base of `Master`): the connections checked,
where every value lives in `signals` (`Layout`), and each FMU's calls prepared once
(`FMUPlan`).

All values live in one numpy array, `signals`: every FMU's outputs (one contiguous block
per FMU, the target of one batched fmi2GetReal) and every external input (inputs fed by
the user, hooks and disturbances rather than by a connection).  An FMU's inputs are set
with one batched fmi2SetReal.  Where an FMU takes all its connected inputs from one other
FMU, the layout puts them at the end of that FMU's output block, followed by the FMU's
external inputs, so that its fmi2SetReal reads straight from `signals` with no copy;
otherwise they are gathered into a preallocated buffer with one `np.take`.  Variables of
every FMI type can be connected where the types are compatible (`plan.COMPATIBLE`).
"""
from __future__ import annotations

import ctypes
from types import MappingProxyType
from typing import Mapping, Sequence

import numpy as np

from .fmu import FMU
from .plan import (COMPATIBLE, Connection, DerivativePlan, FMUPlan, Layout, MasterError, TypedCalls, article,
                   c_array)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def _items_text(v) -> str:
    return f" with items {list(v.items)}" if v.type == "Enumeration" and v.items else ""


class Wiring:
    """The set-up part of `Master`: checks its FMUs' steps and connections, lays out
    `signals` and plans each FMU's calls (from the master's `names`, `fmus`, `_pos`,
    `parameters`, `input_derivatives`, `signals` and `strings`)."""

    def _check_step(self) -> None:
        """An FMU's internal step `dt` must be positive; the communication step need not be a
        multiple of it (the project's FMUs end a step that is not in a shorter internal step,
        FMI's canHandleVariableCommunicationStepSize; tests/test_variable_step.py)."""
        for name, f in zip(self.names, self.fmus):
            if "dt" not in f.variables:
                continue
            dt = float(self.parameters[name].get("dt", f.variables["dt"].start or 0.0))
            if not dt > 0:
                raise MasterError(f"{name}: internal step dt = {dt!r}: expected > 0 s")

    def _var(self, inst: str, var: str, causality: str):
        if inst not in self._pos:
            raise MasterError(f"'{inst}.{var}': no FMU named '{inst}' (have {self.names})")
        f = self.fmus[self._pos[inst]]
        try:
            v = f.variable(var)
        except KeyError as e:
            raise MasterError(f"'{inst}.{var}': {e.args[0]}") from None
        if v.causality != causality:
            raise MasterError(f"'{inst}.{var}' is {article(v.causality)}, expected {article(causality)}")
        return v

    def _connections(self, connections: list) -> list[tuple[int, str, int, str]]:
        """Check the connections; (source FMU, output, target FMU, input) each."""
        conns: list[tuple[int, str, int, str]] = []
        seen_targets: dict[tuple[int, str], str] = {}
        for c in connections:
            c = c if isinstance(c, Connection) else Connection(*c)
            (si, sv), (ti, tv) = c.split()
            src, tgt = self._var(si, sv, "output"), self._var(ti, tv, "input")
            if (src.type, tgt.type) not in COMPATIBLE or (src.type == tgt.type == "Enumeration"
                                                          and src.items != tgt.items):
                fits = sorted(a for a, b in COMPATIBLE if b == tgt.type)
                raise MasterError(f"'{c.source}' ({src.type}{_items_text(src)}) cannot feed '{c.target}' "
                                  f"({tgt.type}{_items_text(tgt)}): expected an output of type "
                                  f"{' or '.join(fits)}"
                                  + (" with the same items" if tgt.type == "Enumeration" else ""))
            key = (self._pos[ti], tv)
            if key in seen_targets:
                raise MasterError(f"'{c.target}' is fed twice ({seen_targets[key]} and {c.source})")
            seen_targets[key] = c.source
            conns.append((self._pos[si], sv, self._pos[ti], tv))
        self.connections = [Connection(f"{self.names[a]}.{b}", f"{self.names[c]}.{d}") for a, b, c, d in conns]
        return conns

    def _layout(self, conns: list[tuple[int, str, int, str]],
                outputs: Mapping[str, Sequence[str]] | None) -> Layout:
        n_fmu = len(self.fmus)
        typ = lambda i, v: self.fmus[i].variables[v].type  # noqa: E731
        # outputs read after each step: Real ones by fmi2GetReal (out_names), the others typed
        out_names: list[list[str]] = []
        typed_out: list[list[str]] = []
        for i, (name, f) in enumerate(zip(self.names, self.fmus)):
            wanted = list((outputs or {}).get(name, [n for n, v in f.variables.items() if v.causality == "output"]))
            for v in wanted:
                self._var(name, v, "output")
            for si, sv, _, _ in conns:
                if si == i and sv not in wanted:
                    wanted.append(sv)
            out_names.append([v for v in wanted if typ(i, v) == "Real"])
            typed_out.append([v for v in wanted if typ(i, v) != "Real"])
        # connected and external inputs; Real inputs are set by fmi2SetReal (conn_in, ext_in)
        conn_in: list[list[tuple[int, str, str]]] = [[] for _ in range(n_fmu)]  # (src fmu, src var, tgt var)
        typed_conn: list[list[tuple[int, str, str]]] = [[] for _ in range(n_fmu)]
        for si, sv, ti, tv in conns:
            (conn_in if typ(ti, tv) == "Real" else typed_conn)[ti].append((si, sv, tv))
        ext_in: list[list[str]] = []
        typed_ext: list[list[str]] = []
        for i, f in enumerate(self.fmus):
            connected = {tv for _, _, tv in conn_in[i] + typed_conn[i]}
            free = [n for n, v in f.variables.items() if v.causality == "input" and n not in connected]
            ext_in.append([n for n in free if typ(i, n) == "Real"])
            typed_ext.append([n for n in free if typ(i, n) != "Real"])

        # alias: FMU i reads its connected inputs straight from the end of source s's (Real) block
        alias_of: dict[int, int] = {}
        for i in range(n_fmu):
            srcs = {s for s, _, _ in conn_in[i]}
            vars_ = [sv for _, sv, _ in conn_in[i]]
            real_sources = all(typ(s, sv) == "Real" for s, sv, _ in conn_in[i])
            if len(srcs) == 1 and len(set(vars_)) == len(vars_) and real_sources:
                s = srcs.pop()
                if s != i and s not in alias_of.values():
                    alias_of[i] = s
        for i, s in alias_of.items():  # consumed outputs at the end of s's block, in i's order
            tail = [sv for _, sv, _ in conn_in[i]]
            out_names[s] = [v for v in out_names[s] if v not in tail] + tail

        # positions in `signals`: the Real blocks as before, then the typed values
        offset = 0
        out_off, ext_off = [0] * n_fmu, [-1] * n_fmu
        consumer_of = {s: i for i, s in alias_of.items()}
        for i in range(n_fmu):
            out_off[i] = offset
            offset += len(out_names[i])
            if i in consumer_of:
                c = consumer_of[i]
                ext_off[c] = offset
                offset += len(ext_in[c])
        for i in range(n_fmu):
            if ext_off[i] < 0:
                ext_off[i] = offset
                offset += len(ext_in[i])
        index: dict[str, int] = {}
        for i, name in enumerate(self.names):
            for k, v in enumerate(out_names[i]):
                index[f"{name}.{v}"] = out_off[i] + k
            for k, v in enumerate(ext_in[i]):
                index[f"{name}.{v}"] = ext_off[i] + k
        for i, name in enumerate(self.names):
            for v in typed_out[i] + typed_ext[i]:
                index[f"{name}.{v}"] = offset
                offset += 1
        typed_in = tuple(tuple((tv, index[f"{self.names[s]}.{sv}"]) for s, sv, tv in typed_conn[i])
                         + tuple((v, index[f"{self.names[i]}.{v}"]) for v in typed_ext[i]) for i in range(n_fmu))
        types = {ref: self.fmus[self._pos[ref.split(".", 1)[0]]].variables[ref.split(".", 1)[1]].type for ref in index}
        return Layout(tuple(self.names), offset, MappingProxyType(index), tuple(map(tuple, out_names)),
                      tuple(out_off), tuple(map(tuple, ext_in)), tuple(ext_off),
                      tuple(map(tuple, conn_in)), MappingProxyType(alias_of), MappingProxyType(types),
                      tuple(map(tuple, typed_out)), tuple(map(tuple, typed_ext)), typed_in)

    def _plan(self, i: int) -> FMUPlan:
        """FMU i's calls: value references and pointers into `signals` (which must not move)."""
        lo, f = self.layout, self.fmus[i]
        base = self.signals.ctypes.data
        ptr = lambda off: ctypes.cast(base + 8 * off, _DOUBLE_P)  # noqa: E731
        conn_in, ext_in = lo.connected_inputs[i], lo.external_names[i]
        out_names = lo.output_names[i]
        in_names = tuple(tv for _, _, tv in conn_in) + ext_in
        gather, buf, in_offset = None, np.zeros(0), None
        if i in lo.alias_of:  # the connected inputs are the last len(conn) outputs of the source, then ext
            s = lo.alias_of[i]
            in_offset = lo.output_offsets[s] + len(lo.output_names[s]) - len(conn_in)
        elif conn_in:
            src_idx = [lo.signal_index[f"{self.names[s]}.{sv}"] for s, sv, _ in conn_in]
            ext_off = lo.external_offsets[i]
            gather = np.array(src_idx + list(range(ext_off, ext_off + len(ext_in))), dtype=np.intp)
            buf = np.zeros(len(gather))
        else:
            in_offset = lo.external_offsets[i]
        in_ptr = buf.ctypes.data_as(_DOUBLE_P) if in_offset is None else ptr(in_offset)
        der = None
        if self.input_derivatives and f.can_interpolate_inputs and ext_in:
            vr_ext = [f.variable(v).vr for v in ext_in]
            n = 2 * len(ext_in)
            values = np.zeros(n)
            orders = c_array([1] * len(ext_in) + [2] * len(ext_in), ctypes.c_int)
            der = DerivativePlan(ext_in, c_array(vr_ext + vr_ext), n, orders, values, values.ctypes.data_as(_DOUBLE_P))
        out_off = lo.output_offsets[i]
        out_vr = c_array([f.variable(v).vr for v in out_names])
        in_vr = c_array([f.variable(v).vr for v in in_names])
        typed_out = self._typed_calls(f, [(v, lo.signal_index[f"{self.names[i]}.{v}"]) for v in lo.typed_outputs[i]],
                                      setting=False)
        typed_in = self._typed_calls(f, lo.typed_inputs[i], setting=True)
        typed_connected = len(lo.typed_inputs[i]) > len(lo.typed_external[i])
        return FMUPlan(i, self.names[i], f, f.fmi2,
                       out_names, out_vr, len(out_names), ptr(out_off), out_off,
                       in_names, in_vr, len(in_names), in_ptr, in_offset,
                       bool(conn_in), gather, buf, der, typed_out, typed_in, typed_connected)

    def _typed_calls(self, f: FMU, names_at: Sequence[tuple[str, int]], setting: bool) -> tuple[TypedCalls, ...]:
        """One `TypedCalls` per fmi2Get/fmi2Set family for the (variable, position) pairs."""
        by_access: dict[str, list[tuple[str, int]]] = {}
        for v, pos in names_at:
            by_access.setdefault(f.variables[v].access, []).append((v, pos))
        return tuple(TypedCalls.make(f, access, [v for v, _ in pairs], [p for _, p in pairs], setting, self.strings)
                     for access, pairs in by_access.items())
