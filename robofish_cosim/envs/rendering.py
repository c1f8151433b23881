"""The env's `render()`: the frame of render_mode "rgb_array" (drawn by `frame.body_frame`)
and the joint angles it draws."""
from __future__ import annotations

import numpy as np


class EnvRendering:
    """`render` and `drawn_joint_angles` of the env.

    A mixin of `PikeNCPGEnv` (envs/pike_ncpg.py): its methods use the env's attributes,
    set in `PikeNCPGEnv.__init__`.
    """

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
                          self._geometry, np.concatenate(self._path) if self._path else None, t=m.time)

    def drawn_joint_angles(self) -> np.ndarray:
        """The joint angles (rad) `render` draws: the pike's own (`pike.joint_angle`: with
        servos the integrated joint state, which lags the command), or the N-CPG's command
        for a pike that records none."""
        m = self._system.master
        ref = "pike.joint_angle" if "pike.joint_angle[1]" in m.signal_index else "ncpg.theta"
        return np.array([m.value(f"{ref}[{i}]") for i in range(1, 5)])
