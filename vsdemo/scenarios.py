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
                    "lost_frames": loop.perception.lost_frames,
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
    "hand_pbvs_model_error": HandScenario,
}


def make_scenario(loop: ClosedLoop) -> Scenario:
    return SCENARIOS[loop.cfg.scenario](loop)
