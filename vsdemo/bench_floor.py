"""Benchmark only: the floor of a Python tick on the TSID comparison's problem.

What no Python controller of that task set (``vsdemo/bench_tsid.py``) can do without, timed in
the comparison's own loop:

- the pinocchio calls it needs: one ``computeAllTerms`` pass, the frame placements and the
  CoM's drift, as :class:`vsdemo.state.RobotState` makes them; each foot's and the wrist's LOCAL
  Jacobian and drift; the wrist's pose error (``actInv``, ``log3``) and the base's rotation
  error (``log3``). The base's angular Jacobian needs no call (a free flyer's LOCAL Jacobian is
  the identity on its 6 columns);
- DAQP on the smallest QP of the same problem: the controller's own QP of that tick with its 18
  equality rows (the dynamics and the feet) eliminated, built untimed by :func:`reduced_qp`.

Everything else a tick does is left out: the tasks' and the rows' arithmetic, the assembly of H
and the rows, the elimination itself. So ``floor / TSID`` is the ratio that a Python tick would
reach if all of that took no time, and (0.8 − floor / TSID) × TSID is the time all of it may take
for the issue's goal of 0.8 × TSID.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import scipy.linalg

from .qp import INF, QPProblem
from .state import LOCAL


class FloorTick:
    """The pinocchio calls of the task set, and DAQP on the reduced QP."""

    def __init__(self, robot, wrist_frame_id: int, wrist_goal: pin.SE3):
        import daqp

        self._daqp = daqp
        self.model = robot.model
        self.data = robot.model.createData()
        self.feet = [points.frame_id for points in robot.contacts.values()]
        self.wrist = wrist_frame_id
        self.goal = wrist_goal
        self.base = robot.frame_id(robot.cfg.base_link)

    def pinocchio_calls(self, q: np.ndarray, v: np.ndarray) -> float:
        """Seconds the task set's pinocchio calls take (their values are dropped)."""
        model, data = self.model, self.data
        t0 = time.perf_counter()
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION, False)
        data.M, data.nle, data.Jcom, data.com[0], data.vcom[0], data.acom[0]  # read, as a tick reads them
        for frame in (*self.feet, self.wrist):
            pin.getFrameJacobian(model, data, frame, LOCAL)
            pin.getFrameAcceleration(model, data, frame, LOCAL)
            data.oMf[frame].rotation
        pin.log3(data.oMf[self.wrist].actInv(self.goal).rotation)
        pin.log3(data.oMf[self.base].rotation)
        return time.perf_counter() - t0

    def solve_reduced(self, p: QPProblem) -> tuple[float, np.ndarray] | None:
        """(seconds DAQP takes on the reduced QP, the whole x recovered from its solution), or
        None if DAQP did not solve it."""
        H, g, A, upper, lower, recover, _ = reduced_qp(p)
        sense = np.zeros(len(upper), dtype=np.int32)
        t0 = time.perf_counter()
        z, _, exitflag, _ = self._daqp.solve(H, g, A, upper, lower, sense)
        elapsed = time.perf_counter() - t0
        return (elapsed, recover(z)) if exitflag == 1 else None


def reduced_qp(p: QPProblem):
    """The QP ``p`` with its equality rows E x = e eliminated (variable elimination): k dependent
    variables x_D chosen by QR with column pivoting, x_D = N z + t with z the others, and

        H_z = Sᵀ H S,   g_z = Sᵀ (g + H x₀),   rows (A S) z in [l, u] − A x₀,   lb_D ≤ N z + t ≤ ub_D

    with x = S z + x₀ (S = [N; I] in D, F order). Returns (H_z, g_z, A_z, upper, lower) in
    DAQP's order (bounds of z, then the rows), ``recover`` (z -> the whole x) and the dependent
    variables' indices. numpy, for the benchmark: its own cost is not part of the floor.
    Variables fixed by their bounds (the visibility rows' hard slacks) stay variables: the
    comparison's problem has none."""
    eq = p.is_equality
    E, e = p.A[eq], p.l[eq]
    k, n = E.shape
    _, _, pivots = scipy.linalg.qr(E, pivoting=True, mode="economic")
    dep, free = np.sort(pivots[:k]), np.sort(pivots[k:])
    sol = np.linalg.solve(E[:, dep], np.column_stack([E[:, free], e]))
    S = np.zeros((n, len(free)))
    S[dep] = -sol[:, :-1]
    S[free, np.arange(len(free))] = 1.0
    x0 = np.zeros(n)
    x0[dep] = sol[:, -1]
    H_z = S.T @ p.H @ S
    g_z = S.T @ (p.g + p.H @ x0)
    A_in = p.A[~eq]
    shift = A_in @ x0
    bounded = (p.lb[dep] > -INF) | (p.ub[dep] < INF)  # the dependent variables' bounds, as rows
    A_z = np.vstack([A_in @ S, S[dep[bounded]]])
    upper = np.concatenate([p.ub[free], p.u[~eq] - shift, p.ub[dep[bounded]] - x0[dep[bounded]]])
    lower = np.concatenate([p.lb[free], p.l[~eq] - shift, p.lb[dep[bounded]] - x0[dep[bounded]]])
    return (np.ascontiguousarray(H_z), g_z, np.ascontiguousarray(A_z), np.clip(upper, -INF, INF),
            np.clip(lower, -INF, INF), lambda z: S @ z + x0, dep)
