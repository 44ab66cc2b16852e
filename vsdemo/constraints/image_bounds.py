"""Visibility as inequalities (paper Sec. III): field of view (eq. 23) and occlusion (eq. 24).

For an image point component e (x or y, normalized, eq. 16) with an upper bound ē, the
one-step second-order preview (eq. 25) e_{k+1} = e_k + ė Δt + ½ ë Δt², with ė = L Jp q̇ and
ë = L Jp q̈ + L J̇p q̇ + L̇ Jp q̇ (eq. 8), is limited by the avoidance function of eq. 30:

    ė Δt + ½ ë Δt² ≤ ξ (e_k − e_s)/(e_i − e_s) − ξ_off        while e_k > e_i

with e_s = ē − δ_s (safety bound), e_i = ē − δ_i (interactive bound), δ_i > δ_s, which gives the
row of eq. 31:

    A = ½ Δt² L Jp,   b = ξ (e_k − e_s)/(e_i − e_s) − ξ_off − L Jp q̇ Δt − ½ Δt² (L J̇p q̇ + L̇ Jp q̇)

At e_k = e_i the feature may still approach by ξ − ξ_off per step; at e_s it must recede by ξ_off;
PAST e_s the right-hand side is negative and keeps pushing it back: the row stays active
exactly when it matters most (a reference implementation drops it there). A lower bound is an
upper bound with both sides negated. ξ and ξ_off are displacements per control step in
normalized image units. Rows keep a fixed count; inactive rows (feature outside the interactive
zone, lost, or behind the camera: Z ≤ 0) get an infinite bound. Bounds are given in pixels and
converted with the intrinsics (eq. 28). Every row has a slack (eq. 15) of large weight so that
the QP stays feasible when a bound cannot be held. The rows are stored divided by ½Δt²
(feature accelerations, 1/s²): the same inequality, but slack and task residuals then share
units, and the slack weight need not be extreme (1e6 on displacement-per-step rows made DAQP
take ~600 iterations, 8 ms).
"""

from __future__ import annotations

import numpy as np

from ..camera import PinholeCamera, points_in_camera
from ..features import point_feature_rates, point_interaction_matrix, point_interaction_matrix_rate
from ..qp import INF, Constraint
from ..state import LOCAL, RobotState


def avoidance_bound(e_k: np.ndarray, e_bar: np.ndarray, delta_s: float, delta_i: float,
                    xi: float, xi_off: float) -> tuple[np.ndarray, np.ndarray]:
    """Right-hand side of eq. 30 per row, and which rows are active (e_k > e_i).

    Returns (rhs, active): rhs = ξ (e_k − e_s)/(e_i − e_s) − ξ_off where active, +INF elsewhere.
    """
    e_s, e_i = e_bar - delta_s, e_bar - delta_i
    active = np.isfinite(e_k) & (e_k > e_i)
    ratio = (e_k - e_s) / (e_i - e_s)
    rhs = np.where(active, xi * ratio - xi_off, INF)
    return rhs, active


class ImageBoundsBase:
    """Rows of eq. 31 for a stack of image points: (sign, axis, ē) per row, points per tick."""

    def __init__(self, name: str, camera: PinholeCamera, camera_frame_id: int, qdd_cols: slice, rows: int,
                 dt: float, safety_px: float, interactive_px: float, xi: float, xi_off: float, use_Le_dot: bool):
        if not interactive_px > safety_px:
            raise ValueError(f"{name}: interactive margin ({interactive_px} px) must exceed the safety margin ({safety_px} px)")
        self.name = name
        self.camera = camera
        self.camera_frame_id = camera_frame_id
        self.cols = qdd_cols
        self.rows = rows
        self.dt = dt
        self.safety_px, self.interactive_px = safety_px, interactive_px
        self.xi, self.xi_off = xi, xi_off
        self.use_Le_dot = use_Le_dot
        self.slack_cols: slice | None = None
        # Image bounds in normalized coordinates (eq. 28): the pixel edges of the image.
        x_lo, y_lo = camera.pixel_to_normalized(0.0, 0.0)
        x_hi, y_hi = camera.pixel_to_normalized(camera.width, camera.height)
        self.bounds_xy = (float(x_lo), float(x_hi), float(y_lo), float(y_hi))
        self.active = np.zeros(rows, dtype=bool)
        nv = qdd_cols.stop - qdd_cols.start
        self._A = np.zeros((rows, nv))
        self._lo = np.full(rows, -INF)
        self._hi = np.full(rows, INF)

    def _px_to_normalized(self, axis: np.ndarray) -> np.ndarray:
        """Per-row focal length, to convert the pixel margins δ (eq. 28)."""
        return np.where(axis == 0, self.camera.fx, self.camera.fy)

    def _build(self, state: RobotState, x, y, Z, valid, point_of_row, axis, sign, e_bar) -> Constraint:
        """Rows for points (x, y, Z)[point_of_row]: sign·e[axis] ≤ e_bar, through eq. 31."""
        Jp = state.jacobian(self.camera_frame_id, LOCAL)
        v_c = Jp @ state.v
        a_c = state.spatial_drift(self.camera_frame_id, LOCAL)
        dt = self.dt
        L = np.zeros((len(x), 2, 6))
        Ldot_v = np.zeros((len(x), 2))
        ok = valid & np.isfinite(x) & np.isfinite(y) & np.isfinite(Z) & (Z > 0)
        for i in np.nonzero(ok)[0]:
            L[i] = point_interaction_matrix(x[i], y[i], Z[i])
            if self.use_Le_dot:
                rates = point_feature_rates(x[i], y[i], Z[i], v_c)
                Ldot_v[i] = point_interaction_matrix_rate(x[i], y[i], Z[i], *rates) @ v_c
        L_rows = sign[:, None] * L[point_of_row, axis]                 # (rows, 6)
        e_k = sign * np.stack([x, y], axis=1)[point_of_row, axis]
        e_k = np.where(ok[point_of_row], e_k, np.nan)
        f = self._px_to_normalized(axis)
        rhs, active = avoidance_bound(e_k, e_bar, self.safety_px / f, self.interactive_px / f, self.xi, self.xi_off)
        e_dot = L_rows @ v_c
        drift = L_rows @ a_c + sign * Ldot_v[point_of_row, axis]
        # Eq. 31 divided by ½Δt² (the same inequality): rows in feature-acceleration units
        # [1/s²], like the visual tasks' residuals, so the slack weight compares with task weights
        # and the QP stays well conditioned.
        scale = 0.5 * dt * dt
        self._A[:] = L_rows @ Jp
        self._hi[:] = np.where(active, (rhs - e_dot * dt) / scale - drift, INF)
        self.active = active
        return Constraint(self.name, self._A, self._lo, self._hi, self.cols, slack_cols=self.slack_cols)


class FieldOfView(ImageBoundsBase):
    """Eq. 23: keep N image points inside the image minus margins (4 rows per point)."""

    def __init__(self, camera: PinholeCamera, camera_frame_id: int, qdd_cols: slice, n_points: int, dt: float,
                 safety_px: float, interactive_px: float, xi: float, xi_off: float, use_Le_dot: bool = True):
        super().__init__("fov", camera, camera_frame_id, qdd_cols, 4 * n_points, dt,
                         safety_px, interactive_px, xi, xi_off, use_Le_dot)
        x_lo, x_hi, y_lo, y_hi = self.bounds_xy
        # Per point: x ≤ x_hi, −x ≤ −x_lo, y ≤ y_hi, −y ≤ −y_lo.
        self._point = np.repeat(np.arange(n_points), 4)
        self._axis = np.tile([0, 0, 1, 1], n_points)
        self._sign = np.tile([1.0, -1.0, 1.0, -1.0], n_points)
        self._e_bar = np.tile([x_hi, -x_lo, y_hi, -y_lo], n_points)
        self.points = (np.full(n_points, np.nan),) * 3
        self.valid = np.zeros(n_points, dtype=bool)

    def set_points(self, x: np.ndarray, y: np.ndarray, Z: np.ndarray, valid: np.ndarray) -> None:
        """The constrained features this tick (measured and predicted, like the tasks')."""
        self.points = (np.asarray(x, float), np.asarray(y, float), np.asarray(Z, float))
        self.valid = np.asarray(valid, dtype=bool)

    def constraint(self, state: RobotState) -> Constraint:
        x, y, Z = self.points
        return self._build(state, x, y, Z, self.valid, self._point, self._axis, self._sign, self._e_bar)


# The four sides of the image an occluder point can be held beyond: (axis, sign).
SIDES = ((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0))  # left, right, top, bottom


class OcclusionAvoidance(ImageBoundsBase):
    """Eq. 24: keep the occluder's N points outside the image (plus margins), one row per point.

    The "or" of eq. 24 is not convex. Each point is held beyond ONE side of the image: while its
    row is inactive, the side is the one it lies farthest beyond (in pixels; the nearest way out
    if it is inside); when the row activates the side is locked until the point leaves the
    interactive zone again, so the constraint never flips sides while it acts.
    The points are known in the world a priori (as in the paper) and projected with the
    controller's own camera model (its kinematics), not with the simulator.
    """

    def __init__(self, camera: PinholeCamera, camera_frame_id: int, qdd_cols: slice, points_world: np.ndarray,
                 dt: float, safety_px: float, interactive_px: float, xi: float, xi_off: float,
                 use_Le_dot: bool = True):
        points_world = np.asarray(points_world, dtype=float).reshape(-1, 3)
        super().__init__("occlusion", camera, camera_frame_id, qdd_cols, len(points_world), dt,
                         safety_px, interactive_px, xi, xi_off, use_Le_dot)
        self.points_world = points_world
        self.side = np.zeros(len(points_world), dtype=int)
        self.projected = np.full((len(points_world), 3), np.nan)  # x, y, Z in the model camera

    def outside_px(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(N, 4) how far [px] each point lies beyond each side (negative: inside that side)."""
        x_lo, x_hi, y_lo, y_hi = self.bounds_xy
        fx, fy = self.camera.fx, self.camera.fy
        return np.stack([(x_lo - x) * fx, (x - x_hi) * fx, (y_lo - y) * fy, (y - y_hi) * fy], axis=1)

    def constraint(self, state: RobotState) -> Constraint:
        P = points_in_camera(state.placement(self.camera_frame_id), self.points_world)
        Z = P[:, 2]
        valid = Z > 1e-6
        x = np.where(valid, P[:, 0] / np.where(valid, Z, 1.0), np.nan)
        y = np.where(valid, P[:, 1] / np.where(valid, Z, 1.0), np.nan)
        self.projected[:] = np.stack([x, y, Z], axis=1)
        free = ~self.active | ~valid
        best = np.argmax(np.nan_to_num(self.outside_px(x, y), nan=-np.inf), axis=1)
        self.side = np.where(free, best, self.side)
        axis = np.array([SIDES[s][0] for s in self.side])
        inward = np.array([-SIDES[s][1] for s in self.side])  # held beyond side: inward coordinate ≤ ē
        x_lo, x_hi, y_lo, y_hi = self.bounds_xy
        edge = np.array([x_lo, x_hi, y_lo, y_hi])[self.side]
        # Beyond the left edge: x ≤ x_lo (upper form, ē = x_lo); beyond the right: −x ≤ −x_hi.
        e_bar = inward * edge
        return self._build(state, x, y, Z, valid, np.arange(len(x)), axis, inward, e_bar)
