"""Short runs cost what they compute (issue 24 item 3): `robofish run --no-plots` draws no
plots (and the default still draws both); a run with `summary_file=False` writes no
summary.json yet returns the same summary; a sweep point whose run folder is not kept writes
nothing into its worker's scratch folder, which the worker holds once for all its points; a serial
sweep builds one system for its memory check and its points; the run plots' quick PNGs hold the
pixels savefig draws; the env ids are registered whenever gymnasium is imported."""
from __future__ import annotations

import json
import os

from robofish_cosim.cli import main
from robofish_cosim.experiments.batch.sweep import ScratchFolder, run_sweep
from robofish_cosim.experiments.batch.sweep_file import parse_sweep
from robofish_cosim.experiments.execution.executor import Executor
from robofish_cosim.experiments.single_run.run import run_scenario
from robofish_cosim.outputs import holder
from robofish_cosim.paths import SCENARIO_DIR

CALM = SCENARIO_DIR / "calm.toml"
PLOTS = {"trajectory.png", "signals.png"}


def _pngs(folder) -> set[str]:
    return {p.name for p in folder.iterdir() if p.suffix == ".png"}


def test_run_draws_its_plots_unless_told_not_to(tmp_path, capsys):
    assert main(["run", str(CALM), "--duration", "0.5", "--out", str(tmp_path / "plotted"), "--quiet"]) == 0
    assert main(["run", str(CALM), "--duration", "0.5", "--out", str(tmp_path / "bare"), "--quiet", "--no-plots"]) == 0
    plotted = json.loads((tmp_path / "plotted" / "summary.json").read_text())
    bare = json.loads((tmp_path / "bare" / "summary.json").read_text())
    assert _pngs(tmp_path / "plotted") == PLOTS and PLOTS <= set(plotted["files"])
    assert all((tmp_path / "plotted" / f).stat().st_size > 1000 for f in PLOTS)
    assert _pngs(tmp_path / "bare") == set() and bare["files"] == ["trace.mcap"] and bare["status"] == "complete"
    assert bare["phases"] == plotted["phases"]  # the same run, only not drawn
    out = capsys.readouterr().out
    assert "signals.png" in out and out.count("wrote") == 4 + 2  # (summary, trace, 2 plots) and (summary, trace)


def test_a_run_without_its_summary_file_returns_the_same_summary(tmp_path):
    kept = run_scenario(CALM, tmp_path / "kept", duration=0.5, trace=False, plots=False)
    bare = run_scenario(CALM, tmp_path / "bare", duration=0.5, trace=False, plots=False, summary_file=False)
    assert not (tmp_path / "bare" / "summary.json").exists() and bare.files == []
    assert kept.files == [tmp_path / "kept" / "summary.json"]
    on_disk = json.loads((tmp_path / "kept" / "summary.json").read_text())
    timing = {"wall_time", "started"}
    strip = lambda s: {k: v for k, v in s.items() if k not in timing}  # noqa: E731
    assert strip(json.loads(json.dumps(bare.summary))) == strip(on_disk) and bare.status == "complete"


def test_a_worker_holds_its_scratch_folder_for_all_its_points():
    scratch = ScratchFolder()
    try:
        assert holder(scratch.path) == os.getpid()
        for _ in range(2):  # a run in a folder this process holds: nothing moved to previous/
            run_scenario(CALM, scratch.path, duration=0.2, trace=False, plots=False, summary_file=False)
        assert not (scratch.path / "previous").exists() and not (scratch.path / ".robofish.reserve").exists()
    finally:
        scratch.close()
    assert not scratch.path.exists() and holder(scratch.path) is None


def test_sweep_points_without_a_kept_folder_still_record_their_summaries(tmp_path):
    sweep = {"name": "short", "scenario": str(CALM), "method": "grid", "set": {"duration": 0.3},
             "axis": [{"key": "cpg.frequency", "values": [0.8, 1.2]}]}
    state = run_sweep(parse_sweep(sweep, "test"), tmp_path / "s", Executor.serial(), plots=False)
    assert state["complete"] == 2
    recs = [json.loads(line) for line in (tmp_path / "s" / "points.jsonl").read_text().splitlines()]
    assert [r["summary"]["status"] for r in recs] == ["complete"] * 2
    assert recs[0]["summary"]["phases"][0] != recs[1]["summary"]["phases"][0]  # each point its own summary
    assert not (tmp_path / "s" / "points").exists()


def test_a_serial_sweep_builds_one_system_for_its_check_and_its_points(tmp_path, monkeypatch):
    """The memory check's system is the one the serial sweep's points run on: one build."""
    from robofish_cosim.cosim import fish
    from robofish_cosim.experiments.execution.worker_process import close_worker_resources
    built = []
    real = fish.PikeSystem.__init__

    def counting(self, *a, **k):
        built.append(1)
        real(self, *a, **k)
    close_worker_resources(0.0)
    monkeypatch.setattr(fish.PikeSystem, "__init__", counting)
    sweep = {"name": "one", "scenario": str(CALM), "method": "grid", "set": {"duration": 0.3},
             "axis": [{"key": "cpg.frequency", "values": [0.8, 1.2]}]}
    try:
        state = run_sweep(parse_sweep(sweep, "test"), tmp_path / "s", Executor.serial(), plots=False)
    finally:
        close_worker_resources(0.0)
    assert state["complete"] == 2 and len(built) == 1


def test_quick_png_holds_the_pixels_savefig_draws(tmp_path):
    """outputs.quick_png: an opaque figure as RGB, a transparent one as RGBA, each pixel as
    savefig's PNG has it."""
    import numpy as np
    from PIL import Image
    from robofish_cosim.figures import pyplot
    from robofish_cosim.outputs import quick_png
    plt = pyplot()
    for transparent in (False, True):
        fig, ax = plt.subplots(figsize=(3.3, 2.1))
        ax.plot([0, 1, 2], [0, 1, 0.5], label="a line")
        ax.legend()
        ax.set_title("a title", y=1.0)
        if transparent:
            fig.patch.set_alpha(0.0)
        fig.savefig(tmp_path / "savefig.png", dpi=97)
        quick_png(fig, tmp_path / "quick.png", 97)
        plt.close(fig)
        with Image.open(tmp_path / "savefig.png") as a, Image.open(tmp_path / "quick.png") as b:
            assert b.mode == ("RGBA" if transparent else "RGB") and a.size == b.size
            assert np.array_equal(np.asarray(a.convert("RGBA")), np.asarray(b.convert("RGBA")))


def test_the_env_ids_are_registered_whenever_gymnasium_comes(tmp_path):
    """`import robofish_cosim` imports no gymnasium (a `robofish run` does not need it), and the
    env ids are there once gymnasium is imported: after the package, before it, or through
    the env package (which imports gymnasium while it is itself being imported)."""
    import subprocess
    import sys
    from robofish_cosim.paths import ROOT
    check = ("import gymnasium as g, sys; assert 'RoboFish/PikeNCPG-bounded-v0' in g.registry; "
             "assert not [f for f in sys.meta_path if type(f).__name__ == '_AfterImport']")
    for first in ("import sys, robofish_cosim; assert 'gymnasium' not in sys.modules",
                  "import sys, robofish_cosim.cli; assert 'gymnasium' not in sys.modules",
                  "import gymnasium, robofish_cosim", "import robofish_cosim.envs",
                  "import robofish_cosim.envs.vector"):
        res = subprocess.run([sys.executable, "-c", f"{first}; {check}"], cwd=ROOT, capture_output=True, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert res.returncode == 0, (first, res.stderr)
