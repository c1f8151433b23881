"""Env throughput and the wall time of the DQN protocol, before and after, side by side.

    .venv/bin/python bench/env.py [--before DIR] [--repeat 3] [--steps 300] [--episodes 60]

Each figure is measured in a fresh subprocess, the runners taking turns `--repeat` times
(the best of each kept), so that a busy moment of this shared machine hits all alike:

1. a single env's steps per second under random actions (`gymnasium.make(id)`; each
   step: 2 settle + 1 measured period at the default 10 ms step), in the paper's
   configuration (`RoboFish/PikeNCPG-paper-v0`) and the default one
   (`RoboFish/PikeNCPG-bounded-v0`: servos, the robot's protocol);
2. 8 envs: `gymnasium.vector.SyncVectorEnv` over 8 single envs, and the batched
   `PikeNCPGVectorEnv` (envs/vector.py) on 1 thread and on 2; env steps per second;
3. `agents.dqn.train` for `--episodes` episodes x 30 actions (as `robofish train` runs it)
   in both configurations: wall time.

`--before DIR`: a checkout of the code before (e.g. `git worktree add DIR 192b229`),
run with this checkout's virtual environment and FMUs (PYTHONPATH=DIR); its figures are
the "before" column (the batched env did not exist).  "after": this checkout; "after,
Python loop": this checkout with the compiled kernel off ($ROBOFISH_KERNEL=python).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAPER, BOUNDED = "RoboFish/PikeNCPG-paper-v0", "RoboFish/PikeNCPG-bounded-v0"


def measure(kind: str, env_id: str, steps: int, episodes: int) -> float:
    """One figure, in this process: env steps per second, or the protocol's wall time (s)."""
    import numpy as np
    import gymnasium as gym
    import robofish_cosim  # noqa: F401  (registers the ids)
    rng = np.random.default_rng(0)
    if kind == "single":
        env = gym.make(env_id)
        env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(int(rng.integers(15)))
            if term or trunc:
                env.reset()
        dt = time.perf_counter() - t0
        env.close()
        return steps / dt
    if kind.startswith("sync") or kind.startswith("batched"):
        n = 8
        if kind == "sync":
            vec = gym.vector.SyncVectorEnv([lambda: gym.make(env_id) for _ in range(n)])
        else:
            from robofish_cosim.envs.vector import PikeNCPGVectorEnv
            kwargs = {} if env_id == PAPER else {"configuration": "bounded"}
            vec = PikeNCPGVectorEnv(n, threads=int(kind.split("-")[1]), **kwargs)
        vec.reset(seed=0)
        rounds = max(1, steps // n)
        t0 = time.perf_counter()
        for _ in range(rounds):
            vec.step(rng.integers(15, size=n))
        dt = time.perf_counter() - t0
        vec.close()
        return rounds * n / dt
    if kind == "protocol":
        import tempfile
        from agents.dqn import DQNConfig, make_env_fn, train
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            train(make_env_fn(env_id), DQNConfig(episodes=episodes, seed=0, progress=False), out)
            return time.perf_counter() - t0
    raise ValueError(kind)


def run_in(checkout: Path, kernel: str | None, kind: str, env_id: str, steps: int, episodes: int) -> float:
    env = dict(os.environ, PYTHONPATH=str(checkout), ROBOFISH_FMU_DIR=str(ROOT / "fmus"))
    if kernel:
        env["ROBOFISH_KERNEL"] = kernel
    code = (f"import sys, json; sys.path.insert(0, {str(checkout)!r}); sys.path.insert(0, {str(ROOT / 'bench')!r}); "
            f"from env import measure; print(json.dumps(measure({kind!r}, {env_id!r}, {steps}, {episodes})))")
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=checkout, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{checkout} ({kind}, {env_id}) failed:\n{r.stderr[-2000:]}")
    return float(json.loads(r.stdout.strip().splitlines()[-1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", type=Path, default=None, help="a checkout of the code before")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--steps", type=int, default=300, help="env steps per throughput figure")
    ap.add_argument("--episodes", type=int, default=60, help="DQN protocol episodes")
    ap.add_argument("--skip-protocol", action="store_true")
    a = ap.parse_args(argv)
    runners = [("after", ROOT, None), ("after, Python loop", ROOT, "python")]
    if a.before is not None:
        runners.insert(0, ("before", a.before.resolve(), None))
    rows = [(f"single env, {cfg}", "single", eid, True) for cfg, eid in (("paper", PAPER), ("default", BOUNDED))]
    rows += [(f"8 envs, {vec}, {cfg}", kind, eid, kind == "sync")
             for cfg, eid in (("paper", PAPER), ("default", BOUNDED))
             for vec, kind in (("SyncVectorEnv", "sync"), ("batched, 1 thread", "batched-1"),
                               ("batched, 2 threads", "batched-2"))]
    if not a.skip_protocol:
        rows += [(f"DQN protocol ({a.episodes} episodes), {cfg}", "protocol", eid, True)
                 for cfg, eid in (("paper", PAPER), ("default", BOUNDED))]
    best: dict[tuple[str, str], float] = {}
    for _ in range(a.repeat):
        for label, kind, eid, everywhere in rows:
            for name, checkout, kernel in runners:
                if not everywhere and name == "before":
                    continue
                v = run_in(checkout, kernel, kind, eid, a.steps, a.episodes)
                better = min if kind == "protocol" else max
                best[label, name] = better(best.get((label, name), v), v)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, Python "
          f"{platform.python_version()}; best of {a.repeat}; load average before the run "
          f"{os.getloadavg()[0]:.2f}")
    names = [n for n, _, _ in runners]
    print("\n| figure | " + " | ".join(names) + (" | after / before |" if a.before else " |"))
    print("|---|" + "---:|" * (len(names) + (1 if a.before else 0)))
    for label, kind, _, _ in rows:
        unit = "s" if kind == "protocol" else "steps/s"
        cells = [f"{best[label, n]:.1f} {unit}" if (label, n) in best else "-" for n in names]
        ratio = ""
        if a.before:
            ref = best.get((label, "before")) or best.get((label.replace("batched, 1 thread", "SyncVectorEnv")
                                                           .replace("batched, 2 threads", "SyncVectorEnv"), "before"))
            if ref:
                r = (ref / best[label, "after"]) if kind == "protocol" else (best[label, "after"] / ref)
                ratio = f" {r:.2f}x |"
            else:
                ratio = " - |"
        print(f"| {label} | " + " | ".join(cells) + (f" |{ratio}" if a.before else " |"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
