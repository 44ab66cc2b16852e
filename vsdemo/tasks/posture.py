"""Posture task (eq. 13): every joint toward a reference posture; the low-priority regularizer.

Its Jacobian selects the joint accelerations, so the objective is an identity on the joint
columns (the base's six excluded): H gets w on those diagonal entries, g −= w ë*."""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState
from .base import Task, tracking_acceleration


class PostureTask(Task):
    name = "posture"

    def __init__(self, kp: float, kd: float, weight: float, cols: slice, q_joints_ref: np.ndarray):
        n = len(q_joints_ref)
        super().__init__(weight, slice(cols.stop - n, cols.stop))  # the joint columns of q̈
        self.kp, self.kd = kp, kd
        self.q_ref = np.asarray(q_joints_ref, dtype=float).copy()
        self._objective = self._objective_buffer(np.eye(n), n, identity=True)

    def objective(self, state: RobotState) -> Objective:
        n = len(self.q_ref)
        o = self._objective
        o.r[:] = tracking_acceleration(self.kp, self.kd, self.q_ref, state.q[-n:], 0.0, state.v[-n:])
        o.weight = self.weight
        return o

    def error(self, state: RobotState) -> np.ndarray:
        return self.q_ref - state.q[-len(self.q_ref):]
