"""IBVS image-point task (eq. 14): the camera body servoes an image point to a desired point.

Feature s = (x, y), normalized image coordinates of the target (eq. 16), error e = s − s*.
With Je = Le Jp (eq. 7; Le of eq. 17, Jp the camera's LOCAL frame Jacobian, twist [v; ω] in the
camera frame) and the drift Le J̇p q̇ + L̇e Jp q̇ (eq. 8; J̇p q̇ is pinocchio's spatial drift in
the LOCAL frame, so the ω × v term is not counted twice once L̇e Jp q̇ is added), eq. 12 with
e_des = 0 gives the least-squares term of eq. 14:

    ½ w ‖ Le Jp q̈ − ( −k e − b Le Jp q̇ − Le J̇p q̇ − L̇e Jp q̇ ) ‖²

A target in the world is assumed static between ticks (its motion is not known to the
controller). A point fixed on the robot (``point_frame_id``: eye-to-hand, the head camera on the
hand, Sec. II-B "Jp changes accordingly") moves with the joints too: with u = ᶜR_w ṗ its world
velocity in camera axes, it moves in the camera frame as a static point seen by a camera of twist
[v − u; ω] (ω the camera's), so eq. 7-8 hold with the relative Jacobian and drift

    Jp → Jp − [ᶜR_w J_point; 0],      J̇p q̇ → J̇p q̇ + [ω × u − ᶜR_w J̇_point q̇; 0]

(J_point, J̇_point q̇: the point's world Jacobian and classical drift). The QP then knows that the
arm moves the feature, instead of chasing it a tick late. The L̇e term can be switched off
(``use_Le_dot``) to compare. When the feature is lost the task fades out over ``fade_s`` (its
weight goes to 0) and fades back in when it is seen again.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ..features import point_acceleration_terms
from ..perception import PointEstimate
from ..state import LOCAL, RobotState
from .base import tracking_acceleration
from .visual import VisualTask


class ImagePointTask(VisualTask):
    def __init__(self, name: str, camera_frame_id: int, kp: float, kd: float, weight: float, cols: slice,
                 nv: int, desired_xy: tuple[float, float], use_Le_dot: bool, fade_s: float, dt: float,
                 point_frame_id: int | None = None):
        super().__init__(name, weight, cols, 2, nv, fade_s, dt)
        self.camera_frame_id = camera_frame_id
        self.point_frame_id = point_frame_id  # the point is this frame's origin; None: static in the world
        self.kp, self.kd = kp, kd
        self.desired_xy = np.asarray(desired_xy, dtype=float)
        self.use_Le_dot = use_Le_dot
        self.feature = PointEstimate()

    def set_feature(self, estimate: PointEstimate) -> None:
        """The current estimate. A lost one keeps the task on the last estimate it was given while
        it fades: for the target, Perception's own estimate, which goes on being predicted from
        the camera's motion; for the wrist, the last point seen."""
        if estimate.visible:
            self.feature = estimate
        self._set_visible(estimate.visible)

    def has_feature(self) -> bool:
        f = self.feature  # a point predicted to infinity (e.g. after a fall) is no feature
        return math.isfinite(f.x) and math.isfinite(f.y) and math.isfinite(f.Z) and f.Z > 0

    def error(self, state: RobotState | None = None) -> np.ndarray:
        f = self.feature
        return np.array([f.x, f.y]) - self.desired_xy

    def terms(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        f = self.feature
        cam = self.camera_frame_id
        # The camera's motion relative to the point, as eq. 7-8 take it: for a static target the
        # camera's own LOCAL Jacobian, twist and spatial drift (cached per tick, state.py)
        J_rel = state.jacobian(cam, LOCAL)
        v_rel = state.twist(cam, LOCAL)           # = J_rel q̇
        a_rel = state.spatial_drift(cam, LOCAL)
        if self.point_frame_id is not None:       # a point on the robot: the module docstring's
            # The point's world velocity and classical acceleration in camera axes, from its frame's
            # LOCAL Jacobian, twist [v; ω] and spatial drift a (cached: the PBVS task's own):
            # ᶜR_w ṗ = ᶜR_p v, ᶜR_w J̇_point q̇ = ᶜR_p (a_lin + ω × v).
            p = self.point_frame_id
            R_camera_point = state.placement(cam).rotation.T @ state.placement(p).rotation
            nu, a = state.twist(p, LOCAL), state.spatial_drift(p, LOCAL)
            u = R_camera_point @ nu[:3]
            a_point = R_camera_point @ (a[:3] + pin.skew(nu[3:]) @ nu[:3])  # (pin.skew: np.cross ~15 µs)
            J_rel = J_rel.copy()
            J_rel[:3] -= R_camera_point @ state.jacobian(p, LOCAL)[:3]
            v_rel = v_rel.copy()
            v_rel[:3] -= u
            a_rel = a_rel.copy()
            a_rel[:3] += pin.skew(v_rel[3:]) @ u - a_point  # ω × u: ω the camera's (v_rel's angular part)
        Le, e_dot, drift = point_acceleration_terms(f.x, f.y, f.Z, v_rel, a_rel, self.use_Le_dot)
        acc = tracking_acceleration(self.kp, self.kd, 0.0, self.error(), 0.0, e_dot)
        return Le @ J_rel, acc - drift
