"""Bad input to any `robofish` verb: one line that says what and where, status 2, no
traceback, nothing written and nothing already written lost."""
from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile

import pytest

from robofish_cosim.cli import main as cli
from robofish_cosim.paths import ROOT, SCENARIO_DIR, fmu_path
from robofish_cosim.experiments.single_run.run import run_scenario

CALM = str(SCENARIO_DIR / "calm.toml")
TRAINED = ROOT / "agents" / "trained" / "seed0"


def one_line(capsys, prefix: str) -> str:
    """The one error line starting with `prefix`: on stderr, none of it on stdout."""
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert not [ln for ln in out.splitlines() if ln.startswith(prefix)], out
    lines = [ln for ln in err.splitlines() if ln.startswith(prefix)]
    assert len(lines) == 1, err
    return lines[0]


def snapshot(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A folder holding a finished run, to check that a refused run leaves it as it was."""
    out = tmp_path_factory.mktemp("earlier") / "out"
    run_scenario(CALM, out, duration=0.5)
    return out


@pytest.mark.parametrize("value, expected", [
    ("0", "--duration 0.0: expected a finite number of seconds in (0, 1e+06]"),
    ("-1", "--duration -1.0: expected a finite number of seconds in (0, 1e+06]"),
    ("nan", "--duration nan: expected a finite number of seconds in (0, 1e+06]"),
    ("inf", "--duration inf: expected a finite number of seconds in (0, 1e+06]"),
    ("1e300", "--duration 1e+300: expected a finite number of seconds in (0, 1e+06]"),
    ("1e-9", "--duration 1e-09: expected at least one communication step (0.01 s)"),
    ("0.005", "--duration 0.005: expected at least one communication step (0.01 s)"),
])
def test_a_bad_duration_is_refused_before_anything_is_written(tmp_path, capsys, value, expected):
    out = tmp_path / "o"
    assert cli(["run", CALM, "--out", str(out), f"--duration={value}", "--quiet"]) == 2
    assert one_line(capsys, "robofish run:") == f"robofish run: {expected}"
    assert not out.exists()


def test_one_communication_step_is_enough(tmp_path):
    assert cli(["run", CALM, "--out", str(tmp_path), "--duration", "0.01", "--quiet", "--no-trace"]) == 0
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == 1


@pytest.mark.parametrize("verb", [
    ["run", CALM, "--duration", "1"],
    ["adapt", CALM, "--agent", str(TRAINED / "agent.pt")],
    ["compare", CALM, "--agent", str(TRAINED / "agent.pt")],
    ["train", "--episodes", "4"],
    ["optimize", "--budget", "1"],
])
def test_out_naming_an_existing_file(tmp_path, capsys, verb):
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    assert cli(verb + ["--out", str(f)] + (["--quiet"] if verb[0] in ("run", "adapt", "train") else [])) == 2
    line = one_line(capsys, f"robofish {verb[0]}:")
    assert line == f"robofish {verb[0]}: --out {f}: expected a folder for the outputs, but it is an existing file"
    assert f.read_text() == "keep me\n"


def _fmu_variants(tmp_path):
    good = fmu_path("Pike")
    not_zip = tmp_path / "not_a_zip.fmu"
    not_zip.write_text("this is not an FMU\n")
    truncated = tmp_path / "truncated.fmu"
    truncated.write_bytes(good.read_bytes()[:5000])
    no_binary = tmp_path / "no_binary.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(no_binary, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    return {"not_zip": not_zip, "truncated": truncated, "no_binary": no_binary}


@pytest.mark.parametrize("kind", ["not_zip", "truncated", "no_binary"])
def test_a_broken_fmu_file_is_one_line_and_touches_no_output(tmp_path, capsys, earlier_run, kind):
    fmu = _fmu_variants(tmp_path)[kind]
    sc = tmp_path / "broken.toml"
    sc.write_text(f'name = "broken"\nduration = 1\n[fmus]\npike = "{fmu.name}"\n')
    out = tmp_path / "out"
    shutil.copytree(earlier_run, out)
    before = snapshot(out)
    assert cli(["run", str(sc), "--out", str(out), "--quiet"]) == 2
    line = one_line(capsys, "robofish run:")
    assert fmu.name in line, line
    assert snapshot(out) == before  # the earlier run's outputs are as they were


def _garbage_agent(tmp_path):
    agent = tmp_path / "agent.pt"
    agent.write_bytes(b"\x00garbage, not a checkpoint\n" * 10)
    shutil.copy(TRAINED / "best_params.json", tmp_path / "best_params.json")
    return agent


@pytest.mark.parametrize("verb", ["run", "adapt", "compare"])
def test_a_garbage_agent_file_is_named(tmp_path, capsys, verb):
    agent = _garbage_agent(tmp_path)
    out = tmp_path / "out"
    if verb == "run":
        sc = tmp_path / "agent.toml"
        sc.write_text('name = "agent"\nduration = 5\n[controller]\ntype = "agent"\nagent = "agent.pt"\n')
        argv = ["run", str(sc), "--quiet"]
    else:
        argv = [verb, CALM, "--agent", str(agent)] + (["--quiet"] if verb == "adapt" else [])
    assert cli(argv + ["--out", str(out)]) == 2
    line = one_line(capsys, f"robofish {verb}:")
    assert f"{agent}: not an agent of `robofish train` (not a PyTorch (zip) archive" in line
    assert "expected a PyTorch checkpoint" in line
    assert not out.exists()


def test_an_agent_file_of_the_wrong_content_is_named(tmp_path):
    import torch
    from agents.dqn import load_agent
    from robofish_cosim.errors import AgentFileError
    p = tmp_path / "tensor.pt"
    torch.save(torch.zeros(3), p)
    with pytest.raises(AgentFileError, match=r"tensor.pt: not an agent .*\(it holds a Tensor\)"):
        load_agent(p)
    ckpt = torch.load(TRAINED / "agent.pt", weights_only=True)
    ckpt["q_state_dict"] = {k: v[..., :1] for k, v in ckpt["q_state_dict"].items()}
    torch.save(ckpt, p)
    with pytest.raises(AgentFileError, match=r"RuntimeError: Error\(s\) in loading state_dict"):
        load_agent(p)


class _ReadOnly:
    """`os` as robofish_cosim.outputs sees it, for a folder that is read-only (root ignores
    chmod): creating or renaming anything in `folder` fails with EACCES, as it would."""

    def __init__(self, folder):
        self._folder = str(folder)

    def _check(self, *paths):
        for p in paths:
            if os.path.abspath(p).startswith(self._folder):
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(p))

    def open(self, path, flags, *a, **k):
        if flags & (os.O_CREAT | os.O_WRONLY | os.O_RDWR) and not os.path.exists(path):
            self._check(path)
        return os.open(path, flags, *a, **k)

    def replace(self, src, dst):
        self._check(src, dst)
        return os.replace(src, dst)

    def mkdir(self, path, *a, **k):
        self._check(path)
        return os.mkdir(path, *a, **k)

    def __getattr__(self, name):
        return getattr(os, name)


@pytest.mark.parametrize("folder_exists", [True, False])
def test_a_read_only_output_folder(tmp_path, capsys, monkeypatch, earlier_run, folder_exists):
    out = tmp_path / "out"
    if folder_exists:
        shutil.copytree(earlier_run, out)
    else:
        out.mkdir()
    before = snapshot(out)
    if os.geteuid() != 0:
        out.chmod(0o555)
    else:
        from robofish_cosim import outputs
        monkeypatch.setattr(outputs, "os", _ReadOnly(out))
    try:
        assert cli(["run", CALM, "--out", str(out), "--duration", "1", "--quiet"]) == 2
    finally:
        out.chmod(0o755)
    line = one_line(capsys, "robofish run:")
    assert str(out) in line and "Permission denied" in line, line
    assert snapshot(out) == before


def test_a_full_disk_while_tracing(tmp_path, capsys, monkeypatch):
    """ENOSPC in the middle of the run: one line naming the trace, status 2, and the summary
    says failed, like the trace's end record."""
    from robofish_cosim.io import trace as trace_mod
    real = trace_mod.TraceWriter.write_rows

    def write_rows(self, steps, t, rows):
        if t[-1] > 0.5:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.part_path))
        return real(self, steps, t, rows)
    monkeypatch.setattr(trace_mod.TraceWriter, "write_rows", write_rows)
    assert cli(["run", CALM, "--out", str(tmp_path), "--duration", "2", "--quiet"]) == 2
    line = one_line(capsys, "robofish run:")
    assert line == f"robofish run: {tmp_path / 'trace.mcap.part'}: No space left on device"
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "failed" and "No space left" in s["error"]
    from robofish_cosim.io.trace_reader import read_trace
    assert read_trace(tmp_path / "trace.mcap").metadata["run_end"]["status"] == "failed"


def test_a_missing_trace_or_topic_is_one_line(tmp_path, capsys, earlier_run):
    assert cli(["trace", "info", str(tmp_path / "none.mcap")]) == 2
    assert one_line(capsys, "robofish trace info:") == \
        f"robofish trace info: {tmp_path / 'none.mcap'}: No such file or directory"
    assert cli(["trace", "csv", str(earlier_run / "trace.mcap"), "--topic", "/nope"]) == 2
    assert "no topic '/nope' (topics: /cpg/command" in one_line(capsys, "robofish trace csv:")
    for topic, schema in (("/tf", "foxglove_msgs/msg/FrameTransforms"), ("/scene/body", "foxglove.SceneUpdate")):
        assert cli(["trace", "csv", str(earlier_run / "trace.mcap"), "--topic", topic]) == 2  # the scene's: no table
        assert f"topic '{topic}' holds {schema} messages" in one_line(capsys, "robofish trace csv:")


def test_ctrl_c_while_a_verb_starts_is_one_line(monkeypatch, capsys):
    from robofish_cosim.experiments.adaptation import compare

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(compare, "load_scenario", interrupted)
    try:
        rc = cli(["compare", CALM, "--agent", str(TRAINED / "agent.pt")])
    except KeyboardInterrupt:  # (not to pytest: that would end the session)
        pytest.fail("KeyboardInterrupt came out of the command")
    assert rc == 130
    assert one_line(capsys, "robofish compare:") == "robofish compare: interrupted"


def test_a_bug_keeps_its_traceback(monkeypatch):
    from robofish_cosim.experiments.single_run import run

    def bug(*a, **k):
        raise ZeroDivisionError("a bug")
    monkeypatch.setattr(run, "run_scenario", bug)
    with pytest.raises(ZeroDivisionError):
        cli(["run", CALM])


def test_trace_csv_into_a_closed_pipe_ends_quietly(tmp_path):
    """`robofish trace csv FILE --topic T | head`: the reader goes away after one line."""
    run_scenario(CALM, tmp_path, duration=5.0, plots=False)
    proc = subprocess.Popen([sys.executable, "-m", "robofish_cosim.cli", "trace", "csv", str(tmp_path / "trace.mcap"),
                             "--topic", "/joints"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().startswith(b"t (s),theta[1] (rad)")  # units in the header (issue 14)
    proc.stdout.close()  # > 64 KiB of rows are still to come: the next write meets a closed pipe
    stderr = proc.stderr.read().decode()
    assert proc.wait(60) == 1
    assert stderr == ""


def test_export_ssp_refuses_a_broken_fmu_and_a_folder(tmp_path, capsys):
    fmu = _fmu_variants(tmp_path)["not_zip"]
    sc = tmp_path / "broken.toml"
    sc.write_text(f'name = "broken"\nduration = 1\n[fmus]\npike = "{fmu.name}"\n')
    assert cli(["export-ssp", str(tmp_path / "x.ssp"), "--scenario", str(sc)]) == 2
    line = one_line(capsys, "robofish export-ssp:")  # the scenario names the file, the key and the problem
    assert line.startswith(f"robofish export-ssp: {sc}: fmus.pike = ") and f"{fmu}: not a zip archive" in line
    assert not (tmp_path / "x.ssp").exists() and not list(tmp_path.glob(".x.ssp*"))
    assert cli(["export-ssp", str(tmp_path)]) == 2
    assert "expected the name of the .ssp file to write, but it is a folder" in one_line(capsys, "robofish export-ssp:")


@pytest.mark.parametrize("verb", ["train", "optimize"])
def test_configuration_with_a_scenario_is_one_line(tmp_path, capsys, verb):
    rc = cli([verb, "--configuration", "bounded", "--scenario", str(SCENARIO_DIR / "calm.toml"),
              "--out", str(tmp_path / "o")])
    out = capsys.readouterr().err
    assert rc == 2 and "--configuration bounded with --scenario" in out and "configuration key" in out
    assert not (tmp_path / "o").exists()


def test_optimize_takes_the_bounded_configuration(tmp_path):
    """--configuration bounded swims the standard servos: the re-measured steady swim
    reports their electrical power, which the paper's kinematic joints do not have."""
    assert cli(["optimize", "--configuration", "bounded", "--budget", "10", "--quiet", "--out", str(tmp_path)]) == 0
    best = json.loads((tmp_path / "best_params.json").read_text())
    text = json.dumps(best)
    assert "electrical" in text, best


def _as_on_a_terminal(text: str) -> list[str]:
    """The lines a terminal shows for `text`: a carriage return goes back over the line."""
    shown = []
    for line in text.split("\n"):
        screen = ""
        for part in line.split("\r"):
            screen = part + screen[len(part):]
        shown.append(screen.rstrip())
    return [ln for ln in shown if ln]


@pytest.mark.parametrize("verb", ["run", "adapt"])
def test_an_error_after_the_progress_bar_is_one_line_on_stderr(tmp_path, capsys, verb):
    """Without --quiet: the bar is erased and the error stands on its own line of stderr."""
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    argv = [verb, CALM, "--out", str(f)] + (["--agent", str(TRAINED / "agent.pt")] if verb == "adapt" else
                                           ["--duration", "1"])
    assert cli(argv) == 2
    out, err = capsys.readouterr()
    assert f"robofish {verb}:" not in out
    assert _as_on_a_terminal(err) == [f"robofish {verb}: --out {f}: expected a folder for the outputs, but it is an "
                                      "existing file"], err


@pytest.mark.parametrize("flag, value, expected", [
    ("--fraction", "2", "--fraction 2.0: expected a fraction of the reward before the disturbance, a number in (0, 1]"),
    ("--fraction", "nan", "--fraction nan: expected a fraction of the reward before the disturbance, a number in (0, 1]"),
    ("--fraction", "0", "--fraction 0.0: expected a fraction of the reward before the disturbance, a number in (0, 1]"),
    ("--final-periods", "0", "--final-periods 0: expected a whole number of periods >= 1"),
    ("--final-periods", "-3", "--final-periods -3: expected a whole number of periods >= 1"),
])
def test_compare_refuses_a_meaningless_recovery_setting(tmp_path, capsys, flag, value, expected):
    out = tmp_path / "o"
    assert cli(["compare", CALM, "--agent", str(TRAINED / "agent.pt"), flag, value, "--out", str(out)]) == 2
    assert one_line(capsys, "robofish compare:") == f"robofish compare: {expected}"
    assert not out.exists()


def test_export_firmware_refuses_a_negative_seed(tmp_path, capsys):
    out = tmp_path / "fw"
    with pytest.raises(SystemExit) as e:
        cli(["export-firmware", "--agent", str(TRAINED / "agent.pt"), "--seed", "-1", "--out", str(out)])
    assert e.value.code == 2
    out_text, err = capsys.readouterr()
    assert "Traceback" not in out_text + err
    assert err == ("robofish export-firmware: argument --seed: '-1': expected a whole number in [0, 4294967295] "
                   "(`robofish export-firmware --help` lists the arguments)\n")
    from robofish_cosim.experiments.export.firmware import export_firmware
    from robofish_cosim.errors import InputError
    with pytest.raises(InputError, match=r"--seed -1: expected a whole number in \[0, 4294967295\]"):
        export_firmware(TRAINED / "agent.pt", out, seed=-1)
    assert not out.exists()


@pytest.mark.parametrize("doc, argv, expected", [
    ('duration = 1\ncomm_step = 1e-9\n', [], "{sc}: comm_step = 1e-09: expected a step >= 0.0001 s, the finest the "
                                             "accuracy study measured"),
    ('duration = 200000\n', [], "{sc}: duration = 200000: expected at most 10,000,000 communication steps a run "
                                "(docs/scenarios.md): 200000 s at comm_step = 0.01 s are 20,000,000"),
    ('duration = 1\ncomm_step = 0.0001\n', ["--duration", "2000"],
     "--duration 2000.0: expected at most 10,000,000 communication steps a run (docs/scenarios.md): 2000 s at "
     "comm_step = 0.0001 s are 20,000,000"),
    ('duration = 1\n', ["--duration", "40000"],
     "--duration 40000: expected at most 4 GiB of recorded signals a run (docs/scenarios.md): 4,000,000 steps of "
     "158 signals are 4.7 GiB; at most 33979.2 s at comm_step = 0.01 s"),
])
def test_a_run_beyond_the_budget_is_refused_before_anything_is_written(tmp_path, capsys, doc, argv, expected):
    sc = tmp_path / "big.toml"
    sc.write_text(f'name = "big"\n{doc}')
    out = tmp_path / "o"
    assert cli(["run", str(sc), "--out", str(out), "--quiet"] + argv) == 2
    assert one_line(capsys, "robofish run:").startswith("robofish run: " + expected.format(sc=sc))
    assert not out.exists()


def test_a_sweep_and_the_env_refuse_a_step_beyond_the_budget(tmp_path, capsys):
    sw = tmp_path / "steps.toml"
    sw.write_text(f'name = "steps"\nscenario = "{CALM}"\n[[axis]]\nkey = "comm_step"\nvalues = [0.01, 1e-9]\n')
    assert cli(["sweep", str(sw), "--out", str(tmp_path / "o"), "--workers", "1", "--quiet"]) == 2
    line = one_line(capsys, "robofish sweep:")
    assert "comm_step = 1e-09: expected a step >= 0.0001 s" in line and "point 1" in line, line
    assert not (tmp_path / "o").exists()
    from robofish_cosim.envs import PikeNCPGEnv
    with pytest.raises(ValueError, match=r"comm_step = 1e-09: expected a step >= 0.0001 s"):
        PikeNCPGEnv(comm_step=1e-9)


def _fmu_with(tmp_path, name: str, extra) -> "Path":
    """A copy of the built Pike FMU with one more archive entry: (ZipInfo or name, data)."""
    dst = tmp_path / name
    with zipfile.ZipFile(fmu_path("Pike")) as src, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
        for item in src.infolist():
            out.writestr(item, src.read(item))
        out.writestr(*extra)
    return dst


def _symlink_entry():
    info = zipfile.ZipInfo("resources/passwd")
    info.external_attr = (0o120777 << 16)  # S_IFLNK: a symbolic link to /etc/passwd
    return info, "/etc/passwd"


@pytest.mark.parametrize("entry, expected", [
    (("/tmp/robofish_absolute_entry.txt", "x"), "entry '/tmp/robofish_absolute_entry.txt' is an absolute path"),
    (("resources/../../escaped.txt", "x"), "entry 'resources/../../escaped.txt' leads out of the FMU's folder"),
    (("resources\\win.txt", "x"), "entry 'resources\\\\win.txt' has a backslash"),
    (_symlink_entry(), "entry 'resources/passwd' is a symbolic link"),
])
def test_an_fmu_archive_with_an_unsafe_entry_is_one_line(tmp_path, capsys, entry, expected):
    fmu = _fmu_with(tmp_path, "unsafe.fmu", entry)
    sc = tmp_path / "unsafe.toml"
    sc.write_text(f'name = "unsafe"\nduration = 1\n[fmus]\npike = "{fmu.name}"\n')
    assert cli(["run", str(sc), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    line = one_line(capsys, "robofish run:")
    assert f"{fmu}: {expected}" in line, line
    assert not (tmp_path / "o").exists() and not (tmp_path.parent / "escaped.txt").exists()
    from robofish_cosim.cosim.fmu import FMU
    from robofish_cosim.cosim.fmu_archive import extract_fmu
    from robofish_cosim.cosim.fmu_errors import FMUError
    with pytest.raises(FMUError, match=re.escape(expected)):
        FMU(fmu)
    with pytest.raises(FMUError):
        extract_fmu(fmu, tmp_path / "x")
    assert not os.path.exists("/tmp/robofish_absolute_entry.txt")


def test_a_zip_bomb_is_refused_from_its_central_directory(tmp_path, capsys, monkeypatch):
    """An entry that inflates beyond the budget: refused before any byte of it is inflated
    (the budget lowered to 4 MiB here, so that the bomb is small)."""
    from robofish_cosim.cosim import fmu_archive as fmu_mod
    monkeypatch.setattr(fmu_mod, "MAX_FMU_BYTES", 4 * 1024 ** 2)
    bomb = _fmu_with(tmp_path, "bomb.fmu", ("resources/zeros.bin", bytes(8 * 1024 ** 2)))
    assert bomb.stat().st_size < 400_000  # 8 MiB of zeros in a few kB
    sc = tmp_path / "bomb.toml"
    sc.write_text(f'name = "bomb"\nduration = 1\n[fmus]\npike = "{bomb.name}"\n')
    assert cli(["run", str(sc), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    line = one_line(capsys, "robofish run:")
    assert f"{bomb}: " in line and "MiB once extracted: expected at most 4 MiB" in line, line
    with pytest.raises(fmu_mod.FMUError, match="expected at most 4 MiB"):
        fmu_mod.extract_fmu(bomb, tmp_path / "x")
    assert not (tmp_path / "x").exists()
    monkeypatch.setattr(fmu_mod, "MAX_FMU_ENTRIES", 10)
    assert "entries in the archive: expected at most 10" in fmu_mod.archive_problem(zipfile.ZipFile(bomb))
    monkeypatch.setattr(fmu_mod, "MAX_FMU_ENTRIES", 10_000)
    monkeypatch.setattr(fmu_mod, "MAX_DESCRIPTION_BYTES", 1000)
    assert fmu_mod.archive_problem(zipfile.ZipFile(fmu_path("Pike"))).startswith("modelDescription.xml of ")


def test_extraction_counts_what_it_writes(tmp_path, monkeypatch):
    """A central directory that understates the sizes passes the check; the extractor's own
    count still stops it at the budget, as zipfile stops a member at its declared size."""
    from robofish_cosim.cosim import fmu_archive as fmu_mod
    fmu = _fmu_with(tmp_path, "big.fmu", ("resources/zeros.bin", bytes(3 * 1024 ** 2)))
    monkeypatch.setattr(fmu_mod, "archive_problem", lambda z: None)  # as if the directory lied
    monkeypatch.setattr(fmu_mod, "MAX_FMU_BYTES", 2 * 1024 ** 2)
    with pytest.raises(fmu_mod.FMUError, match=r"more than 2 MiB once extracted"):
        fmu_mod.extract_fmu(fmu, tmp_path / "x")
    assert sum(p.stat().st_size for p in (tmp_path / "x").rglob("*") if p.is_file()) <= 2 * 1024 ** 2
