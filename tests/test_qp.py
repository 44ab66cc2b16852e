"""Each QP term, and the solution's consistency with the hard constraints."""

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from vsdemo.config import load_run_config
from vsdemo.constraints.base import RowConstraint
from vsdemo.constraints.joint_limits import JointLimits
from vsdemo.controller import TickTiming, TimingHistory, WholeBodyController
from vsdemo.qp import INF, Bounds, Constraint, DaqpSolver, NoSolution, Objective, QPLayout, make_solver
from vsdemo.state import RobotState


def make_controller(robot, *sets):
    cfg = load_run_config("stand", assignments=list(sets))
    q0 = robot.neutral_half_sitting()
    return WholeBodyController(robot, cfg.controller, cfg.sim.dt_control_s, q0), q0


def perturbed_state(robot, q0, seed):
    """Half-sitting with small joint offsets and random velocities (both feet still planted)."""
    rng = np.random.default_rng(seed)
    dq = np.zeros(robot.nv)
    dq[6:] = 0.05 * rng.standard_normal(robot.n_joints)
    q = pin.integrate(robot.model, q0, dq)
    v = 0.2 * rng.standard_normal(robot.nv)
    return q, v


def test_fulfilled_tasks_ask_zero_acceleration(robot):
    ctrl, q0 = make_controller(robot)
    ctrl.update_model(q0, np.zeros(robot.nv))
    ctrl.build_problem()
    s = ctrl.state
    for task in (ctrl.com_task, ctrl.base_task, ctrl.posture_task):
        o = task.objective(s)
        np.testing.assert_allclose(o.r, 0.0, atol=1e-12, err_msg=task.name)
    # ... and the QP then keeps the robot still: q̈ ≈ 0, forces carry the weight.
    cmd = ctrl.step(q0, np.zeros(robot.nv))
    assert cmd.ok
    assert np.max(np.abs(cmd.qdd)) < 1e-3
    assert cmd.forces_N[2::3].sum() == pytest.approx(robot.mass * 9.81, rel=1e-6)


def test_unfulfilled_task_asks_acceleration_toward_its_goal(robot):
    ctrl, q0 = make_controller(robot)
    ctrl.com_task.target_m = ctrl.com_task.target_m + np.array([0.0, 0.01, 0.0])
    cmd = ctrl.step(q0, np.zeros(robot.nv))
    J = ctrl.state.J_com
    com_acc = J @ cmd.qdd + ctrl.state.com_drift
    assert com_acc[1] > 0.05  # toward +y, the new goal (kp 20 × 1 cm = 0.2 m/s² asked)


def test_objective_is_the_weighted_least_squares_sum(robot):
    """H, g assembled from the tasks equal the expanded ½ Σ w ‖J x − r‖² (eq. 10, 32)."""
    ctrl, q0 = make_controller(robot)
    q, v = perturbed_state(robot, q0, 1)
    ctrl.update_model(q, v)
    problem = ctrl.build_problem()
    n = ctrl.n_variables
    const = 0.0
    rng = np.random.default_rng(0)
    x = rng.standard_normal(n)
    cost = 0.0
    for task in ctrl.tasks:
        o = task.objective(ctrl.state)
        J = np.zeros((o.J.shape[0], n))
        J[:, o.cols] = o.J
        cost += 0.5 * o.weight * np.sum((J @ x - o.r) ** 2)
        const += 0.5 * o.weight * o.r @ o.r
    np.testing.assert_allclose(0.5 * x @ problem.H @ x + problem.g @ x + const, cost, rtol=1e-10)
    np.testing.assert_allclose(problem.H, problem.H.T, atol=1e-12 * np.abs(problem.H).max())
    assert np.linalg.eigvalsh(problem.H).min() > 0  # strictly convex (regularizers)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solution_satisfies_hard_constraints(robot, solver, seed):
    """Dynamics rows, foot accelerations, friction cones, normal forces: with DAQP the rows in
    newtons (dynamics, cones, normal forces) to 1e-11 of their magnitude, the weight mg (6e-9 N;
    round-off reached 4e-10 N on forces of ~100 N), the feet's accelerations to 1e-8; with OSQP
    to its stated tolerance eps_abs + eps_rel · max(|Ax|, |z|) (scaled by 10 for OSQP's internal
    Ruiz scaling, which measures residuals in its own units), for every row."""
    ctrl, q0 = make_controller(robot, f"controller.solver={solver}")
    q, v = perturbed_state(robot, q0, seed)
    for _ in range(3 if solver == "osqp" else 1):  # OSQP: the warm-started steady state
        cmd = ctrl.step(q, v)
    assert cmd.ok, ctrl.stats.last_failure
    s, c = ctrl.state, ctrl.contacts
    qdd, f = cmd.qdd, cmd.forces_N
    dyn = s.M[:6] @ qdd + s.h[:6] - c.Jc[:, :6].T @ f
    foot_rows = []
    for foot in c.feet:
        fid = robot.contacts[foot].frame_id
        J = s.jacobian(fid)
        foot_rows.append(J @ qdd + s.spatial_drift(fid) + ctrl.cfg.contacts.foot_acceleration_damping * (J @ v))
    foot = np.concatenate(foot_rows)
    F = f.reshape(-1, 3)
    mu = ctrl.cfg.contacts.friction_coefficient
    cone = np.concatenate([np.abs(F[:, 0]) - mu * F[:, 2], np.abs(F[:, 1]) - mu * F[:, 2]])
    normal = ctrl.cfg.contacts.min_normal_force_N - F[:, 2]
    mg = robot.mass * 9.81
    if solver == "daqp":
        tol_N, tol_feet = 1e-11 * mg, 1e-8
    else:
        # OSQP stops at ‖Ax − z‖∞ ≤ eps_abs + eps_rel · max(‖Ax‖∞, ‖z‖∞) on its scaled problem;
        # measured back in physical units, allow 10× that with the rows' magnitude (~mg).
        eps = ctrl.cfg.osqp_eps
        tol_N = tol_feet = 10 * (eps + eps * mg)
    for name, residual, tol in [("dynamics", np.abs(dyn), tol_N), ("feet", np.abs(foot), tol_feet),
                                ("cone", cone, tol_N), ("normal", normal, tol_N)]:
        assert np.max(residual) < tol, (name, np.max(residual), tol)
    tau = cmd.tau_Nm
    assert np.all(np.abs(tau) <= robot.tau_max + 1e-6)


def test_osqp_agrees_with_daqp(robot):
    ctrl_d, q0 = make_controller(robot, "controller.solver=daqp")
    ctrl_o, _ = make_controller(robot, "controller.solver=osqp")
    q, v = perturbed_state(robot, q0, 4)
    x_d = ctrl_d.step(q, v).qdd
    for _ in range(3):
        x_o = ctrl_o.step(q, v).qdd
    # OSQP (ADMM, eps 1e-5) is inexact: within 1 % of the largest acceleration (2.9 rad/s² here;
    # 0.021 off after three warm-started solves, since session 16's dampers act from farther
    # out: more finite bounds slow ADMM down on this random state; 0.008 before)
    assert np.max(np.abs(x_o - x_d)) < 1e-2 * np.max(np.abs(x_d))


def small_layout():
    layout = QPLayout(2, [("row", 1)])
    obj = Objective("o", np.eye(2), np.array([1.0, 1.0]), 1.0, slice(0, 2))
    row = Constraint("row", np.array([[1.0, 1.0]]), np.array([-INF]), np.array([1.0]), slice(0, 2))
    return layout, obj, row


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_small_qp_exact(solver):
    layout, obj, row = small_layout()
    p = layout.assemble([obj], [row], [])
    x = make_solver(solver, layout).solve(p).x
    np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-4 if solver == "osqp" else 1e-10)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_infeasible_problem_raises_no_solution(solver):
    layout, obj, row = small_layout()
    bounds = Bounds("b", np.array([2.0, 2.0]), np.array([3.0, 3.0]), slice(0, 2))  # x0+x1 ≥ 4 > 1
    p = layout.assemble([obj], [row], [bounds])
    with pytest.raises(NoSolution):
        make_solver(solver, layout).solve(p)


def test_failed_solve_falls_back_and_is_counted(robot, monkeypatch):
    ctrl, q0 = make_controller(robot)
    ok = ctrl.step(q0, np.zeros(robot.nv))

    def fail(problem):
        raise NoSolution("forced")

    monkeypatch.setattr(ctrl.solver, "solve", fail)
    v = np.zeros(robot.nv)
    v[6:] = 0.1
    cmd = ctrl.step(q0, v)
    assert not cmd.ok and ctrl.stats.qp_failures == 1 and ctrl.stats.last_failure == "forced"
    np.testing.assert_allclose(cmd.qdd[6:], -ctrl.cfg.fallback_damping * 0.1)
    np.testing.assert_allclose(cmd.forces_N, ok.forces_N)  # the last valid forces
    assert np.all(np.abs(cmd.tau_Nm) <= robot.tau_max)


class ImpossibleRow(RowConstraint):
    """−q̈_j ≤ −1e6 on one joint: far beyond what its velocity bound lets it do in one tick."""

    name, rows = "impossible", 1

    def __init__(self, ctrl, joint):
        self.cols = ctrl.qdd_cols
        A = np.zeros((1, ctrl.robot.nv))
        A[0, 6 + joint] = -1.0
        self._constraint = Constraint(self.name, A, np.array([-INF]), np.array([-1e6]), self.cols)

    def constraint(self, state):
        self._constraint.slack_cols = self.slack_cols  # set by add_constraint, as the image bounds do
        return self._constraint


def test_an_infeasible_hard_bound_gives_way_for_that_tick_and_is_counted(robot):
    """A hard (visibility-like) row the QP cannot meet: its slack is released for the tick, the
    command is a real solution (balance rows kept), and the tick is reported as relaxed."""
    ctrl, q0 = make_controller(robot)
    row = ImpossibleRow(ctrl, 0)
    ctrl.add_constraint(row, slack_weight=1.0, hard=True)
    slack = ctrl.slack_bounds[0].cols
    cmd = ctrl.step(q0, np.zeros(robot.nv))
    assert cmd.ok and cmd.relaxed and ctrl.stats.relaxed_ticks == 1 and ctrl.stats.qp_failures == 0
    assert ctrl.last_x[slack][0] > 1e5 and np.all(ctrl.last_problem.ub[slack] == INF)  # the slack took it
    assert ctrl.last_problem.violation(ctrl.last_x) < 1e-6  # the relaxed problem, balance rows included
    row.enabled = False
    cmd = ctrl.step(q0, np.zeros(robot.nv))  # held at 0 again the next tick
    assert cmd.ok and not cmd.relaxed and ctrl.stats.relaxed_ticks == 1 and np.all(ctrl.last_problem.ub[slack] == 0.0)


def test_kkt_residuals_certify_the_optimum_and_catch_a_wrong_one():
    """min ½‖x − 1‖² s.t. x0 + x1 ≤ 1: x* = (0.5, 0.5), the row's multiplier 0.5 (upper bound)."""
    layout, obj, row = small_layout()
    p = layout.assemble([obj], [row], [])
    solution = make_solver("daqp", layout).solve(p)
    np.testing.assert_allclose(solution.duals, [0.0, 0.0, 0.5], atol=1e-12)
    assert max(p.kkt_residuals(solution.x, solution.duals)) < 1e-12
    stationarity, _ = p.kkt_residuals(np.array([0.4, 0.6]), solution.duals)  # feasible, not optimal
    assert stationarity == pytest.approx(0.1)
    _, complementarity = p.kkt_residuals(np.array([0.3, 0.3]), np.array([0.0, 0.0, 0.5]))  # row slack
    assert complementarity == pytest.approx(0.5 * 0.4)
    _, wrong_sign = p.kkt_residuals(solution.x, np.array([0.0, 0.0, -0.5]))  # presses on l = −INF
    assert wrong_sign > 1e10


def test_daqp_duals_certify_the_controller_qp(robot):
    """On the whole-body QP (a perturbed standing state), DAQP's solution and multipliers meet
    the optimality conditions: what the solver benchmark's "exact" reference rests on."""
    ctrl, q0 = make_controller(robot)
    q, v = perturbed_state(robot, q0, 5)
    ctrl.update_model(q, v)
    p = ctrl.build_problem()
    solution = ctrl.solver.solve(p)
    assert solution.duals is not None and solution.duals.shape == (p.n + len(p.l),)
    assert p.violation(solution.x) < 1e-8
    stationarity, complementarity = p.kkt_residuals(solution.x, solution.duals)
    assert stationarity < 1e-8 and complementarity < 1e-8
    assert np.count_nonzero(solution.duals) >= 18  # the equality rows at least


def test_the_benchmark_floors_reduced_qp_has_the_same_optimum(robot):
    """vsdemo/bench_floor.py times DAQP on the controller's QP with its equality rows
    eliminated: that reduced QP must be the same problem (same optimum, equalities met)."""
    from vsdemo.bench_floor import reduced_qp

    ctrl, q0 = make_controller(robot, "controller.self_collision.enabled=false")
    q, v = perturbed_state(robot, q0, 7)
    ctrl.update_model(q, v)
    p = ctrl.build_problem()
    x_full = ctrl.solver.solve(p).x
    H, g, A, upper, lower, recover, dependent = reduced_qp(p)
    assert H.shape == (p.n - 18, p.n - 18)  # dynamics (6) and both feet (12) eliminated
    import daqp

    z, _, exitflag, _ = daqp.solve(H, g, A, upper, lower, np.zeros(len(upper), dtype=np.int32))
    assert exitflag == 1
    x = recover(z)
    eq = p.is_equality
    np.testing.assert_allclose(p.A[eq] @ x, p.l[eq], atol=1e-9)
    assert p.violation(x) < 1e-8
    np.testing.assert_allclose(x[:robot.nv], x_full[:robot.nv], atol=1e-7)  # q̈ [rad/s²]
    # Upper bounds that bind where the elimination changes them: an eliminated variable's (a leg
    # joint's q̈: it became a row), a kept variable's, and a row's that touches eliminated ones
    # (a torque limit: its bound is shifted by A_D t).
    eliminated = set(dependent.tolist())
    joint = next(int(j) for j in dependent if j >= 6)
    kept = next(j for j in range(6, robot.nv) if j not in eliminated)
    torque = next(i for i in np.flatnonzero(~eq & (p.u < INF)) if np.any(p.A[i, dependent] != 0.0))
    p.ub[joint] = x_full[joint] - 0.5
    p.ub[kept] = x_full[kept] - 0.5
    p.u[torque] = p.A[torque] @ x_full - 0.5
    x_full = ctrl.solver.solve(p).x
    H, g, A, upper, lower, recover, _ = reduced_qp(p)
    z, _, exitflag, _ = daqp.solve(H, g, A, upper, lower, np.zeros(len(upper), dtype=np.int32))
    x = recover(z)
    assert exitflag == 1 and p.violation(x) < 1e-8
    np.testing.assert_allclose(x, x_full, atol=1e-6)


def test_daqp_eliminates_trailing_fixed_variables_exactly():
    """x = [a, b, s] with s fixed by its bounds (lb = ub, a hard slack): DAQP gets the problem
    on (a, b) only; the answer equals the one with s held by an equality row instead."""
    rng = np.random.default_rng(3)
    M = rng.standard_normal((3, 3))
    H, g = M @ M.T + np.eye(3), rng.standard_normal(3)
    row = np.array([[1.0, 2.0, -1.0]])
    fixed = QPLayout(3, [("row", 1)])
    p = fixed.problem
    p.H[:], p.g[:], p.A[:] = H, g, row
    p.l[:], p.u[:] = -INF, -3.0  # binds (unconstrained: row·x = −2.33)
    p.lb[:], p.ub[:] = [-INF, -INF, 0.7], [INF, INF, 0.7]
    x = make_solver("daqp", fixed).solve(p).x
    by_row = QPLayout(3, [("row", 1), ("s", 1)])
    q = by_row.problem
    q.H[:], q.g[:] = H, g
    q.A[:] = [row[0], [0.0, 0.0, 1.0]]
    q.l[:], q.u[:] = [-INF, 0.7], [-3.0, 0.7]
    q.is_equality[1] = True
    x_ref = make_solver("daqp", by_row).solve(q).x
    assert x[2] == 0.7
    np.testing.assert_allclose(x, x_ref, atol=1e-12)
    assert row[0] @ x == pytest.approx(-3.0)  # the row acts, through the eliminated s
    # The multipliers of the whole problem, s's bound included (on request), certify x as its optimum.
    assert make_solver("daqp", fixed).solve(p).duals is None
    solution = DaqpSolver(fixed, full_duals=True).solve(p)
    assert solution.duals.shape == (3 + 1,)
    assert max(p.kkt_residuals(solution.x, solution.duals)) < 1e-10
    assert abs(solution.duals[2]) > 1e-3  # s's bound holds it (it would move if let go)


RESIDENT_GROWTH = """
import os, sys
from vsdemo.controller import TimingHistory
def resident():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
before = resident()
history = TimingHistory(200_000)
print(resident() - before)
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc")
def test_timing_history_memory_is_committed_up_front():
    """The ring's pages are resident from the start (np.zeros' would be committed only as the
    ticks reach them: resident memory then grows for the first 1000 s of a run). A fresh
    interpreter, so that the ring cannot reuse pages freed by earlier tests."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", RESIDENT_GROWTH], capture_output=True, text=True,
                         cwd=root, check=True)
    assert int(out.stdout.split()[-1]) >= 0.9 * 200_000 * 3 * 8, out.stdout
    history = TimingHistory(4)
    history.append(TickTiming(1e-4, 2e-4, 3e-4))
    assert len(history) == 1 and history[-1].total_s == pytest.approx(6e-4)


def test_timing_history_last_n_in_tick_order_across_the_wrap():
    history = TimingHistory(5)
    for k in range(12):  # wraps twice: rows hold ticks 7..11
        history.append(TickTiming(float(k), 0.0, 0.0))
    assert history.last(3)[:, 0].tolist() == [9.0, 10.0, 11.0]
    assert history.last(4)[:, 0].tolist() == [8.0, 9.0, 10.0, 11.0]  # across the ring's end
    assert history.last(99)[:, 0].tolist() == history.array()[:, 0].tolist() == [7.0, 8.0, 9.0, 10.0, 11.0]
    history = TimingHistory(5)
    history.append(TickTiming(1.0, 0.0, 0.0))
    assert history.last(3)[:, 0].tolist() == [1.0]


def test_joint_limit_bounds_are_the_velocity_dampers(robot):
    """The q̈ bounds of joint_limits.py against its docstring's formulas, written out, for
    joints far from, inside the interactive zone of, past the safety distance of and beyond
    each limit, with velocities toward and away from them."""
    dt, f_i, f_s, xi = 0.005, 0.1, 0.01, 0.5
    limits = JointLimits(robot, slice(0, robot.nv), dt, f_i, f_s, xi)
    rng = np.random.default_rng(5)
    lo_q, hi_q = robot.q_lower, robot.q_upper
    span = hi_q - lo_q
    q = robot.neutral_half_sitting()
    v = np.zeros(robot.nv)
    fractions = np.tile([-0.02, 0.005, 0.05, 0.5, 0.95, 0.995, 1.02], robot.n_joints)[: robot.n_joints]
    q[7:] = lo_q + rng.permutation(fractions) * span
    v[6:] = rng.uniform(-2.0, 2.0, robot.n_joints)
    state = RobotState(robot)
    state.update(q, v)
    b = limits.bounds(state)
    d_low, d_up = q[7:] - lo_q, hi_q - q[7:]
    d_i, d_s = f_i * span, f_s * span
    v_lo = np.where(d_low < d_i, -xi * (d_low - d_s) / (d_i - d_s), -np.inf)
    v_hi = np.where(d_up < d_i, xi * (d_up - d_s) / (d_i - d_s), np.inf)
    v_lo, v_hi = np.maximum(v_lo, -robot.v_max), np.minimum(v_hi, robot.v_max)
    v_lo = np.minimum(v_lo, v_hi)
    np.testing.assert_allclose(b.lower, (v_lo - v[6:]) / dt, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(b.upper, (v_hi - v[6:]) / dt, rtol=1e-12, atol=1e-9)
    assert b.cols == slice(6, robot.nv)


def test_a_foot_out_of_contact_carries_no_force_and_its_rows_are_free(robot):
    """ContactSet.in_contact (nothing switches it yet: no contact detection, both feet stay down;
    walking would): a lifted foot's corner forces are bounded to 0, its acceleration rows become
    free inequalities, and the weight goes to the other foot; put down again, all is restored."""
    ctrl, q0 = make_controller(robot)
    ctrl.step(q0, np.zeros(robot.nv))
    contacts, rows = ctrl.contacts, ctrl.layout.slices["contact_acceleration"]
    lifted = contacts.feet[1]
    both = ctrl.last_x[ctrl.force_cols].reshape(-1, 3)
    contacts.in_contact[lifted] = False
    cmd = ctrl.step(q0, np.zeros(robot.nv))
    p, forces = ctrl.last_problem, cmd.forces_N.reshape(-1, 3)
    assert cmd.ok and np.all(forces[4:] == 0.0) and forces[:4, 2].sum() > 0.9 * ctrl.weight_N
    assert np.all(p.u[rows][6:] == INF) and np.all(p.l[rows][6:] == -INF) and not p.is_equality[rows].any()
    assert np.allclose(p.l[rows][:6], p.u[rows][:6])  # the standing foot keeps its equality
    contacts.in_contact[lifted] = True
    cmd = ctrl.step(q0, np.zeros(robot.nv))
    assert ctrl.last_problem.is_equality[rows].all()
    np.testing.assert_allclose(cmd.forces_N.reshape(-1, 3), both, atol=1e-6)
