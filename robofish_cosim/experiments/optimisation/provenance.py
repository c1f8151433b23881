"""Which code a stored result came from: the git commit and a fingerprint of the sources
an optimum depends on (the FMUs' C, variables and build, the agents, the co-simulation
master, system descriptions, configurations and servo presets, the scenario loader, the env
and the task it optimises, the optimisation and results code).

studies/results.py writes both into every section's run line of docs/results.md, and the
shipped agent's `provenance.json`; tests/test_results_provenance.py fails when the tree's
fingerprint is no longer the one they were produced from, i.e. when they must be
retrained.  The fingerprint hashes file contents (not modification times or the commit),
so a regenerated result committed with the change it follows is current.
"""
from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

from ...paths import ROOT

#: What an optimum depends on, relative to the source checkout: folders (every file in
#: them, recursively) and single files.
FINGERPRINT_SOURCES = ("fmu_src", "fmu_build", "agents", "robofish_cosim/cosim", "robofish_cosim/scenario",
                       "robofish_cosim/envs", "robofish_cosim/task", "robofish_cosim/experiments/optimisation")
#: What inside them it does not: trained agents are results; the FMI 3.0 twins' wrapper
#: and model description (the results run the FMI 2.0 FMUs) and the new-fmu scaffold
#: build nothing a result is computed with; nor does the IMU model (fmu_src/imu: the
#: firmware's sensors, in no system a result is computed on).
FINGERPRINT_EXCLUDED = ("agents/trained", "fmu_src/common/fmi3_wrapper.c", "fmu_build/model_xml3.py",
                        "fmu_build/scaffold.py", "fmu_build/template", "fmu_src/imu")
FINGERPRINT_LENGTH = 16


def _source_files(root: Path) -> list[Path]:
    files = []
    for name in FINGERPRINT_SOURCES:
        p = root / name
        found = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        for q in found:
            rel = q.relative_to(root).as_posix()
            if "__pycache__" in q.parts or q.suffix == ".pyc":
                continue
            if any(rel == ex or rel.startswith(ex + "/") for ex in FINGERPRINT_EXCLUDED):
                continue
            files.append(q)
    return files


def source_fingerprint(root: Path = ROOT) -> str:
    """A hex digest of the paths and contents of `FINGERPRINT_SOURCES` under `root`."""
    h = hashlib.sha256()
    for q in _source_files(root):
        h.update(q.relative_to(root).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(q.read_bytes()).digest())
    return h.hexdigest()[:FINGERPRINT_LENGTH]


def git_commit(root: Path = ROOT) -> str:
    """The checkout's commit (short), with '+changes' when the fingerprinted sources differ
    from it; 'unknown' outside a git checkout."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short=10", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=30, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", *FINGERPRINT_SOURCES,
                                *(f":!{ex}" for ex in FINGERPRINT_EXCLUDED)], cwd=root,
                               capture_output=True, text=True, timeout=30, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+changes" if dirty else "")


def provenance_text(root: Path = ROOT) -> str:
    """'commit C, source fingerprint F (of ...)', as the run lines of docs/results.md say it."""
    return f"commit {git_commit(root)}, source fingerprint {source_fingerprint(root)}"
