"""FMU files that are not what they claim: not a zip, truncated, damaged, no binary for
this platform, an unloadable binary, the wrong model for its role.  Each gets an
FMUError that names the file and what is wrong, leaves no extracted folder behind and
does not move the working directory."""
from __future__ import annotations

import os
import re

import fmpy
import pytest

from fmu_files import private_tempdir, repack
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.paths import fmu_path
from robofish_cosim.cosim.fish import PikeSystem


@pytest.fixture
def folders(monkeypatch, tmp_path):
    return private_tempdir(monkeypatch, tmp_path)


def _bad_pike(kind: str, tmp_path):
    src = fmu_path("Pike")
    p = tmp_path / f"{kind}.fmu"
    data = src.read_bytes()
    if kind == "not_a_zip":
        p.write_text("this is not an FMU\n")
    elif kind == "empty":
        p.write_bytes(b"")
    elif kind == "truncated":
        p.write_bytes(data[: len(data) // 2])
    elif kind == "damaged":  # a member's compressed bytes overwritten: its CRC no longer matches
        import zipfile
        with zipfile.ZipFile(src) as z:
            info = z.getinfo(f"binaries/{fmpy.platform}/Pike.so")
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 200
        p.write_bytes(data[:start] + bytes(64) + data[start + 64:])
    elif kind == "no_binary":
        repack(src, p, drop=lambda n: n.startswith("binaries/"))
    elif kind == "garbage_binary":
        repack(src, p, replace={f"binaries/{fmpy.platform}/Pike.so": b"\x7fELF garbage"})
    return p


@pytest.mark.parametrize("kind, what", [
    ("not_a_zip", "not a zip archive"),
    ("empty", "empty file"),
    ("truncated", "truncated or damaged"),
    ("damaged", "damaged"),
    ("no_binary", f"no binary for this platform ({fmpy.platform})"),
    ("garbage_binary", "cannot load"),
])
def test_a_broken_fmu_file_gets_an_fmu_error_naming_file_and_problem(kind, what, tmp_path, folders):
    p = _bad_pike(kind, tmp_path)
    cwd = os.getcwd()
    with pytest.raises(FMUError) as e:
        FMU(p)
    msg = str(e.value)
    assert str(p) in msg and what in msg, msg
    assert "\n" not in msg and "Traceback" not in msg
    assert folders.count() == 0, folders.names()   # nothing extracted is left behind
    assert os.getcwd() == cwd                       # fmpy chdirs into binaries/ to load the library


def test_no_binary_says_what_the_fmu_has_and_what_it_needs(tmp_path):
    p = repack(fmu_path("Pike"), tmp_path / "src_only.fmu", drop=lambda n: n.startswith("binaries/"))
    with pytest.raises(FMUError, match=re.escape(f"binaries/{fmpy.platform}/Pike.so")) as e:
        FMU(p)
    assert "c-code" in str(e.value)  # what it does carry


def test_a_missing_file_is_still_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.fmu"):
        FMU(tmp_path / "nope.fmu")


@pytest.mark.parametrize("swap", [{"pike_fmu": "NCPG"}, {"ncpg_fmu": "Pike"}])
def test_pike_system_refuses_an_fmu_in_the_wrong_role(swap, folders):
    (arg, model), = swap.items()
    path = fmu_path(model)
    with pytest.raises(FMUError) as e:
        PikeSystem(**{arg: path})
    msg = str(e.value)
    expected = "Pike" if arg == "pike_fmu" else "NCPG"
    instance = arg.removesuffix("_fmu")  # the message names the instance whose file it is
    assert str(path) in msg and f"modelName '{model}'" in msg and f"'{expected}'" in msg and f"'{instance}'" in msg, msg
    assert folders.count() == 0, folders.names()


def test_fmu_is_a_context_manager_that_cleans_up(folders):
    with FMU(fmu_path("NCPG")) as f:
        assert os.path.isdir(f.unzip_dir) and folders.count() == 1
    assert f.closed and folders.count() == 0
    f.close()  # twice is harmless
