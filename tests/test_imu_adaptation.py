"""Online adaptation still beats the frozen agent when the firmware decides on IMU estimates
(docs/adaptation.md, "On estimated signals"): the actuator fault of
scenarios/adapt_actuator_fault.toml shortened to 150 s (120 s of fault), the firmware of the
shipped agents of seeds 0 and 1, frozen and online, deciding on the estimator's mean u and v
range from Imu.fmu, scored in true reward terms over the last 60 periods."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robofish_cosim.experiments.adaptation.imu_loop import run_loop
from robofish_cosim.experiments.export.host_library import build_library

ROOT = Path(__file__).resolve().parents[1]
LAST = 60


def short_fault(tmp: Path) -> Path:
    """adapt_actuator_fault at 150 s: the same fault from 30 s, without the [controller] table."""
    text = (ROOT / "scenarios" / "adapt_actuator_fault.toml").read_text()
    head, _, rest = text.partition("[controller]")
    disturbance = rest[rest.index("[[disturbance]]"):]
    p = tmp / "short_fault.toml"
    p.write_text(head.replace("duration = 330.0", "duration = 150.0") + disturbance)
    return p


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_online_beats_frozen_on_estimated_signals(tmp_path, seed):
    sc = short_fault(tmp_path)
    agent = ROOT / "agents" / "trained" / f"seed{seed}" / "agent.pt"
    res = {}
    for online in (False, True):
        lib = build_library(agent, tmp_path / f"fw{int(online)}", online, seed)
        res[online] = run_loop(sc, lib, "imu", imu_seed=seed, work=tmp_path / f"run{int(online)}")
    frozen, online = (float(np.mean(res[k].reward[-LAST:])) for k in (False, True))
    print(f"seed {seed}: frozen {frozen:.2f}, online {online:.2f} (true reward, last {LAST} periods)")
    assert len(res[True].reward) == 150 and res[True].decisions == 47
    # the decisions were the estimator's: its values are not the pike's, but near them
    err = np.abs(res[True].estimated - res[True].true)
    assert err[:, 0].max() > 1e-4 and err[:, 0].mean() < 0.1 and err[:, 1].mean() < 0.15
    # measured: seed 0 frozen 12.15, online 18.19; seed 1 frozen 7.53, online 15.85
    assert online > frozen + 3.0
