"""The env's `render()`: the frame of render_mode "rgb_array" (drawn by `frame.body_frame`)
and the joint angles it draws."""
from __future__ import annotations

import numpy as np


def control_rate(frequency: float, settle_periods: float, measure_periods: float) -> float:
    """render_fps: env steps per simulated second.  A step swims settle + measure periods at
    the CPG frequency, so a frame per step plays in simulated time."""
    return frequency / (settle_periods + measure_periods)


class EnvRendering:
    """`render` and `drawn_joint_angles` of the env.

    A mixin of `PikeNCPGEnv` (envs/pike_ncpg.py): its methods use the env's attributes,
    set in `PikeNCPGEnv.__init__`.
    """

    def _init_rendering(self, render_mode: str | None) -> None:
        """Check and keep `render_mode`; nothing drawn yet."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: expected None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self._path: list[np.ndarray] = []   # head positions for render(), measured periods since the reset
        self._geometry = None
        self._last_reward = None            # the last step's reward, drawn on the frame (None since a reset)

    def render(self):
        """The frame of `render_mode` "rgb_array" (`PikeNCPGEnv`'s docstring); None without a render mode."""
        if self.render_mode is None:
            return None
        if self._system is None:
            raise RuntimeError("call reset() before render()")
        from ..cosim.body import BodyGeometry
        from .frame import body_frame
        m = self._system.master
        if self._geometry is None:
            self._geometry = BodyGeometry.of_system(self._system)
        return body_frame(m.value("pike.x"), m.value("pike.y"), m.value("pike.psi"), self.drawn_joint_angles(),
                          self._geometry, np.concatenate(self._path) if self._path else None, t=m.time,
                          speed=float(self._obs[7]), reward=self._last_reward)

    def drawn_joint_angles(self) -> np.ndarray:
        """The joint angles (rad) `render` draws: the pike's own (`pike.joint_angle`: with
        servos the integrated joint state, which lags the command), or the N-CPG's command
        for a pike that records none."""
        m = self._system.master
        ref = "pike.joint_angle" if "pike.joint_angle[1]" in m.signal_index else "ncpg.theta"
        return np.array([m.value(f"{ref}[{i}]") for i in range(1, 5)])
