"""Joint position limits as velocity dampers, and joint velocity limits, as bounds on q̈.

Velocity damper (the form of the paper's framework): with d the distance to a limit, d_i the
interactive and d_s the safety distance, while d < d_s + 2 (d_i − d_s) (``constraints.base.
damper_reach``: one ramp before d_i, where the paper starts it, so that a joint arriving faster
than ξ is braked along the line, not in one tick) the next velocity toward the limit is capped
so that it vanishes at d_s:

    q̇ + Δt q̈ ≥ −ξ (d − d_s)/(d_i − d_s)      (lower limit, d = q − q_min)
    q̇ + Δt q̈ ≤  ξ (d − d_s)/(d_i − d_s)      (upper limit, d = q_max − q)

Past d_s the right-hand side changes sign and pushes the joint back, at most at the velocity
limit (the other dampers clip the ratio at −1, ``constraints.base.damper_ratio``; these are
written affine in q, vectorized over the joints). Velocity limits: |q̇ + Δt q̈| ≤ q̇_max. All are
bounds on the joint part of q̈.
"""

from __future__ import annotations

import numpy as np

from ..qp import INF, Bounds
from ..robot import Robot
from ..state import RobotState
from .base import damper_reach


class JointLimits:
    name = "joint_limits"

    def __init__(self, robot: Robot, qdd_cols: slice, dt: float, interactive_fraction: float,
                 safety_fraction: float, damper_gain_rad_s: float):
        self.q_min, self.q_max, self.v_max = robot.q_lower, robot.q_upper, robot.v_max
        span = self.q_max - self.q_min
        d_i, d_s = interactive_fraction * span, safety_fraction * span
        # The dampers are affine in q: toward the lower limit −ξ (q − q_min − d_s)/(d_i − d_s)
        # = c_lo − a q, toward the upper ξ (q_max − q − d_s)/(d_i − d_s) = c_hi − a q.
        self._a = damper_gain_rad_s / (d_i - d_s)
        self._c_lo = self._a * (self.q_min + d_s)
        self._c_hi = self._a * (self.q_max - d_s)
        reach = damper_reach(d_s, d_i)
        self._zone_lo, self._zone_hi = self.q_min + reach, self.q_max - reach  # the dampers act beyond
        self._inv_dt = 1.0 / dt
        n = robot.n_joints
        self.cols = slice(qdd_cols.stop - n, qdd_cols.stop)
        self._lo = np.empty(n)
        self._hi = np.empty(n)
        self._bounds = Bounds(self.name, self._lo, self._hi, self.cols)

    def bounds(self, state: RobotState) -> Bounds:
        n = len(self.q_min)
        q, v = state.q[-n:], state.v[-n:]
        a_q = self._a * q
        v_lo = np.where(q < self._zone_lo, self._c_lo - a_q, -INF)
        v_hi = np.where(q > self._zone_hi, self._c_hi - a_q, INF)
        np.maximum(v_lo, -self.v_max, out=v_lo)
        np.minimum(v_hi, self.v_max, out=v_hi)
        np.minimum(v_lo, v_hi, out=v_lo)  # keep the box non-empty when both sides bind
        np.multiply(v_lo - v, self._inv_dt, out=self._lo)  # q̇ + Δt q̈ ≥ v_lo
        np.multiply(v_hi - v, self._inv_dt, out=self._hi)
        return self._bounds
