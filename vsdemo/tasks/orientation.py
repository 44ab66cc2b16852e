"""Orientation task of a frame (the base, the torso): eq. 12 on the rotation error.

Error in world axes: e = log(R_des Rᵀ) (rotation vector taking the frame to its goal); its rate is
≈ −ω (world; exactly −J_r⁻¹(e) ω, the first order is what the damper uses). With the LOCAL_WORLD_ALIGNED angular Jacobian, ω̇ = J_ω q̈ + (J̇q̇)_ω, and eq. 12 gives
ω̇* = k e − b ω (a static goal).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..qp import Objective
from ..state import WORLD_ALIGNED, RobotState
from .base import Task


class OrientationTask(Task):
    def __init__(self, name: str, frame_id: int, kp: float, kd: float, weight: float, cols: slice, R_world_goal: np.ndarray):
        super().__init__(weight, cols)
        self.name = name
        self.frame_id = frame_id
        self.kp, self.kd = kp, kd
        self.R_world_goal = np.asarray(R_world_goal, dtype=float).copy()
        self._objective = self._objective_buffer(np.zeros((3, 0)), 3)

    def error(self, state: RobotState) -> np.ndarray:
        R = state.placement(self.frame_id).rotation
        return pin.log3(self.R_world_goal @ R.T)

    def objective(self, state: RobotState) -> Objective:
        J = state.jacobian(self.frame_id, WORLD_ALIGNED)[3:]
        omega = state.twist(self.frame_id, WORLD_ALIGNED)[3:]
        drift = state.classical_drift(self.frame_id, WORLD_ALIGNED)[3:]
        acc = self.kp * self.error(state) - self.kd * omega
        o = self._objective
        o.J, o.weight = J, self.weight
        np.subtract(acc, drift, out=o.r)
        return o
