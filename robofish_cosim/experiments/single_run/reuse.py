"""A PikeSystem reused by the runs of one worker (`run_scenario(system=...)`): which runs can
share one (`system_key`) and putting it back to a scenario's start (`reuse_system`)."""
from __future__ import annotations

from ...cosim.fish import PikeSystem
from ...scenario import Scenario


def system_key(sc: Scenario) -> tuple:
    """What a PikeSystem is built from apart from parameters and the start command: runs of
    scenarios with equal keys can share one system (`run_scenario(system=...)`)."""
    return (repr(sc.system), sc.comm_step, sc.scheme, sc.input_derivatives)


def reuse_system(system: PikeSystem, sc: Scenario) -> None:
    m = system.master
    built_for = (sc.system.with_files({"pike": None, "ncpg": None}), sc.comm_step, sc.scheme, sc.input_derivatives)
    if (system.description, m.step_size, m.scheme, m.input_derivatives) != built_for:
        raise ValueError(f"{sc.source}: the system given to reuse was built for another system, step or scheme")
    m.clear_hooks()
    for f in m.fmus:
        f.messages.clear()  # FMUWarnings reads them from the start
    system.reset(sc.cpg, parameters={n: sc.parameters.get(n, {}) for n in m.names})
