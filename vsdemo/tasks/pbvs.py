"""PBVS pose task (eq. 14 with the pose features of eq. 20-22 and theta-u): body p (the right
wrist) servoes its pose relative to a goal frame d to the identity.

Feature e = [ᵈt_p; θu(ᵈR_p)] (6), from a MEASURED relative pose ᵈT_p = ʷT_d⁻¹ · ʷT_c · ᶜT_p
(eye-to-hand: ᶜT_p the hand marker's pose seen by the head camera, ʷT_c the camera's pose in the
controller's model, ʷT_d the goal, a known world pose; vsdemo.loop). Twist of p: [v; ω] in p's
LOCAL frame, so ė = Le Jp q̇ with Le = [[ᵈR_p, 0], [0, L_θu]] (vsdemo.features) and Jp the LOCAL
frame Jacobian of p. The drift is Le J̇p q̇ + L̇e Jp q̇ with J̇p q̇ pinocchio's spatial drift in
the LOCAL frame; L̇e's translation block is +ᵈR_p[ω]×, eq. 22's −[ω]×ᵈR_p in the paper's own
convention (vsdemo.features says why). The goal is treated as fixed between ticks.

With a modelling error (paper IV-B), Jp and J̇p q̇ come from the controller's (wrong) model, while
e and Le come from the visual measurement: the closed loop on e still converges. ʷT_c comes from
the model too; the scenario's error is on the arm (the shoulder pitch), off the head chain, so
the measured pose is right, and the closed loop corrects the arm.

Saturated spring (an addition to eq. 12, which is linear): the stiffness term k·e is scaled down
to at most ``max_pull_m_s2`` in translation and ``max_pull_rad_s2`` in rotation. A goal dragged
1 m away in the UI asked ~10 m/s² of the hand; the QP met it by flinging the untasked arm (9
rad/s, momentum) into its joint-limit damper, the QP became infeasible and the robot fell (also
with the error itself capped at 0.2 m, once the UI's k was 50). With the pull bounded, the hand
approaches a far goal at about max_pull/b however far (b = 2ζ√k, the damping term, unchanged), and pulls
below the bounds see eq. 12 exactly (hand_pbvs_model_error's goal moves; self_collision's two goals,
1.3 rad and 0.2 m off, are approached at the capped pull).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..features import pose_interaction_matrix, pose_interaction_matrix_rate, theta_u
from ..state import LOCAL, RobotState
from .visual import VisualTask


class PoseTask(VisualTask):
    def __init__(self, name: str, frame_id: int, kp: float, kd: float, weight: float, cols: slice,
                 nv: int, use_Le_dot: bool, fade_s: float, dt: float,
                 max_pull_m_s2: float = np.inf, max_pull_rad_s2: float = np.inf):
        super().__init__(name, weight, cols, 6, nv, fade_s, dt)
        self.frame_id = frame_id
        self.kp, self.kd = kp, kd
        self.max_pull = (max_pull_m_s2, max_pull_rad_s2)
        self.use_Le_dot = use_Le_dot
        self.T_d_p: pin.SE3 | None = None

    def set_relative_pose(self, T_d_p: pin.SE3 | None) -> None:
        """The measured pose of p in the goal frame d (None: not measured this tick)."""
        if T_d_p is not None:
            self.T_d_p = T_d_p
        self._set_visible(T_d_p is not None)

    def has_feature(self) -> bool:
        return self.T_d_p is not None

    def error(self, state: RobotState | None = None) -> np.ndarray:
        if self.T_d_p is None:
            return np.full(6, np.nan)
        return np.concatenate([self.T_d_p.translation, theta_u(self.T_d_p.rotation)])

    def terms(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        R_d_p = self.T_d_p.rotation
        e = self.error()
        Jp = state.jacobian(self.frame_id, LOCAL)
        v_p = state.twist(self.frame_id, LOCAL)  # = Jp q̇ (cached: the gaze on the wrist shares it)
        Le = pose_interaction_matrix(R_d_p, e[3:])
        e_dot = Le @ v_p
        drift = Le @ state.spatial_drift(self.frame_id, LOCAL)
        if self.use_Le_dot:
            drift = drift + pose_interaction_matrix_rate(R_d_p, e[3:], v_p, theta_u_dot=e_dot[3:]) @ v_p
        acc = self.pull(e) - self.kd * e_dot  # eq. 12: spring (capped) + damper
        return Le @ Jp, acc - drift

    def pull(self, e: np.ndarray) -> np.ndarray:
        """Eq. 12's spring −kp·e, its translation and rotation parts each capped in size."""
        out = -self.kp * e
        for part, bound in zip((slice(0, 3), slice(3, 6)), self.max_pull):
            norm = float(np.linalg.norm(out[part]))
            if norm > bound:
                out[part] *= bound / norm
        return out
