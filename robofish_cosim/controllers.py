"""Controllers: what acts on the CPG command once per swimming period during a run.

A controller has `start(system)` (called once before the first step) and
`act(system, period) -> dict | None`, called after each swimming period with that
period's recorded `Swim`; it may call `system.set_cpg(...)` and returns a description
of its decision for the trace's /controller channel (None: nothing to report).

Types are looked up in `CONTROLLERS` by the scenario's `controller.type`.  "fixed" is
here; "agent" (a trained DQN agent, optionally learning online) is reserved for the
Gymnasium env / DQN work (issue 5), which registers a factory:

    CONTROLLERS["agent"] = lambda spec: AgentController(spec.options["agent"], ...)
"""
from __future__ import annotations

from typing import Callable


class ControllerUnavailable(RuntimeError):
    """The scenario names a controller type that is not implemented (yet)."""


class FixedController:
    """Keeps the CPG command as the scenario sets it (start values and schedule)."""

    type = "fixed"

    def __init__(self, spec=None):
        self.spec = spec

    def start(self, system) -> None:
        pass

    def act(self, system, period) -> dict | None:
        return None


CONTROLLERS: dict[str, Callable] = {"fixed": FixedController}


def make_controller(spec):
    """The controller a scenario's [controller] table asks for."""
    try:
        factory = CONTROLLERS[spec.type]
    except KeyError:
        if spec.type == "agent":
            raise ControllerUnavailable(
                "controller type 'agent' is not available yet: the DQN agent controller comes with the "
                "Gymnasium env / DQN work (issue 5), which registers it in "
                "robofish_cosim.controllers.CONTROLLERS; use [controller] type = \"fixed\" for now") from None
        raise ControllerUnavailable(f"controller type '{spec.type}' is unknown (known: {', '.join(CONTROLLERS)})") from None
    return factory(spec)
