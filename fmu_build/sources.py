"""Where the model sources are, and what an FMU is built from.

The build runs from a source checkout: this package sits beside ``fmu_src/`` (one folder
per model, each with a ``model.toml``, and ``common/`` shared by all of them) and writes
into ``fmus/`` beside it unless told otherwise.
"""
from __future__ import annotations

import hashlib
import os
import uuid
from datetime import datetime, timezone
from pathlib import Path

from .errors import BuildError

PACKAGE = Path(__file__).resolve().parent
ROOT = PACKAGE.parent
SRC = ROOT / "fmu_src"
COMMON = SRC / "common"
DEFAULT_OUT = ROOT / "fmus"


def model_folders() -> list[Path]:
    """Every model folder under ``fmu_src/`` (one with a ``model.toml``), sorted."""
    return sorted(p.parent for p in SRC.glob("*/model.toml"))


def generator_files() -> list[Path]:
    """The generator's own modules: a change to them can change the header and the XML."""
    return sorted(PACKAGE.glob("*.py"))


def guid_inputs(folder: Path) -> list[Path]:
    """The files an FMU's binary and description are made from: ``fmu_src/common/``, the
    model folder and the generator.  ``robofish_cosim.paths`` judges staleness by the same
    set (without importing this package)."""
    return [p for p in sorted(COMMON.glob("*")) + sorted(folder.glob("*")) + generator_files() if p.is_file()]


#: Reproducible builds' convention (reproducible-builds.org): seconds since the epoch.
ENV_SOURCE_DATE = "SOURCE_DATE_EPOCH"


def source_date(folder: Path) -> datetime:
    """When the FMU's sources were last changed, for ``generationDateAndTime``:
    ``$SOURCE_DATE_EPOCH`` where set, else the newest modification time of the files it
    is built from, so that a rebuild of the same files writes the same description."""
    env = os.environ.get(ENV_SOURCE_DATE, "").strip()
    if env:
        if not env.isdigit():
            raise BuildError(f"${ENV_SOURCE_DATE}={env!r}: expected a whole number of seconds since 1970-01-01 UTC")
        seconds = int(env)
    else:
        seconds = int(max(p.stat().st_mtime for p in guid_inputs(folder)))
    return datetime.fromtimestamp(seconds, tz=timezone.utc)


def source_guid(folder: Path) -> str:
    """A GUID that changes whenever anything the FMU is built from changes."""
    h = hashlib.sha256()
    for p in guid_inputs(folder):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


def archive_sources(folder: Path, variables_h: Path, variables3_h: Path | None = None) -> dict[str, Path]:
    """What goes into the archive's ``sources/``: archive name -> file (the FMI 3.0 wrapper
    and its ``variables3.h`` when ``variables3_h`` is given, else the FMI 2.0 wrapper)."""
    if variables3_h is None:
        sources = {"fmi2_wrapper.c": COMMON / "fmi2_wrapper.c", "model.h": COMMON / "model.h",
                   "variables.h": variables_h}
    else:
        sources = {"fmi3_wrapper.c": COMMON / "fmi3_wrapper.c", "model.h": COMMON / "model.h",
                   "variables.h": variables_h, "variables3.h": variables3_h}
    for p in sorted(folder.iterdir()):
        if p.suffix in (".c", ".h"):
            sources[p.name] = p
    return sources
