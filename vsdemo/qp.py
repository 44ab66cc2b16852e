"""The whole-body QP: plain data from tasks and constraints, a fixed layout, two solver backends.

    min_x  ½ xᵀ H x + gᵀ x      s.t.   lb ≤ x ≤ ub,   l ≤ A x ≤ u   (rows with l = u are equalities)

built as the weighted sum of eq. 32: every :class:`Objective` is a least-squares term
``w/2 ‖J x − r‖²``, i.e. H += w JᵀJ and g −= w Jᵀr (eq. 10 with eq. 12-14 expanded). Tasks and
constraints never call a solver; :class:`QPLayout` fixes the row count of every constraint at
set-up, so the sparsity pattern never changes (inactive rows get infinite bounds) and OSQP can
update in place instead of re-setting up. A failed solve raises :class:`NoSolution`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

INF = 1e20  # "no bound": finite, so that sums and differences of bounds never meet inf − inf; below
            # both solvers' own infinity (1e30), a bound no solution comes near (DAQP took the same
            # time on the controller's QPs with 1e30 or np.inf, session 15)
_INACTIVE = ("inactive",)  # QPLayout._written marker of a disabled constraint's rows


class NoSolution(RuntimeError):
    """The solver did not return a usable solution (status in the message)."""


@dataclass
class Objective:
    """``weight/2 ‖J x[cols] − r‖²``. ``identity``: J is the identity on ``cols`` (a regularizer,
    the posture task), so H gets ``weight`` on its diagonal and no product is formed.

    Tasks keep one Objective and refresh it every tick, its arrays rewritten in place or its J and
    r bound to this tick's arrays (which may be :class:`vsdemo.state.RobotState`'s own, rewritten
    at its next update): it holds the values of the last ``objective()`` call only (copy them to
    keep them)."""

    name: str
    J: np.ndarray
    r: np.ndarray
    weight: float
    cols: slice
    identity: bool = False


@dataclass
class Constraint:
    """``lower ≤ A x[cols] − s ≤ upper``; an equality when ``equality`` (then lower == upper).

    ``slack_cols``: one slack variable per row (eq. 15), entering with −I (so s ≥ 0 relaxes the
    upper bound only: the rows given slacks have no lower one); none when None."""

    name: str
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    cols: slice
    equality: bool = False
    slack_cols: slice | None = None
    constant: bool = False  # the same A and bounds every tick: written into the QP once


@dataclass
class Bounds:
    """``lower ≤ x[cols] ≤ upper``: simple bounds, intersected with other bounds on the same x."""

    name: str
    lower: np.ndarray
    upper: np.ndarray
    cols: slice


@dataclass
class QPProblem:
    H: np.ndarray
    g: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    l: np.ndarray
    u: np.ndarray
    is_equality: np.ndarray  # (m,) bool

    @property
    def n(self) -> int:
        return self.H.shape[0]

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of any bound or row by x (0 when feasible)."""
        Ax = self.A @ x
        return float(
            max(
                np.max(self.lb - x, initial=0.0), np.max(x - self.ub, initial=0.0),
                np.max(self.l - Ax, initial=0.0), np.max(Ax - self.u, initial=0.0),
            )
        )

    def kkt_residuals(self, x: np.ndarray, duals: np.ndarray) -> tuple[float, float]:
        """How far (x, duals) is from the optimality conditions of this QP, as largest entries:
        stationarity ‖H x + g + λ_b + Aᵀ λ_r‖∞ and complementarity max |λᵢ| · (distance of
        constraint i to the bound its multiplier's sign presses on: λᵢ > 0 the upper, λᵢ < 0
        the lower). With x feasible (:meth:`violation`), both 0 means x is the exact optimum.
        ``duals``: (n + m,) multipliers of the simple bounds then the rows (DAQP's convention)."""
        n = self.n
        lam_b, lam_r = duals[:n], duals[n:]
        stationarity = self.H @ x + self.g + lam_b + self.A.T @ lam_r
        value = np.concatenate([x, self.A @ x])
        lower, upper = np.concatenate([self.lb, self.l]), np.concatenate([self.ub, self.u])
        gap = np.where(duals > 0, upper - value, np.where(duals < 0, value - lower, 0.0))
        return float(np.max(np.abs(stationarity))), float(np.max(np.abs(duals * gap), initial=0.0))


class QPLayout:
    """Fixed rows of the problem: the constraint names and sizes given at set-up, in order.

    Fixed sparsity: a constraint's rows outside its ``cols`` (zeros, and −I on its slack
    columns) are written once, at its first assembly; afterwards only ``A[rows, cols]`` and the
    bounds are rewritten (constant constraints not at all)."""

    def __init__(self, n: int, rows: list[tuple[str, int]]):
        self.n = n
        self.slices: dict[str, slice] = {}
        start = 0
        for name, count in rows:
            self.slices[name] = slice(start, start + count)
            start += count
        self.m = start
        self._written: dict[str, tuple] = {}  # constraint name -> (cols, slack_cols, constant) written
        self.problem = QPProblem(
            H=np.zeros((n, n)), g=np.zeros(n), lb=np.full(n, -INF), ub=np.full(n, INF),
            A=np.zeros((self.m, n)), l=np.full(self.m, -INF), u=np.full(self.m, INF),
            is_equality=np.zeros(self.m, dtype=bool),
        )
        self._H_diagonal = self.problem.H.reshape(-1)[:: n + 1]  # a writable view of H's diagonal

    def assemble(
        self, objectives: list[Objective], constraints: list[Constraint], bounds: list[Bounds]
    ) -> QPProblem:
        p = self.problem
        p.H.fill(0.0)
        p.g.fill(0.0)
        for o in objectives:  # eq. 10: H += w JᵀJ, g −= w Jᵀr
            if o.identity:
                self._H_diagonal[o.cols] += o.weight
                p.g[o.cols] -= o.weight * o.r
            else:
                Jw_T = o.J.T * o.weight
                p.H[o.cols, o.cols] += Jw_T @ o.J
                p.g[o.cols] -= Jw_T @ o.r
        p.lb.fill(-INF)
        p.ub.fill(INF)
        for b in bounds:
            np.maximum(p.lb[b.cols], b.lower, out=p.lb[b.cols])
            np.minimum(p.ub[b.cols], b.upper, out=p.ub[b.cols])
        for c in constraints:
            self._write(p, c)
        for b in (p.l, p.u):  # ±inf from a constraint -> ±INF: both solvers want finite bounds
            np.maximum(b, -INF, out=b)
            np.minimum(b, INF, out=b)
        return p

    def _write(self, p: QPProblem, c: Constraint) -> None:
        rows = self.slices[c.name]
        key = (c.cols, c.slack_cols, c.constant)
        if self._written.get(c.name) == key:
            if c.constant:
                return
        else:  # first write (or new columns): the whole rows
            if c.A.shape[0] != rows.stop - rows.start:
                raise ValueError(f"constraint {c.name}: {c.A.shape[0]} rows, layout has {rows.stop - rows.start}")
            p.A[rows] = 0.0
            if c.slack_cols is not None:
                p.A[rows, c.slack_cols] = -np.eye(rows.stop - rows.start)
            self._written[c.name] = key
        p.A[rows, c.cols] = c.A
        p.l[rows], p.u[rows] = c.lower, c.upper  # clipped to ±INF once for all rows (assemble)
        p.is_equality[rows] = c.equality

    def write_inactive(self, c) -> None:
        """A disabled constraint's rows: zero on its columns, infinite bounds, so they never act
        (the layout and the slack columns stay as they are). Written once while it stays disabled."""
        if self._written.get(c.name) == _INACTIVE:
            return
        p, rows = self.problem, self.slices[c.name]
        p.A[rows, c.cols] = 0.0
        p.l[rows] = -INF
        p.u[rows] = INF
        p.is_equality[rows] = False
        self._written[c.name] = _INACTIVE  # no key of _write: the whole rows are rewritten when enabled


@dataclass
class Solution:
    x: np.ndarray
    solve_time_s: float
    iterations: int
    duals: np.ndarray | None = None  # multipliers of bounds then rows (QPProblem.kkt_residuals), if known


class DaqpSolver:
    """DAQP: exact dual active-set; dense; simple bounds passed as such; equalities by sense 5.

    DAQP's cost is its set-up, a dense factorization of H and the product of every row with
    it: O(n²(n/3 + m/2)). Variables fixed by their bounds (lb = ub) at the END of x, i.e. hard
    slacks not released (the controller appends slack columns last), are eliminated before the
    call: the same QP on fewer variables (on replayed gaze_occlusion problems, leaving out its
    5 slack columns took the solve from 112 to 87 µs, median). Rows with infinite bounds cost
    next to nothing (DAQP skips zero rows; dropping them saved 2-3 %): the rows stay whole.

    ``Solution.duals``: DAQP's multipliers of the problem it solved; with variables eliminated,
    those of the whole problem only when ``full_duals`` (the eliminated bounds' multipliers from
    stationarity: ~4 µs a solve, for a KKT certificate; the controller does not need them).
    """

    name = "daqp"

    def __init__(self, layout: QPLayout, full_duals: bool = False, **_):
        import daqp

        self._daqp = daqp
        self.layout = layout
        self.full_duals = full_duals
        n, m = layout.n, layout.m
        self._bu = np.empty(n + m)
        self._bl = np.empty(n + m)
        self._sense = np.zeros(n + m, dtype=np.int32)

    def solve(self, p: QPProblem) -> Solution:
        n = p.n
        # k: the variables kept; x[k:] = lb[k:] = ub[k:] (a trailing run of fixed variables)
        free = np.flatnonzero(p.lb != p.ub)
        k = int(free[-1]) + 1 if len(free) else n
        H, g, A, l, u = p.H, p.g, p.A, p.l, p.u
        if k < n:
            x_fixed = p.lb[k:]
            H, g, A = H[:k, :k].copy(), g[:k], A[:, :k]
            if x_fixed.any():  # fixed values enter the cost and the rows (hard slacks are 0)
                g = g + p.H[:k, k:] @ x_fixed
                shift = p.A[:, k:] @ x_fixed
                l, u = l - shift, u - shift
        end = k + len(l)
        bu, bl, sense = self._bu[:end], self._bl[:end], self._sense[:end]
        bu[:k], bu[k:] = p.ub[:k], u
        bl[:k], bl[k:] = p.lb[:k], l
        sense[:k] = 0
        np.multiply(p.is_equality, 5, out=sense[k:])  # sense 5: equality
        t0 = time.perf_counter()
        x, _, exitflag, info = self._daqp.solve(H, g, A, bu, bl, sense)
        elapsed = time.perf_counter() - t0
        if exitflag != 1 or not np.all(np.isfinite(x)):
            raise NoSolution(f"daqp exitflag {exitflag}")
        x_full = np.empty(n)
        x_full[:k], x_full[k:] = x, p.lb[k:]
        duals = None
        if "lam" in info and (k == n or self.full_duals):  # else the controller does not need them
            lam = np.asarray(info["lam"], dtype=float)
            if k == n:
                duals = lam
            else:  # an eliminated variable's bound takes what stationarity leaves
                duals = np.empty(n + len(p.l))
                duals[:k], duals[n:] = lam[:k], lam[k:]
                duals[k:n] = -(p.H[k:] @ x_full + p.g[k:] + duals[n:] @ p.A[:, k:])
        return Solution(x_full, elapsed, int(info.get("iterations", 0)), duals)


class OsqpSolver:
    """OSQP: set up once with a dense-pattern sparse structure, then update + warm start.

    Variables are scaled (x = D y) so that forces and accelerations have similar magnitude:
    OSQP's ADMM converges poorly on badly scaled problems.
    """

    name = "osqp"

    def __init__(self, layout: QPLayout, scale: np.ndarray | None = None, eps: float = 1e-5):
        import osqp

        self._osqp = osqp
        self.layout = layout
        n, m = layout.n, layout.m
        self.D = np.ones(n) if scale is None else np.asarray(scale, dtype=float)
        # Full (dense) patterns: upper triangle of H, all of [I; A]. Structural zeros stay.
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        self._P_rows, self._P_cols = _csc_coordinates(P)
        A = sp.csc_matrix(np.vstack([np.eye(n), np.ones((m, n))]))
        self._A_rows, self._A_cols = _csc_coordinates(A)
        self._Afull = np.zeros((n + m, n))
        self._Afull[:n] = np.eye(n)  # bound rows, on the scaled variables y = x / D
        self._l = np.empty(n + m)
        self._u = np.empty(n + m)
        self.eps = eps
        self._solver = None
        self._P_template, self._A_template = P, A

    def _scaled(self, p: QPProblem):
        D = self.D
        n = p.n
        H = p.H * np.outer(D, D)
        g = p.g * D
        self._Afull[n:] = p.A * D
        self._l[:n], self._u[:n] = p.lb / D, p.ub / D
        self._l[n:], self._u[n:] = p.l, p.u
        return H, g

    def solve(self, p: QPProblem) -> Solution:
        H, g = self._scaled(p)
        Px = H[self._P_rows, self._P_cols]
        Ax = self._Afull[self._A_rows, self._A_cols]
        t0 = time.perf_counter()
        if self._solver is None:
            P = self._P_template.copy()
            P.data = Px
            A = self._A_template.copy()
            A.data = Ax
            self._solver = self._osqp.OSQP()
            self._solver.setup(
                P, g, A, self._l, self._u, eps_abs=self.eps, eps_rel=self.eps, verbose=False,
                polishing=False, max_iter=4000, adaptive_rho=True,
            )
        else:
            self._solver.update(q=g, l=self._l, u=self._u, Px=Px, Ax=Ax)
        res = self._solver.solve(raise_error=False)
        elapsed = time.perf_counter() - t0
        status = res.info.status_val
        if status != self._osqp.SolverStatus.OSQP_SOLVED or not np.all(np.isfinite(res.x)):
            raise NoSolution(f"osqp status {res.info.status}")
        return Solution(np.asarray(res.x) * self.D, elapsed, int(res.info.iter))


def _csc_coordinates(M: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) of every stored entry of a CSC matrix, in its data order."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.copy(), cols


def make_solver(name: str, layout: QPLayout, scale: np.ndarray | None = None, eps: float = 1e-5):
    if name == "daqp":
        return DaqpSolver(layout)
    if name == "osqp":
        return OsqpSolver(layout, scale=scale, eps=eps)
    raise ValueError(f"unknown solver {name!r}")
