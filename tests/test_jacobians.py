"""Finite-difference proof of every Jacobian and drift (J̇q̇) term the controller uses.

Motions: q(t) = integrate(q, t v) with v constant, so q̇ = v and q̈ = 0 along it (the free-flyer
integrates with the SE(3) exponential). Then, for any task x(q) with Jacobian J:
    d/dt x(q(t)) = J v,     d/dt [J(q(t)) v] = J̇ v = the drift,     d²/dt² x(q(t)) = J̇ v.
Configurations: joints uniform in the middle 90 % of their range, random base pose; velocities
standard normal (base [m/s, rad/s] and joints [rad/s]); all from fixed seeds.

Steps and tolerances (absolute, on quantities of order 1-10):
- first derivatives: central differences, h = 1e-6, TOL1 = 1e-6 (truncation ~h², round-off
  ~1e-16/h; observed errors < 1e-8, i.e. a 100x margin);
- second derivatives of positions: h = 1e-4, (x(h) − 2x(0) + x(−h))/h², tolerance
  TOL2_REL · max(1, |a|) with TOL2_REL = 1e-4 (round-off ~1e-16/h² = 1e-8; observed < 1e-6);
- identities that need no FD (twist = J v, rows copied from another method): 1e-12;
  inverse dynamics vs rnea: 1e-9 relative to the largest generalized force.
Each kind of check also shows that a known wrong variant (LOCAL vs WORLD_ALIGNED, classical vs
spatial drift, frame origin vs point, sign of Jcᵀf, ...) misses the tolerance by far (TEETH),
so these tests can fail.
"""

import numpy as np
import pinocchio as pin
import pytest

from vsdemo.constraints import ContactAcceleration, ContactSet, FloatingBaseDynamics, TorqueLimits
from vsdemo.constraints.torque_limits import joint_torques
from vsdemo.robot import load_robot
from vsdemo.state import LOCAL, WORLD_ALIGNED, RobotState
from vsdemo.tasks import CoMTask, OrientationTask

SEED = 2024
N_SAMPLES = 4
H1 = 1e-6         # first-derivative step
TOL1 = 1e-6       # absolute tolerance of first-order (central) FD checks
H2 = 1e-4         # second-derivative step
TOL2_REL = 1e-4   # relative tolerance of second-order FD checks
TEETH = 1e3       # a wrong variant must miss by at least TEETH x the tolerance (first order)
TEETH2 = 1e2      # ... (second order: the tolerance is looser, the margin smaller)

FRAMES = ["left_foot", "right_foot", "right_hand", "left_hand", "camera", "torso"]


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def robot():
    return load_robot("jvrc1")


@pytest.fixture(scope="module")
def frame_ids(robot):
    ids = {foot: c.frame_id for foot, c in robot.contacts.items()}
    ids.update(robot.hand_frame_ids)
    ids["camera"] = robot.camera_frame_id
    ids["torso"] = robot.torso_frame_id
    assert set(ids) == set(FRAMES)
    return ids


@pytest.fixture(scope="module")
def samples(robot):
    """(q, v, state) triples: random configurations and velocities, state updated at (q, v)."""
    rng = np.random.default_rng(SEED)
    lo, hi = robot.q_lower, robot.q_upper
    mid, half = (lo + hi) / 2, 0.45 * (hi - lo)
    out = []
    for _ in range(N_SAMPLES):
        q = np.empty(robot.model.nq)
        q[:3] = rng.uniform(-1.0, 1.0, 3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        q[7:] = rng.uniform(mid - half, mid + half)
        v = rng.normal(size=robot.nv)
        out.append((q, v, state_at(robot, q, v)))
    return out


def state_at(robot, q, v):
    s = RobotState(robot)
    s.update(q, v)
    return s


def along(robot, q, v, t):
    """q(t) = integrate(q, t v)."""
    return pin.integrate(robot.model, q, t * v)


def central(f, h=H1):
    """Central first derivative at t = 0 of t -> f(t) (arrays)."""
    return (f(h) - f(-h)) / (2 * h)


def second(f, h=H2):
    """Central second derivative at t = 0 of t -> f(t) (arrays)."""
    return (f(h) - 2 * f(0.0) + f(-h)) / h**2


def oMf_at(robot, q, fid) -> pin.SE3:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[fid].copy()


def err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def tol2(a) -> float:
    return TOL2_REL * max(1.0, float(np.max(np.abs(a))))


# ----------------------------------------------------------------------------- CoM


def test_com_jacobian(robot, samples):
    for q, v, s in samples:
        fd = central(lambda t: pin.centerOfMass(robot.model, robot.model.createData(), along(robot, q, v, t)))
        assert err(s.J_com @ v, fd) <= TOL1
        assert err(s.com_velocity, s.J_com @ v) <= 1e-12
        assert err(s.com, pin.centerOfMass(robot.model, robot.model.createData(), q)) <= 1e-12
        # TEETH: the base linear velocity is in the base frame; read as world it is wrong.
        v_world = v.copy()
        v_world[:3] = pin.Quaternion(q[3:7]).toRotationMatrix().T @ v[:3]
        assert err(s.J_com @ v_world, fd) > TEETH * TOL1


def test_com_drift(robot, samples):
    for q, v, s in samples:
        fd = central(lambda t: state_at(robot, along(robot, q, v, t), v).J_com @ v)
        assert err(s.com_drift, fd) <= TOL1
        fd2 = second(lambda t: pin.centerOfMass(robot.model, robot.model.createData(), along(robot, q, v, t)))
        assert err(s.com_drift, fd2) <= tol2(fd2)
        # The CoM task's reference with kp = kd = 0 is −drift, its Jacobian J_com.
        o = CoMTask(0.0, 0.0, 1.0, slice(0, robot.nv), s.com).objective(s)
        assert err(o.J @ v, s.com_velocity) <= 1e-12 and err(-o.r, fd) <= TOL1
        # TEETH: the drift is not negligible (a missing J̇q̇ term would fail).
        assert np.max(np.abs(fd)) > TEETH * TOL1


# ----------------------------------------------------------------------------- frame Jacobians


@pytest.mark.parametrize("frame", FRAMES)
def test_frame_jacobian_local(robot, samples, frame_ids, frame):
    fid = frame_ids[frame]
    for q, v, s in samples:
        M0 = s.placement(fid)
        fd = central(lambda t: pin.log6(M0.actInv(oMf_at(robot, along(robot, q, v, t), fid))).vector)
        J = s.jacobian(fid, LOCAL)
        assert J.shape == (6, robot.nv)
        assert err(J @ v, fd) <= TOL1
        assert err(s.twist(fid, LOCAL), J @ v) <= 1e-12
        # TEETH: the WORLD_ALIGNED Jacobian is not the LOCAL one.
        assert err(s.jacobian(fid, WORLD_ALIGNED) @ v, fd) > TEETH * TOL1


@pytest.mark.parametrize("frame", FRAMES)
def test_frame_jacobian_world_aligned(robot, samples, frame_ids, frame):
    fid = frame_ids[frame]
    for q, v, s in samples:
        lin = central(lambda t: oMf_at(robot, along(robot, q, v, t), fid).translation)
        R_plus = oMf_at(robot, along(robot, q, v, H1), fid).rotation
        R_minus = oMf_at(robot, along(robot, q, v, -H1), fid).rotation
        ang = pin.log3(R_plus @ R_minus.T) / (2 * H1)  # world angular velocity
        J = s.jacobian(fid, WORLD_ALIGNED)
        assert err(J[:3] @ v, lin) <= TOL1
        assert err(J[3:] @ v, ang) <= TOL1
        assert err(s.twist(fid, WORLD_ALIGNED), J @ v) <= 1e-12
        # TEETH: the LOCAL Jacobian gives the velocity in the frame's axes, not the world's.
        assert err(s.jacobian(fid, LOCAL)[:3] @ v, lin) > TEETH * TOL1


# ----------------------------------------------------------------------------- drifts


@pytest.mark.parametrize("frame", FRAMES)
def test_spatial_drift_local(robot, samples, frame_ids, frame):
    """spatial_drift(LOCAL) = d/dt [J_local(q(t))] v  (what ContactAcceleration needs)."""
    fid = frame_ids[frame]
    for q, v, s in samples:
        fd = central(lambda t: state_at(robot, along(robot, q, v, t), v).jacobian(fid, LOCAL) @ v)
        a = s.spatial_drift(fid, LOCAL)
        assert err(a, fd) <= TOL1
        # TEETH: the classical acceleration (+ ω × v) is not the derivative of the LOCAL twist.
        assert err(s.classical_drift(fid, LOCAL), fd) > TEETH * TOL1


@pytest.mark.parametrize("frame", FRAMES)
def test_classical_drift_world_aligned(robot, samples, frame_ids, frame):
    """classical_drift(WORLD_ALIGNED): linear = p̈ of the frame origin, angular = ω̇ (world)."""
    fid = frame_ids[frame]
    for q, v, s in samples:
        a = s.classical_drift(fid, WORLD_ALIGNED)
        fd2 = second(lambda t: oMf_at(robot, along(robot, q, v, t), fid).translation)
        assert err(a[:3], fd2) <= tol2(fd2)
        fd_lin = central(lambda t: state_at(robot, along(robot, q, v, t), v).jacobian(fid, WORLD_ALIGNED) @ v)
        assert err(a, fd_lin) <= TOL1  # = d/dt [J_wa(q(t)) v], both rows
        # TEETH: the spatial acceleration (in world axes) misses the ω × v term.
        assert err(s.spatial_drift(fid, WORLD_ALIGNED)[:3], fd2) > TEETH2 * tol2(fd2)


def sole_corners_and_a_point(robot, rng):
    points = [(c.frame_id, p) for c in robot.contacts.values() for p in c.corners_in_frame]
    points.append((robot.hand_frame_ids["right_hand"], rng.normal(scale=0.2, size=3)))
    points.append((robot.camera_frame_id, np.array([0.0, 0.0, 0.5])))  # 0.5 m ahead of the lens
    return points


def test_frame_quantities_are_computed_once_per_tick(robot, samples, frame_ids):
    """The state caches each frame quantity until the next update: the same read-only array
    within a tick, pinocchio's value, and refreshed (not stale) after update()."""
    fid = frame_ids["camera"]
    (q, v, _), (q2, v2, _) = samples[0], samples[1]
    s = state_at(robot, q, v)
    getters = {
        "J": (s.jacobian, pin.getFrameJacobian),
        "v": (s.twist, lambda m, d, f, r: pin.getFrameVelocity(m, d, f, r).vector),
        "a": (s.spatial_drift, lambda m, d, f, r: pin.getFrameAcceleration(m, d, f, r).vector),
    }
    first = {}
    for name, (cached, fresh) in getters.items():
        value = cached(fid, LOCAL)
        assert cached(fid, LOCAL) is value and not value.flags.writeable, name
        np.testing.assert_array_equal(value, fresh(s.model, s.data, fid, LOCAL))
        first[name] = value.copy()
    s.update(q2, v2)
    for name, (cached, fresh) in getters.items():
        value = cached(fid, LOCAL)
        np.testing.assert_array_equal(value, fresh(s.model, s.data, fid, LOCAL))
        assert err(value, first[name]) > 1e-3, name  # the new tick's value, not the old one


def point_jacobian_world(s: RobotState, frame_id: int, p_frame: np.ndarray) -> np.ndarray:
    """(3, nv) Jacobian of the world velocity of a point fixed in a frame, from the frame's
    LOCAL_WORLD_ALIGNED Jacobian (v_p = v_o + ω × r): the reference for the contact rows."""
    J = s.jacobian(frame_id, WORLD_ALIGNED)
    r = s.data.oMf[frame_id].rotation @ p_frame
    return J[:3] - pin.skew(r) @ J[3:]


def test_point_jacobian_world(robot, samples):
    rng = np.random.default_rng(SEED + 1)
    for q, v, s in samples:
        for fid, p in sole_corners_and_a_point(robot, rng):
            fd = central(lambda t: oMf_at(robot, along(robot, q, v, t), fid).act(p))
            Jp = point_jacobian_world(s, fid, p)
            assert Jp.shape == (3, robot.nv)
            assert err(Jp @ v, fd) <= TOL1
            # TEETH: the frame origin's velocity is not the point's.
            assert err(s.jacobian(fid, WORLD_ALIGNED)[:3] @ v, fd) > TEETH * TOL1


# ----------------------------------------------------------------------------- orientation task


def orientation_task(frame_id, kp=0.0, kd=0.0, R_goal=np.eye(3)):
    nv_cols = slice(0, None)
    return OrientationTask("orientation", frame_id, kp, kd, 1.0, nv_cols, R_goal)


@pytest.mark.parametrize("frame", ["base", "torso", "camera"])
def test_orientation_task_jacobian_and_drift(robot, samples, frame_ids, frame):
    fid = robot.frame_id(robot.cfg.base_link) if frame == "base" else frame_ids[frame]
    task = orientation_task(fid)  # kp = kd = 0: r = −drift exactly
    for q, v, s in samples:
        o = task.objective(s)
        J, r = o.J.copy(), o.r.copy()  # the task refreshes its objective in place on the next call
        assert J.shape == (3, robot.nv)
        R_plus = oMf_at(robot, along(robot, q, v, H1), fid).rotation
        R_minus = oMf_at(robot, along(robot, q, v, -H1), fid).rotation
        omega_fd = pin.log3(R_plus @ R_minus.T) / (2 * H1)
        assert err(J @ v, omega_fd) <= TOL1
        drift_fd = central(lambda t: task.objective(state_at(robot, along(robot, q, v, t), v)).J @ v)
        assert err(-r, drift_fd) <= TOL1
        # TEETH: the LOCAL angular Jacobian gives ω in the frame's axes, not the world's.
        assert err(s.jacobian(fid, LOCAL)[3:] @ v, omega_fd) > TEETH * TOL1
        if frame != "base":  # the root's ω_world = R ω_base has zero drift along q(t): Ṙ ω_base = R (ω × ω)
            assert np.max(np.abs(drift_fd)) > TEETH * TOL1


def test_orientation_task_error_and_reference(robot, samples):
    """e = log3(R_goal Rᵀ) has rate −ω at the goal; r = kp e − kd ω − drift."""
    fid = robot.torso_frame_id
    kp, kd = 20.0, 9.0
    rng = np.random.default_rng(SEED + 3)
    for q, v, s in samples:
        R0 = s.placement(fid).rotation
        at_goal = orientation_task(fid, kp, kd, R0)
        e_rate = central(lambda t: at_goal.error(state_at(robot, along(robot, q, v, t), v)))
        omega = s.twist(fid, WORLD_ALIGNED)[3:]
        assert err(e_rate, -omega) <= TOL1
        R_goal = pin.exp3(rng.normal(scale=0.3, size=3)) @ R0
        task = orientation_task(fid, kp, kd, R_goal)
        e = task.error(s)
        assert err(pin.exp3(e) @ R0, R_goal) <= 1e-12  # e takes the frame to its goal (world axes)
        drift = -orientation_task(fid).objective(s).r
        assert err(task.objective(s).r, kp * e - kd * omega - drift) <= 1e-9


# ----------------------------------------------------------------------------- contacts and dynamics


def test_contact_jacobian_rows_are_sole_corner_point_jacobians(robot, samples):
    contacts = ContactSet(robot, slice(robot.nv, robot.nv + 3 * 4 * len(robot.contacts)))
    for q, v, s in samples:
        contacts.update(s)
        rows = []
        for foot in contacts.feet:
            c = robot.contacts[foot]
            for p in c.corners_in_frame:
                rows.append(point_jacobian_world(s, c.frame_id, p))
                fd = central(lambda t: oMf_at(robot, along(robot, q, v, t), c.frame_id).act(p))
                assert err(rows[-1] @ v, fd) <= TOL1
        expected = np.vstack(rows)
        assert contacts.Jc.shape == expected.shape == (3 * contacts.n_points, robot.nv)
        assert err(contacts.Jc, expected) <= 1e-12
        # TEETH: another corner order (or the feet swapped) gives other rows.
        swapped = np.vstack([expected[12:], expected[:12]])
        assert err(contacts.Jc, swapped) > TEETH * TOL1


def test_contact_acceleration_rows(robot, samples):
    """Contacting foot: J_local q̈ = −J̇q̇ − k J q̇, with both terms from finite differences."""
    nv, k = robot.nv, 20.0
    contacts = ContactSet(robot, slice(nv, nv + 3 * 4 * len(robot.contacts)))
    rows = ContactAcceleration(contacts, slice(0, nv), k)
    for q, v, s in samples:
        c = rows.constraint(s)
        assert c.equality and c.A.shape == (6 * len(contacts.feet), nv)
        for i, foot in enumerate(contacts.feet):
            fid = robot.contacts[foot].frame_id
            M0 = s.placement(fid)
            twist = central(lambda t: pin.log6(M0.actInv(oMf_at(robot, along(robot, q, v, t), fid))).vector)
            drift = central(lambda t: state_at(robot, along(robot, q, v, t), v).jacobian(fid, LOCAL) @ v)
            block = slice(6 * i, 6 * i + 6)
            assert err(c.A[block] @ v, twist) <= TOL1
            assert err(c.lower[block], -drift - k * twist) <= k * TOL1
            assert np.array_equal(c.lower, c.upper)


def test_inverse_dynamics_all_rows(robot, samples):
    nv = robot.nv
    rng = np.random.default_rng(SEED + 4)
    contacts = ContactSet(robot, slice(nv, nv + 3 * 4 * len(robot.contacts)))
    n_f = 3 * contacts.n_points
    dynamics = FloatingBaseDynamics(contacts, nv + n_f, nv)
    torque_limits = TorqueLimits(contacts, nv + n_f, nv, robot.tau_max)
    for q, v, s in samples:
        contacts.update(s)
        qdd = rng.normal(size=nv)
        f = rng.normal(size=n_f) * 50.0
        f[2::3] += robot.mass * 9.81 / contacts.n_points
        x = np.r_[qdd, f]
        data = robot.model.createData()
        expected = pin.rnea(robot.model, data, q, v, qdd) - contacts.Jc.T @ f
        base = dynamics.constraint(s)
        base_rows = base.A @ x - base.lower  # M_b q̈ + h_b − Jc_bᵀ f (zero when feasible)
        tau = joint_torques(s, contacts, qdd, f)
        scale = max(1.0, np.max(np.abs(expected)))
        assert err(np.r_[base_rows, tau], expected) <= 1e-9 * scale
        # The torque-limit rows hold the same τ (shifted by h_j).
        tl = torque_limits.constraint(s)
        assert err(tl.A @ x + s.h[6:], tau) <= 1e-9 * scale
        # M and h themselves.
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert err(s.M, M) <= 1e-9 * scale and err(s.M, s.M.T) == 0.0
        assert err(s.h, pin.rnea(robot.model, data, q, v, np.zeros(nv))) <= 1e-9 * scale
        # TEETH: the wrong sign of the contact forces, or h without gravity, is far off.
        assert err(pin.rnea(robot.model, data, q, v, qdd) + contacts.Jc.T @ f, expected) > 1e3 * 1e-9 * scale
        no_gravity = s.h - pin.computeGeneralizedGravity(robot.model, data, q)
        assert err(s.M @ qdd + no_gravity - contacts.Jc.T @ f, expected) > 1e3 * 1e-9 * scale


# ----------------------------------------------------------------------------- task damping


def test_every_task_damps_its_own_velocity_by_kd(robot):
    """Eq. 12's damper in each task's residual r = ë* − drift: ë* has −kd ė with ė = J q̇, and
    the drift (J̇q̇, L̇e Jp q̇) is quadratic in q̇, so flipping q̇ at the same q leaves
    (r(q̇) − r(−q̇)) / 2 = −kd J q̇ exactly: the damping's sign and size, task by task."""
    from vsdemo.perception import PointEstimate
    from vsdemo.tasks import PostureTask
    from vsdemo.tasks.ibvs import ImagePointTask
    from vsdemo.tasks.pbvs import PoseTask

    kp, kd, nv = 2.0, 3.0, robot.nv
    rng = np.random.default_rng(SEED + 7)
    q = pin.integrate(robot.model, robot.neutral_half_sitting(), 0.05 * rng.standard_normal(nv))
    v = 0.5 * rng.standard_normal(nv)
    cols = slice(0, nv)
    pose = PoseTask("hand", robot.hand_frame_ids["right_hand"], kp, kd, 1.0, cols, nv, True, 0.0, 0.005)
    pose.set_relative_pose(pin.SE3(pin.exp3(np.array([0.1, -0.05, 0.2])), np.array([0.03, -0.02, 0.05])))
    gaze = ImagePointTask("gaze", robot.camera_frame_id, kp, kd, 1.0, cols, nv, (0.0, 0.0), True, 0.0, 0.005)
    gaze.set_feature(PointEstimate(0.1, -0.08, 1.3, visible=True))
    tasks = {
        "com": CoMTask(kp, kd, 1.0, cols, robot_com(robot, q) + 0.01),
        "posture": PostureTask(kp, kd, 1.0, cols, robot.neutral_half_sitting()[7:]),
        "pbvs": pose,
        "gaze": gaze,
    }
    plus, minus = RobotState(robot), RobotState(robot)
    plus.update(q, v)
    minus.update(q, -v)
    for name, task in tasks.items():
        o = task.objective(plus)
        r_plus, J = o.r.copy(), (np.eye(nv)[task.cols] if o.identity else o.J.copy())
        r_minus = task.objective(minus).r.copy()
        damping = -kd * (J @ v)
        assert np.max(np.abs(damping)) > 0.1, name  # TEETH: a damper large against the tolerance
        assert err((r_plus - r_minus) / 2, damping) <= 1e-9, name


def robot_com(robot, q) -> np.ndarray:
    data = robot.model.createData()
    return pin.centerOfMass(robot.model, data, q).copy()
