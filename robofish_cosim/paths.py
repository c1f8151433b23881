"""Where the project's files are, and where the built FMUs are found.

Locating an FMU never builds one (building is `robofish build`, i.e. the `fmu_build`
package, which this module does not import).  The FMU folder is, in this order:

1. ``$ROBOFISH_FMU_DIR``, when it is set;
2. ``fmus/`` of the source checkout this package lives in (one with ``fmu_src/``);
3. ``./fmus`` (an installed package, run from a folder that holds built FMUs).

In a source checkout `fmu_path` also compares modification times, once per process for
each version of a built file: an FMU older than a
file it is built from (``fmu_src/common/``, its model folder, ``fmu_build/``) is still
returned, with a `StaleFMUWarning`.  A warning and not an error: a stale FMU is
self-consistent (its GUID, description and binary agree) and runs as built, and
modification times are only a hint (a checkout, a touched doc.md or an edited comment
also move them); `robofish build`, `make` and the test session rebuild anyway.
"""
from __future__ import annotations

import os
import stat
import tomllib
import warnings
from pathlib import Path

ENV_FMU_DIR = "ROBOFISH_FMU_DIR"
ROOT = Path(__file__).resolve().parent.parent   # the source checkout, if this is one
SCENARIO_DIR = ROOT / "scenarios"


class StaleFMUWarning(UserWarning):
    """An FMU is older than a source file it is built from: rebuild it with `robofish build`."""


def source_checkout() -> Path | None:
    """The source checkout this package runs from (the folder with ``fmu_src/``), or None
    (looked up once per process: a sweep locates its FMUs at every point)."""
    global _CHECKOUT
    if _CHECKOUT is None:
        _CHECKOUT = (ROOT if (ROOT / "fmu_src").is_dir() else None,)
    return _CHECKOUT[0]


_CHECKOUT: tuple[Path | None] | None = None


def fmu_dir() -> Path:
    """The folder the FMUs are found in (and `robofish build` writes to): see the module doc."""
    env = os.environ.get(ENV_FMU_DIR)
    if env:
        return Path(env).expanduser()
    root = source_checkout()
    if root is None:
        return Path.cwd() / "fmus"
    global _CHECKOUT_FMUS
    if _CHECKOUT_FMUS is None:
        _CHECKOUT_FMUS = root / "fmus"
    return _CHECKOUT_FMUS


_CHECKOUT_FMUS: Path | None = None


_CHECKED: set[tuple[str, int]] = set()  # FMU files (path, mtime) already compared with their sources
_PATHS: dict[str, Path] = {}  # fmu_path's Path of each name it was asked for

FMU_DIR = fmu_dir()  # as at import (the command line's default); fmu_path() asks fmu_dir() each call


def _model_folders() -> dict[str, Path]:
    """Model name -> folder, from ``fmu_src/*/model.toml`` of the source checkout ({} outside one)."""
    root = source_checkout()
    folders = {}
    for toml in sorted((root / "fmu_src").glob("*/model.toml")) if root else []:
        try:
            folders[tomllib.loads(toml.read_text())["model"]["name"]] = toml.parent
        except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
            pass  # the build reports a broken model.toml; locating only skips it
    return folders


def model_sources(model: str) -> list[Path] | None:
    """The files of the source checkout that FMU ``model`` is built from, or None outside a
    checkout or when no ``fmu_src/*/model.toml`` names this model.  The same set as
    ``fmu_build.sources.guid_inputs``, found without importing the build."""
    folder = _model_folders().get(model)
    if folder is None:
        return None
    root = folder.parent.parent
    files = [*(root / "fmu_src" / "common").glob("*"), *folder.glob("*"), *(root / "fmu_build").glob("*.py")]
    return sorted(p for p in files if p.is_file())


def stale_sources(model: str, fmu: Path) -> list[Path]:
    """The source files (see `model_sources`) modified after ``fmu``; [] when there is
    nothing to compare with.  Only stats files: no parsing beyond the model names, no compiler."""
    sources = model_sources(model)
    if not sources or not fmu.exists():
        return []
    built = fmu.stat().st_mtime
    return [p for p in sources if p.stat().st_mtime > built]


def fmu_path(model: str, sanitize: bool = False) -> Path:
    """Path of the built ``model`` FMU (NCPG or Pike; ``sanitize``: the ASan + UBSan build).

    Raises FileNotFoundError when it has not been built; warns (`StaleFMUWarning`) when
    it is older than its sources.  Never builds."""
    out = fmu_dir() / "sanitize" if sanitize else fmu_dir()
    name = os.path.join(out, f"{model}.fmu")  # (a sweep asks at every point: strings, one stat)
    try:
        st = os.stat(name)
    except (OSError, ValueError):
        st = None
    path = _PATHS.get(name)
    if path is None:
        path = _PATHS[name] = Path(name)  # (immutable: one object per name)
    if st is None or not stat.S_ISREG(st.st_mode):
        command = "robofish build" + (" --sanitize" if sanitize else "")
        known = sorted(_model_folders())
        hint = f" (the models in fmu_src/ are {', '.join(known)})" if known and model not in known else ""
        raise FileNotFoundError(f"no FMU {path}{hint}: build it with `{command}`")
    version = (name, st.st_mtime_ns)
    if version in _CHECKED:  # each built file is compared with its sources once per process
        return path
    _CHECKED.add(version)
    newer = stale_sources(model, path)
    if newer:
        warnings.warn(StaleFMUWarning(
            f"{path} is older than {len(newer)} of its source files (e.g. {newer[0]}): "
            f"rebuild it with `robofish build{' --sanitize' if sanitize else ''}`"), stacklevel=2)
    return path

