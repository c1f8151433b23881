"""Nothing leaks: FMU states, instances and extracted folders are freed on every path
(closed, never closed, failed half-way), and make/reset/step/close cycles of the env do
not grow the process."""
from __future__ import annotations

import gc
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

import robofish_cosim  # noqa: F401  (registers the env)
from fmu_files import private_tempdir
from robofish_cosim.envs import PikeNCPGEnv
from robofish_cosim.cosim.fmu import FMU
from robofish_cosim.cosim.fmu_errors import FMUError
from robofish_cosim.cosim.plan import MasterError
from robofish_cosim.paths import fmu_path
from robofish_cosim.cosim.fish import PikeSystem

ROOT = Path(__file__).resolve().parent.parent
TINY = dict(settle_periods=0.0, warmup_periods=0.5, measure_periods=0.1)


@pytest.fixture
def folders(monkeypatch, tmp_path):
    return private_tempdir(monkeypatch, tmp_path)


def _python(script: str, tmpdir: Path) -> str:
    """Run `script` in a fresh interpreter with TMPDIR = `tmpdir`; its stdout."""
    env = dict(os.environ, TMPDIR=str(tmpdir), PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


# ---------------------------------------------------------------------- FMU states

def test_env_close_frees_every_fmu_state(folders):
    e = PikeNCPGEnv(**TINY)
    e.reset(seed=0)
    for a in (6, 6, 14):
        e.step(a)
    fmus = list(e.system.master.fmus)
    assert all(f.live_states > 0 for f in fmus)  # the initial and the best snapshot
    e.close()
    assert all(f.closed and f.live_states == 0 for f in fmus)
    assert folders.count() == 0


def test_a_snapshot_dropped_without_free_frees_its_states():
    with PikeSystem() as fish:
        fmus = fish.master.fmus
        snap = fish.snapshot()
        assert [f.live_states for f in fmus] == [1, 1]
        del snap
        gc.collect()
        assert [f.live_states for f in fmus] == [0, 0]
        kept = fish.snapshot()
        kept.free()
        kept.free()  # twice is harmless
        assert [f.live_states for f in fmus] == [0, 0] and kept.freed


def test_closing_frees_the_states_of_snapshots_still_held():
    fish = PikeSystem()
    snaps = [fish.snapshot() for _ in range(3)]
    fmus = fish.master.fmus
    assert [f.live_states for f in fmus] == [3, 3]
    fish.close()
    assert [f.live_states for f in fmus] == [0, 0]
    for s in snaps:
        s.free()  # after the close: nothing left to free, no crash


def test_make_reset_step_close_cycles_do_not_grow_memory(tmp_path):
    """Before the fix every cycle left its FMU states behind, and they kept the heap
    from shrinking: RSS grew by about 8 kB a cycle, for good (2 MB over these 250
    cycles).  Now it is flat after the warm-up; the bound leaves room for noise.  In a
    fresh interpreter, so that what other tests did to this one does not count.

    pathlib interns path components, so every extracted folder's random name passes
    through the interpreter's table of interned strings; the first time that churn makes
    the table resize, it doubles (+1 MB, once).  The warm-up churns it to its steady
    size first, so that this one-off step does not land inside the measurement.  And
    fmpy's ctypes library objects are reference cycles, freed by the cyclic collector on
    its own schedule: RSS rises by about 0.8 MB over the first 200 cycles and stays
    there (that garbage is bounded); the warm-up covers that too."""
    script = textwrap.dedent(f"""
        import gc
        import sys
        import gymnasium as gym
        import robofish_cosim
        from robofish_cosim.envs import ENV_ID

        def rss_kb():
            with open("/proc/self/status") as f:
                return next(int(l.split()[1]) for l in f if l.startswith("VmRSS:"))

        def cycle():
            e = gym.make(ENV_ID, **{TINY!r})
            e.reset(seed=0)
            e.step(6)
            e.close()

        for _ in range(200):  # warm-up: imports, caches, the collector's schedule
            cycle()
        for i in range(200_000):  # and the interned-string table at its steady size
            sys.intern("churn-%d" % i)
        gc.collect()
        before = rss_kb()
        for _ in range(250):
            cycle()
        print(rss_kb() - before)
    """)
    # extracting and removing 900 folders: on tmpfs if there is one (ten times faster than disk)
    shm = Path("/dev/shm")
    where = Path(tempfile.mkdtemp(dir=shm)) if shm.is_dir() and os.access(shm, os.W_OK) else tmp_path
    try:
        out = _python(script, where)
    finally:
        if where != tmp_path:
            shutil.rmtree(where, ignore_errors=True)
    growth = int(out.strip().splitlines()[-1])
    assert growth < 512, f"RSS grew by {growth} kB over 250 make/reset/step/close cycles"


# ---------------------------------------------------------------------- extracted folders

def test_an_fmu_never_closed_is_cleaned_up_when_collected(folders):
    f = FMU(fmu_path("NCPG"))
    f.get_state()  # a state never freed
    d = f.unzip_dir
    assert os.path.isdir(d)
    del f
    gc.collect()
    assert not os.path.exists(d) and folders.count() == 0


def test_a_pike_system_never_closed_is_cleaned_up_when_collected(folders):
    fish = PikeSystem()
    fish.snapshot()
    fish.add_hook(lambda s: None)  # a reference cycle through the master's hooks
    assert folders.count() == 2
    del fish
    gc.collect()
    assert folders.count() == 0


@pytest.mark.parametrize("kwargs, exc", [
    (dict(pike_parameters={"rho": -1.0}), FMUError),            # refused at initialization
    (dict(ncpg_parameters={"dt": 0.0}), MasterError),            # refused by the master
    (dict(pike_fmu="NCPG"), FMUError),                          # the wrong model for its role
    (dict(pike_fmu="missing.fmu"), FileNotFoundError),          # the second FMU fails
])
def test_a_pike_system_that_fails_half_way_leaves_no_folder(kwargs, exc, folders):
    kwargs = {k: (fmu_path(v) if v == "NCPG" else v) for k, v in kwargs.items()}
    with pytest.raises(exc):
        PikeSystem(**kwargs)
    assert folders.count() == 0, folders.names()


def test_objects_never_closed_leave_no_folders_after_the_process_exits(tmp_path):
    """An env, a PikeSystem and an FMU that nobody closes, still referenced when the
    interpreter exits: their extracted folders are gone afterwards."""
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    script = textwrap.dedent(f"""
        import json, os, sys
        import gymnasium as gym
        import robofish_cosim
        from robofish_cosim.envs import ENV_ID
        from robofish_cosim.cosim.fmu import FMU
        from robofish_cosim.paths import fmu_path
        from robofish_cosim.cosim.fish import PikeSystem
        env = gym.make(ENV_ID, **{TINY!r})
        env.reset(seed=0)
        env.step(6)
        fish = PikeSystem()
        fish.snapshot()
        fmu = FMU(fmu_path("Pike"))
        fmu.get_state()
        print(json.dumps(sorted(os.listdir({str(tmp)!r}))))
    """)
    out = _python(script, tmp)
    during = [n for n in json.loads(out.strip().splitlines()[-1]) if n.startswith("tmp")]
    assert len(during) == 5  # 2 (env) + 2 (system) + 1 (FMU) extracted while running
    left = [n for n in os.listdir(tmp) if n.startswith("tmp")]
    assert left == [], left


def test_a_closed_fmu_refuses_calls_instead_of_crashing():
    f = FMU(fmu_path("NCPG"))
    f.close()
    for call in (lambda: f.initialize(), lambda: f.do_step(0.01), lambda: f.get(["theta[1]"]), f.get_state):
        with pytest.raises(FMUError, match="the FMU is closed"):
            call()


def test_a_forked_child_leaves_its_parents_fmu_alone():
    with FMU(fmu_path("NCPG")) as f:
        f.initialize()
        pid = os.fork()
        if pid == 0:  # the child: closing (or its exit handlers) must not touch the parent's folder
            f.close()
            os._exit(0)
        os.waitpid(pid, 0)
        assert os.path.isdir(f.unzip_dir)
        f.do_step(0.01)


def test_an_env_whose_warm_up_fails_leaves_no_folder(folders):
    from robofish_cosim.scenario.disturbances import Disturbances, Envelope, UniformCurrent
    from robofish_cosim.scenario import parse_scenario
    sc = parse_scenario({"name": "w", "duration": 5.0})
    sc.disturbances = Disturbances([UniformCurrent(Envelope(0.1), velocity=(-50.0, 0.0))])  # unvalidated
    e = PikeNCPGEnv(**TINY, scenario=sc)
    with pytest.raises(FMUError, match="current_x"):  # the pike refuses it 0.1 s into the warm-up
        e.reset(seed=0)
    assert e.system is None and folders.count() == 0
    e.close()
