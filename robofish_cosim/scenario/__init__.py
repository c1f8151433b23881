"""Scenario files: the keys (`schema`), the error type and typed reads of values (`checks`),
their checks against the FMUs (`fmu_checks`), the [controller] table (`controller`), the
[system] table (`system_table`), the validated `Scenario` (`scenario`), the loader (`loader`)
and the disturbances they describe (`disturbances`).  Format: docs/scenarios.md."""
from .checks import ScenarioError
from .controller import ControllerSpec, optimised_params, parse_controller
from .loader import load_scenario, parse_scenario
from .scenario import Scenario, ScheduledChange
from .schema import (AGENT_KEYS, CONTROLLER_TYPES, CPG_KEYS, DISTURBANCE_KEYS, ENVELOPE_KEYS, FMU_MODELS, FMU_NAMES,
                     MAX_CURRENT, MAX_DURATION, ONLINE_KEYS, REVERT_KEYS, TOP_KEYS)

__all__ = ["AGENT_KEYS", "CONTROLLER_TYPES", "CPG_KEYS", "DISTURBANCE_KEYS", "ENVELOPE_KEYS", "FMU_MODELS", "FMU_NAMES",
           "MAX_CURRENT", "MAX_DURATION", "ONLINE_KEYS", "REVERT_KEYS", "TOP_KEYS", "ControllerSpec", "Scenario", "ScenarioError",
           "ScheduledChange", "load_scenario", "optimised_params", "parse_controller", "parse_scenario"]
