"""Extracting an FMU archive safely: a user's file, hostile until checked.

The archive is read from its central directory before anything is extracted
(`archive_problem`: at most MAX_FMU_ENTRIES entries and MAX_FMU_BYTES uncompressed, a
modelDescription.xml of at most MAX_DESCRIPTION_BYTES, no absolute, escaping or
backslashed path, no symbolic link) and extracted by `extract_fmu` alone, which counts
the bytes it writes against the same budget (a member cannot inflate past its declared
size: zipfile stops there and its CRC check fails).
"""
from __future__ import annotations

import stat
import zipfile
import zlib
from pathlib import Path
from typing import Callable

from .fmu_errors import FMUError

#: The budget of an FMU archive (module docstring): entries, and bytes once extracted.
MAX_FMU_ENTRIES = 10_000
MAX_FMU_BYTES = 1024 ** 3
MAX_DESCRIPTION_BYTES = 64 * 1024 ** 2  # modelDescription.xml, parsed in memory


def _entry_problem(info: zipfile.ZipInfo) -> str | None:
    """What makes the archive entry `info` unsafe to extract (None: nothing)."""
    name = info.filename
    if "\\" in name:
        return f"entry {name!r} has a backslash: expected forward slashes only (FMI 2.0, section 2.5)"
    if name.startswith("/") or ":" in name:
        return f"entry {name!r} is an absolute path: expected a path inside the FMU"
    if ".." in name.split("/"):
        return f"entry {name!r} leads out of the FMU's folder ('..'): expected a path inside the FMU"
    if stat.S_ISLNK(info.external_attr >> 16):
        return f"entry {name!r} is a symbolic link: expected files and folders only"
    return None


def archive_problem(z: zipfile.ZipFile) -> str | None:
    """What in the central directory of the FMU archive `z` is beyond the budget or unsafe
    to extract (None: nothing)."""
    infos = z.infolist()
    if len(infos) > MAX_FMU_ENTRIES:
        return f"{len(infos)} entries in the archive: expected at most {MAX_FMU_ENTRIES}"
    total = sum(i.file_size for i in infos)
    if total > MAX_FMU_BYTES:
        return (f"{total / 1024 ** 2:.0f} MiB once extracted: expected at most {MAX_FMU_BYTES / 1024 ** 2:.0f} MiB "
                f"(the archive holds {sum(i.compress_size for i in infos) / 1024 ** 2:.1f} MiB compressed)")
    for info in infos:
        problem = _entry_problem(info)
        if problem:
            return problem
        if info.filename == "modelDescription.xml" and info.file_size > MAX_DESCRIPTION_BYTES:
            return (f"modelDescription.xml of {info.file_size / 1024 ** 2:.0f} MiB: expected at most "
                    f"{MAX_DESCRIPTION_BYTES / 1024 ** 2:.0f} MiB")
    return None


def extract_fmu(path: str | Path, dest: str | Path, include: Callable[[str], bool] | None = None) -> Path:
    """Extract the members of the FMU archive `path` that `include(name)` selects (all by
    default) into the folder `dest`; the archive is checked first (`archive_problem`) and
    the bytes written are counted against MAX_FMU_BYTES.  FMUError names the file and what
    is wrong."""
    path, dest = Path(path), Path(dest).resolve()
    written = 0
    try:
        with zipfile.ZipFile(path) as z:
            problem = archive_problem(z)
            if problem:
                raise FMUError(f"{path}: {problem}")
            for info in z.infolist():
                if include is not None and not include(info.filename):
                    continue
                target = (dest / info.filename).resolve()
                if target != dest and dest not in target.parents:  # (archive_problem refused these already)
                    raise FMUError(f"{path}: entry {info.filename!r} leads out of the FMU's folder")
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with z.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        if written > MAX_FMU_BYTES:
                            raise FMUError(f"{path}: more than {MAX_FMU_BYTES / 1024 ** 2:.0f} MiB once extracted: "
                                           "expected at most that")
                        out.write(chunk)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as e:
        raise FMUError(f"{path}: damaged zip archive, cannot be extracted ({type(e).__name__}: {e})") from None
    return dest
