"""Initializing a master's system at its start time (`Initialization`, a base of `Master`):
external start values, the FMUs initialized in connection order, the outputs at t0.
"""
from __future__ import annotations

import numpy as np

from .plan import split_ref


class Initialization:
    """Initializing and resetting a `Master` (its FMUs, `parameters`, `layout`, `signals`,
    `plans` and counters)."""

    def initialize(self, connect_initial_values: bool = True) -> None:
        """Set parameters, external start values, initialize each FMU, read the outputs at t0.

        FMUs are initialized in connection order (sources first), so that an FMU's
        connected inputs hold its sources' outputs at t0 before it leaves initialization
        mode.  `connect_initial_values=False` reproduces fmpy's `simulate_ssp`, whose
        connectors are all 0.0 before the first step: the FMUs start from their start
        values and the first step sees 0.0 on every connected input.
        """
        lo = self.layout
        index = lo.signal_index
        starts, reals, fed = self._external_starts()
        for i, (name, f) in enumerate(zip(self.names, self.fmus)):  # externals take the FMU's start values
            pos, vals, texts = starts[i]
            self.signals[pos] = vals
            for v in texts:  # (String and Binary: through the string table, as they are set)
                start = f.variables[v].start_value()
                self.signals[index[f"{name}.{v}"]] = 0.0 if start is None else self._encode(f"{name}.{v}", start)
            for k, val in self.parameters[name].items():
                if k in reals[i] and type(val) is float:  # (what _encode makes of a float for a Real)
                    self.signals[reals[i][k]] = val
                elif f"{name}.{k}" in index and (k in lo.external_names[i] or k in lo.typed_external[i]):
                    self.signals[index[f"{name}.{k}"]] = self._encode(f"{name}.{k}", val)
        done: set[int] = set()
        pending = list(range(len(self.fmus)))
        while pending:
            ready = [i for i in pending
                     if all(s in done or s == i for s, _, _ in lo.connected_inputs[i])] or pending[:1]
            i = ready[0]
            pending.remove(i)
            f, name, p = self.fmus[i], self.names[i], self.plans[i]
            values = dict(self.parameters[name])
            if connect_initial_values:
                for s, tv, pos in fed[i]:
                    if s in done:
                        values[tv] = float(self.signals[pos])
                typed_src = {pos: tv for tv, pos in lo.typed_inputs[i] if tv not in lo.typed_external[i]}
                for ref, pos in index.items() if typed_src else ():
                    if pos in typed_src and self._pos[split_ref(ref)[0]] in done:
                        values[typed_src[pos]] = self.decode(ref, self.signals[pos])
            f.initialize(self.start_time, values)
            f.check(p.calls.getReal(p.calls.component, p.out_vr, p.n_out, p.out_ptr), "fmi2GetReal")
            for tc in p.typed_out:
                f.check(tc.get(p.calls.component, self.signals), f"fmi2Get{tc.access}({', '.join(tc.names)})")
            done.add(i)
        if not connect_initial_values:
            for c in self.connections:
                self.signals[index[c.source]] = 0.0
        for p in self.plans:
            p.gather_buf[:] = 0.0
            if p.der is not None:
                p.der.values[:] = 0.0
        self.step_index = 0
        self._origin = (self.start_time, 0)
        self._stepped_with = None
        self._dirty[:] = [True] * len(self.fmus)
        self._der_active[:] = [False] * len(self.fmus)
        self._inconsistent = ""
        self.end = None
        self.initialized = True

    def _external_starts(self) -> tuple[list, list[dict[str, int]], list[list[tuple[int, str, int]]]]:
        """Per FMU: the positions of its external inputs other than String and Binary ones
        and their start values as held in `signals` (encoded once: an FMU's variables do not
        change while it is open), and the names of its String and Binary externals; and per
        FMU its Real externals' positions by name (of an instance whose name has no '.'), and
        its connected inputs as (source FMU, input name, the source output's position)."""
        cached = self.__dict__.get("_starts_cache")
        key = (self.layout, *self.fmus)  # (the objects themselves, held: an id could be a new object's)
        if cached is not None and len(cached[0]) == len(key) and all(a is b for a, b in zip(cached[0], key)):
            return cached[1]
        lo, index, out, reals = self.layout, self.layout.signal_index, [], []
        for i, (name, f) in enumerate(zip(self.names, self.fmus)):
            pos, vals, texts = [], [], []
            for v in lo.external_names[i] + lo.typed_external[i]:
                if f.variables[v].type in ("String", "Binary"):
                    texts.append(v)
                    continue
                start = f.variables[v].start_value()
                pos.append(index[f"{name}.{v}"])
                vals.append(0.0 if start is None else self._encode(f"{name}.{v}", start))
            out.append((np.array(pos, dtype=np.intp), np.array(vals, dtype=float), texts))
            reals.append({v: index[f"{name}.{v}"] for v in lo.external_names[i] + lo.typed_external[i]
                          if f.variables[v].type == "Real" and "." not in name})
        fed = [[(s, tv, index[f"{self.names[s]}.{sv}"]) for s, sv, tv in lo.connected_inputs[i]]
               for i in range(len(self.fmus))]
        self.__dict__["_starts_cache"] = (key, (out, reals, fed))
        return out, reals, fed

    def reset(self, connect_initial_values: bool = True) -> None:
        """fmi2Reset every FMU and initialize again with `parameters` (no re-instantiation)."""
        for f in self.fmus:
            f.reset()
        self.initialize(connect_initial_values)
