"""summary.json of a `robofish run`: the run's status, settings, timing, FMUs, files, warnings
and its per-phase metrics (task.span_metrics.phase_summary of the recorded rows)."""
from __future__ import annotations

import json

from ... import __version__
from ...cosim.body import BodyGeometry
from ...cosim.fish import PikeSystem, swim_inputs
from ...scenario import Scenario
from ...task.span_metrics import phase_summary


def summary_bytes(summary: dict) -> bytes:
    return (json.dumps(summary, indent=2) + "\n").encode()


def summary_of(sc: Scenario, system: PikeSystem, t, rows, status, error, wall, started, files, warnings) -> dict:
    idx = system.master.signal_index
    freq = rows[:, idx["ncpg.frequency"]]
    bounds = sc.disturbances.phase_boundaries(sc.duration) + [c.time for c in sc.schedule if c.time > 0]
    end = float(t[-1]) if len(t) else 0.0
    body = BodyGeometry.of_system(system)
    phases = phase_summary(swim_inputs(t, rows, idx, body), freq, bounds, min(sc.duration, end), sc.settle_periods,
                           system.fish_mass(), body.length, sc.imu_distance, sc.phase_label) if len(t) > 2 else []
    return {"status": status, "error": error, "scenario": sc.name, "comm_step": sc.comm_step,
            "settings": sc.settings(), "simulated_time": end, "steps": int(len(t) - 1),
            "wall_time": wall, "started": started, "fish_mass": system.fish_mass(), "body_length": body.length,
            "fmus": {n: {"guid": f.guid, "path": str(f.path)} for n, f in zip(system.master.names, system.master.fmus)},
            "files": list(files), "warnings": list(warnings), "phases": phases, "version": __version__}
