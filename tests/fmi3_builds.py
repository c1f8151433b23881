"""The FMI 2.0 and FMI 3.0 builds of each model from the same sources, once per session
(fmu_build into a private folder: the twins compared are always of one checkout)."""
from __future__ import annotations

from pathlib import Path

import pytest

import fmu_build
from fmu_build.build import build_model, fmi_out

MODELS = ("NCPG", "Pike", "Servo", "Imu")
_BUILT: dict[str, dict[str, tuple[Path, Path]]] = {}


def build_twins(out: Path, sanitize: bool = False, versions: tuple[int, ...] = (2, 3)) -> dict[str, tuple[Path, ...]]:
    """{model: (FMI 2.0 FMU, FMI 3.0 FMU)} (or those of ``versions``) built into ``out``
    (linux64 only, unvalidated: the tests validate)."""
    folders = {fmu_build.load_model(f).name: f for f in fmu_build.model_folders()}
    return {m: tuple(build_model(folders[m], fmi_out(out, v), sanitize, validate=False, win64=False, fmi_version=v)
                     for v in versions) for m in MODELS}


@pytest.fixture(scope="session")
def fmi_builds(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    if "release" not in _BUILT:
        _BUILT["release"] = build_twins(tmp_path_factory.mktemp("fmi3_twins"))
    return _BUILT["release"]


@pytest.fixture(scope="session")
def fmi3_sanitized(tmp_path_factory) -> dict[str, Path]:
    """{model: its FMI 3.0 FMU built with ASan + UBSan}."""
    if "sanitize" not in _BUILT:
        _BUILT["sanitize"] = build_twins(tmp_path_factory.mktemp("fmi3_sanitize"), sanitize=True, versions=(3,))
    return {m: fmus[0] for m, fmus in _BUILT["sanitize"].items()}
