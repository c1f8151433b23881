"""Shared fixtures: the built FMUs (built on demand, once per session)."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # build_fmus.py lives in the repository root

from robofish_cosim.paths import fmu_path  # noqa: E402


@pytest.fixture(scope="session")
def ncpg_fmu() -> Path:
    return fmu_path("NCPG")


@pytest.fixture(scope="session")
def ncpg_fmu_sanitized() -> Path:
    return fmu_path("NCPG", sanitize=True)
