"""IBVS image-point task (eq. 14): the camera body servoes an image point to a desired point.

Feature s = (x, y), normalized image coordinates of the target (eq. 16), error e = s − s*.
With Je = Le Jp (eq. 7; Le of eq. 17, Jp the camera's LOCAL frame Jacobian, twist [v; ω] in the
camera frame) and the drift Le J̇p q̇ + L̇e Jp q̇ (eq. 8; J̇p q̇ is pinocchio's spatial drift in
the LOCAL frame, so the ω × v term is not counted twice once L̇e Jp q̇ is added), eq. 12 with
e_des = 0 gives the least-squares term of eq. 14:

    ½ w ‖ Le Jp q̈ − ( −k e − b Le Jp q̇ − Le J̇p q̇ − L̇e Jp q̇ ) ‖²

The target is assumed static between ticks (its motion is not known to the controller). The
L̇e term can be switched off (``use_Le_dot``) to compare. When the feature is lost the task
fades out over ``fade_s`` (its weight goes to 0) and fades back in when it is seen again.
"""

from __future__ import annotations

import math

import numpy as np

from ..features import point_acceleration_terms
from ..perception import PointEstimate
from ..state import LOCAL, RobotState
from .base import tracking_acceleration
from .visual import VisualTask


class ImagePointTask(VisualTask):
    def __init__(self, name: str, camera_frame_id: int, kp: float, kd: float, weight: float, cols: slice,
                 nv: int, desired_xy: tuple[float, float], use_Le_dot: bool, fade_s: float, dt: float):
        super().__init__(name, weight, cols, 2, nv, fade_s, dt)
        self.camera_frame_id = camera_frame_id
        self.kp, self.kd = kp, kd
        self.desired_xy = np.asarray(desired_xy, dtype=float)
        self.use_Le_dot = use_Le_dot
        self.feature = PointEstimate()

    def set_feature(self, estimate: PointEstimate) -> None:
        """The current estimate; a lost one keeps the last seen feature while the task fades."""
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
        Jp = state.jacobian(self.camera_frame_id, LOCAL)        # cached per tick (state.py)
        v_camera = state.twist(self.camera_frame_id, LOCAL)     # = Jp q̇
        Le, e_dot, drift = point_acceleration_terms(
            f.x, f.y, f.Z, v_camera, state.spatial_drift(self.camera_frame_id, LOCAL), self.use_Le_dot)
        acc = tracking_acceleration(self.kp, self.kd, 0.0, self.error(), 0.0, e_dot)
        return Le @ Jp, acc - drift
