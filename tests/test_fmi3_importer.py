"""The FMI 3.0 twins in a C importer of our own (tests/c/fmi3_importer.c, compiled against
the FMI 3.0 headers fmpy ships, with ASan + UBSan): instantiate, step, get/set and
serialize states, and the refusal of wrong calls and hostile serialized states (another
model's, a flipped byte, truncated, the FMI 2.0 format), each with fmi3Error and a logged
message; against the release build and the sanitizer build of each model, and (cross-compiled
with MinGW-w64) against binaries/x86_64-windows under wine."""
from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

import fmu_build
from fmi3_builds import MODELS, fmi3_sanitized, fmi_builds  # noqa: F401 (the fixtures)
from fmi_checks import fmpy_headers
from fmu_build import compile as fcompile
from fmu_build.build import build_model
from fmu_harness import C_DIR, build_driver, run_driver, sanitizer_clean
from test_win64 import _windows_path, wine  # noqa: F401 (the fixture: a fresh wine prefix)

# per model: a Float64 input array (elements, declared max) and a Float64 output array
ARRAYS = {"NCPG": ("amplitude", "theta"), "Pike": ("theta", "joint_angle"), "Servo": ("command", "torque_limit")}
#: the models the importer drives: it needs an array input (Imu's inputs u, v, r are scalars)
IMPORTED = [m for m in MODELS if m in ARRAYS]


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
@pytest.mark.parametrize("model", IMPORTED)
def test_c_importer(model, build, importer, fmi_builds, fmi3_sanitized, tmp_path):
    fmus = {m: pair[1] for m, pair in fmi_builds.items()} if build == "release" else fmi3_sanitized
    r = run_driver(importer, _args(model, fmus, tmp_path), timeout=120)
    assert r.returncode == 0 and r.stdout.rstrip().endswith("PASS"), r.stdout[-3000:] + r.stderr[-3000:]
    assert sanitizer_clean(r), r.stderr[-3000:]
    # every hostile case was refused with its own logged message
    refused = [line for line in r.stdout.splitlines() if line.startswith("ok:") and "(" in line]
    assert len(refused) >= 15 and all(line.rstrip(")").split("(", 1)[1].strip() for line in refused)


# --- the same importer, cross-compiled, on binaries/x86_64-windows under wine ---------------

@pytest.fixture(scope="module")
def win64_twins(tmp_path_factory) -> dict[str, object]:
    """{model: its FMI 3.0 twin with binaries/x86_64-windows} (skips without MinGW-w64)."""
    if fcompile.cross_compiler() is None:
        pytest.skip(f"{fcompile.CROSS_CC} not installed: no binaries/x86_64-windows")
    out = tmp_path_factory.mktemp("fmi3_win64")
    folders = {fmu_build.load_model(f).name: f for f in fmu_build.model_folders()}
    return {m: build_model(folders[m], out, validate=True, win64=True, fmi_version=3) for m in IMPORTED}


@pytest.mark.parametrize("model", IMPORTED)
def test_c_importer_on_win64_under_wine(model, win64_twins, wine, tmp_path):
    loader, env = wine
    exe = tmp_path / "fmi3_importer.exe"
    r = subprocess.run([fcompile.CROSS_CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-Wno-format",
                        "-D__USE_MINGW_ANSI_STDIO=1", f"-I{fmpy_headers()}", str(C_DIR / "fmi3_importer.c"),
                        "-static-libgcc", "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    args = _args(model, win64_twins, tmp_path)
    for k in (0, 2):   # the two binaries: the DLLs of the same archives
        so = Path(args[k])
        dll = so.parent.parent / "x86_64-windows" / f"{so.stem}.dll"
        assert dll.is_file(), dll
        args[k] = _windows_path(dll)
    r = subprocess.run([loader, str(exe), *args], env=env, capture_output=True, text=True, timeout=300,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0 and r.stdout.rstrip().endswith("PASS"), r.stdout[-3000:] + r.stderr[-3000:]
    assert "FAIL" not in r.stdout
