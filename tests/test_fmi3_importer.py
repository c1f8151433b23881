"""The FMI 3.0 twins in a C importer of our own (tests/c/fmi3_importer.c, compiled against
the FMI 3.0 headers fmpy ships, with ASan + UBSan): instantiate, step, get/set and
serialize states, and the refusal of wrong calls and hostile serialized states (another
model's, a flipped byte, truncated, the FMI 2.0 format), each with fmi3Error and a logged
message; against the release build and the sanitizer build of each model."""
from __future__ import annotations

import zipfile

import pytest
from fmpy import read_model_description

from fmi3_builds import MODELS, fmi3_sanitized, fmi_builds  # noqa: F401 (the fixtures)
from fmu_harness import build_driver, run_driver, sanitizer_clean

# per model: a Float64 input array (elements, declared max) and a Float64 output array
ARRAYS = {"NCPG": ("amplitude", "theta"), "Pike": ("theta", "joint_angle"), "Servo": ("command", "torque_limit")}


def _unpacked(fmu, into):
    with zipfile.ZipFile(fmu) as z:
        z.extractall(into)
    md = read_model_description(str(fmu))
    return into / "binaries" / "x86_64-linux" / f"{md.coSimulation.modelIdentifier}.so", md


def _args(model, fmus, tmp_path) -> list[str]:
    lib, md = _unpacked(fmus[model], tmp_path / model)
    other = "Pike" if model != "Pike" else "NCPG"
    other_lib, other_md = _unpacked(fmus[other], tmp_path / other)
    by_name = {v.name: v for v in md.modelVariables}
    inp, out = (by_name[n] for n in ARRAYS[model])
    assert inp.causality == "input" and out.causality == "output" and inp.dimensions and out.dimensions
    return [str(lib), md.instantiationToken, str(other_lib), other_md.instantiationToken,
            *map(str, (inp.valueReference, inp.dimensions[0].start, inp.max, out.valueReference, out.dimensions[0].start))]


@pytest.fixture(scope="module")
def importer(tmp_path_factory):
    return build_driver("fmi3_importer", tmp_path_factory.mktemp("fmi3_importer"))


@pytest.mark.parametrize("build", ["release", "sanitize"])
@pytest.mark.parametrize("model", MODELS)
def test_c_importer(model, build, importer, fmi_builds, fmi3_sanitized, tmp_path):
    fmus = {m: pair[1] for m, pair in fmi_builds.items()} if build == "release" else fmi3_sanitized
    r = run_driver(importer, _args(model, fmus, tmp_path), timeout=120)
    assert r.returncode == 0 and r.stdout.rstrip().endswith("PASS"), r.stdout[-3000:] + r.stderr[-3000:]
    assert sanitizer_clean(r), r.stderr[-3000:]
    # every hostile case was refused with its own logged message
    refused = [line for line in r.stdout.splitlines() if line.startswith("ok:") and "(" in line]
    assert len(refused) >= 15 and all(line.rstrip(")").split("(", 1)[1].strip() for line in refused)
