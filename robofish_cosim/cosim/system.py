"""A co-simulated system as data: which FMUs, how they are connected, which of their inputs
are driven from outside, and which outputs are recorded.

    SystemDescription(
        fmus=(FMUSpec("pike", "Pike"), FMUSpec("ncpg", "NCPG")),     # the Gauss-Seidel order
        connections=(("ncpg.theta[1]", "pike.theta[1]"), ...),        # output -> input
        inputs=("ncpg.frequency", "pike.current_x", ...),             # driven by the user, hooks, disturbances
        record={"pike": ("x", "y", "u", ...)})                        # default: every output

`PIKE_NCPG` is the paper's system (the N-CPG driving the kinematic pike).  Another system
is another description, not another code path: a scenario's `[system]` table
(docs/scenarios.md) couples a user's own FMU in, or puts an actuator between the N-CPG and
the pike.  `build()` opens the FMUs (checking each file is the model it stands for) and
couples them on a `Master`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

from ..paths import fmu_path
from ..task.paper import JOINTS
from .fmu import FMU
from .fmu3 import open_fmu
from .model_description import check_role
from .master import Master
from .plan import GAUSS_SEIDEL


@dataclass(frozen=True)
class FMUSpec:
    """One FMU instance of a system."""

    name: str
    """Instance name, the prefix of its variables ("pike.u")."""
    model: str | None = None
    """modelName (or modelIdentifier) the file must have; None: any model."""
    path: Path | None = None
    """The .fmu file; None: the built fmus/<model>.fmu."""

    def file(self) -> Path:
        if self.path is not None:
            return Path(self.path)
        if self.model is None:
            raise ValueError(f"FMU '{self.name}': neither a file nor a model to find a built FMU by")
        return fmu_path(self.model)


@dataclass(frozen=True)
class SystemDescription:
    """Which FMUs (in Gauss-Seidel stepping order), the connections between them
    ("instance.output", "instance.input"), the external inputs the system drives (each must
    exist and be left unconnected), and per instance the outputs to record (instances not
    named record every output, of any FMI type)."""

    fmus: tuple[FMUSpec, ...]
    connections: tuple[tuple[str, str], ...] = ()
    inputs: tuple[str, ...] = ()
    record: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self):
        names = [f.name for f in self.fmus]
        if len(set(names)) != len(names) or not names:
            raise ValueError(f"FMU instance names {names}: expected one or more, each once")
        for ref in [r for c in self.connections for r in c] + list(self.inputs):
            if ref.split(".", 1)[0] not in names:
                raise ValueError(f"'{ref}': no FMU instance '{ref.split('.', 1)[0]}' (have {names})")
        for inst in self.record:
            if inst not in names:
                raise ValueError(f"record: no FMU instance '{inst}' (have {names})")

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.fmus]

    def fmu(self, name: str) -> FMUSpec:
        for f in self.fmus:
            if f.name == name:
                return f
        raise KeyError(f"no FMU instance '{name}' (have {self.names})")

    def with_files(self, files: Mapping[str, str | Path | None]) -> "SystemDescription":
        """The same system with other files for some instances (None keeps the instance's)."""
        unknown = set(files) - set(self.names)
        if unknown:
            raise KeyError(f"no FMU instance {sorted(unknown)} (have {self.names})")
        if not any(files.values()):  # (no other file: this very system, as it is frozen)
            return self
        return replace(self, fmus=tuple(replace(f, path=Path(files[f.name])) if files.get(f.name) else f
                                        for f in self.fmus))

    def build(self, step: float, scheme: str = GAUSS_SEIDEL, order: Sequence[str] | None = None,
              input_derivatives: bool = True,
              parameters: Mapping[str, Mapping[str, float]] | None = None) -> Master:
        """Open every FMU (FMI 2.0 or 3.0, each checked to be its model) and couple them on a Master; whatever
        fails on the way frees what was made."""
        fmus: dict[str, FMU] = {}
        try:
            for spec in self.fmus:
                path = spec.file()
                fmus[spec.name] = f = open_fmu(path, spec.name)  # FMI 2.0 or 3.0
                if spec.model is not None:
                    check_role(f.model_description, spec.model, path, f"the FMU of '{spec.name}'")
            outputs = {n: list(v) for n, v in self.record.items()}
            master = Master(fmus, list(self.connections), step, scheme=scheme, order=order,
                            input_derivatives=input_derivatives, outputs=outputs, parameters=parameters)
        except BaseException:
            for f in fmus.values():
                f.close()
            raise
        external = {f"{n}.{v}" for n, names, typed in zip(master.names, master.layout.external_names,
                                                    master.layout.typed_external) for v in names + typed}
        missing = [ref for ref in self.inputs if ref not in external]
        if missing:
            master.close()
            raise ValueError(f"inputs {missing}: not external inputs of this system (connected, or no such input)")
        return master


JOINT_SIGNALS = tuple(f"{v}[{i}]" for v in ("theta", "dtheta", "ddtheta") for i in range(1, JOINTS + 1))
CPG_INPUTS = tuple([f"amplitude[{i}]" for i in range(1, JOINTS + 1)] + [f"phase_lag[{i}]" for i in range(1, JOINTS)]
                   + ["frequency"] + [f"offset[{i}]" for i in range(1, JOINTS + 1)])
CURRENT_INPUTS = ("current_x", "current_y")
PIKE_OUTPUTS = tuple(["x", "y", "psi", "u", "v", "r", "vx", "vy", "com_x", "com_y"]
                     + [f"torque[{i}]" for i in range(1, JOINTS + 1)] + ["power", "thrust"])
#: The pike's running integrals (fmu_src/pike/model.toml, integrated at its internal step):
#: what every mean power and cost of transport of a summary is computed from.
PIKE_ENERGY_OUTPUTS = (tuple(f"{v}[{i}]" for v in ("work", "positive_work") for i in range(1, JOINTS + 1))
                       + ("hydro_work", "kinetic_energy"))
#: The pike's own joints at the end of each step: the body's angles (the tail tip of the
#: metrics, the trace's 3D scene and joint states) and their rates.
PIKE_JOINT_ANGLES = tuple(f"{v}[{i}]" for v in ("joint_angle", "joint_speed") for i in range(1, JOINTS + 1))
NCPG_OUTPUTS = JOINT_SIGNALS + tuple(f"{v}[{i}]" for v in ("x", "y") for i in range(1, JOINTS + 1))

#: The paper's system: the N-CPG's joint angles and their two derivatives drive the
#: kinematic pike.  The pike steps first, so that it sees the CPG's values at the start of
#: each step (cosim/fish.py says why).
PIKE_NCPG = SystemDescription(
    fmus=(FMUSpec("pike", "Pike"), FMUSpec("ncpg", "NCPG")),
    connections=tuple((f"ncpg.{s}", f"pike.{s}") for s in JOINT_SIGNALS),
    inputs=tuple(f"ncpg.{v}" for v in CPG_INPUTS) + tuple(f"pike.{v}" for v in CURRENT_INPUTS),
    record={"pike": PIKE_OUTPUTS + PIKE_ENERGY_OUTPUTS + PIKE_JOINT_ANGLES, "ncpg": NCPG_OUTPUTS})
