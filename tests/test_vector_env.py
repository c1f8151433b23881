"""The batched env (robofish_cosim/envs/vector.py): the same observations, rewards,
terminations, truncations and infos as SyncVectorEnv over single envs, seeded alike,
through autoresets, on one thread and on several; its fish swim in one kernel call."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import robofish_cosim  # noqa: F401  (registers the ids)
from robofish_cosim.cosim import batch
from robofish_cosim.envs import ENV_ID_BOUNDED, ENV_ID_PAPER
from robofish_cosim.envs.vector import PikeNCPGVectorEnv


def assert_same(a, b, where="") -> None:
    """Equal to the bit, recursively through the vector infos (dicts of arrays with masks)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), (where, sorted(a), sorted(b))
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, (str, type(None))) or np.asarray(a).dtype.kind in "USO":
        assert a == b, (where, a, b)
    else:
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), (where, a, b)
        assert np.asarray(a).dtype == np.asarray(b).dtype, where


def _episodes(vec, actions, seed):
    out = [vec.reset(seed=seed)]
    for a in actions:
        out.append(vec.step(a))
    vec.close()
    return out


@pytest.mark.parametrize("env_id, kwargs, steps", [(ENV_ID_PAPER, {}, 33),
                                                   (ENV_ID_BOUNDED, {"configuration": "bounded"}, 8)])
def test_the_batched_env_equals_sync_vector_env_over_single_envs(env_id, kwargs, steps):
    n = 3
    actions = np.random.default_rng(7).integers(15, size=(steps, n))
    expected = _episodes(gym.vector.SyncVectorEnv([lambda: gym.make(env_id) for _ in range(n)]), actions, 11)
    for threads in (1, 2):
        got = _episodes(PikeNCPGVectorEnv(n, threads=threads, **kwargs), actions, 11)
        assert_same(expected, got, f"threads={threads}")
    if steps > 30:  # the registered TimeLimit truncated, and the next step reset (reward 0)
        assert expected[30][3].all() and not expected[31][3].any() and (expected[31][1] == 0).all()


def test_the_fish_swim_in_one_kernel_call_per_stretch(monkeypatch):
    calls = []
    real = batch.step_systems
    monkeypatch.setattr(batch, "step_systems", lambda k, s, f=None: calls.append(len(k)) or real(k, s, f))
    vec = PikeNCPGVectorEnv(4, threads=1)
    vec.reset(seed=0)
    calls.clear()
    vec.step(np.array([0, 3, 8, 14]))
    vec.close()
    assert calls == [4, 4]  # the settling stretch and the measured one, every fish in each


def test_spaces_and_bad_arguments():
    vec = PikeNCPGVectorEnv(2, threads=1)
    obs, info = vec.reset(seed=1)
    assert obs.shape == (2, 8) and obs.dtype == np.float32 and vec.observation_space.contains(obs)
    assert vec.action_space == gym.spaces.MultiDiscrete([15, 15])
    with pytest.raises(ValueError, match=r"actions of shape \(3,\): expected \(2,\)"):
        vec.step(np.array([0, 1, 2]))
    vec.close()
    for bad, match in (({"num_envs": 0}, "num_envs = 0"), ({"threads": 0}, "threads = 0"),
                       ({"autoreset_mode": "SameStep"}, "expected 'NextStep' or 'Disabled'")):
        with pytest.raises(ValueError, match=match):
            PikeNCPGVectorEnv(**{"num_envs": 2, **bad})


def test_make_vec_of_a_registered_id_is_the_batched_env_with_its_time_limit():
    vec = gym.make_vec(ENV_ID_BOUNDED, num_envs=2)
    assert isinstance(vec, PikeNCPGVectorEnv) and vec.max_episode_steps == 30
    assert all(e.configuration == "bounded" for e in vec.envs)
    vec.close()
    sync = gym.make_vec(ENV_ID_PAPER, num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    sync.close()
