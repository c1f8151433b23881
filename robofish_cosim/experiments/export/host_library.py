"""The exported firmware compiled for the host as one shared library with the IMU estimator:
robofish_fw.c, ncpg_core.c, the agent's generated rf_agent.c (online learning on or off, a
minibatch seed, started at its best_params.json) and rf_estimator.c, with the export's
flags, for driving it through ctypes (experiments/adaptation/imu_loop.py).
"""
from __future__ import annotations

import subprocess
from pathlib import Path

from ...errors import InputError

FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wconversion", "-DNCPG_FLOAT=1",
         "-fPIC", "-shared"]
SOURCES = ("robofish_fw.c", "ncpg_core.c", "rf_agent.c", "rf_estimator.c")


def build_library(agent: Path, out_dir: Path, online: bool, seed: int) -> Path:
    """The firmware of `agent` (online learning on or off, minibatch seed `seed`, started
    at its best_params.json) with the estimator, its sources written into out_dir and
    compiled into out_dir/firmware.so."""
    from .firmware import COPIED, agent_sources, sources, start_parameters
    ncpg_dir, fw_dir = sources()
    out_dir.mkdir(parents=True, exist_ok=True)
    texts = {n: ((ncpg_dir if n.startswith("ncpg") else fw_dir) / n).read_text() for n in COPIED}
    texts.update(agent_sources(Path(agent), ncpg_dir, online, seed, start_parameters(Path(agent), "optimised")))
    for name, text in texts.items():
        (out_dir / name).write_text(text)
    lib = out_dir / "firmware.so"
    r = subprocess.run(["gcc", *FLAGS, *(str(out_dir / s) for s in SOURCES), "-o", str(lib), "-lm"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        from .fmu import gcc_error
        raise InputError(f"compiling the firmware for the host failed: {gcc_error(r.stderr, r.returncode)}")
    return lib
