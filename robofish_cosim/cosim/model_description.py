"""Checking an FMU file and reading its model description (`read_fmu`), and which model it is
(`check_role`).

A broken FMU file (not a zip, truncated, damaged, beyond the archive's budget, no valid
modelDescription.xml, not FMI 2.0 co-simulation (or FMI 3.0, for a caller that reads it:
`read_fmu(..., fmi3=True)`), no binary for this platform) raises FMUError naming the file
and what is wrong.  An FMI 3.0 FMU's binary is looked for under binaries/<platform
tuple>/ (x86_64-linux), an FMI 2.0 one's under binaries/linux64/.

A file that passed is not read again in this process while it stays the same version
(`file_version`: the same real path, device, inode, size, modification and change times): a
run asked for each of its FMUs twice (the scenario's checks, then the FMU object), a process
building several systems (a test session, a comparison, a sweep's memory check) once more
per system.  The cached description is shared: read it, never change it.
"""
from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import fmpy
from fmpy import read_model_description, sharedLibraryExtension, supported_platforms

from .fmu_archive import archive_problem
from .fmu_errors import FMUError


def _zip_problem(path: Path, test_members: bool) -> str | None:
    """What is wrong with `path` as a zip archive (None: nothing); `test_members` also
    checks every member's CRC (reads the whole archive)."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as e:
        return f"cannot be read ({e.strerror or e})"
    if size == 0:
        return "empty file (0 bytes): an FMU is a zip archive"
    if magic[:2] != b"PK":
        return f"not a zip archive (it starts with {magic!r}; an FMU is a zip archive)"
    try:
        with zipfile.ZipFile(path) as z:
            unsafe = archive_problem(z)  # before a member is read: testzip inflates them all
            bad = z.testzip() if test_members and unsafe is None else None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as e:
        return f"truncated or damaged zip archive ({size} bytes: {e})"
    if unsafe is not None:
        return unsafe
    if bad is not None:
        return f"damaged zip archive: member {bad} fails its CRC check"
    return None


#: the file versions read in this process: version -> (model description, every member's CRC checked)
_READ: dict[tuple, tuple[Any, bool]] = {}
_READ_LIMIT = 64  # file versions kept (a process seldom sees more than a few FMU files)


def file_version(path: Path) -> tuple:
    """What identifies the content of the file `path` without reading it: its real path,
    inode, size, modification and change times (a rebuilt or copied-over FMU differs in
    at least one).  OSError if it cannot be stat'ed."""
    st = os.stat(path)
    return (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _same_version(path: Path, version: tuple) -> bool:
    try:
        return file_version(path) == version
    except OSError:
        return False


def forget_read_fmus() -> None:
    """Drop this process's cached model descriptions (the next `read_fmu` reads the files)."""
    _READ.clear()


def read_fmu(path: str | Path, test_members: bool = True, fmi3: bool = False):
    """The model description (fmpy's `read_model_description`) of the FMI 2.0 (with `fmi3`:
    or 3.0) co-simulation FMU file `path`, checked first: a readable zip archive (every member's
    CRC too, unless `test_members` is false), a valid modelDescription.xml,
    co-simulation, a binary for this platform.  Anything else raises FMUError naming the
    file and what is wrong; a missing file FileNotFoundError.  Read once per file version
    and process (module docstring): the description returned is shared, not to be changed."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"FMU not found: {path} (build it with `robofish build`)")
    if not path.is_file():
        raise FMUError(f"{path}: not an FMU file (a directory)")
    try:
        version = file_version(path)
    except OSError:
        version = None  # (read below, which says what is wrong)
    cached = _READ.get(version) if version is not None else None
    if cached is not None and (cached[1] or not test_members):
        return _version_checked(cached[0], path, fmi3)
    problem = _zip_problem(path, test_members)
    if problem:
        raise FMUError(f"{path}: {problem}")
    md = cached[0] if cached is not None else _checked_description(path, fmi3)
    if version is not None and _same_version(path, version):  # (not replaced while it was read)
        if len(_READ) >= _READ_LIMIT:
            _READ.clear()
        _READ[version] = (md, test_members)
    return _version_checked(md, path, fmi3)


def _version_checked(md, path: Path, fmi3: bool):
    """`md`, unless it is an FMI 3.0 FMU's and the caller reads FMI 2.0 only (FMUError)."""
    if md.fmiVersion == "3.0" and not fmi3:
        raise FMUError(f"{path}: an FMI 3.0 FMU: expected FMI 2.0 here (the master opens FMI 3.0 FMUs "
                       "through cosim.fmu3.open_fmu)")
    return md


def binary_folder(fmi_version: str) -> str:
    """The archive folder holding an FMU's binary for this platform: binaries/<platform>/
    (FMI 2.0: linux64) or binaries/<platform tuple>/ (FMI 3.0: x86_64-linux)."""
    return f"binaries/{fmpy.platform_tuple if fmi_version == '3.0' else fmpy.platform}/"


def _checked_description(path: Path, fmi3: bool):
    """`read_fmu`'s reading and checks of modelDescription.xml and the binary, the archive's
    own checks done."""
    try:
        md = read_model_description(str(path))
    except KeyError:
        raise FMUError(f"{path}: a zip archive without modelDescription.xml (not an FMU)") from None
    except Exception as e:  # lxml syntax errors, fmpy's ValidationError, unsupported versions
        detail = " ".join(str(e).split())
        raise FMUError(f"{path}: modelDescription.xml is not a valid FMI model description "
                       f"({type(e).__name__}: {detail[:300]})") from None
    if md.fmiVersion not in ("2.0", "3.0"):
        raise FMUError(f"{path}: an FMI {md.fmiVersion} FMU: expected FMI 2.0{' or 3.0' if fmi3 else ''}")
    if md.coSimulation is None:
        raise FMUError(f"{path}: not a co-simulation FMU (modelName '{md.modelName}' has no <CoSimulation>)")
    binary = f"{binary_folder(md.fmiVersion)}{md.coSimulation.modelIdentifier}{sharedLibraryExtension}"
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    if binary not in names:
        has = ", ".join(supported_platforms(str(path))) or "nothing"
        raise FMUError(f"{path}: no binary for this platform ({binary.split('/')[1]}): expected {binary}; "
                       f"the FMU has: {has} (rebuild it here, e.g. `robofish build`)")
    return md


def check_role(md, expected: str, path: Path, what: str) -> None:
    """Raise FMUError if the FMU described by `md` is not the model `expected` (by
    modelName or modelIdentifier): `what` names the argument or key it was given as."""
    mid = md.coSimulation.modelIdentifier if md.coSimulation is not None else None
    if expected not in (md.modelName, mid):
        raise FMUError(f"{what} = {path}: expected the {expected} FMU (modelName '{expected}'), "
                       f"got modelName '{md.modelName}' (modelIdentifier '{mid}')")
