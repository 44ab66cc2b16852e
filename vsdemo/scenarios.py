"""The paper's scenarios: scene, scripted events, metrics and success criteria.

A scenario is chosen by name (``configs/scenarios/<name>.yaml``, whose ``scenario`` field names
the class below). The loop calls :meth:`Scenario.before_tick` each control period, so scripted
target motion is deterministic in sim time; :meth:`metrics` adds ``tasks.*`` and
``constraints.*`` entries to the summary; :meth:`success_failures` checks the scenario's own
criteria (the same numbers the tests assert).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .camera import points_in_camera
from .loop import ClosedLoop


class Scenario:
    """Balance only: stand in half-sitting (a push, if configured, is applied by the loop)."""

    # Success criteria of standing (issue: CoM > 2 cm inside the support polygon, slip < 5 mm).
    min_support_margin_m = 0.02
    max_foot_slip_m = 0.005

    def __init__(self, loop: ClosedLoop):
        self.loop = loop

    def before_tick(self) -> None:
        """Scripted events at the loop's current sim time (none for standing)."""

    def after_tick(self) -> None:
        """Record per-tick metrics after the loop stepped."""

    def metrics(self) -> dict:
        return {"tasks": {}, "constraints": {}}

    def success_failures(self, summary: dict) -> list[str]:
        failures = []
        if summary["fell"]:
            failures.append(f"fell: {summary['fall_reason']}")
        if summary["qp_failures"]:
            failures.append(f"{summary['qp_failures']} QP failures")
        if not self.loop.cfg.push.enabled:
            margin = summary["min_support_margin_m"]
            if margin is None or margin < self.min_support_margin_m:
                failures.append(f"CoM support margin {margin} m < {self.min_support_margin_m} m")
            if summary["max_foot_slip_m"] > self.max_foot_slip_m:
                failures.append(f"foot slip {summary['max_foot_slip_m']:.4f} m > {self.max_foot_slip_m} m")
        return failures


def time_to_converge(t: np.ndarray, err: np.ndarray, t_move: float, t_end: float,
                     threshold: float, hold_s: float = 0.5) -> float | None:
    """First time after ``t_move`` (relative to it) from which ``err`` < threshold for ``hold_s``
    within [t_move, t_end); None when never. ``err`` NaN (target not seen) counts as not converged."""
    window = (t >= t_move) & (t < t_end)
    tw, ok = t[window], np.nan_to_num(err[window], nan=np.inf) < threshold
    dt = t[1] - t[0] if len(t) > 1 else 0.0
    run_start = None
    for ti, good in zip(tw, ok):
        if good:
            run_start = ti if run_start is None else run_start
            if ti - run_start >= hold_s - 1e-9 - dt:
                return float(run_start - t_move)
        else:
            run_start = None
    return None


class GazeScenario(Scenario):
    """IBVS gaze on the scripted target (Fig. 2 style). Metrics use the TRUE image error (the
    target's projection in the true camera pose), not the controller's estimate."""

    def __init__(self, loop: ClosedLoop):
        super().__init__(loop)
        self.t: list[float] = []
        self.error_xy: list[tuple[float, float]] = []      # true, normalized
        self.measured_xy: list[tuple[float, float]] = []   # the controller's estimate

    def after_tick(self) -> None:
        loop = self.loop
        t = loop.t - loop.dt  # the tick that just ran
        if loop.target_hidden(t):
            e = (np.nan, np.nan)
        else:
            P = loop.true_target_in_camera()
            e = tuple(P[:2] / P[2] - loop.gaze.desired_xy) if P[2] > 0 else (np.nan, np.nan)
        self.t.append(t)
        self.error_xy.append(e)
        self.measured_xy.append(tuple(loop.gaze.error()))

    def metrics(self) -> dict:
        loop = self.loop
        t = np.asarray(self.t)
        err = np.max(np.abs(np.asarray(self.error_xy, dtype=float).reshape(-1, 2)), axis=1)
        thr = loop.cfg.gaze.converged_below
        moves = [m for m in loop.target_script.move_times() if m < loop.t]
        ends = moves[1:] + [loop.t + 1e-9]
        return {
            "tasks": {
                "gaze": {
                    "final_error": float(err[-1]) if len(err) and np.isfinite(err[-1]) else None,
                    "time_to_converge_s": [time_to_converge(t, err, m, e, thr) for m, e in zip(moves, ends)],
                    "move_times_s": moves,
                    "lost_frames": loop.perception.lost_frames["target"],
                    "frames": loop.perception.frames,
                    "use_Le_dot": loop.cfg.gaze.use_Le_dot,
                }
            },
            "constraints": {},
        }

    def success_failures(self, summary: dict) -> list[str]:
        failures = super().success_failures(summary)
        for i, tc in enumerate(summary["tasks"]["gaze"]["time_to_converge_s"]):
            if tc is None or tc > 3.0:
                failures.append(f"gaze move {i}: converged in {tc} s (> 3 s or never)")
        return failures


def outside_image_px(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N,) how far [px] each pixel lies outside the image (0 inside; NaN stays NaN)."""
    u, v = uv[..., 0], uv[..., 1]
    return np.maximum.reduce([np.zeros_like(u), -u, u - width, -v, v - height])


def inside_image_px(uv: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N,) signed distance [px] to the nearest image border, positive inside."""
    u, v = uv[..., 0], uv[..., 1]
    return np.minimum.reduce([u, width - u, v, height - v])


class VisibilityScenario(GazeScenario):
    """Gaze with the visibility inequalities (Sec. III): field of view of the tracked features,
    occlusion by the wall. All metrics use the TRUE projection (simulator camera pose), so a
    feature that left the image, or a wall point that entered it, counts even if the controller
    did not see it; they are computed whether or not the constraints are enabled."""

    def __init__(self, loop: ClosedLoop):
        super().__init__(loop)
        self.fov_inside_px: list[np.ndarray] = []   # per tick: features' distance inside the image
        self.wall_inside_px: list[np.ndarray] = []  # per tick: wall points' distance inside
        self.active = {"fov": [], "occlusion": []}
        self.slack = {"fov": [], "occlusion": []}
        self.occluded: list[tuple[float, bool]] = []  # per camera frame: (t, target covered by the wall)
        self._frames_seen = 0

    def after_tick(self) -> None:
        super().after_tick()
        loop = self.loop
        cam = loop.camera
        T = loop.true_camera_placement()
        features = []
        for name in loop.fov_features:
            body = loop.sim.target if name == "target" else loop.landmark_body
            features.append(T.actInv(loop.sim.body_position(body)))
        if features:
            self.fov_inside_px.append(inside_image_px(cam.project(np.array(features)), cam.width, cam.height))
        if len(loop.wall_points_world):
            P = points_in_camera(T, loop.wall_points_world)
            uv = cam.project(P)  # NaN behind the camera: never "inside"
            self.wall_inside_px.append(inside_image_px(uv, cam.width, cam.height))
        for name in ("fov", "occlusion"):
            c = getattr(loop, name)
            if c is not None:
                self.active[name].append(bool(c.active.any()))
                slack = loop.slack(c)
                self.slack[name].append(float(slack.max()) if slack.size else 0.0)
        p = loop.perception
        if p.frames != self._frames_seen and loop.wall_body is not None:
            self._frames_seen = p.frames
            self.occluded.append((loop.t - loop.dt, self._target_covered_by_wall(p.last_image, T)))

    def _target_covered_by_wall(self, image, T_world_camera) -> bool:
        """The rendered wall covers the target's true centre (segmentation of the frame)."""
        P = T_world_camera.actInv(self.loop.sim.target_position())
        if P[2] <= 0:
            return False
        u, v = self.loop.camera.project(P)
        cam = self.loop.camera
        if not (0 <= u < cam.width and 0 <= v < cam.height):
            return False
        return int(image.segmentation[int(v), int(u)]) == self.loop.wall_body

    def metrics(self) -> dict:
        out = super().metrics()
        loop = self.loop
        gaze = out["tasks"]["gaze"]
        t = np.asarray(self.t)
        err = np.max(np.abs(np.asarray(self.error_xy, dtype=float).reshape(-1, 2)), axis=1)
        last = t >= t[-1] - 2.0
        gaze["error_range_last_2s"] = float(np.nanmax(err[last]) - np.nanmin(err[last])) if last.any() else None
        first = next((tc + m for tc, m in zip(gaze["time_to_converge_s"], gaze["move_times_s"]) if tc is not None), None)
        constraints = {}
        if self.fov_inside_px:
            inside = np.array(self.fov_inside_px)
            constraints["fov"] = self._constraint_metrics("fov", np.nan_to_num(-inside, nan=0.0), inside)
        if self.wall_inside_px:
            inside = np.nan_to_num(np.array(self.wall_inside_px), nan=-np.inf)
            c = self._constraint_metrics("occlusion", inside, -inside)
            c["occluded_frames"] = sum(o for _, o in self.occluded)
            c["occluded_frames_after_first_convergence"] = (
                sum(o for t_o, o in self.occluded if t_o >= first) if first is not None else None
            )
            constraints["occlusion"] = c
        out["constraints"] = constraints
        out["final_joint_angles_rad"] = dict(zip(loop.robot.joint_names, map(float, loop.last_state.q[7:])))
        return out

    def _constraint_metrics(self, name: str, violation_px: np.ndarray, margin_px: np.ndarray) -> dict:
        return {
            "enabled": getattr(self.loop, name) is not None,
            "max_violation_px": float(max(0.0, np.max(violation_px))),
            "min_margin_px": float(np.min(margin_px)),
            "active_fraction": float(np.mean(self.active[name])) if self.active[name] else 0.0,
            "max_slack": float(max(self.slack[name], default=0.0)),
        }


class HandScenario(Scenario):
    """PBVS of the hand to goal frames moved over time (Fig. 4 style). Metrics use the TRUE hand
    pose (simulator) against the goal, so a controller fooled by its model cannot pass."""

    max_time_to_converge_s = 5.0

    def __init__(self, loop: ClosedLoop):
        super().__init__(loop)
        self.t: list[float] = []
        self.position_error_m: list[float] = []
        self.rotation_error_rad: list[float] = []
        self.measured_error: list[np.ndarray] = []

    def after_tick(self) -> None:
        loop = self.loop
        t = loop.t - loop.dt
        T_d_p = loop.hand_goal(t).actInv(loop.true_hand_placement())
        self.t.append(t)
        self.position_error_m.append(float(np.linalg.norm(T_d_p.translation)))
        self.rotation_error_rad.append(float(np.linalg.norm(pin.log3(T_d_p.rotation))))
        self.measured_error.append(loop.hand.error())

    def metrics(self) -> dict:
        loop, h = self.loop, self.loop.cfg.hand
        t = np.asarray(self.t)
        pos, rot = np.asarray(self.position_error_m), np.asarray(self.rotation_error_rad)
        # One normalized error: < 1 exactly when both thresholds hold.
        both = np.maximum(pos / h.converged_below_m, rot / h.converged_below_rad)
        moves = [g.t_s for g in h.goals if g.t_s < loop.t]
        ends = moves[1:] + [loop.t + 1e-9]
        perception = loop.perception
        return {
            "tasks": {
                "hand": {
                    "final_error": {"position_m": pos[-1], "rotation_rad": rot[-1]} if len(t) else None,
                    "time_to_converge_s": [time_to_converge(t, both, m, e, 1.0) for m, e in zip(moves, ends)],
                    "goal_times_s": moves,
                    "lost_frames": perception.marker_lost_frames if perception else 0,
                    "pose_source": h.pose_source,
                    "hand_pose_from": {
                        "vision": "marker dots detected in the camera image, cv2.solvePnP",
                        "model": "forward kinematics of the controller's (possibly wrong) model: open loop",
                    }[h.pose_source],
                    "model_error_rad": loop.cfg.model_error.offset_rad if loop.cfg.model_error.enabled else 0.0,
                }
            },
            "constraints": {},
        }

    def success_failures(self, summary: dict) -> list[str]:
        failures = super().success_failures(summary)
        for i, tc in enumerate(summary["tasks"]["hand"]["time_to_converge_s"]):
            if tc is None or tc > self.max_time_to_converge_s:
                failures.append(f"hand goal {i}: converged in {tc} s (> {self.max_time_to_converge_s} s or never)")
        return failures


SCENARIOS: dict[str, type[Scenario]] = {
    "stand": Scenario,
    "push": Scenario,
    "gaze": GazeScenario,
    "gaze_occlusion": VisibilityScenario,
    "fov": VisibilityScenario,
    "hand_pbvs_model_error": HandScenario,
}


def make_scenario(loop: ClosedLoop) -> Scenario:
    return SCENARIOS[loop.cfg.scenario](loop)
