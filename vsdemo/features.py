"""Visual features as plain math (Agravante et al., RA-L 2017, Sec. II-B).

No robot, no solver, no simulator: each function maps feature values and twists to the
feature's value, interaction matrix Le (eq. 1: ė = Le v) and its time derivative L̇e, which
the QP needs for ë = Le J̇p q̇ + Le Jp q̈ + L̇e Jp q̇ (eq. 8, 14, 27, 31).

Twist convention, used everywhere in this module
------------------------------------------------
A twist is v = [v_lin; ω] (linear first, then angular) of a body, expressed in that body's
own frame: pinocchio's LOCAL frame, so Jp in eq. 7 is a LOCAL frame Jacobian.

* Camera and image point (eq. 16-19): v is the camera's twist in the camera frame. A static
  3D point P_camera then moves as  Ṗ = −v_lin − ω × P.
* Pose features (eq. 20-22 and theta-u): the desired frame d is FIXED and v_p is the twist
  of the servoed body p in p's own frame, so  ᵈṫ_p = ᵈR_p v_lin  and  ᵈṘ_p = ᵈR_p [ω]×.
  With that convention L̇e of the translation is +ᵈR_p[ω]× (the paper's −[ω]×ᵈR_p in eq. 22
  belongs to its own convention) and L_θu carries +(θ/2)[u]× (see the functions below).
  The finite-difference tests in tests/test_features.py are the arbiter of both signs.

For eq. 8 this means J̇p q̇ must be the LOCAL frame spatial drift of p (pinocchio's frame
acceleration with q̈ = 0, not the "classical" one): the ω × v part is supplied by L̇e.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "skew",
    "project_point",
    "point_interaction_matrix",
    "point_depth_rate_row",
    "point_feature_rates",
    "point_interaction_matrix_rate",
    "point_acceleration_terms",
    "translation_feature",
    "translation_interaction_matrix",
    "translation_interaction_matrix_rate",
    "theta_u",
    "theta_u_interaction_matrix",
    "theta_u_interaction_matrix_rate",
    "pose_interaction_matrix",
    "pose_interaction_matrix_rate",
]


# ----------------------------------------------------------------------------- helpers

def skew(w) -> np.ndarray:
    """[w]×, the 3x3 matrix with [w]× a = w × a."""
    wx, wy, wz = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -wz, wy],
                     [wz, 0.0, -wx],
                     [-wy, wx, 0.0]])


def _vee(A: np.ndarray) -> np.ndarray:
    """The axial vector of A − Aᵀ (for a rotation R: 2 sin θ u)."""
    return np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def _check_depth(Z: float, where: str) -> float:
    Z = float(Z)
    if not math.isfinite(Z) or Z <= 0.0:
        raise ValueError(
            f"{where}: depth Z must be finite and > 0 (point in front of the camera), got Z={Z!r}"
        )
    return Z


def _check_finite(where: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(float(value)):
            raise ValueError(f"{where}: {name} must be finite, got {value!r}")


def _twist(v) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(v, dtype=float).reshape(6)
    return v[:3], v[3:]


# ------------------------------------------------------------------- image point (16-19)

def project_point(P_camera) -> tuple[float, float, float]:
    """Eq. 16: normalized image coordinates x = X/Z, y = Y/Z of P_camera, and its depth Z.

    Raises ValueError if the point is not strictly in front of the camera (Z <= 0) or not finite.
    """
    X, Y, Z = np.asarray(P_camera, dtype=float).reshape(3)
    Z = _check_depth(Z, "project_point")
    _check_finite("project_point", X=X, Y=Y)
    return X / Z, Y / Z, Z


# The rows of eq. 17-19 as float tuples: the matrix functions below are these as arrays, and
# point_acceleration_terms (every tick, for every servoed or bounded point) multiplies them out
# in plain floats, where numpy's per-call cost on 2x6 arrays was most of its time.

def _le_rows(x: float, y: float, Z: float) -> tuple[tuple, tuple]:
    iZ = 1.0 / Z
    return ((-iZ, 0.0, x * iZ, x * y, -(1.0 + x * x), y),
            (0.0, -iZ, y * iZ, 1.0 + y * y, -x * y, -x))


def _depth_rate_row(x: float, y: float, Z: float) -> tuple:
    return (0.0, 0.0, -1.0, -y * Z, x * Z, 0.0)


def _le_dot_rows(x: float, y: float, Z: float, xdot: float, ydot: float, Zdot: float) -> tuple[tuple, tuple]:
    iZ2 = 1.0 / (Z * Z)
    return ((Zdot * iZ2, 0.0, (xdot * Z - x * Zdot) * iZ2, xdot * y + x * ydot, -2.0 * x * xdot, ydot),
            (0.0, Zdot * iZ2, (ydot * Z - y * Zdot) * iZ2, 2.0 * y * ydot, -xdot * y - x * ydot, -xdot))


def _dot(row: tuple, v: list) -> float:
    return row[0] * v[0] + row[1] * v[1] + row[2] * v[2] + row[3] * v[3] + row[4] * v[4] + row[5] * v[5]


def point_interaction_matrix(x: float, y: float, Z: float) -> np.ndarray:
    """Eq. 17: Le (2x6) of the image point (x, y) at depth Z, so that [ẋ; ẏ] = Le v_camera.

    Raises ValueError if Z <= 0 or Z is not finite (the point would be behind the camera or
    the depth unknown; ViSP refuses these too).
    """
    Z = _check_depth(Z, "point_interaction_matrix")
    _check_finite("point_interaction_matrix", x=x, y=y)
    return np.array(_le_rows(x, y, Z))


def point_depth_rate_row(x: float, y: float, Z: float) -> np.ndarray:
    """Eq. 19: the row such that Ż = row @ v_camera, built from the image POSITION (x, y).

    From Ż = −v_z − (ω × P)_z with P = Z·(x, y, 1): row = [0, 0, −1, −yZ, xZ, 0].
    """
    Z = _check_depth(Z, "point_depth_rate_row")
    _check_finite("point_depth_rate_row", x=x, y=y)
    return np.array(_depth_rate_row(x, y, Z))


def point_feature_rates(x: float, y: float, Z: float, v_camera) -> tuple[float, float, float]:
    """(ẋ, ẏ, Ż) of a static point seen by a camera moving with twist v_camera (eq. 7 and 19)."""
    v_camera = np.asarray(v_camera, dtype=float).reshape(6)
    xdot, ydot = point_interaction_matrix(x, y, Z) @ v_camera
    Zdot = point_depth_rate_row(x, y, Z) @ v_camera
    return float(xdot), float(ydot), float(Zdot)


def point_interaction_matrix_rate(x: float, y: float, Z: float,
                                  xdot: float, ydot: float, Zdot: float) -> np.ndarray:
    """Eq. 18: L̇e (2x6), the entry-wise time derivative of eq. 17.

    (xdot, ydot, Zdot) are the feature rates, e.g. from point_feature_rates(): Zdot must come
    from eq. 19 evaluated at the image POSITION (x, y) with the [v; ω] twist order (building it
    from (ẋ, ẏ), or with the twist's halves swapped, is an easy mistake: the tests would catch it).
    """
    Z = _check_depth(Z, "point_interaction_matrix_rate")
    _check_finite("point_interaction_matrix_rate", x=x, y=y, xdot=xdot, ydot=ydot, Zdot=Zdot)
    return np.array(_le_dot_rows(x, y, Z, xdot, ydot, Zdot))


def point_acceleration_terms(x: float, y: float, Z: float, v_camera, a_camera,
                             use_Le_dot: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 8 for an image point: (Le, ė, drift) with ė = Le v and ë = Le (Jp q̈) + drift,
    drift = Le J̇p q̇ + L̇e Jp q̇, from the camera twist v = Jp q̇ and its spatial drift
    a = J̇p q̇ (both LOCAL, arrays of 6). Without ``use_Le_dot`` the L̇e term is left out.
    Raises ValueError like the matrix functions (a point behind the camera, a non-finite input)."""
    Z = _check_depth(Z, "point_acceleration_terms")
    _check_finite("point_acceleration_terms", x=x, y=y)
    v, a = v_camera.tolist(), a_camera.tolist()
    L1, L2 = _le_rows(x, y, Z)                                                # eq. 17
    xdot, ydot = _dot(L1, v), _dot(L2, v)                                     # eq. 7
    d1, d2 = _dot(L1, a), _dot(L2, a)
    if use_Le_dot:
        Zdot = _dot(_depth_rate_row(x, y, Z), v)                              # eq. 19
        Ld1, Ld2 = _le_dot_rows(x, y, Z, xdot, ydot, Zdot)                    # eq. 18
        d1, d2 = d1 + _dot(Ld1, v), d2 + _dot(Ld2, v)
    _check_finite("point_acceleration_terms", xdot=xdot, ydot=ydot, drift_x=d1, drift_y=d2)
    return np.array((L1, L2)), np.array((xdot, ydot)), np.array((d1, d2))


# --------------------------------------------------------------- PBVS translation (20-22)

def translation_feature(R_d_p, t_d_p) -> np.ndarray:
    """Eq. 20: e = ᵈt_p, the position of p in the (fixed) desired frame d.

    R_d_p is unused; it is taken for symmetry with the other pose-feature functions.
    """
    del R_d_p
    return np.asarray(t_d_p, dtype=float).reshape(3).copy()


def translation_interaction_matrix(R_d_p) -> np.ndarray:
    """Eq. 21: Le = [ᵈR_p  0] (3x6), since ᵈṫ_p = ᵈR_p v_lin for v_p in p's LOCAL frame."""
    return np.hstack([np.asarray(R_d_p, dtype=float).reshape(3, 3), np.zeros((3, 3))])


def translation_interaction_matrix_rate(R_d_p, omega_p) -> np.ndarray:
    """Eq. 22 in this module's convention: L̇e = [ᵈR_p [ω_p]×  0] (3x6).

    d fixed and ω_p the angular velocity of p in p's frame give ᵈṘ_p = ᵈR_p [ω_p]×
    (= [ᵈω]× ᵈR_p with ω in d): a PLUS sign; the paper's minus is its own convention.
    """
    R_d_p = np.asarray(R_d_p, dtype=float).reshape(3, 3)
    return np.hstack([R_d_p @ skew(omega_p), np.zeros((3, 3))])


# ------------------------------------------------------------------- PBVS theta-u

def theta_u(R) -> np.ndarray:
    """Angle-axis vector θu of the rotation R (e.g. ᵈR_p), θ in [0, π], u a UNIT axis.

    The error is θ·u, not vee(R − Rᵀ)/2 = sin θ·u (nor 2 sin θ·u, a known trap). θ comes
    from atan2(sin θ, cos θ), accurate over the whole range. For θ <= π/2 the axis comes from
    the antisymmetric part; near π that part vanishes (∝ sin θ), so the axis comes from the
    symmetric part, R + Rᵀ = 2cos θ I + 2(1 − cos θ) uuᵀ, and only its sign from the
    antisymmetric part. At θ = π exactly, both ±πu describe R; one of them is returned.
    """
    R = np.asarray(R, dtype=float).reshape(3, 3)
    w = _vee(R)                                  # = 2 sin θ · u
    sin_theta = 0.5 * np.linalg.norm(w)
    cos_theta = 0.5 * (np.trace(R) - 1.0)
    theta = math.atan2(sin_theta, cos_theta)
    if theta < 1e-8:
        # θ/sin θ = 1 + θ²/6 + O(θ⁴), exact to double precision here (and safe at θ = 0).
        return 0.5 * (1.0 + theta * theta / 6.0) * w
    if cos_theta >= 0.0:
        return (0.5 * theta / sin_theta) * w
    # θ in (π/2, π]: uuᵀ from the symmetric part, 1 − cos θ >= 1 keeps this well conditioned.
    uuT = (0.5 * (R + R.T) - cos_theta * np.eye(3)) / (1.0 - cos_theta)
    i = int(np.argmax(np.diag(uuT)))             # u_i² >= 1/3: divide by the largest entry
    u = uuT[:, i] / math.sqrt(uuT[i, i])
    u /= np.linalg.norm(u)
    if u @ w < 0.0:                              # u·w = 2 sin θ >= 0 fixes the sign
        u = -u
    return theta * u


def _c_and_g(theta: float) -> tuple[float, float]:
    """c(θ) = (1 − (θ/2)cot(θ/2))/θ² and g(θ) = c'(θ)/θ, with their series near 0.

    (1 − sinc θ / sinc²(θ/2)) = θ² c(θ), so L_θu = I + ½[θu]× + c(θ)[θu]×². Both are smooth
    on [0, π] (cot(θ/2) only blows up at 0, where the series take over).
    """
    if theta < 0.1:
        # Below 0.1 the closed forms lose digits to cancellation (g: ~1e-7 at 0.02); the
        # truncated series are accurate to ~1e-13 relative up to 0.1.
        t2 = theta * theta
        c = 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0 + t2**3 / 1209600.0 + t2**4 / 47900160.0
        g = 1.0 / 360.0 + t2 / 7560.0 + t2**2 / 201600.0 + t2**3 / 5987520.0
        return c, g
    half = 0.5 * theta
    s = math.sin(half)
    h = half * math.cos(half) / s                # (θ/2) cot(θ/2)
    dh = 0.5 * math.cos(half) / s - 0.25 * theta / (s * s)
    c = (1.0 - h) / theta ** 2
    dc = -dh / theta ** 2 - 2.0 * (1.0 - h) / theta ** 3
    return c, dc / theta


def theta_u_interaction_matrix(theta_u_vec) -> np.ndarray:
    """L_θu (3x3) with d(θu)/dt = L_θu ω_p, for θu of R = ᵈR_p, d fixed, ω_p in p's frame.

        L_θu = I + (θ/2)[u]× + (1 − sinc θ / sinc²(θ/2)) [u]×²,   sinc x = sin x / x.

    Sign: PLUS (θ/2)[u]× in this convention (ᵈṘ_p = ᵈR_p[ω_p]×), decided by finite
    differences (tests); the minus of the paper-notes' form holds for ω expressed in d.
    θ → 0 gives the limit I. This is the inverse of SO(3)'s right Jacobian; singular only at
    θ = 2π, so it is finite on [0, π].
    """
    phi = np.asarray(theta_u_vec, dtype=float).reshape(3)
    c, _ = _c_and_g(float(np.linalg.norm(phi)))
    S = skew(phi)
    return np.eye(3) + 0.5 * S + c * (S @ S)


def theta_u_interaction_matrix_rate(theta_u_vec, theta_u_dot) -> np.ndarray:
    """L̇_θu (3x3), the time derivative of L_θu along d(θu)/dt = theta_u_dot (analytic).

    With φ = θu and L = I + ½[φ]× + c(θ)[φ]×²:
        L̇ = ½[φ̇]× + c(θ)([φ̇]×[φ]× + [φ]×[φ̇]×) + (c'(θ)/θ)(φ·φ̇)[φ]×²,
    using θ̇ = φ·φ̇/θ. theta_u_dot = L_θu ω_p for the PBVS trajectory.
    """
    phi = np.asarray(theta_u_vec, dtype=float).reshape(3)
    phi_dot = np.asarray(theta_u_dot, dtype=float).reshape(3)
    c, g = _c_and_g(float(np.linalg.norm(phi)))
    S, Sd = skew(phi), skew(phi_dot)
    return 0.5 * Sd + c * (Sd @ S + S @ Sd) + g * float(phi @ phi_dot) * (S @ S)


# ------------------------------------------------------------------- full PBVS pose

def pose_interaction_matrix(R_d_p, theta_u_vec) -> np.ndarray:
    """Le (6x6) of e = [ᵈt_p; θu(ᵈR_p)] for v_p = [v; ω] in p's frame: eq. 21 over L_θu.

    theta_u_vec must be theta_u(R_d_p) (passed in because the caller already has it).
        Le = [ ᵈR_p   0    ]
             [ 0      L_θu ]
    """
    L = np.zeros((6, 6))
    L[:3, :3] = np.asarray(R_d_p, dtype=float).reshape(3, 3)
    L[3:, 3:] = theta_u_interaction_matrix(theta_u_vec)
    return L


def pose_interaction_matrix_rate(R_d_p, theta_u_vec, v_p, theta_u_dot=None) -> np.ndarray:
    """L̇e (6x6) of pose_interaction_matrix along the twist v_p = [v; ω] of p in p's frame.

        L̇e = [ ᵈR_p[ω]×   0                           ]
             [ 0          L̇_θu(θu, L_θu ω)            ]

    theta_u_dot: L_θu ω if the caller has it (the last 3 entries of Le v_p), else computed.
    """
    _, omega_p = _twist(v_p)
    L_dot = np.zeros((6, 6))
    L_dot[:3, :] = translation_interaction_matrix_rate(R_d_p, omega_p)
    if theta_u_dot is None:
        theta_u_dot = theta_u_interaction_matrix(theta_u_vec) @ omega_p
    L_dot[3:, 3:] = theta_u_interaction_matrix_rate(theta_u_vec, theta_u_dot)
    return L_dot
