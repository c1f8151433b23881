"""The per-process cache of model descriptions (cosim/model_description.py `read_fmu`): a file
is parsed once per version, a changed file is read again (and refused if it is broken now),
a cached read without the members' CRCs does not excuse a later read that asks for them,
and two FMU objects of one file in one process stay independent."""
from __future__ import annotations

import os
import shutil

import fmpy
import pytest

from fmu_files import repack
from robofish_cosim.cosim import model_description
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.model_description import read_fmu
from robofish_cosim.paths import fmu_path


@pytest.fixture
def parses(monkeypatch):
    """The files fmpy's read_model_description parsed during the test (the cache emptied first)."""
    model_description.forget_read_fmus()
    seen: list[str] = []
    real = model_description.read_model_description

    def counting(path, *a, **k):
        seen.append(path)
        return real(path, *a, **k)
    monkeypatch.setattr(model_description, "read_model_description", counting)
    yield seen
    model_description.forget_read_fmus()


def test_a_file_is_parsed_once_per_process(parses, tmp_path):
    p = shutil.copy(fmu_path("NCPG"), tmp_path / "n.fmu")
    first = read_fmu(p)
    assert read_fmu(p, test_members=False) is first and read_fmu(p) is first
    with FMU(p) as f:  # the FMU object takes the cached description too
        assert f.model_description is first
    assert len(parses) == 1


def test_a_changed_file_is_read_again(parses, tmp_path):
    p = tmp_path / "x.fmu"
    shutil.copy(fmu_path("NCPG"), p)
    assert read_fmu(p).modelName == "NCPG"
    shutil.copy(fmu_path("Pike"), p)  # overwritten in place: same path, other content
    assert read_fmu(p).modelName == "Pike"
    tmp = tmp_path / "y.fmu"  # replaced by a rename (as a build does): another inode
    shutil.copy(fmu_path("NCPG"), tmp)
    os.replace(tmp, p)
    assert read_fmu(p).modelName == "NCPG"
    assert len(parses) == 3


def test_a_file_broken_after_it_was_read_is_refused(parses, tmp_path):
    p = shutil.copy(fmu_path("NCPG"), tmp_path / "n.fmu")
    read_fmu(p)
    repack(fmu_path("NCPG"), tmp_path / "nobin.fmu", drop=lambda n: n.startswith("binaries/"))
    os.replace(tmp_path / "nobin.fmu", p)
    with pytest.raises(FMUError, match="no binary for this platform"):
        read_fmu(p)
    p.write_text("not a zip\n")
    with pytest.raises(FMUError, match="not a zip archive"):
        read_fmu(p)


def test_a_read_without_the_crcs_does_not_excuse_one_with_them(parses, tmp_path):
    """A member whose bytes are damaged (the binary's) passes a read that skips the CRCs;
    cached, it must still fail the read that checks them, every time."""
    src = fmu_path("NCPG")
    data = src.read_bytes()
    import zipfile
    with zipfile.ZipFile(src) as z:
        info = z.getinfo(f"binaries/{fmpy.platform}/NCPG.so")
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 200
    p = tmp_path / "damaged.fmu"
    p.write_bytes(data[:start] + bytes(64) + data[start + 64:])
    assert read_fmu(p, test_members=False).modelName == "NCPG"
    for _ in range(2):
        with pytest.raises(FMUError, match="damaged"):
            read_fmu(p)
    assert len(parses) == 1


def test_two_instances_of_one_file_in_one_process_are_independent():
    with FMU(fmu_path("NCPG"), instance_name="a") as a, FMU(fmu_path("NCPG"), instance_name="b") as b:
        assert a.model_description is b.model_description  # one description, read once
        assert a.unzip_dir != b.unzip_dir
        for f in (a, b):
            f.initialize()
        a.set({"frequency": 2.0})
        for _ in range(20):
            a.do_step(0.01)
        b.do_step(0.01)
        ta, tb = a.get(["theta[4]"])["theta[4]"], b.get(["theta[4]"])["theta[4]"]
        assert a.time == pytest.approx(0.2) and b.time == pytest.approx(0.01) and ta != tb
        a.close()
        for _ in range(5):  # b goes on after a is closed
            b.do_step(0.01)
        assert b.time == pytest.approx(0.06)
