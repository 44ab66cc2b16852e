"""The task base class and the tracking law of eq. 12."""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState


def tracking_acceleration(
    k: float,
    b: float,
    e_des: np.ndarray,
    e: np.ndarray,
    e_dot_des: np.ndarray,
    e_dot: np.ndarray,
    e_ddot_des: np.ndarray | float = 0.0,
) -> np.ndarray:
    """ë* of eq. 12: the task acceleration that makes the error a mass-spring-damper."""
    return k * (e_des - e) + b * (e_dot_des - e_dot) + e_ddot_des


class Task:
    """A weighted least-squares objective on q̈ (and possibly forces), rebuilt every tick."""

    name: str = "task"

    def __init__(self, weight: float, cols: slice):
        self.weight = float(weight)
        self.cols = cols
        self.enabled = True

    def _objective_buffer(self, J: np.ndarray, rows: int, identity: bool = False) -> Objective:
        """The task's one Objective, refreshed in place every tick (no per-tick allocation)."""
        return Objective(self.name, J, np.zeros(rows), self.weight, self.cols, identity)

    def objective(self, state: RobotState) -> Objective:
        raise NotImplementedError

    def error(self, state: RobotState) -> np.ndarray:
        """The task's error for metrics and logs, in the task's units. Its sign differs: e_des − e
        for the CoM, posture and orientation tasks; the paper's feature error for the visual
        tasks (IBVS e = s − s*, PBVS e = [ᵈt_p; θu]), which eq. 12 drives to 0 with e_des = 0."""
        raise NotImplementedError
