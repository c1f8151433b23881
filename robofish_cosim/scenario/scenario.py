"""A scenario, validated: the `Scenario` a scenario file describes (what to simulate: its
system, parameters, CPG command and schedule, controller, disturbances, trace and summary
settings) and its `ScheduledChange`s; `loader` reads and checks the file into one."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..cosim.configurations import PAPER
from ..cosim.fish import DEFAULT_COMM_STEP
from ..cosim.system import PIKE_NCPG, SystemDescription
from ..task.command import CPGCommand
from ..task.metrics import DEFAULT_IMU_DISTANCE
from .controller import ControllerSpec
from .disturbances import Disturbances


@dataclass
class ScheduledChange:
    time: float
    changes: dict[str, Any]  # CPGCommand field name -> value


@dataclass
class Scenario:
    name: str
    duration: float
    source: str = "<memory>"
    description: str = ""
    comm_step: float = DEFAULT_COMM_STEP
    scheme: str = "gauss-seidel"
    input_derivatives: bool = True
    fmus: dict[str, Path | None] = field(default_factory=lambda: {"pike": None, "ncpg": None})
    system: SystemDescription = PIKE_NCPG
    parameters: dict[str, dict[str, float]] = field(default_factory=lambda: {"pike": {}, "ncpg": {}})
    cpg: CPGCommand = field(default_factory=CPGCommand)
    schedule: list[ScheduledChange] = field(default_factory=list)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    disturbances: Disturbances = field(default_factory=Disturbances)
    disturbance_specs: list[dict] = field(default_factory=list)
    decimation: int = 1
    settle_periods: float = 2.0
    imu_distance: float = DEFAULT_IMU_DISTANCE
    """Where the summary's lateral_velocity_range_imu is taken: m ahead of the head's centre of mass."""
    text: str = ""
    servo: str | dict | None = None
    """The `servo` key as written, or the configuration's preset (None: kinematic joints)."""
    configuration: str = PAPER
    """The named model configuration (cosim/configurations.py)."""

    def phase_label(self, t: float) -> str:
        """What disturbs the fish at time t: the labels of the active disturbances (a ramp
        marked), or "no disturbance"."""
        active = []
        for d, spec in zip(self.disturbances.items, self.disturbance_specs):
            e, _ = d.envelope(np.array([t]))
            if e[0] > 0:
                active.append(spec.get("label", d.kind) + (" (ramp)" if 0 < e[0] < 1 else ""))
        return ", ".join(active) or "no disturbance"

    def system_arguments(self) -> dict:
        """The keyword arguments of `PikeSystem` for this scenario's system."""
        return dict(comm_step=self.comm_step, scheme=self.scheme, input_derivatives=self.input_derivatives,
                    description=self.system, parameters=self.parameters, cpg=self.cpg)

    def settings(self) -> dict:
        """The run's settings as plain data (summary.json, trace metadata)."""
        servo = {} if self.servo is None else {"servo": self.servo}
        return {"name": self.name, "source": self.source, "description": self.description,
                "duration": self.duration, "comm_step": self.comm_step, "scheme": self.scheme,
                "input_derivatives": self.input_derivatives,
                "fmus": {k: str(v) if v else "default" for k, v in self.fmus.items()},
                "system": {"fmus": {f.name: str(f.path) if f.path else f"default ({f.model})" for f in self.system.fmus},
                           "connections": [list(c) for c in self.system.connections]},
                "parameters": self.parameters, "cpg": self.cpg.as_dict(),
                "schedule": [{"time": s.time, **s.changes} for s in self.schedule],
                "controller": {"type": self.controller.type, **self.controller.options},
                "disturbances": self.disturbance_specs, "decimation": self.decimation,
                "settle_periods": self.settle_periods, "imu_distance": self.imu_distance,
                "configuration": self.configuration, **servo}
