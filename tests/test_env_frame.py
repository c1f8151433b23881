"""The env's rgb_array frame (time, speed, reward, scale bar: envs/frame.py) and its render_fps."""
from __future__ import annotations

import numpy as np
import pytest

from robofish_cosim.cosim.body import BodyGeometry
from robofish_cosim.envs.frame import RENDER_SIZE, VIEW_HALF_WIDTH, body_frame, scale_bar_length

H, W = RENDER_SIZE


@pytest.fixture(scope="module")
def stepped_env():
    from robofish_cosim.envs import PikeNCPGEnv
    env = PikeNCPGEnv(render_mode="rgb_array", settle_periods=0.5, warmup_periods=0.5)
    env.reset(seed=0)
    obs, reward, *_ = env.step(14)
    yield env, obs, reward
    env.close()


def _scene(env):
    m = env.system.master
    geometry = BodyGeometry.of_system(env.system)
    return (m.value("pike.x"), m.value("pike.y"), m.value("pike.psi"), env.drawn_joint_angles(), geometry,
            np.concatenate(env._path)), m.time


def test_the_frame_shows_time_speed_and_reward_top_left_and_a_scale_bar_bottom_right(stepped_env):
    env, obs, reward = stepped_env
    frame = env.render()
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    scene, t = _scene(env)
    labels = {"t": t, "speed": float(obs[7]), "reward": reward}
    assert np.array_equal(frame, body_frame(*scene, **labels))   # the env passes its time, speed and reward
    changed = np.any(frame != body_frame(*scene, scale_bar=False), axis=2)
    assert changed[: H // 3, : W // 2].mean() > 0.05          # the labels, top left
    assert changed[2 * H // 3:, W // 2:].sum() > 50           # the scale bar, bottom right
    assert not changed[H // 3: 2 * H // 3].any()               # the body in the middle is left as it was
    assert not changed[: H // 3, W // 2:].any() and not changed[2 * H // 3:, : W // 2].any()
    for name, value in labels.items():                        # each value is drawn, in the label box only
        moved = np.any(body_frame(*scene, **{**labels, name: value + 1.0}) != frame, axis=2)
        assert moved[: H // 3, : W // 2].any(), name
        assert not moved[H // 3:].any() and not moved[:, W // 2:].any(), name


def test_the_scale_bar_is_as_long_as_it_says(stepped_env):
    env, *_ = stepped_env
    scene, _ = _scene(env)
    view_width = 2 * VIEW_HALF_WIDTH * scene[4].length
    bar = scale_bar_length(view_width)
    dark = np.all(body_frame(*scene, scale_bar=True) < 60, axis=2) & ~np.all(body_frame(*scene, scale_bar=False) < 60,
                                                                           axis=2)
    runs = [np.diff(np.flatnonzero(np.diff(np.concatenate([[0], row.astype(int), [0]])))).max(initial=0)
            for row in dark[2 * H // 3:, W // 2:]]
    assert max(runs) == pytest.approx(bar / view_width * W, abs=2)   # pixels of the drawn bar


@pytest.mark.parametrize("width", [0.011, 0.08, 0.4, 0.9, 1.0, 3.7, 120.0])
def test_scale_bar_length_is_a_round_length_within_a_quarter_of_the_view(width):
    bar = scale_bar_length(width)
    mantissa = bar / 10.0 ** np.floor(np.log10(bar) + 1e-9)
    assert min(abs(mantissa - m) for m in (1, 2, 5)) < 1e-9
    assert 0.1 * width < bar <= 0.25 * width * (1 + 1e-9)    # the next round length (x 2.5 at most) is too long


def test_render_fps_is_the_control_rate_of_the_envs_own_configuration():
    import gymnasium as gym

    from robofish_cosim.envs import ENV_ID_PAPER, PikeNCPGEnv
    assert PikeNCPGEnv.metadata["render_fps"] == pytest.approx(1 / 3)   # 1 Hz, 2 + 1 periods
    assert PikeNCPGEnv(frequency=2.0, settle_periods=1.0).metadata["render_fps"] == pytest.approx(1.0)
    env = gym.make(ENV_ID_PAPER, settle_periods=0.5, warmup_periods=0.5, render_mode="rgb_array")
    try:
        fps = env.metadata["render_fps"]
        assert fps == pytest.approx(1 / 1.5)
        env.reset(seed=0)
        t0 = env.unwrapped.system.time
        env.step(0)
        assert env.unwrapped.system.time - t0 == pytest.approx(1 / fps, abs=1e-9)   # one step = one frame
    finally:
        env.close()
    assert PikeNCPGEnv.metadata["render_fps"] == pytest.approx(1 / 3)   # the class's dict is not changed
