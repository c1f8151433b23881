"""`robofish new-fmu NAME` (fmu_build/scaffold.py) and `build --model-dir DIR`: a scaffolded
FMU project builds with the project's flags and wrapper, validates, passes the sanitizer
call sequence, and its scenario runs with the FMU between the N-CPG and the pike; bad
names, occupied folders and a broken model.toml are refused in one line."""
from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

import fmu_build
from fmi_checks import run_call_sequence
from test_fmu_safety import accepted, positions, tamper
from fmu_build.build import model_dir_folders
from fmu_build.compile import compile_command
from fmu_build.scaffold import TEMPLATE_FILES, ScaffoldError, new_fmu
from fmu_build.scaffold import main as new_fmu_main
from robofish_cosim.cli import main as robofish
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.io.trace_reader import read_trace

NAME = "LowPass"


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A scaffolded LowPass, built (release and sanitizer) into its own fmus/."""
    folder = new_fmu(NAME, tmp_path_factory.mktemp("models"))
    assert fmu_build.main(["--model-dir", str(folder)]) == 0
    assert fmu_build.main(["--model-dir", str(folder), "--sanitize"]) == 0
    return folder


def test_scaffold_writes_the_project_without_placeholders(project):
    assert sorted(p.name for p in project.iterdir() if p.is_file()) == sorted(TEMPLATE_FILES)
    for f in TEMPLATE_FILES:
        text = (project / f).read_text()
        assert not re.search(r"@[A-Z_]+@", text), f
    assert 'name = "LowPass"' in (project / "model.toml").read_text()
    assert "LOWPASS_MODEL_STATE_H" in (project / "model_state.h").read_text()
    assert 'to = "lowpass.command"' in (project / "scenario.toml").read_text()


def test_built_fmu_validates_and_uses_the_shared_wrapper(project):
    fmu = project / "fmus" / f"{NAME}.fmu"
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.modelName == NAME and md.coSimulation.canSerializeFMUstate
    causality = {v.name: v.causality for v in md.modelVariables}
    assert causality == {"command": "input", "time_constant": "parameter", "dt": "parameter",
                         "angle": "output", "rate": "output", "acceleration": "output"}
    tau = next(v for v in md.modelVariables if v.name == "time_constant")
    assert (tau.unit, float(tau.min), float(tau.max)) == ("s", 0.001, 10.0)
    # the same flags and the same wrapper as the project's own FMUs
    cmd = compile_command(fmu_build.load_model(project), project, project / "x.so", sanitize=False)
    assert {"-std=c99", "-Wall", "-Wextra", "-Werror"} <= set(cmd)
    assert str(fmu_build.SRC / "common" / "fmi2_wrapper.c") in cmd


def test_sanitizer_call_sequence_is_clean(project, tmp_path):
    r = run_call_sequence(project / "fmus" / "sanitize" / f"{NAME}.fmu", tmp_path, "command")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "call sequence OK" in r.stdout
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_scenario_runs_the_lag_between_ncpg_and_pike(project, tmp_path):
    out = tmp_path / "run"
    assert robofish(["run", str(project / "scenario.toml"), "--out", str(out), "--duration", "4", "--quiet"]) == 0
    trace = read_trace(out / "trace.mcap")
    assert trace.complete
    sig, fmu = trace.table("/signals"), trace.table("/fmu/values")
    t = sig["t"]
    steady = t >= 2.0
    w, tau, h = 2 * math.pi * 1.0, 0.04, 0.01  # the scenario's 1 Hz gait, time_constant, comm_step

    def sine(y):
        a = np.c_[np.sin(w * t[steady]), np.cos(w * t[steady]), np.ones(steady.sum())]
        c = np.linalg.lstsq(a, y[steady], rcond=None)[0]
        return math.hypot(c[0], c[1]), math.atan2(c[1], c[0])

    theta4 = sig["theta"][:, 3]
    command, angle = sine(theta4), sine(fmu["lowpass.angle"])
    # a first-order lag: |G| = 1 / sqrt(1 + (w tau)^2), phase -atan(w tau) (it steps after the
    # N-CPG, so its ramp is the N-CPG's angle interpolated linearly: no delay of its own)
    assert angle[0] / command[0] == pytest.approx(1 / math.hypot(1, w * tau), rel=2e-3)
    assert command[1] - angle[1] == pytest.approx(math.atan(w * tau), abs=math.radians(0.2))
    # the pike's joint 4 follows the lag's angle (its own expansion over each step of the
    # lag's angle, rate and acceleration), its joints 1-3 the N-CPG's
    joints = sig["joint_angle"]
    assert sine(joints[:, 3])[0] == pytest.approx(angle[0], rel=2e-3)
    assert sine(joints[:, 3])[0] < 0.98 * command[0]
    for j in range(3):
        assert sine(joints[:, j])[0] == pytest.approx(sine(sig["theta"][:, j])[0], rel=1e-3)
    # rate and acceleration: the lag's derivatives for the ramp between the N-CPG's angles
    rate, accel = fmu["lowpass.rate"], fmu["lowpass.acceleration"]
    assert np.allclose(rate, (theta4 - fmu["lowpass.angle"]) / tau, rtol=1e-9, atol=1e-12)
    assert np.allclose(accel[1:], (np.diff(theta4) / h - rate[1:]) / tau, rtol=1e-6, atol=1e-6)
    assert sine(rate)[0] == pytest.approx(w * angle[0], rel=2e-3)


@pytest.mark.parametrize("name", ["1abc", "low-pass", "int", "NAN", "Pike", "ncpg", "fmi2Thing", "", "A" * 65])
def test_bad_names_are_refused_and_write_nothing(tmp_path, capsys, name):
    with pytest.raises(ScaffoldError, match="model name"):
        new_fmu(name, tmp_path)
    assert list(tmp_path.iterdir()) == []
    assert new_fmu_main([name, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: model name") and "expected" in err


def test_an_occupied_folder_is_left_alone_and_an_empty_one_filled(tmp_path):
    kept = tmp_path / NAME / "notes.txt"
    kept.parent.mkdir()
    kept.write_text("mine")
    with pytest.raises(ScaffoldError, match="not empty"):
        new_fmu(NAME, tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == [NAME] and [p.name for p in kept.parent.iterdir()] == ["notes.txt"]
    assert kept.read_text() == "mine"
    empty = tmp_path / "Other"
    empty.mkdir()
    assert new_fmu("Other", tmp_path) == empty
    assert sorted(p.name for p in empty.iterdir()) == sorted(TEMPLATE_FILES)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([NAME, "Other"])  # no .part left


def test_a_broken_model_toml_is_one_line_naming_file_key_and_expectation(tmp_path, capsys):
    folder = new_fmu(NAME, tmp_path)
    toml = folder / "model.toml"
    toml.write_text(toml.read_text().replace('unit = "s"\nmin = 0.001', 'unit = "seconds"\nmin = 0.001', 1))
    assert fmu_build.main(["--model-dir", str(folder)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert [e for e in err if e.startswith("error:")] == err[-1:]
    assert str(toml) in err[-1] and "variable 'time_constant'.unit = 'seconds'" in err[-1] and "expected one of" in err[-1]
    assert not (folder / "fmus").exists()


def test_a_warning_in_model_c_stops_the_build(tmp_path, capsys):
    folder = new_fmu(NAME, tmp_path)
    c = folder / "model.c"
    c.write_text(c.read_text().replace("    const double h = step_length", "    int unused;\n    const double h = "
                                       "step_length", 1))
    assert fmu_build.main(["--model-dir", str(folder), "--win64", "off"]) == 1
    err = capsys.readouterr().err
    assert "gcc failed for LowPass" in err and "unused" in err
    assert not (folder / "fmus" / f"{NAME}.fmu").exists()


def test_model_dir_is_one_model_or_a_folder_of_them(tmp_path):
    a, b = new_fmu("Alpha", tmp_path), new_fmu("Beta", tmp_path)
    assert model_dir_folders(tmp_path) == [a, b]
    assert model_dir_folders(a) == [a]
    # built from the folder of models, each FMU still lands where its own scenario looks
    assert fmu_build.main(["--model-dir", str(tmp_path), "--win64", "off", "Beta"]) == 0
    assert (b / "fmus" / "Beta.fmu").is_file() and not (a / "fmus").exists() and not (tmp_path / "fmus").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(fmu_build.BuildError, match="holds no model.toml"):
        model_dir_folders(tmp_path / "empty")
    with pytest.raises(fmu_build.BuildError, match="no such folder"):
        model_dir_folders(tmp_path / "missing")


def test_a_tampered_state_is_refused_by_the_models_own_check(project):
    """The wrapper checks ranges, GUID and checksum; the template's model_check_state what
    only the model knows: its state in range, the outputs the functions of it."""
    f = FMU(project / "fmus" / f"{NAME}.fmu", "lowpass")
    try:
        f.initialize()
        for k in range(30):
            f.set({"command": 0.5 * math.sin(k / 5)})
            f.do_step(0.01)
        s = f.get_state()
        blob = f.serialize_state(s)
        f.free_state(s)
        assert accepted(f, blob)
        angle = f.get(["angle"])["angle"]
        output, state = positions(blob, angle)      # the output, and the model state it copies
        for at, value in ((state, angle + 0.01), (state, 2.0), (state, float("nan")), (output, angle + 0.01)):
            assert not accepted(f, tamper(blob, at, struct.pack("<d", value))), (at, value)
        with pytest.raises(FMUError, match="does not match the state"):
            f.deserialize_state(tamper(blob, state, struct.pack("<d", angle + 0.01)))
    finally:
        f.close()
