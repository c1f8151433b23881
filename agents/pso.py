"""Particle swarm optimisation of the N-CPG parameters: the paper's comparator ([9], [10]).

Objective contract
==================
``objective(params) -> float`` with ``params`` a float64 array of 7 values in degrees:
``[A1, A2, A3, A4, dphi1, dphi2, dphi3]`` (four amplitudes head to tail, then three
phase lags). It returns the reward of that parameter set measured exactly as the
Gymnasium env measures it (``a*mean(u)^2 - b*range(v)``, a=200, b=100; larger is
better). PSO **maximises** it. A non-finite return value counts as ``-inf`` (the call
still counts against the budget).

Constraints (the paper's prior knowledge) and repair
=====================================================
Amplitudes in [0, 60] deg and non-decreasing head to tail; phase lags in [0, 60] deg.
The objective is only ever called on feasible points: after every position update a
particle is *repaired*:

* ``repair="sort"`` (default): clip every coordinate to [0, 60], then sort the four
  amplitudes ascending. Sorting keeps the particle's set of amplitude values (no
  collapse onto the faces ``A_i = A_{i+1}``, so the swarm keeps its diversity), is
  continuous and leaves feasible points unchanged.
* ``repair="project"``: the Euclidean projection onto the feasible set (isotonic
  regression of the amplitudes by pool-adjacent-violators, then clipping; for equal
  bounds on all amplitudes this is the exact projection). Violating particles land on
  the boundary ``A_i = A_{i+1}``.

The velocity is left as it is after a repair (standard PSO practice).

Budget
======
``budget`` is the number of objective calls, exactly: the initial swarm costs
``n_particles`` calls, each iteration one call per particle, and the last iteration is cut
short when the budget runs out. To give PSO the co-simulated time of a DQN run, pass
the number of DQN env steps (e.g. 60 x 30 = 1800) when one objective call costs what one
env step costs (the same settle + measurement periods).

Algorithm
=========
Standard global-best PSO (Kennedy & Eberhart 1995 with inertia, Shi & Eberhart 1998),
coefficients of Clerc & Kennedy (2002) constriction in inertia form:

    v <- w*v + c1*r1*(pbest - x) + c2*r2*(gbest - x),   x <- repair(x + v)

* ``inertia`` w = 0.7298: how much of its velocity a particle keeps;
* ``cognitive`` c1 = 1.49618: pull towards the particle's own best position;
* ``social`` c2 = 1.49618: pull towards the swarm's best position;
* r1, r2 ~ U(0, 1) per coordinate; ``v_max`` = 20 % of each coordinate's range.

Synchronous update: the global best is refreshed after each full iteration. Particle 0
starts at ``x0`` (by default the paper's initial parameters A = [10, 15, 20, 25], lags
[30, 15, 15]) so the result is never worse than the start; the others are uniform in the
box, repaired. All randomness comes from ``numpy.random.default_rng(seed)``.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, Sequence

import numpy as np

from robofish_cosim.task.objective import feasible
from robofish_cosim.task.paper import JOINTS, MAX_DEG, PAPER_AMPLITUDES_DEG, PAPER_PHASE_LAGS_DEG

N_AMPLITUDES = JOINTS
N_PARAMS = JOINTS + (JOINTS - 1)    # an amplitude per joint, a lag per pair of neighbours
LOWER = np.zeros(N_PARAMS)
UPPER = np.full(N_PARAMS, MAX_DEG)
#: The paper's initial parameters (section 5), flat: four amplitudes, then three lags.
INITIAL_PARAMS = np.array(PAPER_AMPLITUDES_DEG + PAPER_PHASE_LAGS_DEG)
PARAM_NAMES = ["A1", "A2", "A3", "A4", "dphi1", "dphi2", "dphi3"]


def _isotonic(y: np.ndarray) -> np.ndarray:
    """Least-squares non-decreasing fit of y (pool adjacent violators)."""
    blocks: list[list[float]] = []          # [mean, weight]
    for v in y:
        blocks.append([float(v), 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, w2 = blocks.pop()
            m1, w1 = blocks.pop()
            blocks.append([(m1 * w1 + m2 * w2) / (w1 + w2), w1 + w2])
    return np.concatenate([np.full(int(w), m) for m, w in blocks])


def repair(params, method: Literal["sort", "project"] = "sort",
           lower: np.ndarray = LOWER, upper: np.ndarray = UPPER) -> np.ndarray:
    """Map a parameter vector (or an (n, 7) array) onto the feasible set (module doc)."""
    x = np.array(params, dtype=float, copy=True)
    flat = x.reshape(-1, N_PARAMS)
    for row in flat:
        if method == "sort":
            np.clip(row, lower, upper, out=row)
            row[:N_AMPLITUDES] = np.sort(row[:N_AMPLITUDES])
        elif method == "project":
            row[:N_AMPLITUDES] = _isotonic(row[:N_AMPLITUDES])
            np.clip(row, lower, upper, out=row)
        else:
            raise ValueError(f"repair method must be 'sort' or 'project', not {method!r}")
    return flat.reshape(x.shape)


def is_feasible(params) -> bool:
    """The prior knowledge (`robofish_cosim.task.objective.feasible`) of a flat parameter vector."""
    p = np.asarray(params, dtype=float)
    return feasible(p[:N_AMPLITUDES], p[N_AMPLITUDES:])


@dataclass
class PSOResult:
    """Outcome of :func:`optimize`."""

    best_params: np.ndarray
    """Best feasible parameters found, shape (7,), degrees."""
    best_value: float
    """Objective value of best_params."""
    history: list[dict] = field(default_factory=list)
    """One dict per objective call: eval, iteration, particle, value, best_value,
    params (list of 7)."""
    n_evals: int = 0
    """Objective calls made (== budget)."""
    wall_time: float = 0.0
    """Seconds spent in optimize (objective calls included)."""
    initial_value: float | None = None
    """Objective at x0 (particle 0 of the initial swarm), if it was evaluated."""

    def best_params_dict(self) -> dict:
        """Same layout as DQN's best_params.json / env.unwrapped.best_params."""
        return {"amplitudes_deg": self.best_params[:N_AMPLITUDES].tolist(),
                "phase_lags_deg": self.best_params[N_AMPLITUDES:].tolist(),
                "reward": float(self.best_value)}


def optimize(objective: Callable[[np.ndarray], float], budget: int, seed: int = 0,
             n_particles: int = 10, *, x0=INITIAL_PARAMS, inertia: float = 0.7298,
             cognitive: float = 1.49618, social: float = 1.49618,
             v_max_fraction: float = 0.2, repair_method: Literal["sort", "project"] = "sort",
             callback: Callable[[dict], None] | None = None,
             evaluate_batch: Callable[[np.ndarray], Sequence[float]] | None = None) -> PSOResult:
    """Maximise ``objective`` over the feasible CPG parameters with global-best PSO.

    Args:
        objective: params (7,) in degrees -> reward (module doc).
        budget: number of objective calls, exactly (>= 1).
        seed: seeds every random draw; same seed + deterministic objective = same result.
        n_particles: swarm size (10: with a budget of 1800, 180 iterations).
        x0: start of particle 0 (repaired); None = all particles random.
        inertia, cognitive, social: w, c1, c2 of the velocity update (module doc).
        v_max_fraction: velocity clamp as a fraction of each coordinate's range.
        repair_method: "sort" or "project" (module doc).
        callback: called with each history record right after the objective call.
        evaluate_batch: params (k, 7) -> k rewards, for the particles of one iteration at
            once (on workers: robofish_cosim.experiments.execution.executor); the swarm's update is
            synchronous, so this gives the same history as calling ``objective`` one by one
            when the objective is deterministic (``objective`` is then not called).
    """
    if budget < 1:
        raise ValueError("budget must be >= 1")
    if n_particles < 1:
        raise ValueError("n_particles must be >= 1")
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    span = UPPER - LOWER
    v_max = v_max_fraction * span

    x = repair(LOWER + rng.random((n_particles, N_PARAMS)) * span, repair_method)
    if x0 is not None:
        x[0] = repair(np.asarray(x0, dtype=float), repair_method)
    v = rng.uniform(-v_max, v_max, size=(n_particles, N_PARAMS))
    pbest_x = x.copy()
    pbest_f = np.full(n_particles, -np.inf)
    gbest_x, gbest_f = x[0].copy(), -math.inf
    history: list[dict] = []
    initial_value = None

    def evaluate(i: int, iteration: int, value: float | None = None) -> None:
        nonlocal gbest_x, gbest_f, initial_value
        f = float(objective(x[i].copy()) if value is None else value)
        if not math.isfinite(f):
            f = -math.inf
        if iteration == 0 and i == 0 and x0 is not None:
            initial_value = f
        if f > pbest_f[i]:
            pbest_f[i], pbest_x[i] = f, x[i].copy()
        if f > gbest_f:                  # running best (for the record and the result)
            gbest_f, gbest_x = f, x[i].copy()
        rec = {"eval": len(history), "iteration": iteration, "particle": i, "value": f,
               "best_value": gbest_f, "params": x[i].tolist()}
        history.append(rec)
        if callback is not None:
            callback(rec)

    def evaluate_swarm(n: int, iteration: int) -> None:
        """Particles 0..n-1 of this iteration, in their order."""
        values = list(evaluate_batch(x[:n].copy())) if evaluate_batch is not None else [None] * n
        if len(values) != n:
            raise ValueError(f"evaluate_batch returned {len(values)} values for {n} particles")
        for i in range(n):
            evaluate(i, iteration, values[i])

    iteration = 0
    evaluate_swarm(min(n_particles, budget), iteration)
    swarm_best_x = gbest_x.copy()        # synchronous: social target fixed per iteration
    while len(history) < budget:
        iteration += 1
        r1 = rng.random((n_particles, N_PARAMS))
        r2 = rng.random((n_particles, N_PARAMS))
        v = inertia * v + cognitive * r1 * (pbest_x - x) + social * r2 * (swarm_best_x - x)
        np.clip(v, -v_max, v_max, out=v)
        x = repair(x + v, repair_method)
        evaluate_swarm(min(n_particles, budget - len(history)), iteration)
        swarm_best_x = gbest_x.copy()

    return PSOResult(best_params=gbest_x, best_value=float(gbest_f), history=history,
                     n_evals=len(history), wall_time=time.perf_counter() - t0,
                     initial_value=initial_value)


def write_history_csv(result: PSOResult, path: str | Path) -> Path:
    """One row per objective call: eval, iteration, particle, value, best_value, then
    the seven parameters (A1..A4, dphi1..dphi3, degrees)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["eval", "iteration", "particle", "value", "best_value", *PARAM_NAMES])
        for r in result.history:
            w.writerow([r["eval"], r["iteration"], r["particle"], repr(r["value"]),
                        repr(r["best_value"]), *(repr(p) for p in r["params"])])
    return path
