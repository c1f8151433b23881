"""Shared fixtures: the built FMUs, rebuilt once per session where missing or stale.

Locating an FMU (`robofish_cosim.paths.fmu_path`) never builds one, so the session
builds first: at session start (before collection, so that code run while collecting
finds them too) every model's release and sanitizer FMU in `paths.fmu_dir()` that is
missing or older than its sources is rebuilt, and so is the master's compiled stepping
kernel.  The `fmus` fixture is the same build
(done once) for the tests that want the paths.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # fmu_build/ and build_fmus.py live in the repository root

import fmu_build  # noqa: E402
from robofish_cosim import paths  # noqa: E402

_BUILT: dict[tuple[str, bool], Path] | None = None


def build_stale_fmus() -> dict[tuple[str, bool], Path]:
    """(model, sanitize) -> FMU path, every FMU built if missing or stale (once per session)."""
    global _BUILT
    if _BUILT is None:
        built = {}
        for folder in fmu_build.model_folders():
            name = fmu_build.load_model(folder).name
            for sanitize in (False, True):
                out = paths.fmu_dir() / "sanitize" if sanitize else paths.fmu_dir()
                fmu = out / f"{name}.fmu"
                if not fmu.is_file() or paths.stale_sources(name, fmu):
                    fmu_build.build_model(folder, out, sanitize=sanitize)
                built[name, sanitize] = fmu
        kernel = paths.fmu_dir() / fmu_build.native_kernel.KERNEL_FILE
        if not kernel.is_file() or kernel.stat().st_mtime < fmu_build.native_kernel.KERNEL_SOURCE.stat().st_mtime:
            fmu_build.native_kernel.build_kernel(paths.fmu_dir())
        _BUILT = built
    return _BUILT


def pytest_sessionstart(session: pytest.Session) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER"):  # pytest-xdist: the controller built them before starting the workers
        return
    try:
        build_stale_fmus()
    except fmu_build.BuildError as e:
        pytest.exit(f"building the FMUs failed: {e}", returncode=1)


@pytest.fixture(scope="session", autouse=True)
def fmus() -> dict[tuple[str, bool], Path]:
    return build_stale_fmus()


@pytest.fixture(autouse=True)
def plots_drawn_in_the_test_process(monkeypatch):
    """`robofish` verbs called in a test draw their plots in the test's process, as by
    default, also where the machine's environment asks for the plot worker (a stand-in for a
    plotting function is then always the one used); tests/test_plot_worker.py asks for the
    worker where it tests it."""
    monkeypatch.setenv("ROBOFISH_PLOT_WORKER", "0")


@pytest.fixture(scope="session")
def ncpg_fmu(fmus) -> Path:
    return paths.fmu_path("NCPG")


@pytest.fixture(scope="session")
def ncpg_fmu_sanitized(fmus) -> Path:
    return paths.fmu_path("NCPG", sanitize=True)
