"""Centre-of-mass task (eq. 12 with e = CoM position, world frame)."""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState
from .base import Task, tracking_acceleration


class CoMTask(Task):
    name = "com"

    def __init__(self, kp: float, kd: float, weight: float, cols: slice, target_m: np.ndarray):
        super().__init__(weight, cols)
        self.kp, self.kd = kp, kd
        self.target_m = np.asarray(target_m, dtype=float).copy()
        self.target_velocity = np.zeros(3)
        self.target_acceleration = np.zeros(3)
        self._objective = self._objective_buffer(np.zeros((3, 0)), 3)

    def objective(self, state: RobotState) -> Objective:
        # ë = J_com q̈ + (J̇_com q̇): the drift is pinocchio's CoM acceleration at q̈ = 0.
        acc = tracking_acceleration(
            self.kp, self.kd, self.target_m, state.com,
            self.target_velocity, state.com_velocity, self.target_acceleration,
        )
        o = self._objective
        o.J, o.weight = state.J_com, self.weight
        np.subtract(acc, state.com_drift, out=o.r)
        return o

    def error(self, state: RobotState) -> np.ndarray:
        return self.target_m - state.com
