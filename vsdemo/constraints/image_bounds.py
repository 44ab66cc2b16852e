"""Visibility as inequalities (paper Sec. III): field of view (eq. 23) and occlusion (eq. 24).

For an image point component e (x or y, normalized, eq. 16) with an upper bound ē, the
one-step second-order preview (eq. 25) e_{k+1} = e_k + ė Δt + ½ ë Δt², with ė = L Jp q̇ and
ë = L Jp q̈ + L J̇p q̇ + L̇ Jp q̇ (eq. 8), is limited by the avoidance function of eq. 30:

    ė Δt + ½ ë Δt² ≤ ξ (e_k − e_s)/(e_i − e_s) − ξ_off        while e_k > e_s − 2 (e_s − e_i)

with e_s = ē − δ_s (safety bound), e_i = ē − δ_i (interactive bound), δ_i > δ_s, which gives the
row of eq. 31:

    A = ½ Δt² L Jp,   b = ξ (e_k − e_s)/(e_i − e_s) − ξ_off − L Jp q̇ Δt − ½ Δt² (L J̇p q̇ + L̇ Jp q̇)

The paper's rows act while e_k > e_i; here from one ramp (e_s − e_i) before e_i, where the line
allows up to 2ξ (``constraints.base.DAMPER_REACH``): a feature approaching faster than ξ per
step is braked along the line from where its speed meets it, not in one step at e_i (that asked
the neck 231 rad/s² in gaze_occlusion).
At e_k = e_i the feature may still approach by ξ − ξ_off per step; at e_s it must recede by ξ_off;
PAST e_s the right-hand side is negative and keeps pushing it back: the row stays active
exactly when it matters most, as the paper's condition implies (dropping the row
past e_s would free the feature where it is already too far). The ratio is clipped at −1, as
the self-collision dampers' is: a point found deep past e_s (the constraint switched on with
the wall in view) is asked to recede by at most ξ + ξ_off per step, not by a step that grows
with its depth (150 px past the occlusion bound asked 4.3 /s in one step). A lower bound is an
upper bound with both sides negated. ξ and ξ_off are displacements per control step in
normalized image units. Rows keep a fixed count; inactive rows (feature farther from the bound,
lost, or behind the camera: Z ≤ 0) get an infinite bound. Bounds are given in pixels and
converted with the intrinsics (eq. 28). Every row has a slack (eq. 15): with ``hard`` (the
default) it is held at 0 and released only for a tick whose QP fails with the bounds
(counted: ``qp.relaxed`` in the log), otherwise it is free at a large weight (a soft bound;
``WholeBodyController.add_constraint``). The rows are stored divided by ½Δt²
(feature accelerations, 1/s²): the same inequality, but slack and task residuals then share
units, and the slack weight need not be extreme (1e6 on displacement-per-step rows made DAQP
take ~600 iterations, 8 ms).
"""

from __future__ import annotations

import math

import numpy as np

from ..camera import PinholeCamera, points_in_camera
from ..features import point_acceleration_terms
from ..qp import INF, Constraint
from ..state import LOCAL, RobotState
from .base import RowConstraint, damper_ratio, damper_reach


def avoidance_rhs(e_k: float, e_bar: float, delta_s: float, delta_i: float, xi: float, xi_off: float):
    """Right-hand side of eq. 30 for one row: ξ (e_k − e_s)/(e_i − e_s) − ξ_off while the row acts
    (closer to the bound than ``damper_reach``), the ratio clipped at −1; None otherwise (NaN e_k
    included)."""
    d = e_bar - e_k  # the distance to the bound, whose damper this is
    if not (d < damper_reach(delta_s, delta_i) and math.isfinite(d)):
        return None
    return xi * damper_ratio(d, delta_s, delta_i) - xi_off


class ImageBoundsBase(RowConstraint):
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
        # Image bounds in normalized coordinates (eq. 28): the image's outer edges.
        u_lo, v_lo, u_hi, v_hi = camera.edges_px
        x_lo, y_lo = camera.pixel_to_normalized(u_lo, v_lo)
        x_hi, y_hi = camera.pixel_to_normalized(u_hi, v_hi)
        self.bounds_xy = (float(x_lo), float(x_hi), float(y_lo), float(y_hi))
        self.active = np.zeros(rows, dtype=bool)
        nv = qdd_cols.stop - qdd_cols.start
        self._A = np.zeros((rows, nv))
        self._lo = np.full(rows, -INF)
        self._hi = np.full(rows, INF)
        self._constraint = Constraint(name, self._A, self._lo, self._hi, qdd_cols)

    def _build(self, state: RobotState, x, y, Z, valid, point_of_row, axis, sign, e_bar) -> Constraint:
        """Rows for points (x, y, Z)[point_of_row]: sign·e[axis] ≤ e_bar, through eq. 31.

        Which rows act (eq. 30) depends on the image positions alone; only the acting rows are
        computed: Le, ė and the drift of their points (eq. 7, 8, 17-19), then every acting row's
        products in one go. The per-row logic is plain float math over a few points (numpy's
        per-call cost on 5-element arrays was most of this constraint's time). The arguments are
        lists, one entry per point (x, y, Z, valid) or per row. Inactive rows are zero with an
        infinite bound: the same (vacuous) inequality, which the solver skips."""
        fx, fy = self.camera.fx, self.camera.fy
        ok = [v and z > 0 and (a + b + z) - (a + b + z) == 0.0  # a NaN or inf fails the last test
              for v, a, b, z in zip(valid, x, y, Z)]
        acting = []  # (row, point, axis, sign, rhs of eq. 30)
        for r, (p, a, s, bar) in enumerate(zip(point_of_row, axis, sign, e_bar)):
            if ok[p]:
                f = fx if a == 0 else fy  # the pixel margins δ in normalized units (eq. 28)
                rhs = avoidance_rhs(s * (x[p] if a == 0 else y[p]), bar, self.safety_px / f,
                                    self.interactive_px / f, self.xi, self.xi_off)
                if rhs is not None:
                    acting.append((r, p, a, s, rhs))
        self.active.fill(False)
        self._A.fill(0.0)
        self._hi.fill(INF)
        if acting:
            Jp = state.jacobian(self.camera_frame_id, LOCAL)      # cached: shared with the gaze task
            v_c = state.twist(self.camera_frame_id, LOCAL)
            a_c = state.spatial_drift(self.camera_frame_id, LOCAL)
            # Eq. 31 divided by ½Δt² (the same inequality): rows in feature-acceleration units
            # [1/s²], like the visual tasks' residuals, so the slack weight compares with task
            # weights and the QP stays well conditioned.
            scale, dt = 0.5 * self.dt * self.dt, self.dt
            terms, Le_rows, upper = {}, [], []
            for _, p, a, s, rhs in acting:
                if p not in terms:  # Le, ė, drift of the point (eq. 7, 8, 17-19), once per point
                    terms[p] = point_acceleration_terms(x[p], y[p], Z[p], v_c, a_c, self.use_Le_dot)
                Le, e_dot, drift = terms[p]
                Le_rows.append(s * Le[a])
                upper.append((rhs - s * e_dot[a] * dt) / scale - s * drift[a])
            rows = [r for r, *_ in acting]
            self.active[rows] = True
            self._A[rows] = np.array(Le_rows) @ Jp                 # sign · Le row · Jp
            self._hi[rows] = upper
        self._constraint.slack_cols = self.slack_cols  # set by the controller (add_constraint)
        return self._constraint


class FieldOfView(ImageBoundsBase):
    """Eq. 23: keep N image points inside the image minus margins (4 rows per point)."""

    def __init__(self, camera: PinholeCamera, camera_frame_id: int, qdd_cols: slice, n_points: int, dt: float,
                 safety_px: float, interactive_px: float, xi: float, xi_off: float, use_Le_dot: bool = True):
        super().__init__("fov", camera, camera_frame_id, qdd_cols, 4 * n_points, dt,
                         safety_px, interactive_px, xi, xi_off, use_Le_dot)
        x_lo, x_hi, y_lo, y_hi = self.bounds_xy
        # Per point: x ≤ x_hi, −x ≤ −x_lo, y ≤ y_hi, −y ≤ −y_lo (per row: point, axis, sign, ē).
        self._point = [i for i in range(n_points) for _ in range(4)]
        self._axis = [0, 0, 1, 1] * n_points
        self._sign = [1.0, -1.0, 1.0, -1.0] * n_points
        self._e_bar = [x_hi, -x_lo, y_hi, -y_lo] * n_points
        self.points = (np.full(n_points, np.nan),) * 3
        self.valid = np.zeros(n_points, dtype=bool)

    def set_points(self, x: np.ndarray, y: np.ndarray, Z: np.ndarray, valid: np.ndarray) -> None:
        """The constrained features this tick (measured and predicted, like the tasks')."""
        self.points = (np.asarray(x, float), np.asarray(y, float), np.asarray(Z, float))
        self.valid = np.asarray(valid, dtype=bool)

    def constraint(self, state: RobotState) -> Constraint:
        x, y, Z = (c.tolist() for c in self.points)
        return self._build(state, x, y, Z, self.valid.tolist(), self._point, self._axis, self._sign, self._e_bar)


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
        self._all_points = list(range(len(points_world)))  # one row per point
        # Per side (left, right, top, bottom): its edge ē (normalized) and sign · focal, so that
        # (coordinate − edge) · scale is how far [px] a point lies beyond it (< 0: inside).
        self._edges = self.bounds_xy
        self._side_scale = [s * (camera.fx if a == 0 else camera.fy) for a, s in SIDES]

    def constraint(self, state: RobotState) -> Constraint:
        P = points_in_camera(state.placement(self.camera_frame_id), self.points_world)
        was_active, sides = self.active.tolist(), self.side.tolist()
        per_point = []  # (x, y, Z, valid, axis, inward sign, ē) of each point
        for i, (X, Y, depth) in enumerate(P.tolist()):  # a few points: plain floats (see _build)
            ok = depth > 1e-6
            xy = (X / depth, Y / depth) if ok else (math.nan, math.nan)
            if ok and not was_active[i]:  # choose the side; locked while the row acts
                beyond = [(xy[a] - edge) * scale
                          for (a, _), edge, scale in zip(SIDES, self._edges, self._side_scale)]
                sides[i] = max(range(4), key=beyond.__getitem__)
            elif not ok:
                sides[i] = 0
            a, s = SIDES[sides[i]]
            # Held beyond a side: inward coordinate ≤ ē, e.g. beyond the left edge x ≤ x_lo,
            # beyond the right −x ≤ −x_hi.
            per_point.append((xy[0], xy[1], depth, ok, a, -s, -s * self._edges[sides[i]]))
        x, y, Z, valid, axis, inward, e_bar = zip(*per_point) if per_point else [()] * 7
        self.side[:] = sides
        self.projected[:] = np.array([x, y, Z]).T
        return self._build(state, x, y, Z, valid, self._all_points, axis, inward, e_bar)
