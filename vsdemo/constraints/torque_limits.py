"""Actuation limits on the joint torques the QP solution implies (actuated rows of the dynamics):

    τ = M_j q̈ + h_j − Jc_jᵀ f,        −τ_max ≤ τ ≤ τ_max
"""

from __future__ import annotations

import numpy as np

from ..qp import Constraint
from ..state import RobotState
from .base import RowConstraint
from .contacts import ContactSet


def joint_torques(state: RobotState, contacts: ContactSet, qdd: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Inverse dynamics of the actuated joints for a QP solution (the torque command)."""
    return state.M[6:] @ qdd + state.h[6:] - contacts.Jc[:, 6:].T @ forces


class TorqueLimits(RowConstraint):
    name = "torque_limits"

    def __init__(self, contacts: ContactSet, n_variables: int, nv: int, tau_max: np.ndarray):
        self.contacts = contacts
        self.nv = nv
        self.tau_max = np.asarray(tau_max, dtype=float)
        self.rows = len(self.tau_max)
        self._A = np.zeros((self.rows, n_variables))
        self._lo = np.zeros(self.rows)
        self._hi = np.zeros(self.rows)
        self.cols = slice(0, n_variables)
        self._constraint = Constraint(self.name, self._A, self._lo, self._hi, self.cols)

    def constraint(self, state: RobotState) -> Constraint:
        self._A[:, : self.nv] = state.M[6:]
        self._A[:, self.nv:] = -self.contacts.Jc[:, 6:].T
        self._lo[:] = -self.tau_max - state.h[6:]
        self._hi[:] = self.tau_max - state.h[6:]
        return self._constraint
