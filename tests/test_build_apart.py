"""Build apart from run: locating and running FMUs never loads the build, the build never
loads the run side.

`fmu_build` (and its entry point `build_fmus.py`) imports nothing from `robofish_cosim`;
in `robofish_cosim` only the verbs that build on request (`robofish build` in cli/model.py,
`robofish calibrate --write`) import the build.  Checked twice: in fresh interpreters
(what `sys.modules` holds after the import) and on the source (every import, at module
level and inside functions, by test_layering's scan).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from test_layering import imported_modules, module_name, project_modules

ROOT = Path(__file__).resolve().parent.parent
BUILD = ("fmu_build", "build_fmus")
RUN = ("robofish_cosim",)
BUILDS_ON_REQUEST = {"robofish_cosim.cli.model", "robofish_cosim.experiments.optimisation.calibration"}


def _loaded_after(code: str) -> list[str]:
    """The modules loaded in a fresh interpreter (this checkout first on the path) after ``code``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-c", code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"],
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


def _of(modules: list[str], packages: tuple[str, ...]) -> list[str]:
    return [m for m in modules if m.split(".")[0] in packages]


def test_locating_and_opening_an_fmu_loads_no_build(fmus):
    loaded = _loaded_after(
        "import robofish_cosim, robofish_cosim.paths, robofish_cosim.cosim.fmu\n"
        "from robofish_cosim.paths import fmu_path\n"
        "from robofish_cosim.cosim.fmu import FMU\n"
        "p = fmu_path('NCPG'); fmu_path('Pike', sanitize=True)\n"
        "with FMU(p, 'ncpg') as f:\n    f.initialize()\n    f.do_step(0.01)\n")
    assert "robofish_cosim.paths" in loaded and "robofish_cosim.cosim.fmu" in loaded
    assert _of(loaded, BUILD) == []


def test_the_coupled_system_and_the_cli_load_no_build(fmus):
    loaded = _loaded_after("import robofish_cosim.cosim.fish, robofish_cosim.cosim.master, robofish_cosim.cli\n"
                           "robofish_cosim.cli.build_parser()")
    assert _of(loaded, BUILD) == []


def test_the_build_loads_nothing_of_the_run_side():
    loaded = _loaded_after("import fmu_build, build_fmus\n"
                           "from fmu_build import build, compile, documentation, header, model_xml, pack, "
                           "schema, sources, validate")
    assert "fmu_build.build" in loaded
    assert _of(loaded, RUN) == []


BUILD_FILES = sorted((ROOT / "fmu_build").glob("*.py")) + [ROOT / "build_fmus.py"]


@pytest.mark.parametrize("path", BUILD_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_build_sources_import_nothing_from_robofish_cosim(path):
    imports = imported_modules(path.read_text(), module_name(path), path.name == "__init__.py")
    bad = [f"{line}: {m}" for line, m in imports if m.split(".")[0] in RUN]
    assert bad == [], f"{path.relative_to(ROOT)} imports the run side: {bad}"


def test_only_the_building_verbs_import_the_build():
    found = {}
    for path in project_modules():
        module = module_name(path)
        if module.split(".")[0] in BUILD:  # the build itself (project_modules scans fmu_build/ too)
            continue
        imports = imported_modules(path.read_text(), module, path.name == "__init__.py")
        if any(m.split(".")[0] in BUILD for _, m in imports):
            found[module] = path
    assert set(found) <= BUILDS_ON_REQUEST, f"the build imported by {sorted(set(found) - BUILDS_ON_REQUEST)}"
    assert "robofish_cosim.cli.model" in found  # `robofish build` does build
