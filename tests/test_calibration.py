"""The calibrated pike at the paper's initial CPG parameters, and `robofish calibrate`."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from robofish_cosim.experiments.optimisation import calibration
from robofish_cosim.experiments.optimisation.calibration import TARGET_U, TARGET_V_RANGE, steady_swim


def test_paper_parameters_swim_at_the_paper_speed_and_head_swing():
    u, v_range = steady_swim()
    assert abs(u - TARGET_U) <= 0.01, u
    assert abs(v_range - TARGET_V_RANGE) <= 0.02, v_range


def test_calibration_coefficients_move_their_targets():
    base = calibration.current_defaults()
    u0, vr0 = steady_swim(base)
    u1, vr1 = steady_swim(dict(base, ct=base["ct"] * 1.3))
    u2, vr2 = steady_swim(dict(base, fin_cd90=base["fin_cd90"] * 0.5))
    assert u1 < u0 - 0.01                     # more drag, slower
    assert vr2 < vr0 - 0.02                   # weaker fin, less head swing


def test_defaults_round_trip_through_model_toml(tmp_path):
    toml = tmp_path / "model.toml"
    shutil.copy(calibration.MODEL_TOML, toml)
    calibration.write_defaults({"ct": 0.0777, "fin_cd90": 2.5}, toml)
    assert calibration.current_defaults(toml) == {"ct": 0.0777, "fin_cd90": 2.5}
    untouched = [line for line in toml.read_text().splitlines() if "start" in line]
    original = [line for line in calibration.MODEL_TOML.read_text().splitlines() if "start" in line]
    assert sum(a != b for a, b in zip(untouched, original)) == 2


@pytest.mark.slow
def test_calibrate_recovers_the_defaults_from_elsewhere():
    cal = calibration.calibrate(start={"ct": 0.08, "fin_cd90": 2.0})
    assert cal.within_tolerance, cal
    assert np.isclose(cal.values["fin_cd90"], calibration.BOUNDS["fin_cd90"][1], rtol=0.05)


# ---------------------------------------------------------------- the bounded configuration

def test_physical_bounds_have_sources_and_hold_the_bounded_coefficients():
    from robofish_cosim.cosim.configurations import BOUNDED_COEFFICIENTS
    assert set(calibration.PHYSICAL_BOUNDS) == set(calibration.COEFFICIENTS) == set(BOUNDED_COEFFICIENTS)
    for name, (lo, hi, source) in {**calibration.PHYSICAL_BOUNDS, **calibration.FIXED_RANGES}.items():
        assert 0 < lo < hi and len(source) > 40, name
    for name, value in BOUNDED_COEFFICIENTS.items():
        lo, hi, _ = calibration.PHYSICAL_BOUNDS[name]
        assert lo <= value <= hi, (name, value)
    # the plausibility ceilings
    assert calibration.PHYSICAL_BOUNDS["ct"][1] <= 0.04 and calibration.PHYSICAL_BOUNDS["fin_cd90"][1] <= 2.0


def test_bounded_coefficients_are_the_constrained_least_squares_optimum():
    """No feasible move from the bounded values lowers the scaled squared residuals: each
    coefficient stepped 2 % of its bound interval into the box (or both ways when it is
    inside) costs more.  So the values in cosim/configurations.py are what
    `robofish calibrate --configuration bounded` finds, not numbers typed in."""
    from robofish_cosim.cosim.configurations import BOUNDED, BOUNDED_COEFFICIENTS

    def cost(values):
        return float(np.sum(np.square(calibration.scaled_residuals(*steady_swim(values, config=BOUNDED)))))

    base = dict(BOUNDED_COEFFICIENTS)
    c0 = cost(base)
    for name, (lo, hi, _) in calibration.PHYSICAL_BOUNDS.items():
        step = 0.02 * (hi - lo)
        moves = [s for s in (+step, -step) if lo <= base[name] + s <= hi]
        assert moves, name
        for s in moves:
            assert cost(dict(base, **{name: base[name] + s})) > c0, (name, s)


def test_bounded_configuration_swims_with_servo_and_unsteady_fin():
    """The bounded configuration is the torque-driven pike behind the standard servo with the
    unsteady fin: at the paper's gait it differs from the paper configuration, and switching
    its fin back to quasi-steady changes its speed."""
    from robofish_cosim.cosim.configurations import BOUNDED, CONFIGURATIONS, PAPER
    cfg = CONFIGURATIONS[BOUNDED]
    args = cfg.system_arguments()
    assert list(args["description"].names) == ["pike", "servo", "ncpg"]
    assert args["parameters"]["pike"]["torque_driven"] and args["parameters"]["pike"]["fin_unsteady"]
    assert CONFIGURATIONS[PAPER].system_arguments() == {"parameters": {"pike": {}}}
    u_b, _ = steady_swim(config=BOUNDED)
    u_qs, _ = steady_swim({"fin_unsteady": False, "fin_dynamic_stall": False}, config=BOUNDED)
    assert abs(u_b - steady_swim()[0]) > 0.005
    assert abs(u_b - u_qs) > 0.002


def test_calibrate_refuses_write_for_the_bounded_configuration(capsys):
    from robofish_cosim.cli import main as cli
    assert cli(["calibrate", "--write", "--configuration", "bounded"]) == 2
    assert "configurations.py" in capsys.readouterr().err
