"""The swimming metrics of a real run's summary: energy-based powers (not the sampled
`power`), net speed below the yawing head's surge, the IMU's point, the scenario key."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.scenario import ScenarioError
from robofish_cosim.scenario.loader import parse_scenario

CALM = {"name": "calm", "configuration": "paper", "duration": 8.0, "cpg": {"amplitudes_deg": [10, 15, 20, 25], "phase_lags_deg": [30, 15, 15]}}


@pytest.fixture(scope="module")
def calm(tmp_path_factory):
    out = tmp_path_factory.mktemp("calm")
    res = run_scenario(parse_scenario(dict(CALM, summary={"imu_distance": 0.15})), out / "run", trace=False,
                       plots=False)
    return res


def test_mean_powers_are_the_energy_balance_not_the_sampled_power(calm):
    (ph,) = calm.summary["phases"]
    assert ph["periods_measured"] == 6
    # steady swimming over whole periods: the joints' work all goes into the water (issue 11 point 4: 0.5 %)
    assert ph["mean_power"] == pytest.approx(ph["mean_dissipated_power"], rel=0.005)
    assert ph["mean_positive_power"] >= ph["mean_power"]
    assert sum(ph["mean_joint_power"]) == pytest.approx(ph["mean_power"], rel=1e-12)
    # the sampled output at 10 ms overstates it (issue 11: 4.8 % at this gait); the summary is not that
    from robofish_cosim.cosim.fish import PikeSystem
    with PikeSystem() as fish:
        fish.run(2.0, record=False)
        sampled = float(np.mean(fish.run(6.0).power))
    assert sampled > 1.03 * ph["mean_power"]


def test_net_speed_is_below_the_yawing_heads_surge(calm):
    (ph,) = calm.summary["phases"]
    assert 0.2 < ph["net_speed"] < ph["mean_forward_speed"]
    assert ph["net_speed"] == pytest.approx(ph["speed_through_water"], rel=1e-12)  # still water
    assert 10 < ph["head_yaw_amplitude_deg"] < 40
    assert ph["strouhal_number"] == pytest.approx(ph["tail_excursion"] * 1.0 / ph["net_speed"], rel=1e-12)
    assert ph["tail_excursion_body_lengths"] == pytest.approx(ph["tail_excursion"] / calm.summary["body_length"])
    assert ph["cost_of_transport_basis"] == "positive_mechanical"
    assert ph["cost_of_transport"] == pytest.approx(
        ph["mean_positive_power"] / (calm.summary["fish_mass"] * 9.81 * ph["speed_through_water"]), rel=1e-12)


def test_the_imu_at_the_nose_sees_more_sway_than_the_centre_of_mass(calm):
    (ph,) = calm.summary["phases"]
    assert ph["imu_distance"] == 0.15 and calm.summary["settings"]["imu_distance"] == 0.15
    assert ph["lateral_velocity_range_imu"] > 1.5 * ph["lateral_velocity_range"]


@pytest.mark.parametrize("value", [0.2, -0.16, "nose", True])
def test_an_imu_outside_the_head_is_refused(value):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(dict(CALM, summary={"imu_distance": value}))
    assert "<memory>: summary.imu_distance = " in str(e.value) and "expected" in str(e.value)
    assert "head" in str(e.value)


def test_the_head_length_of_the_scenario_bounds_the_imu():
    sc = parse_scenario(dict(CALM, parameters={"pike": {"head_length": 0.5}}, summary={"imu_distance": 0.2}))
    assert sc.imu_distance == 0.2
