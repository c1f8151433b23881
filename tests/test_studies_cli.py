"""Every study (studies/NAME.py, run as `python -m studies.NAME`) has a command line:
`--help` prints its usage and exits 0 without running the study or writing any file of docs/,
and studies/__init__.py lists it.  The studies are found by listing the folder, so a new one is
covered."""
from __future__ import annotations

import ast
import os
import subprocess
import sys

import pytest

from robofish_cosim.paths import ROOT

STUDIES = sorted(p.stem for p in (ROOT / "studies").glob("*.py") if p.stem != "__init__")
DOCS = ROOT / "docs"
HELP_TIMEOUT_S = 30  # a study that ignores --help runs for minutes: it fails here instead


def _docs_files() -> dict[str, tuple[int, int]]:
    """Every file under docs/ -> (size, mtime in ns): a rewrite changes the mtime even when
    it writes the same bytes."""
    return {str(p.relative_to(DOCS)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(DOCS.rglob("*")) if p.is_file()}


def test_the_studies_are_found():
    assert {"accuracy", "results", "scene_render", "servo_loop"} <= set(STUDIES)


@pytest.mark.parametrize("name", STUDIES)
def test_help_prints_usage_and_writes_nothing(name):
    before = _docs_files()
    done = subprocess.run([sys.executable, "-m", f"studies.{name}", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=HELP_TIMEOUT_S, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"usage: python -m studies.{name}"), done.stdout[:300]
    assert _docs_files() == before, f"studies.{name} --help changed docs/"


def test_the_package_docstring_lists_every_study():
    doc = ast.get_docstring(ast.parse((ROOT / "studies" / "__init__.py").read_text()))
    listed = {line.split()[0] for line in doc.splitlines() if line.startswith("    ") and line.strip()
              and not line.startswith("     ")}
    assert listed == set(STUDIES)
