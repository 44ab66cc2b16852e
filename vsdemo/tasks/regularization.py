"""Small regularizers that make the QP strictly convex and its solution unique."""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState
from .base import Task


class Regularization(Task):
    """``w/2 ‖x[cols]‖²``: keeps H positive definite in directions no task sees (q̈), or costs
    slack variables (eq. 15)."""

    def __init__(self, weight: float, cols: slice, n: int, name: str = "qdd_regularization"):
        super().__init__(weight, cols)
        self.name = name
        self._objective = self._objective_buffer(np.eye(n), n, identity=True)  # r = 0

    def objective(self, state: RobotState) -> Objective:
        self._objective.weight = self.weight
        return self._objective


class ForceRegularization(Task):
    """``w/2 ‖f − f_ref‖²`` with f_ref the robot's weight shared by the loaded contact points."""

    name = "force_regularization"

    def __init__(self, weight: float, cols: slice, n_points: int, weight_N: float):
        super().__init__(weight, cols)
        self._objective = self._objective_buffer(np.eye(3 * n_points), 3 * n_points, identity=True)
        self.f_ref = self._objective.r  # the objective's r, refreshed in place
        self.f_ref[2::3] = weight_N / n_points
        self._loaded: np.ndarray | None = None  # the (read-only) array f_ref was shared for
        self._weight_N: float | None = None

    def set_loaded_points(self, loaded: np.ndarray, weight_N: float) -> None:
        """Share the weight among the points flagged in ``loaded`` (bool per point; pass
        ContactSet.loaded_points(), which keeps its read-only array while the contacts do not
        change: the same array is not shared again)."""
        if loaded is self._loaded and weight_N == self._weight_N:
            return
        self._loaded, self._weight_N = loaded, weight_N
        self.f_ref[:] = 0.0
        if loaded.any():
            self.f_ref[2::3][loaded] = weight_N / loaded.sum()

    def objective(self, state: RobotState) -> Objective:
        self._objective.weight = self.weight
        return self._objective
