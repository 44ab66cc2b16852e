"""Posture task (eq. 13): every joint toward a reference posture; the low-priority regularizer."""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState
from .base import Task, tracking_acceleration


class PostureTask(Task):
    name = "posture"

    def __init__(self, kp: float, kd: float, weight: float, cols: slice, nv: int, q_joints_ref: np.ndarray):
        super().__init__(weight, cols)
        self.kp, self.kd = kp, kd
        self.q_ref = np.asarray(q_joints_ref, dtype=float).copy()
        n = len(self.q_ref)
        self._J = np.zeros((n, nv))
        self._J[:, nv - n:] = np.eye(n)  # selects the joint accelerations (base excluded)

    def objective(self, state: RobotState) -> Objective:
        n = len(self.q_ref)
        acc = tracking_acceleration(self.kp, self.kd, self.q_ref, state.q[-n:], 0.0, state.v[-n:])
        return Objective(self.name, self._J, acc, self.weight, self.cols)

    def error(self, state: RobotState) -> np.ndarray:
        return self.q_ref - state.q[-len(self.q_ref):]
