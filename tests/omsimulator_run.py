"""Running an SSP in OMSimulator 3.0 (its Python API, `import OMSimulator`: the package and
its libOMSimulator.so, imported only when called; docs/interop.md says how it was built).

    values = run_ssp(tmp_path, "robofish.ssp", ["pike.x", "servo.thermal_load[4]"], step=0.01, steps=200)

OMSimulator's fixed-step master adds the step to its time at every step (time += h), so
after n steps its time is the float sum, not n h (1000 steps of 0.01 s end at
9.999999999999831 s): asked for 10 s it takes a last step of 1.7e-13 s, which the pike
refuses.  `run_ssp` steps with `stepUntil` to the same sum, one communication step a call,
and reads every signal after each (`getValue`: the doubles themselves, where its CSV result
file holds 12 digits).
"""
from __future__ import annotations

import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest


def omsimulator():
    """The OMSimulator package, or skip (a whole module where called at its top) saying why."""
    try:
        import OMSimulator
    except (ImportError, OSError) as e:  # OSError: the package without its libOMSimulator.so
        pytest.skip(f"OMSimulator 3.0 is not importable ({e}): PyPI's OMSimulator sdist downloads its binaries "
                    "from build.openmodelica.org when it installs; docs/interop.md says how to build it",
                    allow_module_level=True)
    return OMSimulator


@contextmanager
def _temp_under(folder: Path):
    """OMSimulator makes its temporary folders with tempfile.mkdtemp(): under ``folder``."""
    saved = tempfile.tempdir
    tempfile.tempdir = str(folder)
    try:
        yield
    finally:
        tempfile.tempdir = saved


def run_ssp(tmp: Path, path: str | Path, signals, step: float, steps: int) -> dict[str, np.ndarray]:
    """Instantiate the SSP's system in OMSimulator, initialize it and take ``steps``
    communication steps of ``step``; each "instance.variable" of ``signals`` after every
    step.  Raises RuntimeError (OMSimulator's) where it cannot."""
    oms = omsimulator()
    with _temp_under(Path(tmp)):
        ssp = oms.SSP(str(path), temp_dir=str(tmp))
        system = str(ssp.activeVariant.system.name)
        model = ssp.instantiate()
        try:
            model.setResultFile(str(Path(tmp) / "omsimulator_res.mat"))
            model.setFixedStepSize(step)
            model.setStopTime(step * (steps + 1))  # beyond the last stepUntil: no shortened step
            model.initialize()
            t, out = 0.0, {s: [] for s in signals}
            for _ in range(steps):
                t = t + step  # OMSimulator's own time after this step, bit for bit
                model.stepUntil(t)
                for s in signals:
                    out[s].append(model.getValue(oms.CRef(system, *s.split(".", 1))))
            model.terminate()
        finally:
            model.delete()
    return {s: np.array(v) for s, v in out.items()}
