"""Joint position limits as velocity dampers, and joint velocity limits, as bounds on q̈.

Velocity damper (the form of the paper's framework): with d the distance to a limit, d_i the
interactive and d_s the safety distance, while d < d_i the next velocity toward the limit is
capped so that it vanishes at d_s:

    q̇ + Δt q̈ ≥ −ξ (d − d_s)/(d_i − d_s)      (lower limit, d = q − q_min)
    q̇ + Δt q̈ ≤  ξ (d − d_s)/(d_i − d_s)      (upper limit, d = q_max − q)

Past d_s the right-hand side changes sign and pushes the joint back. Velocity limits:
|q̇ + Δt q̈| ≤ q̇_max. All are bounds on the joint part of q̈.
"""

from __future__ import annotations

import numpy as np

from ..qp import INF, Bounds
from ..robot import Robot
from ..state import RobotState


class JointLimits:
    name = "joint_limits"

    def __init__(self, robot: Robot, qdd_cols: slice, dt: float, interactive_fraction: float,
                 safety_fraction: float, damper_gain_rad_s: float):
        self.q_min, self.q_max, self.v_max = robot.q_lower, robot.q_upper, robot.v_max
        span = self.q_max - self.q_min
        self.d_i = interactive_fraction * span
        self.d_s = safety_fraction * span
        self.xi = damper_gain_rad_s
        self.dt = dt
        n = robot.n_joints
        self.cols = slice(qdd_cols.stop - n, qdd_cols.stop)
        self._lo = np.empty(n)
        self._hi = np.empty(n)
        self.active = np.zeros(n, dtype=bool)
        self._bounds = Bounds(self.name, self._lo, self._hi, self.cols)

    def bounds(self, state: RobotState) -> Bounds:
        n = len(self.q_min)
        q, v, dt = state.q[-n:], state.v[-n:], self.dt
        d_low, d_up = q - self.q_min, self.q_max - q
        ratio_low = (d_low - self.d_s) / (self.d_i - self.d_s)
        ratio_up = (d_up - self.d_s) / (self.d_i - self.d_s)
        v_lo = np.where(d_low < self.d_i, -self.xi * ratio_low, -INF)
        v_hi = np.where(d_up < self.d_i, self.xi * ratio_up, INF)
        self.active = (d_low < self.d_i) | (d_up < self.d_i)
        v_lo = np.maximum(v_lo, -self.v_max)
        v_hi = np.minimum(v_hi, self.v_max)
        v_lo = np.minimum(v_lo, v_hi)  # keep the box non-empty when both sides bind
        self._lo[:] = (v_lo - v) / dt
        self._hi[:] = (v_hi - v) / dt
        return self._bounds
