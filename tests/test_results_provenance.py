"""Stored results come from today's code: docs/results.md's sections and the shipped agent
record the source fingerprint of the code that trained them (experiments/optimisation/provenance.py),
and it must be the tree's.  When this fails, retrain: studies/results.py (README, "Results")."""
from __future__ import annotations

import json
import os
import re
import shutil

import pytest

from robofish_cosim.experiments.optimisation.provenance import FINGERPRINT_SOURCES, source_fingerprint
from robofish_cosim.paths import ROOT

RESULTS = ROOT / "docs" / "results.md"
SHIPPED = ROOT / "agents" / "trained" / "seed0"
RETRAIN = ("retrain: .venv/bin/python -m studies.results --workers 2 (docs/results.md says how long it "
           "takes); re-measuring old optima does not make them today's")


@pytest.fixture
def tree(tmp_path):
    """A copy of the fingerprinted sources, small enough to edit."""
    for name in FINGERPRINT_SOURCES:
        src = ROOT / name
        if src.is_file():
            (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, tmp_path / name)
        else:
            shutil.copytree(src, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_the_fingerprint_follows_contents_not_times(tree):
    before = source_fingerprint(tree)
    model = tree / "fmu_src" / "servo" / "model.c"
    st = model.stat()
    os.utime(model, (st.st_atime + 100, st.st_mtime + 100))
    assert source_fingerprint(tree) == before, "a touched file is the same source"
    model.write_text(model.read_text() + "\n/* changed */\n")
    assert source_fingerprint(tree) != before, "a changed model must change the fingerprint"


def test_the_fmi3_twins_and_the_scaffold_build_no_result(tree):
    """The results run the FMI 2.0 FMUs: the FMI 3.0 wrapper, its model description and the
    new-fmu template do not move the fingerprint; the FMI 2.0 wrapper and the kernel do."""
    before = source_fingerprint(tree)
    for name in ("fmu_src/common/fmi3_wrapper.c", "fmu_build/model_xml3.py", "fmu_build/scaffold.py",
                 "fmu_build/template/model.c"):
        (tree / name).write_text((tree / name).read_text() + "\n/* changed */\n")
    assert source_fingerprint(tree) == before
    for name in ("fmu_src/common/fmi2_wrapper.c", "robofish_cosim/cosim/native/stepping_kernel.c"):
        (tree / name).write_text((tree / name).read_text() + "\n/* changed */\n")
        assert source_fingerprint(tree) != before, name
        before = source_fingerprint(tree)


def test_trained_agents_are_results_not_sources(tree):
    before = source_fingerprint(tree)
    (tree / "agents" / "trained" / "seed0" / "agent.pt").write_bytes(b"another agent")
    assert source_fingerprint(tree) == before
    (tree / "agents" / "dqn.py").write_text((tree / "agents" / "dqn.py").read_text() + "\n# changed\n")
    assert source_fingerprint(tree) != before


def test_results_md_comes_from_the_current_code():
    current = source_fingerprint()
    sections = re.findall(r"^## Configuration `([^`]+)`\n(.*?)(?=^## |\Z)", RESULTS.read_text(), re.S | re.M)
    assert sections, f"{RESULTS}: no configuration sections"
    for name, body in sections:
        found = re.search(r"source fingerprint ([0-9a-f]+)", body)
        assert found, f"{RESULTS}, configuration {name}: its run line records no source fingerprint; {RETRAIN}"
        assert found.group(1) == current, (f"{RESULTS}, configuration {name}: trained on sources {found.group(1)}, "
                                           f"the tree's are {current}; {RETRAIN}")


def test_the_shipped_agent_comes_from_the_current_code():
    provenance = json.loads((SHIPPED / "provenance.json").read_text())
    assert provenance["source_fingerprint"] == source_fingerprint(), f"{SHIPPED}: {RETRAIN}"
    assert provenance["configuration"] == "paper" and provenance["seed"] == 0
    for name in ("agent.pt", "best_params.json", "training.csv"):
        assert (SHIPPED / name).is_file()


def test_every_shipped_agent_comes_from_the_current_code():
    """agents/trained/seed1 (the IMU adaptation's second agent, `robofish train --configuration
    paper --seeds 1`) and any other shipped agent: trained on today's fingerprint, by its seed."""
    shipped = sorted((ROOT / "agents" / "trained").glob("seed*/provenance.json"))
    assert len(shipped) >= 2
    for path in shipped:
        provenance = json.loads(path.read_text())
        assert provenance["source_fingerprint"] == source_fingerprint(), f"{path}: retrain it ({provenance['run']})"
        assert path.parent.name == f"seed{provenance['seed']}" and (path.parent / "agent.pt").is_file()


def test_a_run_written_elsewhere_never_replaces_the_shipped_agent(tmp_path):
    """Only a run that writes docs/results.md ships its agent by default; --agent-out ships
    it where asked, with its provenance."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("docs_results", ROOT / "studies" / "results.py")
    results = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(results)
    shipped = (SHIPPED / "agent.pt").read_bytes()
    tiny = ["--config", "paper", "--seeds", "1", "--episodes", "1", "--episode-steps", "3", "--method", "dqn",
            "--csv", str(tmp_path / "r.csv"), "--figure", str(tmp_path / "r.png")]
    assert results.main(tiny + ["--out", str(tmp_path / "r.md")]) == 0
    assert (SHIPPED / "agent.pt").read_bytes() == shipped
    assert results.main(tiny + ["--out", str(tmp_path / "s.md"), "--agent-out", str(tmp_path / "agent")]) == 0
    assert (SHIPPED / "agent.pt").read_bytes() == shipped
    provenance = json.loads((tmp_path / "agent" / "provenance.json").read_text())
    assert provenance["source_fingerprint"] == source_fingerprint() and (tmp_path / "agent" / "agent.pt").is_file()
