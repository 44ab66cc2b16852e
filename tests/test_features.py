"""Finite-difference proof of vsdemo.features (eq. 16-22 and theta-u of Agravante et al. 2017).

Motions are applied exactly with pinocchio's exponentials: a camera / body p moving with a
constant twist v (LOCAL frame, [linear; angular]) has pose T(t) = T0 · exp6(t v). Every
analytic Le / L̇e is compared with central differences (h = 1e-6 for first derivatives).
Each "teeth" test shows that a known wrong variant misses the same tolerance by orders of
magnitude, so these tests can fail.
"""

import numpy as np
import pinocchio as pin
import pytest

from vsdemo import features as F

H = 1e-6          # first-derivative step
TOL = 1e-6        # absolute tolerance of the FD comparisons (errors observed <= ~5e-10)


# ----------------------------------------------------------------------------- helpers

def random_point_and_camera(rng):
    """A world point and a camera pose such that the point sits at x, y in ±0.5, Z in 0.3..5."""
    x, y = rng.uniform(-0.5, 0.5, size=2)
    Z = rng.uniform(0.3, 5.0)
    T_world_camera = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    P_world = T_world_camera.act(np.array([x * Z, y * Z, Z]))
    return P_world, T_world_camera


def random_twist(rng, scale=1.0):
    return scale * rng.normal(size=6)


def point_in_moving_camera(P_world, T_world_camera, v_camera, t):
    """P in the camera frame at time t, camera moving with constant body twist v_camera."""
    T_t = T_world_camera * pin.exp6(t * v_camera)
    return T_t.actInv(P_world)


def point_state(P_world, T_world_camera, v_camera, t):
    x, y, Z = F.project_point(point_in_moving_camera(P_world, T_world_camera, v_camera, t))
    return np.array([x, y, Z])


def central_diff(f, h=H):
    return (f(h) - f(-h)) / (2.0 * h)


def fd_point_Le_rate(P_world, T0, v):
    """FD of Le along the trajectory, x, y, Z recomputed from the moved point."""
    def Le_at(t):
        return F.point_interaction_matrix(*point_state(P_world, T0, v, t))
    return central_diff(Le_at)


# Wrong variants of the depth-rate row, as found in a reference implementation (design.md).
def wrong_Zdot_from_velocity(x, y, Z, v):
    """Ż row built from the image VELOCITY (ẋ, ẏ) instead of the position (x, y)."""
    xdot, ydot = F.point_interaction_matrix(x, y, Z) @ v
    return np.array([0.0, 0.0, -1.0, -ydot * Z, xdot * Z, 0.0]) @ v


def wrong_Zdot_swapped_twist(x, y, Z, v):
    """Correct row, but applied to [ω; v] instead of [v; ω]."""
    return F.point_depth_rate_row(x, y, Z) @ np.concatenate([v[3:], v[:3]])


def rotation_with_angle(rng, theta):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis, pin.exp3(theta * axis)


def pose_trajectory(T0, v_p, t):
    """Pose of p in the fixed frame d at time t under a constant body twist v_p."""
    return T0 * pin.exp6(t * v_p)


# ----------------------------------------------------------------------------- image point

def test_project_point_eq16():
    x, y, Z = F.project_point([0.2, -0.4, 2.0])
    assert (x, y, Z) == pytest.approx((0.1, -0.2, 2.0))


@pytest.mark.parametrize("Z", [0.0, -1.0, -1e-12, np.nan, np.inf])
def test_refuses_bad_depth(Z):
    with pytest.raises(ValueError, match="Z"):
        F.point_interaction_matrix(0.1, 0.2, Z)
    with pytest.raises(ValueError, match="Z"):
        F.point_depth_rate_row(0.1, 0.2, Z)
    with pytest.raises(ValueError, match="Z"):
        F.point_interaction_matrix_rate(0.1, 0.2, Z, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="Z"):
        F.project_point([0.1, 0.2, Z])


def test_point_Le_matches_finite_differences():
    """Eq. 17: every column of Le vs FD of the projection under a unit camera twist."""
    rng = np.random.default_rng(17)
    for _ in range(20):
        P_world, T0 = random_point_and_camera(rng)
        x, y, Z = point_state(P_world, T0, np.zeros(6), 0.0)
        Le_fd = np.column_stack([
            central_diff(lambda t, e=e: point_state(P_world, T0, e, t)[:2])
            for e in np.eye(6)
        ])
        np.testing.assert_allclose(F.point_interaction_matrix(x, y, Z), Le_fd, atol=TOL)


def test_point_depth_row_and_rates_match_finite_differences():
    """Eq. 19 and point_feature_rates (eq. 7 + 19) vs FD of (x, y, Z)."""
    rng = np.random.default_rng(19)
    for _ in range(20):
        P_world, T0 = random_point_and_camera(rng)
        v = random_twist(rng)
        x, y, Z = point_state(P_world, T0, v, 0.0)
        rates_fd = central_diff(lambda t: point_state(P_world, T0, v, t))
        assert F.point_depth_rate_row(x, y, Z) @ v == pytest.approx(rates_fd[2], abs=TOL)
        np.testing.assert_allclose(F.point_feature_rates(x, y, Z, v), rates_fd, atol=TOL)


def test_point_Le_rate_matches_finite_differences():
    """Eq. 18: L̇e vs FD of Le along a constant-twist camera trajectory, static point."""
    rng = np.random.default_rng(18)
    for _ in range(20):
        P_world, T0 = random_point_and_camera(rng)
        v = random_twist(rng)
        x, y, Z = point_state(P_world, T0, v, 0.0)
        Le_dot = F.point_interaction_matrix_rate(x, y, Z, *F.point_feature_rates(x, y, Z, v))
        np.testing.assert_allclose(Le_dot, fd_point_Le_rate(P_world, T0, v), atol=TOL)


def test_point_second_derivative_is_Le_rate_times_twist():
    """Eq. 8 with constant body twist (J̇p q̇ = 0, q̈ = 0): s̈ = L̇e v, second-order FD."""
    rng = np.random.default_rng(8)
    h = 1e-4  # second differences: roundoff ~ eps/h², truncation ~ h²
    for _ in range(10):
        P_world, T0 = random_point_and_camera(rng)
        v = random_twist(rng, 0.5)
        x, y, Z = point_state(P_world, T0, v, 0.0)
        s = lambda t: point_state(P_world, T0, v, t)[:2]  # noqa: E731
        s_ddot_fd = (s(h) - 2.0 * s(0.0) + s(-h)) / h**2
        Le_dot = F.point_interaction_matrix_rate(x, y, Z, *F.point_feature_rates(x, y, Z, v))
        np.testing.assert_allclose(Le_dot @ v, s_ddot_fd, atol=1e-5)


@pytest.mark.parametrize("wrong_Zdot", [wrong_Zdot_from_velocity, wrong_Zdot_swapped_twist])
def test_point_Le_rate_test_rejects_known_wrong_depth_rate(wrong_Zdot):
    """Teeth: the known-bad Ż rows give an L̇e far outside the tolerance of the FD test."""
    rng = np.random.default_rng(1818)
    for _ in range(20):
        P_world, T0 = random_point_and_camera(rng)
        v = random_twist(rng)
        x, y, Z = point_state(P_world, T0, v, 0.0)
        xdot, ydot, _ = F.point_feature_rates(x, y, Z, v)
        Le_dot_wrong = F.point_interaction_matrix_rate(x, y, Z, xdot, ydot,
                                                       wrong_Zdot(x, y, Z, v))
        err = np.max(np.abs(Le_dot_wrong - fd_point_Le_rate(P_world, T0, v)))
        assert err > 1e3 * TOL


# ----------------------------------------------------------------------------- translation

def test_translation_feature_Le_and_rate_match_finite_differences():
    """Eq. 20-22 with d fixed and v_p in p's frame: Le = [R 0], L̇e = [R[ω]× 0]."""
    rng = np.random.default_rng(20)
    for _ in range(20):
        T0 = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        v_p = random_twist(rng)
        e = lambda t: F.translation_feature(  # noqa: E731
            pose_trajectory(T0, v_p, t).rotation, pose_trajectory(T0, v_p, t).translation)
        Le = lambda t: F.translation_interaction_matrix(  # noqa: E731
            pose_trajectory(T0, v_p, t).rotation)

        np.testing.assert_allclose(e(0.0), T0.translation)
        np.testing.assert_allclose(Le(0.0) @ v_p, central_diff(e), atol=TOL)
        Le_dot = F.translation_interaction_matrix_rate(T0.rotation, v_p[3:])
        Le_dot_fd = central_diff(Le)
        np.testing.assert_allclose(Le_dot, Le_dot_fd, atol=TOL)

        # Teeth: the paper's written form −[ω]× R (eq. 22) does not hold in this convention.
        paper_form = np.hstack([-F.skew(v_p[3:]) @ T0.rotation, np.zeros((3, 3))])
        assert np.max(np.abs(paper_form - Le_dot_fd)) > 1e3 * TOL


# ----------------------------------------------------------------------------- theta-u

THETAS = [0.0, 1e-9, 1e-6, 1e-3, 0.1, 1.0, 2.0, 3.0, np.pi / 2, np.pi - 1e-2,
          np.pi - 1e-4, np.pi - 5e-5, np.pi - 1e-5, np.pi - 1e-6]


@pytest.mark.parametrize("theta", THETAS)
def test_theta_u_round_trips_with_exp3(theta):
    rng = np.random.default_rng(int(1e6 * theta) % 2**32)
    for _ in range(10):
        axis, R = rotation_with_angle(rng, theta)
        tu = F.theta_u(R)
        np.testing.assert_allclose(tu, theta * axis, atol=1e-9)
        assert np.linalg.norm(tu) == pytest.approx(theta, abs=1e-12)
        np.testing.assert_allclose(pin.exp3(tu), R, atol=1e-12)


def test_theta_u_at_exactly_pi():
    """At θ = π, ±πu are the same rotation: check the angle and that exp3 gives R back."""
    rng = np.random.default_rng(314)
    for _ in range(10):
        axis, R = rotation_with_angle(rng, np.pi)
        tu = F.theta_u(R)
        assert np.linalg.norm(tu) == pytest.approx(np.pi, abs=1e-12)
        assert abs(abs(tu @ axis) - np.pi) < 1e-9
        np.testing.assert_allclose(pin.exp3(tu), R, atol=1e-12)


def test_theta_u_rejects_unnormalized_axis_error():
    """Teeth: the known-bad error vee(R − Rᵀ) = 2 sin θ·u fails the round-trip check."""
    rng = np.random.default_rng(2)
    for theta in [0.3, 1.0, 2.0, 3.0]:
        axis, R = rotation_with_angle(rng, theta)
        wrong = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        np.testing.assert_allclose(wrong, 2 * np.sin(theta) * axis, atol=1e-12)
        assert np.max(np.abs(wrong - theta * axis)) > 1e3 * 1e-9
        np.testing.assert_allclose(F.theta_u(R), theta * axis, atol=1e-9)


def fd_theta_u_rate(R, omega_p):
    return central_diff(lambda t: F.theta_u(R @ pin.exp3(t * omega_p)))


@pytest.mark.parametrize("theta", [0.0, 1e-6, 1e-3, 1e-2, 0.03, 0.5, 1.5, 2.5, 3.0])
def test_theta_u_Le_matches_finite_differences(theta):
    """d(θu)/dt = L_θu ω_p for R = ᵈR_p, d fixed, Ṙ = R[ω_p]×."""
    rng = np.random.default_rng(int(1000 * theta) + 7)
    for _ in range(10):
        _, R = rotation_with_angle(rng, theta)
        omega_p = rng.normal(size=3)
        L = F.theta_u_interaction_matrix(F.theta_u(R))
        np.testing.assert_allclose(L @ omega_p, fd_theta_u_rate(R, omega_p), atol=TOL)


def test_theta_u_Le_sign_is_decided_by_finite_differences():
    """Teeth: the −(θ/2)[u]× form (the other convention) misses the FD by far."""
    rng = np.random.default_rng(22)
    _, R = rotation_with_angle(rng, 1.0)
    tu = F.theta_u(R)
    L_other_sign = F.theta_u_interaction_matrix(tu) - F.skew(tu)  # flips the ½[θu]× term
    omega_p = rng.normal(size=3)
    assert np.max(np.abs(L_other_sign @ omega_p - fd_theta_u_rate(R, omega_p))) > 1e3 * TOL


def test_theta_u_Le_limit_is_identity():
    np.testing.assert_array_equal(F.theta_u_interaction_matrix(np.zeros(3)), np.eye(3))


@pytest.mark.parametrize("theta", [0.0, 1e-6, 1e-3, 0.099, 0.101, 0.5, 1.5, 2.5, 3.0])
def test_theta_u_Le_rate_matches_finite_differences(theta):
    """L̇_θu vs FD of L_θu(θu(R exp3(t ω))) along the trajectory."""
    rng = np.random.default_rng(int(1000 * theta) + 11)
    for _ in range(10):
        _, R = rotation_with_angle(rng, theta)
        omega_p = rng.normal(size=3)
        tu = F.theta_u(R)
        tu_dot = F.theta_u_interaction_matrix(tu) @ omega_p
        L_dot = F.theta_u_interaction_matrix_rate(tu, tu_dot)
        L_dot_fd = central_diff(
            lambda t: F.theta_u_interaction_matrix(F.theta_u(R @ pin.exp3(t * omega_p))))
        np.testing.assert_allclose(L_dot, L_dot_fd, atol=TOL)


# ----------------------------------------------------------------------------- full pose

def test_pose_Le_and_rate_match_finite_differences():
    """e = [ᵈt_p; θu(ᵈR_p)], v_p = [v; ω] in p's frame: Le and L̇e vs FD, and ë = L̇e v."""
    rng = np.random.default_rng(6)
    for _ in range(20):
        axis, _ = rotation_with_angle(rng, 1.0)
        T0 = pin.SE3(pin.exp3(rng.uniform(0.0, 2.8) * axis), rng.normal(size=3))
        v_p = random_twist(rng)

        def e(t):
            T = pose_trajectory(T0, v_p, t)
            return np.concatenate([F.translation_feature(T.rotation, T.translation),
                                   F.theta_u(T.rotation)])

        def Le(t):
            T = pose_trajectory(T0, v_p, t)
            return F.pose_interaction_matrix(T.rotation, F.theta_u(T.rotation))

        tu0 = F.theta_u(T0.rotation)
        np.testing.assert_allclose(Le(0.0) @ v_p, central_diff(e), atol=TOL)
        Le_dot = F.pose_interaction_matrix_rate(T0.rotation, tu0, v_p)
        np.testing.assert_allclose(Le_dot, central_diff(Le), atol=TOL)
        # the caller's θu̇ (the last rows of Le v_p, as the PBVS task passes it): the same matrix
        np.testing.assert_allclose(
            F.pose_interaction_matrix_rate(T0.rotation, tu0, v_p, theta_u_dot=(Le(0.0) @ v_p)[3:]), Le_dot,
            rtol=1e-14, atol=1e-15)

        h = 1e-4
        e_ddot_fd = (e(h) - 2.0 * e(0.0) + e(-h)) / h**2
        np.testing.assert_allclose(Le_dot @ v_p, e_ddot_fd, atol=1e-5)


# ----------------------------------------------------------------------------- series branch

def paper_coefficient(theta):
    """1 − sinc θ / sinc²(θ/2), the [u]×² coefficient as written in the paper-notes."""
    sinc = lambda a: np.sin(a) / a  # noqa: E731
    return 1.0 - sinc(theta) / sinc(theta / 2.0) ** 2


@pytest.mark.parametrize("theta", [1e-3, 5e-3, 0.02, 0.099, 0.101, 0.5, 1.0, 2.0, 3.0, np.pi])
def test_theta_u_Le_equals_paper_form_with_plus_sign(theta):
    """L_θu = I + (θ/2)[u]× + (1 − sinc θ/sinc²(θ/2))[u]×², on both sides of the series switch.

    The FD tests cannot see errors ~1e-9 in the series' θ² terms; this closed form can.
    """
    rng = np.random.default_rng(int(1e4 * theta))
    axis, _ = rotation_with_angle(rng, theta)
    U = F.skew(axis)
    L_paper = np.eye(3) + 0.5 * theta * U + paper_coefficient(theta) * U @ U
    np.testing.assert_allclose(F.theta_u_interaction_matrix(theta * axis), L_paper, atol=1e-13)


def test_theta_u_rate_coefficient_is_derivative_of_the_series():
    """g(θ) = c'(θ)/θ of the L̇_θu formula: vs FD of c, and continuous at the series switch.

    Private helper, tested directly: its series' θ² terms are invisible to the FD tests.
    """
    for theta in [2e-3, 1e-2, 0.05, 0.099, 0.101, 0.3, 1.0, 3.0]:
        h = 1e-4 if theta < 0.1 else 1e-3  # closed-form c has ~1e-14 noise: larger h there
        dc_fd = (F._c_and_g(theta + h)[0] - F._c_and_g(theta - h)[0]) / (2.0 * h)
        assert F._c_and_g(theta)[1] == pytest.approx(dc_fd / theta, rel=1e-6)
    below, above = F._c_and_g(0.1 * (1 - 1e-12)), F._c_and_g(0.1 * (1 + 1e-12))
    assert below == pytest.approx(above, rel=1e-9)


@pytest.mark.parametrize("use_Le_dot", [True, False])
def test_point_acceleration_terms_are_eq_8_with_the_matrices(use_Le_dot):
    """The plain-float expansion of eq. 8 equals its matrix form: Le v, Le a + L̇e v."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        x, y, Z = rng.uniform(-0.6, 0.6), rng.uniform(-0.5, 0.5), rng.uniform(0.2, 4.0)
        v, a = rng.standard_normal(6), rng.standard_normal(6)
        Le, e_dot, drift = F.point_acceleration_terms(x, y, Z, v, a, use_Le_dot)
        Le_ref = F.point_interaction_matrix(x, y, Z)
        drift_ref = Le_ref @ a
        if use_Le_dot:
            drift_ref = drift_ref + F.point_interaction_matrix_rate(x, y, Z, *F.point_feature_rates(x, y, Z, v)) @ v
        np.testing.assert_allclose(Le, Le_ref, rtol=1e-14)
        np.testing.assert_allclose(e_dot, Le_ref @ v, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(drift, drift_ref, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="depth"):
        F.point_acceleration_terms(0.1, 0.1, -1.0, v, a)
    with pytest.raises(ValueError, match="finite"):
        F.point_acceleration_terms(0.1, 0.1, 1.0, np.full(6, np.nan), a)
