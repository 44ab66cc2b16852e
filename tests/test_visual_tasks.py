"""The visual tasks as QP terms: eq. 14 expanded, and their acceleration model (eq. 8) against
finite differences of the feature along a trajectory with q̈ ≠ 0."""

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from conftest import random_motion
from vsdemo.features import (
    point_feature_rates,
    point_interaction_matrix,
    point_interaction_matrix_rate,
    theta_u,
)
from vsdemo.perception import PointEstimate
from vsdemo.vision import TargetMeasurement
from vsdemo.qp import QPLayout
from vsdemo.state import LOCAL, RobotState
from vsdemo.tasks.ibvs import ImagePointTask
from vsdemo.tasks.pbvs import PoseTask

H2 = 1e-4  # second-difference step [s]


@pytest.fixture(scope="module")
def sample(robot):
    """Half-sitting, perturbed, with random v and q̈; a world point in front of the camera."""
    q, v, a, state = random_motion(robot, 7, q_scale=0.1, v_scale=0.5, a_scale=2.0)
    T_wc = state.placement(robot.camera_frame_id)
    point_world = T_wc.act(np.array([0.15, -0.1, 1.3]))
    return q, v, a, state, point_world


def moved(robot, q, v, a, t):
    """q(t) with q̇(0) = v and q̈(0) = a (exact at t = 0 on the free-flyer's SE(3) too)."""
    return pin.integrate(robot.model, q, v * t + 0.5 * a * t * t)


def image_point(robot, q, point_world):
    s = RobotState(robot)
    s.update(q, np.zeros(robot.nv))
    X, Y, Z = s.placement(robot.camera_frame_id).actInv(point_world)
    return np.array([X / Z, Y / Z]), Z


def make_gaze(robot, state, point_world, use_Le_dot, kp=0.0, kd=0.0):
    task = ImagePointTask("gaze", robot.camera_frame_id, kp, kd, 1.0, slice(0, robot.nv), robot.nv,
                          (0.02, -0.03), use_Le_dot, 0.0, 0.005)
    s, Z = image_point(robot, state.q, point_world)
    task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
    return task


@pytest.mark.parametrize("use_Le_dot", [True, False])
def test_ibvs_acceleration_model_matches_finite_differences(robot, sample, use_Le_dot):
    """Je q̈ + drift (eq. 8) = ë along the trajectory; without L̇e Jp q̇ it does not."""
    q, v, a, state, pw = sample
    Je, r = make_gaze(robot, state, pw, use_Le_dot).terms(state)  # kp = kd = 0: r = −drift
    predicted = Je @ a - r
    e = [image_point(robot, moved(robot, q, v, a, t), pw)[0] for t in (-H2, 0.0, H2)]
    fd = (e[2] - 2 * e[1] + e[0]) / H2**2
    gap = np.max(np.abs(predicted - fd))
    if use_Le_dot:
        assert gap < 1e-4 * max(1.0, np.abs(fd).max()), gap
    else:
        assert gap > 1e-2, gap  # the L̇e term matters at these speeds: the check has teeth


def hand_image_point(robot, q, frame_id):
    """The image point of a robot frame's origin (eye-to-hand) at q, from the model."""
    s = RobotState(robot)
    s.update(q, np.zeros(robot.nv))
    X, Y, Z = s.placement(robot.camera_frame_id).actInv(s.placement(frame_id).translation)
    return np.array([X / Z, Y / Z]), Z


@pytest.mark.parametrize("on_the_robot", [True, False])
def test_ibvs_of_a_point_on_the_hand_matches_finite_differences(robot, sample, on_the_robot):
    """Eye-to-hand (the gaze on the hand): Je q̈ + drift = ë of the hand's image point, the arm
    moving it too; modelled as a point static in the world, the same task misses that."""
    q, v, a, state, _ = sample
    hand = robot.hand_frame_ids["right_hand"]
    (x, y), Z = hand_image_point(robot, q, hand)
    assert Z > 0.1
    task = ImagePointTask("gaze", robot.camera_frame_id, 0.0, 0.0, 1.0, slice(0, robot.nv), robot.nv,
                          (0.0, 0.0), True, 0.0, 0.005, point_frame_id=hand if on_the_robot else None)
    task.set_feature(PointEstimate(x, y, Z, visible=True))
    Je, r = task.terms(state)  # kp = kd = 0: r = −drift
    e = [hand_image_point(robot, moved(robot, q, v, a, t), hand)[0] for t in (-H2, 0.0, H2)]
    fd_rate = (e[2] - e[0]) / (2 * H2)
    fd_acc = (e[2] - 2 * e[1] + e[0]) / H2**2
    gap_rate, gap_acc = np.max(np.abs(Je @ v - fd_rate)), np.max(np.abs(Je @ a - r - fd_acc))
    if on_the_robot:
        assert gap_rate < 1e-6 * max(1.0, np.abs(fd_rate).max()), gap_rate
        assert gap_acc < 1e-4 * max(1.0, np.abs(fd_acc).max()), gap_acc
    else:
        assert gap_rate > 1e-2 and gap_acc > 1e-1, (gap_rate, gap_acc)  # the check has teeth


def test_ibvs_objective_is_eq14(robot, sample):
    """H, g of the gaze objective alone equal eq. 14 written out from Le, L̇e, Jp, J̇p q̇."""
    q, v, a, state, pw = sample
    k, b, w = 20.0, 2 * np.sqrt(20.0), 3.0
    task = make_gaze(robot, state, pw, True, k, b)
    task.weight = w
    layout = QPLayout(robot.nv, [])
    p = layout.assemble([task.objective(state)], [], [])
    f = task.feature
    Jp = state.jacobian(robot.camera_frame_id, LOCAL)
    Le = point_interaction_matrix(f.x, f.y, f.Z)
    vc = Jp @ v
    Le_dot = point_interaction_matrix_rate(f.x, f.y, f.Z, *point_feature_rates(f.x, f.y, f.Z, vc))
    e = np.array([f.x, f.y]) - task.desired_xy
    Q = Jp.T @ Le.T @ Le @ Jp
    c = -Jp.T @ Le.T @ (k * (0 - e) + b * (0 - Le @ Jp @ v) + 0 - Le @ state.spatial_drift(robot.camera_frame_id)
                        - Le_dot @ Jp @ v)
    np.testing.assert_allclose(p.H, w * Q, rtol=1e-10, atol=1e-10 * np.abs(Q).max())
    np.testing.assert_allclose(p.g, w * c, rtol=1e-10, atol=1e-10 * np.abs(c).max())


def test_lost_feature_fades_out_and_back(robot, sample):
    q, v, a, state, pw = sample
    task = ImagePointTask("gaze", robot.camera_frame_id, 1, 1, 5.0, slice(0, robot.nv), robot.nv,
                          (0, 0), True, fade_s=0.02, dt=0.005)
    assert task.objective(state).weight == 0.0  # never seen yet
    s, Z = image_point(robot, q, pw)
    for _ in range(4):
        task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
    assert task.objective(state).weight == pytest.approx(5.0)
    task.set_feature(PointEstimate())  # lost: NaN feature
    assert task.objective(state).weight == pytest.approx(3.75)  # fading, last estimate kept
    for _ in range(3):
        task.set_feature(PointEstimate())
    assert task.objective(state).weight == 0.0


def test_a_task_switched_on_fades_in(robot, sample):
    """Fed its feature while switched off (the loop does), a task switched on starts at one fade
    step of its weight, not at full weight: no step in the QP's cost."""
    q, v, a, state, pw = sample
    task = ImagePointTask("gaze", robot.camera_frame_id, 1, 1, 5.0, slice(0, robot.nv), robot.nv,
                          (0, 0), True, fade_s=0.02, dt=0.005)
    s, Z = image_point(robot, q, pw)
    task.enabled = False
    for _ in range(10):
        task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
    task.enabled = True
    weights = []
    for _ in range(5):
        task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
        weights.append(task.objective(state).weight)
    assert weights == pytest.approx([1.25, 2.5, 3.75, 5.0, 5.0])
    task.enabled = False  # at full weight, off, and on again: from one fade step again
    task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
    task.enabled = True
    task.set_feature(PointEstimate(s[0], s[1], Z, visible=True))
    assert task.objective(state).weight == pytest.approx(1.25)


def test_a_point_predicted_out_to_infinity_stays_unknown_without_raising():
    """Out of sight, a point predicted under a camera turning away runs off toward infinity, one
    under a camera moving onto it toward a zero depth; either becomes unknown (far off it
    overflowed, then raised ValueError on the infinite point and stopped the loop), and the
    gaze task takes it for no feature."""
    turning = np.array([0.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    onto = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])  # 1 m/s along the optical axis
    for start, twist, steps in (((0.5, 0.2, 2.0), turning, 300), ((0.05, 0.02, 0.5), onto, 120)):
        p = PointEstimate(*start)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no overflow on the way either
            for _ in range(steps):
                p.predict(twist, 0.005)
        assert np.isnan([p.x, p.y, p.Z]).all(), start
    task = ImagePointTask("gaze", 0, 1.0, 1.0, 1.0, slice(0, 6), 6, (0.0, 0.0), True, 0.0, 0.005)
    task.set_feature(PointEstimate(p.x, p.y, p.Z, visible=True))
    assert not task.has_feature()
    # a measurement that is not finite is no sighting (its point was then predicted: it raised)
    seen = PointEstimate(0.1, 0.1, 1.0)
    seen.correct(TargetMeasurement(detected=True, x=math.inf, y=0.0, Z_m=1.0), t=1.0)
    assert not seen.visible and seen.x == 0.1
    seen.predict(twist, 0.005)
    assert np.isfinite([seen.x, seen.y, seen.Z]).all()


def exact_image_point(p_camera0: np.ndarray, twist: np.ndarray, t: float) -> np.ndarray:
    """(x, y, Z) at time t of a static point, p_camera0 in the camera frame at t = 0, seen by a
    camera moving with the constant LOCAL twist ``twist``."""
    p = pin.exp6(pin.Motion(twist * t)).actInv(p_camera0)
    return np.array([p[0] / p[2], p[1] / p[2], p[2]])


def test_a_predicted_point_follows_the_camera_motion():
    """Between frames (hold: predict) eq. 19 and Ż integrated under the camera's twist: a static
    point's predicted (x, y, Z) matches the exact projection after 1 s of a turning and
    translating camera, to the Euler steps' first order (halving the step halves the gap)."""
    twist = np.array([0.05, -0.03, 0.1, 0.1, 0.3, -0.2])  # LOCAL [v; ω]
    p0 = np.array([0.2, -0.1, 1.5])
    exact = exact_image_point(p0, twist, 1.0)
    assert np.linalg.norm(exact[:2] - p0[:2] / p0[2]) > 0.2  # the point moved across the image
    gaps = []
    for dt in (0.005, 0.0025):
        point = PointEstimate(*(p0[:2] / p0[2]), p0[2])
        for _ in range(round(1.0 / dt)):
            point.predict(twist, dt)
        gaps.append(np.max(np.abs([point.x, point.y, point.Z] - exact)))
    assert gaps[0] < 5e-3 and gaps[1] / gaps[0] == pytest.approx(0.5, abs=0.05), gaps


def test_a_lockstep_frame_is_brought_to_the_present_for_the_points_it_sees():
    """A frame taken k ticks ago (the lockstep pipeline's) sets the points it sees to their
    measurements, then predicts them on with the camera twists since; a point it misses keeps
    the prediction it had (already at this tick), instead of getting those twists twice."""
    from vsdemo.camera import PinholeCamera
    from vsdemo.perception import Perception

    class Scripted:
        def __init__(self, measurement):
            self.measurement = measurement

        def detect(self, rgb, depth_m, hsv):
            return self.measurement

    dt, twist = 0.005, np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0])
    camera = PinholeCamera.from_horizontal_fov(160, 120, 1.0, 0.01, 10.0)
    seen = TargetMeasurement(detected=True, x=0.1, y=-0.05, Z_m=1.2)
    perception = Perception(camera, 30.0, dt, {"seen": Scripted(seen), "lost": Scripted(TargetMeasurement(detected=False))},
                            0.0, "predict", 0)
    lost = perception.points["lost"]
    lost.x, lost.y, lost.Z = 0.3, 0.1, 2.0
    twists = [twist] * 6
    for v_camera in twists:  # the ticks since the frame, this one included
        perception.between_frames(v_camera)
    lost_before = (lost.x, lost.y, lost.Z)
    perception.process(np.zeros((120, 160, 3), np.uint8), None, 0.0,
                       twists_since=twists)
    expected = PointEstimate(seen.x, seen.y, seen.Z_m)
    for v_camera in twists:
        expected.predict(v_camera, dt)
    point = perception.points["seen"]
    assert point.visible and (point.x, point.y, point.Z) == (expected.x, expected.y, expected.Z)
    assert point.x != seen.x  # the twists moved it
    assert not lost.visible and (lost.x, lost.y, lost.Z) == lost_before


def pose_error(robot, q, T_world_goal, frame_id):
    s = RobotState(robot)
    s.update(q, np.zeros(robot.nv))
    T = T_world_goal.actInv(s.placement(frame_id))
    return np.concatenate([T.translation, theta_u(T.rotation)]), T


@pytest.mark.parametrize("use_Le_dot", [True, False])
def test_pbvs_acceleration_model_matches_finite_differences(robot, sample, use_Le_dot):
    q, v, a, state, _ = sample
    fid = robot.hand_frame_ids["right_hand"]
    goal = state.placement(fid) * pin.SE3(pin.exp3(np.array([0.3, -0.2, 0.5])), np.array([0.05, 0.02, -0.04]))
    task = PoseTask("hand", fid, 0.0, 0.0, 1.0, slice(0, robot.nv), robot.nv, use_Le_dot, 0.0, 0.005)
    task.set_relative_pose(pose_error(robot, q, goal, fid)[1])
    Je, r = task.terms(state)
    predicted = Je @ a - r
    e = [pose_error(robot, moved(robot, q, v, a, t), goal, fid)[0] for t in (-H2, 0.0, H2)]
    fd = (e[2] - 2 * e[1] + e[0]) / H2**2
    gap = np.max(np.abs(predicted - fd))
    if use_Le_dot:
        assert gap < 1e-4 * max(1.0, np.abs(fd).max()), gap
    else:
        assert gap > 1e-2, gap


def test_pbvs_spring_saturates_beyond_its_bounds(robot, sample):
    """Eq. 12 exactly while the spring's pull kp·e is within max_pull_m_s2 / max_pull_rad_s2;
    beyond, the pull is scaled down to the bound's size, in the same direction (the damping term
    is unchanged)."""
    q, v, a, state, _ = sample
    fid = robot.hand_frame_ids["right_hand"]
    kp, kd = 10.0, 6.0

    def acceleration(task, offset_m, rotvec_rad):
        goal = state.placement(fid) * pin.SE3(pin.exp3(np.asarray(rotvec_rad)), np.asarray(offset_m))
        task.set_relative_pose(pose_error(robot, q, goal, fid)[1])
        Je, r = task.terms(state)
        return r, task.error()

    free = PoseTask("hand", fid, kp, kd, 1.0, slice(0, robot.nv), robot.nv, True, 0.0, 0.005)
    capped = PoseTask("hand", fid, kp, kd, 1.0, slice(0, robot.nv), robot.nv, True, 0.0, 0.005, 2.0, 5.0)
    near = ([0.05, -0.1, 0.08], [0.1, 0.2, -0.1])  # pulls 1.4 m/s², 2.4 rad/s²: inside both bounds
    np.testing.assert_array_equal(acceleration(capped, *near)[0], acceleration(free, *near)[0])
    far = ([0.6, -0.5, 0.3], [0.9, 0.3, -0.6])     # pulls 8.4 m/s², 11.2 rad/s²
    r_free, e = acceleration(free, *far)
    r_capped, _ = acceleration(capped, *far)
    pull = -kp * e
    pull_capped = np.concatenate([pull[:3] * 2.0 / np.linalg.norm(pull[:3]), pull[3:] * 5.0 / np.linalg.norm(pull[3:])])
    # r = pull + (damping and drift, the same in both)
    np.testing.assert_allclose(r_capped - r_free, pull_capped - pull, atol=1e-12)


def test_marker_pose_from_image_matches_truth(robot):
    """The hand marker seen by the head camera: solvePnP within 2 mm and 0.01 rad of the truth."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop
    from vsdemo.marker import MarkerPoseEstimator

    loop = ClosedLoop(load_run_config("hand_pbvs_model_error"), robot)
    try:
        est = MarkerPoseEstimator(loop.camera, robot.cfg.markers["right_hand"])
        T_wc = loop.true_camera_placement()
        image = loop.sim.render(loop.camera, T_wc)
        pose = est.estimate(image.rgb)
        assert pose.detected and pose.reprojection_error_px < 0.5
        err = (T_wc.actInv(loop.true_hand_placement())).inverse() * pose.T_camera_link
        assert np.linalg.norm(err.translation) < 0.002
        assert np.linalg.norm(pin.log3(err.rotation)) < 0.01
        # A hand out of view gives no pose (never a wrong one).
        image = loop.sim.render(loop.camera, T_wc * pin.SE3(pin.exp3(np.array([0.0, 1.2, 0.0])), np.zeros(3)))
        assert not est.estimate(image.rgb).detected
    finally:
        loop.close()


def test_marker_pose_with_one_dot_hidden_comes_from_the_prediction(robot):
    """A dot covered (painted over in the image): with a predicted pose 1 cm and 0.05 rad off,
    the three other dots give the pose within 5 mm and 0.03 rad of the truth, flagged
    ``three_dots``; without a prediction, or with two dots covered, no pose."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop
    from vsdemo.marker import MarkerPoseEstimator

    loop = ClosedLoop(load_run_config("hand_pbvs_model_error"), robot)
    try:
        est = MarkerPoseEstimator(loop.camera, robot.cfg.markers["right_hand"])
        T_wc = loop.true_camera_placement()
        rgb = loop.sim.render(loop.camera, T_wc).rgb
        truth = T_wc.actInv(loop.true_hand_placement())
        dots = est.estimate(rgb).dots_px
    finally:
        loop.close()
    background = rgb[2, 2].copy()
    v, u = np.mgrid[:rgb.shape[0], :rgb.shape[1]]

    def covered(*which):
        out = rgb.copy()
        for i in which:
            out[np.hypot(u - dots[i, 0], v - dots[i, 1]) < 9.0] = background
        return out

    predicted = truth * pin.SE3(pin.exp3(np.array([0.05, 0.0, 0.0])), np.array([0.01, 0.0, 0.0]))
    for hidden in range(len(dots)):
        pose = est.estimate(covered(hidden), T_camera_link_predicted=predicted)
        assert pose.detected and pose.three_dots and np.isnan(pose.reprojection_error_px), hidden
        err = truth.actInv(pose.T_camera_link)
        assert np.linalg.norm(err.translation) < 0.005 and np.linalg.norm(pin.log3(err.rotation)) < 0.03, hidden
        assert not est.estimate(covered(hidden)).detected
    assert not est.estimate(covered(0, 1), T_camera_link_predicted=predicted).detected

    # Through Perception, as the loop calls it: the prediction is the link's belief (world) seen
    # from the model's camera; the frame's pose lands in the world within the same tolerance.
    from vsdemo.marker import MarkerPose
    from vsdemo.perception import Perception

    T_world_link = T_wc * truth
    for hidden in range(len(dots)):  # (each has two P3P poses in front of the camera)
        perception = Perception(est.camera, 30.0, 0.005, {}, 0.0, "predict", 0, marker=est)
        link = perception.link_pose
        # the belief: a frame at 0.9 s measured it 1 cm and 0.05 rad off, the model's link still there
        link.correct(MarkerPose(True, predicted), T_wc, T_world_link, 0.9)
        perception.process(covered(hidden), None, 1.0, T_world_camera_model=T_wc, T_world_link_model=T_world_link)
        assert perception.last_marker_pose.three_dots and link.visible and link.t_measured == 1.0, hidden
        err = T_world_link.actInv(link.T_world_link)
        assert np.linalg.norm(err.translation) < 0.005 and np.linalg.norm(pin.log3(err.rotation)) < 0.03, hidden


def test_a_three_dot_pose_against_the_prediction_is_never_taken():
    """Four-dot poses far from the prediction are taken after ``reacquire_after`` frames (the
    prediction is then the wrong one); three-dot poses, checked by the prediction only, never."""
    from vsdemo.marker import MarkerPose
    from vsdemo.perception import LinkPoseEstimate

    identity = pin.SE3.Identity()
    far = pin.SE3(np.eye(3), np.array([0.2, 0.0, 0.0]))
    for three_dots, taken in ((True, False), (False, True)):
        estimate = LinkPoseEstimate("predict", reacquire_after=3)
        estimate.correct(MarkerPose(True, identity), identity, identity, 0.0)
        for k in range(1, 6):
            estimate.correct(MarkerPose(True, far, three_dots=three_dots), identity, identity, 0.1 * k)
        assert bool(estimate.T_world_link.translation[0] == 0.2) is taken
        assert estimate.recent(0.5, 0.15) is taken and estimate.recent(0.1, 0.15)
