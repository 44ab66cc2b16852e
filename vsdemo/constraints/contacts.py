"""Contacts: the sole corners as point contacts, their force variables and constraints.

Each foot carries 4 corner points with one 3D force each (world axes), so the friction cone is
linearized per point (a pyramid) and the CoP stays in the sole by construction. A foot that is
not in contact keeps its variables and rows (fixed sparsity) with forces bounded to zero and
free acceleration rows (tested; nothing switches ``ContactSet.in_contact`` yet: both feet stay
down in every scenario, walking would lift them).
"""

from __future__ import annotations

import numpy as np

from ..qp import INF, Bounds, Constraint
from ..robot import Robot
from ..state import LOCAL, RobotState
from .base import RowConstraint


class ContactSet:
    """The contact points of all feet and, per tick, their stacked world Jacobian Jc."""

    def __init__(self, robot: Robot, force_cols: slice):
        self.feet = list(robot.contacts)
        self.points = robot.contacts
        self.force_cols = force_cols
        self.n_points = 4 * len(self.feet)
        self.in_contact = {foot: True for foot in self.feet}
        self._loaded_key: tuple | None = None
        self.Jc = np.zeros((3 * self.n_points, robot.nv))  # rows: point-major, xyz
        n_feet = len(self.feet)
        corners = np.array([self.points[f].corners_in_frame for f in self.feet])  # (feet, 4, 3)
        self._frames = [self.points[f].frame_id for f in self.feet]
        # Per corner p (in the foot frame), [I  −[p]×] maps the foot's LOCAL twist [v; ω] to the
        # corner's velocity v + ω × p in foot axes (constant: the corners are fixed in the foot).
        G = np.zeros((n_feet, 4, 3, 6))
        G[..., :3] = np.eye(3)
        p = corners
        G[..., 0, 4], G[..., 0, 5] = p[..., 2], -p[..., 1]   # −[p]× = [[0, pz, −py],
        G[..., 1, 3], G[..., 1, 5] = -p[..., 2], p[..., 0]   #          [−pz, 0, px],
        G[..., 2, 3], G[..., 2, 4] = p[..., 1], -p[..., 0]   #          [py, −px, 0]]
        self._G_local = G

    def update(self, state: RobotState) -> None:
        """Jc rows of the 4 corners of each foot from the foot's LOCAL Jacobian (the one the
        contact rows use): a corner's world velocity is R (v + ω × p), i.e. J_p = R [I  −[p]×] J."""
        R = np.array([state.placement(f).rotation for f in self._frames])      # (feet, 3, 3)
        J = np.array([state.jacobian(f, LOCAL) for f in self._frames])          # (feet, 6, nv)
        G_world = R[:, None] @ self._G_local                                    # (feet, 4, 3, 6)
        np.matmul(G_world.reshape(len(R), 12, 6), J, out=self.Jc.reshape(len(R), 12, -1))

    def loaded_points(self) -> np.ndarray:
        """(n_points,) bool: which points may carry force (read-only; the same array while the
        contacts do not change)."""
        key = tuple(self.in_contact[f] for f in self.feet)
        if key != self._loaded_key:
            self._loaded_key = key
            self._loaded = np.repeat(key, 4)
            self._loaded.flags.writeable = False
        return self._loaded


class ContactAcceleration(RowConstraint):
    """Each contacting foot held: its 6D acceleration J q̈ + J̇q̇ = −k J q̇ (LOCAL frame), zero once
    the foot is still.

    The damping term k J q̇ bleeds off any residual foot velocity instead of keeping it.
    """

    name = "contact_acceleration"

    def __init__(self, contacts: ContactSet, qdd_cols: slice, damping: float):
        self.contacts = contacts
        self.cols = qdd_cols
        self.damping = damping
        self.rows = 6 * len(contacts.feet)
        nv = qdd_cols.stop - qdd_cols.start
        self._A = np.zeros((self.rows, nv))
        self._lo = np.zeros(self.rows)
        self._hi = np.zeros(self.rows)
        self._constraint = Constraint(self.name, self._A, self._lo, self._hi, self.cols)

    def constraint(self, state: RobotState) -> Constraint:
        for k, foot in enumerate(self.contacts.feet):
            rows = slice(6 * k, 6 * k + 6)
            fid = self.contacts.points[foot].frame_id
            J = state.jacobian(fid, LOCAL)
            self._A[rows] = J
            if self.contacts.in_contact[foot]:
                target = -state.spatial_drift(fid, LOCAL) - self.damping * (J @ state.v)
                self._lo[rows] = self._hi[rows] = target
            else:
                self._lo[rows], self._hi[rows] = -INF, INF
        # All feet in contact: pure equalities; otherwise the free rows are inequalities (±INF).
        self._constraint.equality = all(self.contacts.in_contact.values())
        return self._constraint


class FrictionCones(RowConstraint):
    """Linearized friction cone per point, |fx|, |fy| ≤ μ fz, and the normal force bounds.

    The 4-sided pyramid is the cone's outer one (along a diagonal it allows √2 μ fz), as TSID's."""

    name = "friction_cones"

    def __init__(self, contacts: ContactSet, mu: float, min_normal_force_N: float):
        self.contacts = contacts
        self.mu = mu
        self.min_normal_force_N = min_normal_force_N
        n = contacts.n_points
        self.rows = 4 * n
        pyramid = np.array([[1.0, 0.0, -mu], [-1.0, 0.0, -mu], [0.0, 1.0, -mu], [0.0, -1.0, -mu]])
        self._A = np.kron(np.eye(n), pyramid)  # constant: the ground is flat and level
        self._lo = np.full(self.rows, -INF)
        self._hi = np.zeros(self.rows)
        self._f_lo = np.full(3 * n, -INF)
        self._f_hi = np.full(3 * n, INF)
        self._bounds_loaded: np.ndarray | None = None  # the loaded_points() array the bounds are for
        self._bounds = Bounds(self.name, self._f_lo, self._f_hi, contacts.force_cols)
        self.cols = contacts.force_cols
        self._constraint = Constraint(self.name, self._A, self._lo, self._hi, self.cols, constant=True)

    def constraint(self, state: RobotState) -> Constraint:
        return self._constraint

    def bounds(self) -> Bounds:
        loaded = self.contacts.loaded_points()
        if loaded is self._bounds_loaded:  # the same array while the contacts do not change
            return self._bounds
        self._bounds_loaded = loaded
        lo, hi = self._f_lo, self._f_hi
        lo[:], hi[:] = -INF, INF
        lo[2::3] = np.where(loaded, self.min_normal_force_N, 0.0)  # unilateral, fz ≥ f_min
        for axis in range(3):
            hi[axis::3] = np.where(loaded, INF, 0.0)
            lo[axis::3] = np.where(loaded, lo[axis::3], 0.0)
        return self._bounds
