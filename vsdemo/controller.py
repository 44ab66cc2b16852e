"""WholeBodyController: one tick = tasks and constraints -> one QP -> q̈, contact forces, τ.

Decision variables x = [q̈ (nv), f (3 per sole corner, world axes)]. Hard constraints:
floating-base dynamics, contacting feet held (6D acceleration −k J q̇: a residual velocity is
damped), friction pyramids and unilateral normal forces, joint limits (velocity dampers) and
velocity limits, torque limits, self-collision (velocity dampers on distances); the visibility
inequalities of Sec. III are added by the loop (:meth:`add_constraint`). Objectives, weighted
(eq. 32): CoM, base orientation, posture, small regularizers (the base orientation and the
regularizers are additions to the paper's list); the weights are ordered as a pseudo-hierarchy
in the spirit of eq. 33 (see configs/default.yaml; the inequality itself is not checked). A failed
solve never raises out of :meth:`step`: the command falls back to damping the joint velocities
(q̈ = −k q̇) with the last valid forces, and the failure is counted.

Every row constraint and task has ``enabled``: a disabled task leaves the cost, a disabled row
constraint is not computed and its rows are written as inactive (zero, infinite bounds; its
slack columns and the QP layout stay), so it can be switched at run time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .config import ControllerConfig
from .constraints import (
    ContactAcceleration,
    ContactSet,
    FloatingBaseDynamics,
    FrictionCones,
    JointLimits,
    TorqueLimits,
)
from .constraints.self_collision import SelfCollision
from .constraints.torque_limits import joint_torques
from .qp import INF, Bounds, NoSolution, QPLayout, QPProblem, make_solver
from .robot import Robot
from .state import RobotState
from .tasks import (
    Regularization,
    CoMTask,
    ForceRegularization,
    OrientationTask,
    PostureTask,
    Task,
)

GRAVITY = 9.81
TIMING_HISTORY = 200_000  # ticks of timing kept for statistics (1000 s at 5 ms)


@dataclass
class Command:
    qdd: np.ndarray
    forces_N: np.ndarray        # (3 * n_points,) world axes, point-major
    tau_Nm: np.ndarray          # (n_joints,)
    ok: bool                    # False: the fallback command after a failed solve
    relaxed: bool = False       # solved only with the hard visibility slacks free (add_constraint)


@dataclass
class TickTiming:
    model_s: float = 0.0        # pinocchio update + contact Jacobians
    assembly_s: float = 0.0     # tasks/constraints -> QP arrays
    solve_s: float = 0.0

    @property
    def total_s(self) -> float:
        return self.model_s + self.assembly_s + self.solve_s


class TimingHistory:
    """The last ``capacity`` tick timings in a preallocated ring: memory stays flat however long
    the run (a list of objects grew ~2.4 MB per simulated minute in the soak).

    The ring is written through once at creation: np.zeros' pages are only committed by the OS
    when first written, so a zeros ring grows resident memory by 4.8 MB over its first 1000 s."""

    def __init__(self, capacity: int = TIMING_HISTORY):
        self._rows = np.empty((capacity, 3))  # model, assembly, solve [s]
        self._rows.fill(0.0)  # commits every page now
        self._count = 0

    def append(self, t: TickTiming) -> None:
        self._rows[self._count % len(self._rows)] = (t.model_s, t.assembly_s, t.solve_s)
        self._count += 1

    def __len__(self) -> int:
        return min(self._count, len(self._rows))

    def array(self) -> np.ndarray:
        """(n, 3) timings in tick order, oldest first: model, assembly, solve [s]."""
        return self.last(len(self))

    def last(self, n: int) -> np.ndarray:
        """(≤ n, 3) the newest n timings, oldest first, without copying the whole ring (a live
        display asks for the last few hundred ticks many times a second)."""
        n, cap = min(n, len(self)), len(self._rows)
        end = self._count % cap if self._count > cap else self._count
        if n <= end:
            return self._rows[end - n:end]
        return np.concatenate([self._rows[cap - (n - end):], self._rows[:end]])

    def __getitem__(self, i: int) -> TickTiming:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        row = self._rows[(self._count + i if i < 0 else self._count - len(self) + i) % len(self._rows)]
        return TickTiming(*row)

    def __iter__(self):
        return (TickTiming(*row) for row in self.array())


@dataclass
class ControllerStats:
    ticks: int = 0
    qp_failures: int = 0
    relaxed_ticks: int = 0      # ticks whose hard slacks had to be released (infeasible without)
    last_failure: str = ""
    timings: TimingHistory = field(default_factory=TimingHistory)  # the last TIMING_HISTORY ticks


class WholeBodyController:
    def __init__(self, robot: Robot, cfg: ControllerConfig, dt: float, q0: np.ndarray):
        self.robot = robot
        self.cfg = cfg
        self.dt = dt
        nv = robot.nv
        self.state = RobotState(robot)
        self.state.update(q0, np.zeros(nv))

        self.qdd_cols = slice(0, nv)
        n_points = 4 * len(robot.contacts)
        self.n_variables = nv + 3 * n_points
        self.force_cols = slice(nv, self.n_variables)
        self.contacts = ContactSet(robot, self.force_cols)

        c = cfg
        self.weight_N = robot.mass * GRAVITY
        self.com_task = CoMTask(c.com.kp, c.com.kd, c.com.weight, self.qdd_cols, self.state.com)
        self.base_task = OrientationTask(
            "base_orientation", robot.frame_id(robot.cfg.base_link),
            c.base_orientation.kp, c.base_orientation.kd, c.base_orientation.weight, self.qdd_cols,
            np.eye(3),
        )
        self.posture_task = PostureTask(c.posture.kp, c.posture.kd, c.posture.weight, self.qdd_cols, q0[7:])
        self.force_regularization = ForceRegularization(
            c.contacts.force_regularization_weight, self.force_cols, n_points, self.weight_N
        )
        self.tasks: list[Task] = [
            self.com_task,
            self.base_task,
            self.posture_task,
            Regularization(c.acceleration_regularization, self.qdd_cols, nv),
            self.force_regularization,
        ]

        self.dynamics = FloatingBaseDynamics(self.contacts, self.n_variables, nv)
        self.contact_acceleration = ContactAcceleration(self.contacts, self.qdd_cols, c.contacts.foot_acceleration_damping)
        self.friction = FrictionCones(self.contacts, c.contacts.friction_coefficient, c.contacts.min_normal_force_N)
        self.joint_limits = JointLimits(
            robot, self.qdd_cols, dt, c.joint_limits.interactive_fraction,
            c.joint_limits.safety_fraction, c.joint_limits.damper_gain_rad_s,
        )
        self.row_constraints = [self.dynamics, self.contact_acceleration, self.friction]
        if c.joint_limits.enabled_torque_limits:
            self.row_constraints.append(TorqueLimits(self.contacts, self.n_variables, nv, robot.tau_max))
        self.self_collision: SelfCollision | None = None
        sc = c.self_collision
        if sc.enabled:
            self.self_collision = SelfCollision(
                robot, [tuple(p) for p in robot.cfg.self_collision_pairs], self.qdd_cols, dt,
                sc.safety_distance_m, sc.interactive_distance_m, sc.damper_gain_m_s,
            )
            self.row_constraints.append(self.self_collision)
        self.slack_bounds: list[Bounds] = []
        self.layout: QPLayout | None = None  # fixed at the first solve (see finalize)
        self.stats = ControllerStats()
        self._timing = TickTiming()
        self.last_problem: QPProblem | None = None
        self.last_x: np.ndarray | None = None  # the last valid QP solution (q̈, f, slacks)
        self.last_command: Command | None = None

    # ------------------------------------------------------------------ set-up

    def add_task(self, task: Task) -> None:
        """Add an objective (e.g. a visual task, eq. 14): each tick its ``objective()`` adds
        w JᵀJ to H and −w Jᵀr to g. Tasks touch no rows, so one can be added at any time."""
        self.tasks.append(task)

    def add_constraint(self, constraint, slack_weight: float | None = None, hard: bool = True) -> None:
        """Register a row constraint before the first solve.

        With ``slack_weight`` every row gets a slack s ≥ 0 (A x − s ≤ u) costed w/2 ‖s‖² (eq. 15).
        ``hard``: the slacks are held at 0 and released only for a tick whose QP is infeasible
        without them (then re-solved once: the bound gives way, balance does not); otherwise
        they are always free (a soft constraint of weight w).
        """
        if self.layout is not None:
            raise RuntimeError("add_constraint after the QP layout was fixed")
        if slack_weight is not None:
            cols = slice(self.n_variables, self.n_variables + constraint.rows)
            self.n_variables = cols.stop
            constraint.slack_cols = cols
            self.tasks.append(Regularization(slack_weight, cols, constraint.rows, name=f"{constraint.name}_slack"))
            upper = np.zeros(constraint.rows) if hard else np.full(constraint.rows, INF)
            self.slack_bounds.append(Bounds(f"{constraint.name}_slack", np.zeros(constraint.rows), upper, cols))
        self.row_constraints.append(constraint)

    def finalize(self) -> None:
        """Fix the QP layout (rows, variables) and set up the solver once."""
        if self.layout is not None:
            return
        self.layout = QPLayout(self.n_variables, [(k.name, k.rows) for k in self.row_constraints])
        # OSQP works on scaled variables: q̈ in rad/s², forces in units of osqp_force_scale_N.
        scale = np.ones(self.n_variables)
        scale[self.force_cols] = self.cfg.osqp_force_scale_N
        self.solver = make_solver(self.cfg.solver, self.layout, scale=scale, eps=self.cfg.osqp_eps)

    # ------------------------------------------------------------------ one tick

    def update_model(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Pinocchio terms and contact Jacobians for this tick (once per tick, eq. 6 terms)."""
        t0 = time.perf_counter()
        self.state.update(q, v, t)
        self.contacts.update(self.state)
        self._timing.model_s = time.perf_counter() - t0
        self._timing.assembly_s = self._timing.solve_s = 0.0

    def build_problem(self) -> QPProblem:
        """Tasks and constraints at the current model state -> the QP (no solver call)."""
        self.finalize()
        t0 = time.perf_counter()
        s = self.state
        self.force_regularization.set_loaded_points(self.contacts.loaded_points(), self.weight_N)
        objectives = [o for task in self.tasks if task.enabled and task.weight > 0
                      and (o := task.objective(s)).weight > 0]  # (a faded-out visual task: none)
        rows = []
        for k in self.row_constraints:
            if k.enabled:
                rows.append(k.constraint(s))
            else:  # not computed; its rows written as inactive (zero, infinite bounds)
                k.deactivate()
                self.layout.write_inactive(k)
        bounds = [self.joint_limits.bounds(s), self.friction.bounds(), *self.slack_bounds]
        problem = self.layout.assemble(objectives, rows, bounds)
        self._timing.assembly_s = time.perf_counter() - t0
        self.last_problem = problem
        return problem

    def solve(self) -> Command:
        """Build and solve the QP at the current model state; never raises on a failed solve."""
        problem = self.build_problem()
        t0 = time.perf_counter()
        relaxed = False
        try:
            try:
                x = self.solver.solve(problem).x
            except NoSolution:
                hard = [b for b in self.slack_bounds if np.any(b.upper < INF)]  # slacks held at 0
                if not hard:
                    raise
                for b in hard:  # hard visibility bounds give way for this tick only
                    problem.ub[b.cols] = INF
                x = self.solver.solve(problem).x
                relaxed = True
                self.stats.relaxed_ticks += 1
            self.last_x = x
            qdd, forces = x[self.qdd_cols], x[self.force_cols]
            command = Command(qdd, forces, joint_torques(self.state, self.contacts, qdd, forces), True, relaxed)
        except NoSolution as exc:
            command = self._fallback(str(exc))
        self._timing.solve_s = time.perf_counter() - t0
        self.stats.ticks += 1
        self.stats.timings.append(self._timing)
        self.last_command = command
        return command

    def step(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> Command:
        self.update_model(q, v, t)
        return self.solve()

    def _fallback(self, reason: str) -> Command:
        """Safe command after a failed solve: the last valid forces, joints damped toward rest."""
        self.stats.qp_failures += 1
        self.stats.last_failure = reason
        s = self.state
        qdd = np.zeros(self.robot.nv)
        qdd[6:] = -self.cfg.fallback_damping * s.v[6:]
        # (the solver did not run: no slack values either)
        if self.last_command is not None and self.last_command.ok:
            forces = self.last_command.forces_N
        else:
            forces = self.force_regularization.f_ref.copy()
        tau = joint_torques(s, self.contacts, qdd, forces)
        tau = np.clip(tau, -self.robot.tau_max, self.robot.tau_max)
        return Command(qdd, forces, tau, False)
