"""`make demo` / `make test` say each set-up step and its time (tools/step.sh): no silent minutes."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
STEP = ROOT / "tools" / "step.sh"
#: the targets whose recipes set up the machine and the checkout before a demo or the tests run
SETUP_TARGETS = ("$(STAMP)", "win64-gcc", "wine", "firmware-tools", "fmus")


def test_a_step_is_said_before_and_timed_after():
    r = subprocess.run(["bash", str(STEP), "say hello", "echo", "hello"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0
    assert r.stdout.splitlines()[0] == "==> say hello ..."
    assert r.stdout.splitlines()[1] == "hello"
    assert re.fullmatch(r"==> say hello: done in \d+ s", r.stdout.splitlines()[2])


def test_a_failing_step_says_so_and_keeps_its_status():
    r = subprocess.run(["bash", str(STEP), "fail", "bash", "-c", "exit 3"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 3
    assert re.fullmatch(r"==> fail: failed after \d+ s, exit status 3", r.stderr.strip())


def _recipes(makefile: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    target = None
    for line in makefile.replace("\\\n", " ").splitlines():  # a recipe line continued with \ is one command
        if line.startswith("\t") and target is not None:
            out[target].append(line.strip())
        elif re.match(r"^[^\s#=][^=]*:(?!=)", line):
            target = line.split(":", 1)[0].strip()
            out[target] = []
        elif not line.startswith("\t"):
            target = None if not line.strip() or line.startswith("#") else target
    return out


def test_every_set_up_command_of_the_makefile_goes_through_a_step():
    recipes = _recipes((ROOT / "Makefile").read_text())
    for target in SETUP_TARGETS:
        assert recipes.get(target), f"Makefile: no recipe for {target}"
        for cmd in recipes[target]:
            if cmd.lstrip("@").startswith("touch "):
                continue  # the stamp: instant
            assert "$(STEP)" in cmd, f"Makefile, {target}: {cmd!r} runs without saying so (expected $(STEP) ...)"


@pytest.mark.skipif(shutil.which("make") is None, reason="no make on this machine")
def test_make_prints_the_steps_of_a_set_up():
    """`make -n fmus` with the stamp up to date: the FMU builds, each through tools/step.sh."""
    r = subprocess.run(["make", "-n", "fmus", "ROBOFISH_WIN64=0"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    builds = [ln for ln in r.stdout.splitlines() if "robofish build" in ln]
    assert builds and all(ln.startswith("bash tools/step.sh '") for ln in builds)
