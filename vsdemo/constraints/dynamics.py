"""The floating-base rows of the equation of motion (the unactuated part of M q̈ + h = Sᵀτ + Jcᵀf):

    M_b q̈ + h_b = Jc_bᵀ f     ⇔    [M_b  −Jc_bᵀ] [q̈; f] = −h_b

so the contact forces alone must produce the base's motion: balance is a hard constraint.
"""

from __future__ import annotations

import numpy as np

from ..qp import Constraint
from ..state import RobotState
from .base import RowConstraint
from .contacts import ContactSet


class FloatingBaseDynamics(RowConstraint):
    name = "dynamics"
    rows = 6

    def __init__(self, contacts: ContactSet, n_variables: int, nv: int):
        self.contacts = contacts
        self.nv = nv
        self._A = np.zeros((6, n_variables))
        self._b = np.zeros(6)
        self.cols = slice(0, n_variables)
        self._constraint = Constraint(self.name, self._A, self._b, self._b, self.cols, equality=True)

    def constraint(self, state: RobotState) -> Constraint:
        self._A[:, : self.nv] = state.M[:6]
        self._A[:, self.nv:] = -self.contacts.Jc[:, :6].T
        self._b[:] = -state.h[:6]
        return self._constraint
