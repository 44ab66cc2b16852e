"""The visibility inequalities (eq. 25-31): activation logic, rows against a finite-difference
prediction of the feature motion, side choice of the occlusion "or", and degenerate inputs."""

import numpy as np
import pinocchio as pin
import pytest

from conftest import random_motion
from vsdemo.camera import PinholeCamera, points_in_camera
from vsdemo.constraints.image_bounds import INF, FieldOfView, OcclusionAvoidance, avoidance_rhs
from vsdemo.state import RobotState

DT = 0.005
CAMERA = PinholeCamera.from_horizontal_fov(320, 240, 1.0, 0.05, 10.0)


def test_activation_walk_free_interactive_past_safety():
    """ē = 1, δ_s = 0.1, δ_i = 0.3: e_s = 0.9, e_i = 0.7; the row acts from one ramp (δ_i − δ_s)
    before e_i, e = 0.5, where it allows a step of 2ξ − ξ_off (DAMPER_REACH). The allowed step
    shrinks to ξ − ξ_off at e_i, −ξ_off at e_s, and keeps decreasing (pushing back) past e_s,
    still active, down to a recede of ξ + ξ_off per step one ramp past e_s, and no more deeper."""
    xi, xi_off = 0.01, 0.001
    e = [0.0, 0.49, 0.5001, 0.7, 0.8, 0.9, 0.95, 1.0, 1.1, 1.2, 5.0]
    rhs = [avoidance_rhs(e_k, 1.0, 0.1, 0.3, xi, xi_off) for e_k in e]
    assert [r is not None for r in rhs] == [False, False] + [True] * 9
    np.testing.assert_allclose(rhs[2], xi * (0.5001 - 0.9) / (0.7 - 0.9) - xi_off)  # ~2ξ − ξ_off
    np.testing.assert_allclose(rhs[3], xi - xi_off)              # at the interactive bound
    np.testing.assert_allclose(rhs[4], 0.5 * xi - xi_off)        # halfway: half the step
    np.testing.assert_allclose(rhs[5], -xi_off)                  # at the safety bound: recede
    assert rhs[6] < rhs[5] and rhs[7] < rhs[6] and rhs[8] < rhs[7]  # past it: pushed back harder
    np.testing.assert_allclose(rhs[7], -0.5 * xi - xi_off)
    np.testing.assert_allclose(rhs[8:], -xi - xi_off)            # at most ξ + ξ_off, however deep


def test_nan_or_infinite_feature_is_inactive():
    for e_k in (np.nan, np.inf):
        assert avoidance_rhs(e_k, 1.0, 0.1, 0.3, 0.01, 0.0) is None


@pytest.fixture(scope="module")
def moving_state(robot):
    return random_motion(robot, 3, q_scale=0.05, v_scale=0.4, a_scale=3.0)


def to_world(T, P_camera) -> np.ndarray:
    """Camera-frame points (N, 3) to world points."""
    return np.asarray(P_camera, float) @ T.rotation.T + T.translation


def project(robot, q, P_world):
    s = RobotState(robot)
    s.update(q, np.zeros(robot.nv))
    P = points_in_camera(s.placement(robot.camera_frame_id), P_world)
    return P[:, :2] / P[:, 2:3]


def displacement_gap(robot, moving_state, dt, use_Le_dot):
    """max |predicted − actual| one-step displacement of 3 occluder points (all rows active)."""
    q, v, a, state = moving_state
    T = state.placement(robot.camera_frame_id)
    P_world = to_world(T, [[0.3, -0.2, 1.5], [-0.4, 0.25, 2.0], [0.1, 0.1, 0.8]])
    # Huge interactive margin: every row active (the side each point is held beyond is fixed).
    occ = OcclusionAvoidance(CAMERA, robot.camera_frame_id, slice(0, robot.nv), P_world, dt,
                             safety_px=1000.0, interactive_px=5000.0, xi=0.01, xi_off=0.0, use_Le_dot=use_Le_dot)
    c = occ.constraint(state)
    assert occ.active.all()
    x, y, _ = occ.projected.T
    inward = np.array([1.0, -1.0, 1.0, -1.0])[occ.side]  # the row bounds inward·e ≤ ē
    axis = np.array([0, 0, 1, 1])[occ.side]
    e_k = inward * np.stack([x, y], 1)[np.arange(3), axis]
    e_bar = inward * np.array(occ.bounds_xy)[occ.side]
    f = np.where(axis == 0, CAMERA.fx, CAMERA.fy)
    rhs = np.array([avoidance_rhs(*row, 0.01, 0.0) for row in zip(e_k, e_bar, 1000.0 / f, 5000.0 / f)])
    # Row: A q̈ ≤ u with u = (rhs − ė Δt)/(½Δt²) − drift, so ė Δt + ½Δt²(A q̈ + drift) = rhs − ½Δt²(u − A q̈).
    predicted = rhs - 0.5 * dt * dt * (c.upper - c.A @ a)
    moved = pin.integrate(robot.model, q, v * dt + 0.5 * a * dt * dt)
    actual = inward * (project(robot, moved, P_world) - project(robot, q, P_world))[np.arange(3), axis]
    return np.max(np.abs(predicted - actual))


def test_rows_predict_the_feature_displacement_to_second_order(robot, moving_state):
    """Apply q̈ for one Δt in the model: the displacement the rows predict (eq. 25, recovered
    from A and b) matches the actual one up to O(Δt³): halving Δt divides the gap by ~8. Without
    the L̇e term the prediction is only first-order accurate in ë: the gap shrinks by ~4."""
    with_Le = [displacement_gap(robot, moving_state, dt, True) for dt in (DT, DT / 2)]
    without = [displacement_gap(robot, moving_state, dt, False) for dt in (DT, DT / 2)]
    assert with_Le[0] < 1e-6
    assert with_Le[0] / with_Le[1] > 6.5, with_Le
    assert without[0] / without[1] < 5.0, without
    assert without[0] > 5 * with_Le[0], (without, with_Le)


def test_fov_rows_fixed_count_and_inactive_when_lost_or_behind(robot, moving_state):
    q, _, _, _ = moving_state
    state = RobotState(robot)
    state.update(q, np.zeros(robot.nv))  # at rest: the row's bound is the avoidance function alone
    fov = FieldOfView(CAMERA, robot.camera_frame_id, slice(0, robot.nv), 3, DT, 8.0, 30.0, 0.003, 1e-4)
    x_hi = CAMERA.pixel_to_normalized(CAMERA.width - 2.0, 0)[0]  # 2 px from the right border
    fov.set_points(np.array([x_hi, x_hi, 0.0]), np.zeros(3), np.array([1.0, -1.0, 1.0]),
                   np.array([True, True, False]))
    c = fov.constraint(state)
    assert c.A.shape == (12, robot.nv) and fov.rows == 12
    assert fov.active[0] and not fov.active[1:4].any()   # only point 0's x-upper row
    assert not fov.active[4:].any()                      # point 1 behind the camera, point 2 lost
    assert np.all(c.upper[4:] == INF)
    assert c.upper[0] < 0  # past the safety bound: it must move back (a negative feature accel.)


def test_occlusion_side_is_chosen_then_locked(robot, moving_state):
    _, _, _, state = moving_state
    T = state.placement(robot.camera_frame_id)
    x_lo = CAMERA.pixel_to_normalized(0.0, 0)[0]
    # A point just left of the image (outside by 10 px), near the vertical middle.
    X = (x_lo - 10 / CAMERA.fx) * 2.0
    P_world = to_world(T, [[X, 0.0, 2.0]])
    occ = OcclusionAvoidance(CAMERA, robot.camera_frame_id, slice(0, robot.nv), P_world, DT, 8.0, 30.0, 0.003, 1e-4)
    occ.constraint(state)
    assert occ.side[0] == 0 and occ.active[0]            # held beyond the LEFT side, active (10 < 30 px)
    # Move it to the top-left, farther beyond the top than the left: the side stays locked.
    P_world2 = to_world(T, [[X, -0.9 * 2.0, 2.0]])
    occ.points_world = P_world2
    occ.constraint(state)
    assert occ.side[0] == 0
    # Far out of the interactive zone the row frees, and the side is chosen again.
    occ.points_world = to_world(T, [[4 * X, -5.0, 2.0]])
    occ.constraint(state)
    assert not occ.active[0]
    occ.constraint(state)
    assert occ.side[0] == 2                              # now beyond the TOP


def test_occluder_behind_camera_is_inactive(robot, moving_state):
    _, _, _, state = moving_state
    T = state.placement(robot.camera_frame_id)
    occ = OcclusionAvoidance(CAMERA, robot.camera_frame_id, slice(0, robot.nv),
                             to_world(T, [[0.0, 0.0, -1.0]]), DT, 8.0, 30.0, 0.003, 1e-4)
    c = occ.constraint(state)
    assert not occ.active[0] and c.upper[0] == INF


def test_bad_margins_refused():
    with pytest.raises(ValueError, match="interactive margin"):
        FieldOfView(CAMERA, 0, slice(0, 3), 1, DT, 30.0, 8.0, 0.003, 1e-4)


def test_disabled_fov_lets_the_feature_cross_and_reenabling_restores_the_rows(robot):
    """A gaze goal beyond the right border pulls a feature that is already in the interactive
    zone: the FoV row holds it (A q̈ ≤ u); disabled, its rows are zero with infinite bounds and
    the solution crosses the bound it had; enabled again, the rows come back and hold."""
    from vsdemo.config import load_run_config
    from vsdemo.controller import WholeBodyController
    from vsdemo.perception import PointEstimate
    from vsdemo.qp import INF as QP_INF
    from vsdemo.tasks.ibvs import ImagePointTask

    cfg = load_run_config("stand")
    q0 = robot.neutral_half_sitting()
    ctrl = WholeBodyController(robot, cfg.controller, DT, q0)
    x = CAMERA.pixel_to_normalized(CAMERA.width - 15.0, 0)[0]  # 15 px from the border: interactive
    gaze = ImagePointTask("gaze", robot.camera_frame_id, 400.0, 40.0, 1e4, ctrl.qdd_cols, robot.nv,
                          (x + 0.3, 0.0), True, 0.0, DT)
    gaze.set_feature(PointEstimate(x, 0.0, 1.5, visible=True))
    ctrl.tasks.append(gaze)
    fov = FieldOfView(CAMERA, robot.camera_frame_id, ctrl.qdd_cols, 1, DT, 8.0, 30.0, 0.003, 1e-4)
    fov.set_points(np.array([x]), np.array([0.0]), np.array([1.5]), np.array([True]))
    ctrl.add_constraint(fov, slack_weight=1e4, hard=True)
    rows = None

    def step():
        nonlocal rows
        ctrl.step(q0, np.zeros(robot.nv))
        p, x_qp, active = ctrl.last_problem, ctrl.last_x, fov.active.copy()
        rows = ctrl.layout.slices["fov"]
        own = fov.constraint(ctrl.state)  # the rows as the constraint computes them
        margin = own.upper[0] - own.A[0] @ x_qp[ctrl.qdd_cols]  # ≥ 0: the x-upper row holds
        return p, margin, active

    p, margin, active = step()
    assert active[0] and p.u[rows][0] < QP_INF and margin > -1e-9
    A_on, u_on = p.A[rows].copy(), p.u[rows].copy()

    fov.enabled = False
    p, margin, active = step()
    assert not active.any()
    assert np.all(p.A[rows, : robot.nv] == 0.0) and np.all(p.u[rows] == QP_INF) and np.all(p.l[rows] == -QP_INF)
    assert margin < -1e-3  # without the rows, the gaze pulls the feature past its bound
    assert p.A.shape[0] == ctrl.layout.m and np.all(p.A[rows, fov.slack_cols] == -np.eye(fov.rows))

    fov.enabled = True
    p, margin, _ = step()
    np.testing.assert_allclose(p.A[rows], A_on, atol=1e-12)
    np.testing.assert_allclose(p.u[rows], u_on)
    assert margin > -1e-9


def test_one_image_edge_for_the_rows_the_metrics_and_the_overlay():
    """The image's edges are half a pixel beyond its border pixels' centres, for the bounds' rows,
    the metrics' distance to the edge and the overlay's rectangles; the occlusion's margins lie
    outside the image, so the overlay draws only the edges for it."""
    from types import SimpleNamespace

    from vsdemo.overlay import bound_rectangles
    from vsdemo.scenarios import inside_image_px

    edges = CAMERA.edges_px
    assert edges == (-0.5, -0.5, CAMERA.width - 0.5, CAMERA.height - 0.5)
    u_lo, v_lo, u_hi, v_hi = edges
    fov = FieldOfView(CAMERA, 0, slice(0, 6), 1, DT, 8.0, 30.0, 0.003, 1e-4)
    x_lo, y_lo = CAMERA.pixel_to_normalized(u_lo, v_lo)
    x_hi, y_hi = CAMERA.pixel_to_normalized(u_hi, v_hi)
    assert fov.bounds_xy == pytest.approx((x_lo, x_hi, y_lo, y_hi), abs=1e-15)
    uv = np.array([[u_lo, 100.0], [50.0, v_hi], [u_hi - 3.0, 100.0], [u_lo - 2.0, 100.0]])
    np.testing.assert_allclose(inside_image_px(uv, CAMERA), [0.0, 0.0, 3.0, -2.0])
    assert bound_rectangles(CAMERA, fov, None) == {
        "image": edges, "safety": (u_lo + 8, v_lo + 8, u_hi - 8, v_hi - 8),
        "interactive": (u_lo + 30, v_lo + 30, u_hi - 30, v_hi - 30), "active": False, "acting": ()}
    occlusion = SimpleNamespace(name="occlusion", enabled=True, active=np.array([False, True]), safety_px=8.0,
                                interactive_px=30.0)
    assert bound_rectangles(CAMERA, None, occlusion) == {"image": edges, "active": True, "acting": ("occlusion",)}
    assert bound_rectangles(CAMERA, fov, occlusion)["acting"] == ("occlusion",)  # the field of view's rows idle
    fov.enabled = False
    assert bound_rectangles(CAMERA, fov, None) is None
