"""The paper's scenarios: per-tick log columns, metrics, success criteria and figures.

A scenario is chosen by name (``configs/scenarios/<name>.yaml``, whose ``scenario`` field names
the class below). Scripted motion is part of the config (``target.moves``, ``hand.goals``) and
is played by the loop, so it is deterministic in sim time. Each tick a scenario adds its columns
to the log row (:meth:`Scenario.row`): the controller's view (``tasks.*``, ``features.*``,
``constraints.*``) and the simulator's ground truth (``truth.*``). Metrics are computed from the
log alone (:meth:`Scenario.metrics`), so ``python app.py report DIR`` recomputes them from a
recorded run; they use the ``truth.*`` columns, so a controller fooled by its model or its
camera cannot pass. :meth:`Scenario.success_failures` checks the scenario's own criteria (the
same numbers the tests assert).
"""

from __future__ import annotations

import math

from pathlib import Path

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera, points_in_camera
from .config import ConfigError, RunConfig
from .features import theta_u
from .loop import ClosedLoop, fov_features
from .plots import plot_balance, plot_image_error, plot_pose_error, plot_visibility


CONVERGED_HOLD_S = 0.5  # converged: below the threshold for this long


class NotShown(str):
    """A criterion the run cannot show (too short after a move, say): it is not judged, neither
    passed nor failed. ``success_failures`` lists these among the failures; :func:`verdict`
    sorts them out."""


def verdict(failures: list[str]) -> dict:
    """summary.json's ``success``: passed only when every criterion was shown and met."""
    failed = [str(f) for f in failures if not isinstance(f, NotShown)]
    not_shown = [str(f) for f in failures if isinstance(f, NotShown)]
    return {"passed": not failures, "failures": failed, "not_shown": not_shown}


def time_to_converge(t: np.ndarray, err: np.ndarray, t_move: float, t_end: float,
                     threshold: float, hold_s: float = CONVERGED_HOLD_S) -> float | None:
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


def convergence_times(t: np.ndarray, err: np.ndarray, moves: list[float], threshold: float) -> list:
    """time_to_converge after each move that happened before the end of the log."""
    moves = [m for m in moves if m <= t[-1]]
    ends = moves[1:] + [t[-1] + 1e-9]
    return [time_to_converge(t, err, m, e, threshold) for m, e in zip(moves, ends)]


def inside_image_px(uv: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Signed distance [px] to the nearest of the image's edges (``camera.edges_px``), positive inside."""
    u, v = uv[..., 0], uv[..., 1]
    u_lo, v_lo, u_hi, v_hi = camera.edges_px
    return np.minimum.reduce([u - u_lo, u_hi - u, v - v_lo, v_hi - v])


# The scenarios that reproduce each plotted figure of the paper (Fig. 2: the plain gaze, then
# the target behind the wall); the others plot in its style.
PAPER_FIGURES = {2: ("gaze", "gaze_occlusion"), 4: ("hand_pbvs_model_error",)}


def figure_title(cfg: RunConfig, what: str, figure: int) -> str:
    """'<scenario>: <what> (paper Fig. N)' for a scenario of Fig. N, else '(in the style of
    paper Fig. N)'."""
    source = "paper" if cfg.scenario in PAPER_FIGURES[figure] else "in the style of paper"
    return f"{cfg.scenario}: {what} ({source} Fig. {figure})"


class Scenario:
    """Balance only: the base of every scenario (a push, if configured, is applied by the loop).

    ``records``: the parts (of :data:`PARTS`) whose log columns, metrics and figures this
    scenario writes, whether or not the config has them on (off, their criteria fail: the
    scenario is about them). A part switched on in a scenario that does not record it (``--set``,
    a ``--config`` of another scenario's run) still acts, unrecorded: :func:`unrecorded_parts`."""

    records: frozenset[str] = frozenset()

    def __init__(self, loop: ClosedLoop):
        self.loop = loop

    def row(self) -> dict:
        """The scenario's log columns for the tick that just ran."""
        return {}

    @classmethod
    def metrics(cls, log: dict, cfg: RunConfig) -> dict:
        return {"tasks": {}, "constraints": {}}

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        """What the run failed of this scenario's criteria, from its summary alone (so that
        ``report`` can judge a recorded run again); empty when it passed."""
        return cls.balance_failures(summary)

    @classmethod
    def balance_failures(cls, summary: dict) -> list[str]:
        """The criteria of every scenario: no fall, no QP failure, a run that ran to its end (else
        not shown), a push over before the end (else not shown)."""
        failures = []
        push = summary.get("push")
        if push is not None and push["time_s"] + push["duration_s"] > summary["sim_time_s"] + 1e-9:
            failures.append(NotShown(f"push: the push at {push['time_s']:g} s is not in the run "
                                     f"(it ends at {summary['sim_time_s']:.2f} s)"))
        if summary["fell"]:
            failures.append(f"fell: {summary['fall_reason']}")
        elif not summary["complete"]:  # interrupted: what it would have shown after is unknown
            why = summary["stopped_reason"] or "reason unknown"
            if summary["sim_time_s"] >= summary.get("duration_s", math.inf) - 1e-9:  # (a last write failed)
                failures.append(NotShown(f"the run reached its end ({summary['sim_time_s']:.2f} s) but did not "
                                         f"finish ({why})"))
            else:
                failures.append(NotShown(f"the run stopped at {summary['sim_time_s']:.2f} s ({why}), before its end"))
        if summary["qp_failures"]:
            failures.append(f"{summary['qp_failures']} QP failures")
        return failures

    @classmethod
    def too_soon_to_tell(cls, window_s: float) -> bool:
        """A move not converged yet with only ``window_s`` left cannot be judged: it may still
        converge within max_time_to_converge_s and hold it for CONVERGED_HOLD_S."""
        return window_s < cls.max_time_to_converge_s + CONVERGED_HOLD_S

    @classmethod
    def slow_convergences(cls, summary: dict, task: str, event: str, first: int = 0) -> list[str]:
        """A failure per target/goal move (from the ``first``) the task took longer than
        max_time_to_converge_s after; the last move, when the run ends too soon after it to tell
        (not converged, and less than that time and the hold left), is said not shown (a run
        shortened with --duration)."""
        limit = cls.max_time_to_converge_s
        metrics = summary["tasks"][task]
        if not metrics.get("enabled", True):
            return cls.task_off(task)
        times, events = metrics["time_to_converge_s"], metrics[f"{event}_times_s"]
        failures = []
        for i, (tc, t_event) in list(enumerate(zip(times, events)))[first:]:
            window_s = (events[i + 1] if i + 1 < len(events) else summary["sim_time_s"]) - t_event
            if tc is None and i == len(times) - 1 and cls.too_soon_to_tell(window_s):
                failures.append(NotShown(f"{task} {event} {i}: convergence not shown: the run ends {window_s:.2f} s "
                                         f"after the {event}, the criterion allows {limit} s"))
            elif tc is None:
                failures.append(f"{task} {event} {i}: never converged (in the {window_s:.2f} s until "
                                f"{'the next ' + event if i + 1 < len(events) else 'the end'})")
            elif tc > limit:
                failures.append(f"{task} {event} {i}: converged in {tc:.2f} s (> {limit} s)")
        return failures + cls.script_after_the_end(summary, task, event)

    @staticmethod
    def script_after_the_end(summary: dict, task: str, event: str) -> list[str]:
        """Not shown: the moves/goals of the script that a run shortened with --duration (or
        stopped) did not reach."""
        late = summary["tasks"][task].get(f"{event}_times_after_end_s", [])
        if not late:
            return []
        return [NotShown(f"{task}: the {event}s at {', '.join(f'{x:g}' for x in late)} s are not in the run "
                         f"(it ends at {summary['sim_time_s']:.2f} s)")]

    @staticmethod
    def task_off(task: str) -> list[str]:
        """The failure of a run whose scenario task was not built (the UI's box unticked)."""
        return [f"{task}: the task was off ({task}.enabled: false), its criteria cannot be met"]

    @staticmethod
    def constraint_off(field: str) -> str:
        """What a failure of a constraint's criterion adds when the run had the constraint off."""
        return f" (the constraint was off: {field}: false)"

    @classmethod
    def plots(cls, log: dict, cfg: RunConfig, out_dir: Path) -> list[Path]:
        path = Path(out_dir) / "balance.png"
        plot_balance(log, path, title=f"{cfg.scenario}: balance",
                     push_times_s=[cfg.push.time_s] if cfg.push.enabled else [])
        return [path]


class StandScenario(Scenario):
    """Stand in half-sitting: balance, and the standing criteria (the other scenarios move on
    purpose): the CoM > 2 cm inside the support polygon, slip < 5 mm."""

    min_support_margin_m = 0.02
    max_foot_slip_m = 0.005

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        failures = cls.balance_failures(summary)
        margin = summary["min_support_margin_m"]
        if margin is None or margin < cls.min_support_margin_m:
            failures.append(f"CoM support margin {margin} m < {cls.min_support_margin_m} m")
        if summary["max_foot_slip_m"] > cls.max_foot_slip_m:
            failures.append(f"foot slip {summary['max_foot_slip_m']:.4f} m > {cls.max_foot_slip_m} m")
        return failures


class PushScenario(Scenario):
    """A push on the torso, taken standing: balance, with the push in the run."""

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        failures = cls.balance_failures(summary)
        if "push" not in summary:
            failures.append("push: the push was off (push.enabled: false), the scenario's criteria cannot be met")
        return failures


class GazeScenario(Scenario):
    """IBVS gaze on the scripted target (Fig. 2 style)."""

    records = frozenset({"gaze"})
    max_time_to_converge_s = 3.0

    def row(self) -> dict:
        loop = self.loop
        gaze = loop.gaze
        if gaze is None:  # built with gaze.enabled false (the UI's gaze box unticked): nothing servoed
            return {"truth.gaze.error": np.full(2, np.nan), "tasks.gaze.error": np.full(2, np.nan),
                    "tasks.gaze.weight": 0.0, "features.target.px": np.full(2, np.nan),
                    "features.target.visible": False}
        t = loop.t - loop.dt  # the tick that just ran
        e_true = np.full(2, np.nan)
        if not loop.target_hidden(t):
            P = loop.true_target_in_camera()
            if P[2] > 0:
                e_true = P[:2] / P[2] - gaze.desired_xy
        f = gaze.feature
        u, v = loop.camera.normalized_to_pixel(f.x, f.y)
        return {
            "truth.gaze.error": e_true,
            "tasks.gaze.error": gaze.error(),
            "tasks.gaze.weight": gaze.weight * gaze.fade,
            "features.target.px": np.array([u, v], dtype=float),
            "features.target.visible": bool(f.visible),
        }

    @classmethod
    def metrics(cls, log: dict, cfg: RunConfig) -> dict:
        t = log["t"]
        err = np.max(np.abs(log["truth.gaze.error"]), axis=1)  # ‖e‖∞, NaN while hidden
        moves = [m.t_s for m in cfg.target.moves]
        last = err[t >= t[-1] - 2.0]
        last = last[np.isfinite(last)]
        frames = log["camera.frame"]
        return {
            "tasks": {
                "gaze": {
                    "enabled": cfg.gaze.enabled,
                    "final_error": float(err[-1]) if np.isfinite(err[-1]) else None,
                    "time_to_converge_s": convergence_times(t, err, moves, cfg.gaze.converged_below),
                    "move_times_s": [m for m in moves if m <= t[-1]],
                    "move_times_after_end_s": [m for m in moves if m > t[-1]],
                    "error_range_last_2s": float(last.max() - last.min()) if last.size else None,
                    "frames": int(frames.sum()),
                    "lost_frames": int((frames & ~log["features.target.visible"]).sum()),
                    "use_Le_dot": cfg.gaze.use_Le_dot,
                }
            },
            "constraints": {},
        }

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        return super().success_failures(summary) + cls.slow_convergences(summary, "gaze", "move")

    @classmethod
    def plots(cls, log: dict, cfg: RunConfig, out_dir: Path) -> list[Path]:
        path = Path(out_dir) / "fig2_image_error.png"
        plot_image_error(log, [m.t_s for m in cfg.target.moves], path,
                         title=figure_title(cfg, "IBVS image error", 2),
                         threshold=cfg.gaze.converged_below)
        return super().plots(log, cfg, out_dir) + [path]


class VisibilityScenario(GazeScenario):
    """Gaze with the visibility inequalities (Sec. III): field of view of the tracked features,
    occlusion by the wall. Measured on the TRUE projection, so a feature that left the image or
    a wall point that entered it counts even if the controller did not see it; computed whether
    or not the constraints are enabled (to compare on and off)."""

    records = frozenset({"gaze", "fov", "occlusion"})

    def row(self) -> dict:
        row = super().row()
        loop = self.loop
        cam = loop.camera
        T = loop.true_camera_placement()
        bodies = [loop.sim.target if n == "target" else loop.landmark_body for n in loop.fov_features]
        P = points_in_camera(T, [loop.sim.body_position(b) for b in bodies])
        row["truth.fov.inside_px"] = inside_image_px(cam.project(P), cam)
        if len(loop.wall_points_world):
            uv = cam.project(points_in_camera(T, loop.wall_points_world))  # NaN behind the camera
            row["truth.occlusion.inside_px"] = np.nan_to_num(inside_image_px(uv, cam), nan=-1e9)
            row["truth.occlusion.target_covered"] = bool(loop.camera_frame_this_tick and self._target_covered())
            # Wall pixels in this frame (segmentation): the sliver between sampled edge points.
            row["truth.occlusion.wall_pixels"] = loop.wall_pixels_in_frame() if loop.camera_frame_this_tick else 0
        for name in ("fov", "occlusion"):
            c = getattr(loop, name)
            slack = loop.slack(c) if c is not None else np.zeros(0)
            row[f"constraints.{name}.active"] = bool(c is not None and c.active.any())
            row[f"constraints.{name}.max_slack"] = float(slack.max()) if slack.size else 0.0
        return row

    @classmethod
    def plots(cls, log: dict, cfg: RunConfig, out_dir: Path) -> list[Path]:
        """Also visibility.png: the field of view when it is on or a landmark is tracked (the fov
        experiment, with or without its bound), the occlusion bound when there is a wall."""
        paths = super().plots(log, cfg, out_dir)
        fov_logged = np.size(log.get("truth.fov.inside_px", ())) > 0  # no tracked feature: no column
        bounds = [name for name, shown in (("fov", (cfg.fov.enabled or cfg.landmark.enabled) and fov_logged),
                                           ("occlusion", cfg.wall.enabled and "truth.occlusion.inside_px" in log))
                  if shown]
        if not bounds:
            return paths
        path = Path(out_dir) / "visibility.png"
        on = [name for name in bounds if getattr(cfg, name).enabled]
        plot_visibility(log, [m.t_s for m in cfg.target.moves], path,
                        {"fov": cfg.fov.safety_px, "occlusion": cfg.occlusion.safety_px}, bounds,
                        title=f"{cfg.scenario}: visibility, true projection (Sec. III; bound on: "
                              f"{', '.join(on) or 'none'})")
        return paths + [path]

    def _target_covered(self) -> bool:
        """The rendered wall covers the target's true centre (segmentation of the frame used, and
        where the target was when it was rendered: lockstep's frame is a frame old)."""
        loop = self.loop
        if loop.camera_image_target_m is None:
            return False
        image = loop.camera_image
        P = points_in_camera(pin.SE3(image.T_world_camera), [loop.camera_image_target_m])[0]
        if P[2] <= 0:
            return False
        column, row = (round(float(c)) for c in loop.camera.project(P))  # the pixel whose centre is nearest
        if not (0 <= column < loop.camera.width and 0 <= row < loop.camera.height):
            return False
        return int(image.segmentation[row, column]) == loop.wall_body

    @classmethod
    def metrics(cls, log: dict, cfg: RunConfig) -> dict:
        out = super().metrics(log, cfg)
        gaze = out["tasks"]["gaze"]
        first = first_convergence_s(gaze)
        constraints = {}
        if "truth.fov.inside_px" in log and log["truth.fov.inside_px"].size:
            inside = log["truth.fov.inside_px"]
            constraints["fov"] = cls._constraint_metrics(log, "fov", cfg.fov.enabled, -inside, inside)
            constraints["fov"]["features"] = fov_features(cfg)
        if "truth.occlusion.inside_px" in log:
            inside = log["truth.occlusion.inside_px"]
            c = cls._constraint_metrics(log, "occlusion", cfg.occlusion.enabled, inside, -inside)
            covered = log["truth.occlusion.target_covered"]
            c["occluded_frames"] = int(covered.sum())
            c["occluded_frames_after_first_convergence"] = (
                int(covered[log["t"] >= first].sum()) if first is not None else None
            )
            wall = log["truth.occlusion.wall_pixels"]
            c["max_wall_pixels_after_first_convergence"] = int(wall[log["t"] >= first].max()) if first is not None else None
            constraints["occlusion"] = c
        out["constraints"] = constraints
        return out

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        """Balance, then the visibility criteria: no bound crossed (true projection), the target
        never covered by the wall after the first convergence, the gaze settled. A bound is judged
        with its constraint switched off too, where the scene has what it is for (a wall to keep
        out, a landmark to keep in), as the self-collision scenario's: the run that leaves the
        constraint out shows what it does, and fails."""
        failures = cls.balance_failures(summary)
        for name, c in summary["constraints"].items():
            if not (c["enabled"] or name == "occlusion" or "landmark" in c.get("features", ())):
                continue  # the field of view off, and no landmark there to be kept in view
            off = "" if c["enabled"] else cls.constraint_off(f"{name}.enabled")
            if c["max_violation_px"] > 0:
                failures.append(f"{name}: a feature went {c['max_violation_px']:.1f} px past its bound{off}")
            covered = c.get("occluded_frames_after_first_convergence")
            if covered:
                failures.append(f"occlusion: target covered in {covered} frames{off}")
        if "occlusion" in summary["constraints"]:  # (in fov the gaze is meant to be held back)
            failures += cls.settling_failures(summary)
        elif not summary["tasks"]["gaze"].get("enabled", True):
            failures += cls.task_off("gaze")
        return failures + cls.script_after_the_end(summary, "gaze", "move")

    @classmethod
    def settling_failures(cls, summary: dict) -> list[str]:
        """The gaze settled: its error's range over the last 2 s under 0.01, judged when those 2 s
        come after the convergence on the last move (else the run is too short to show it)."""
        gaze, end = summary["tasks"]["gaze"], summary["sim_time_s"]
        if not gaze.get("enabled", True):
            return cls.task_off("gaze")
        moves, times = gaze["move_times_s"], gaze["time_to_converge_s"]
        if moves:
            if times[-1] is None:
                left = end - moves[-1]
                if cls.too_soon_to_tell(left):
                    return [NotShown(f"gaze settling not shown: the run ends {left:.2f} s after the last move")]
                return [f"gaze never converged after the move at {moves[-1]:.2f} s"]
            left = end - (moves[-1] + times[-1])
            if left < 2.0:  # the last 2 s still hold the transient
                return [NotShown(f"gaze settling not shown: the run ends {left:.2f} s after the convergence on "
                                 "the last move, the criterion needs the last 2 s")]
        settle = gaze["error_range_last_2s"]
        if settle is None:
            return [NotShown("gaze settling not shown: the target was out of sight over the last 2 s")]
        if not settle < 0.01:
            return [f"gaze did not settle: error range {settle:.3g} over the last 2 s"]
        return []

    @staticmethod
    def _constraint_metrics(log: dict, name: str, enabled: bool, violation_px, margin_px) -> dict:
        return {
            "enabled": enabled,
            "max_violation_px": float(max(0.0, np.max(violation_px))),
            "min_margin_px": float(np.min(margin_px)),
            "active_fraction": float(np.mean(log[f"constraints.{name}.active"])),
            "max_slack": float(np.max(log[f"constraints.{name}.max_slack"])),
        }


def first_convergence_s(gaze: dict) -> float | None:
    """When the gaze first converged [s] (after the move it converged on), from its metrics."""
    return next((tc + m for tc, m in zip(gaze["time_to_converge_s"], gaze["move_times_s"]) if tc is not None), None)


class FieldOfViewScenario(VisibilityScenario):
    """fov: the visibility criteria, with the landmark the field of view is there to keep in view."""

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        failures = super().success_failures(summary)
        if "landmark" not in summary["constraints"].get("fov", {}).get("features", ()):
            failures.append("fov: the landmark was off (landmark.enabled: false), nothing for the "
                            "field of view to keep in the image")
        return failures


class HandScenario(Scenario):
    """PBVS of the hand to goal frames moved over time (Fig. 4 style); the true hand pose
    (simulator) against the goal is what is measured."""

    records = frozenset({"hand", "gaze on the hand", "model_error"})
    # hand_pbvs_model_error converges in 1.6-2.0 s and its goals are 4 s apart: with this and
    # CONVERGED_HOLD_S within 4 s its last goal is judged too (at 5 s a full-length run never was)
    max_time_to_converge_s = 3.0

    def row(self) -> dict:
        loop = self.loop
        hand = loop.hand
        row = {}
        if loop.gaze_on_wrist:  # the servoed feature's error (the image's wrist, eye-to-hand)
            row["tasks.gaze.error"] = loop.gaze.error() if loop.gaze.visible else np.full(2, np.nan)
        if hand is None:  # built with hand.enabled false (the UI's hand box unticked): nothing servoed
            return {**row, "truth.hand.error": np.full(6, np.nan), "tasks.hand.error": np.full(6, np.nan),
                    "tasks.hand.weight": 0.0, "features.hand_marker.visible": False}
        T_d_p = loop.hand_goal(loop.t - loop.dt).actInv(loop.true_hand_placement())
        return {
            **row,
            "truth.hand.error": np.concatenate([T_d_p.translation, theta_u(T_d_p.rotation)]),
            "tasks.hand.error": hand.error(),
            "tasks.hand.weight": hand.weight * hand.fade,
            "features.hand_marker.visible": self._marker_seen(),
        }

    def _marker_seen(self) -> bool:
        """The hand's marker accepted in the last frame; with the pose from the model (no marker
        looked for) the task's own visibility."""
        loop = self.loop
        if loop.perception is not None and loop.perception.marker is not None:
            return bool(loop.perception.link_pose.visible)
        return bool(loop.hand.visible)

    @classmethod
    def metrics(cls, log: dict, cfg: RunConfig) -> dict:
        h = cfg.hand
        t = log["t"]
        e = log["truth.hand.error"]
        pos, rot = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
        both = np.maximum(pos / h.converged_below_m, rot / h.converged_below_rad)  # < 1: converged
        goals = [g.t_s for g in h.goals]
        frames = log["camera.frame"] if "camera.frame" in log else np.zeros(len(t), bool)
        return {
            "tasks": {
                "hand": {
                    "enabled": h.enabled,
                    "final_error": ({"position_m": float(pos[-1]), "rotation_rad": float(rot[-1])}
                                    if np.isfinite(pos[-1]) else None),
                    "time_to_converge_s": convergence_times(t, both, goals, 1.0),
                    "goal_times_s": [g for g in goals if g <= t[-1]],
                    "goal_times_after_end_s": [g for g in goals if g > t[-1]],
                    "lost_frames": int((frames & ~log["features.hand_marker.visible"]).sum()),
                    "pose_source": h.pose_source,
                    "hand_pose_from": {
                        "vision": "marker dots detected in the camera image, cv2.solvePnP (cv2.solveP3P with one hidden)",
                        "model": "forward kinematics of the controller's (possibly wrong) model: open loop",
                    }[h.pose_source],
                    "model_error_rad": cfg.model_error.offset_rad if cfg.model_error.enabled else 0.0,
                },
                **cls._gaze_on_wrist_metrics(log, cfg),
            },
            "constraints": {},
        }

    @classmethod
    def _gaze_on_wrist_metrics(cls, log: dict, cfg: RunConfig) -> dict:
        """The gaze on the wrist: ‖e‖∞ (normalized) of the feature it servoes, at the end and at
        worst once the goal has first moved (the arm moving the feature: eye-to-hand)."""
        if "tasks.gaze.error" not in log:  # logged only with the gaze on the wrist
            return {}
        t, err = log["t"], np.max(np.abs(log["tasks.gaze.error"]), axis=1)
        later = err[t >= cfg.hand.goals[1].t_s] if len(cfg.hand.goals) > 1 else err[:0]
        later = later[np.isfinite(later)]
        return {"gaze": {"enabled": True, "servoes": "the wrist (eye-to-hand)",
                         "final_error": float(err[-1]) if np.isfinite(err[-1]) else None,
                         "max_error_after_first_goal_move": float(later.max()) if later.size else None}}

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        return super().success_failures(summary) + cls.slow_convergences(summary, "hand", "goal")

    @classmethod
    def plots(cls, log: dict, cfg: RunConfig, out_dir: Path) -> list[Path]:
        path = Path(out_dir) / "fig4_pose_error.png"
        plot_pose_error(log, [g.t_s for g in cfg.hand.goals], path,
                        title=figure_title(cfg, "PBVS pose error", 4))
        return super().plots(log, cfg, out_dir) + [path]


class SelfCollisionScenario(HandScenario):
    """A hand goal inside the torso: every listed pair must stay above its safety distance.
    Distances are measured on the SIMULATED configuration (the controller's collision geometry
    evaluated at the simulator's q), so the metric does not trust the controller's estimate."""

    def __init__(self, loop: ClosedLoop):
        super().__init__(loop)
        from .constraints.self_collision import SelfCollision
        from .state import RobotState

        sc = loop.cfg.controller.self_collision
        pairs = [tuple(p) for p in loop.robot.cfg.self_collision_pairs]
        # Our own instance: it measures whether or not the controller uses the constraint.
        self._meter = SelfCollision(loop.robot, pairs, loop.controller.qdd_cols, loop.dt, sc.safety_distance_m,
                                    sc.interactive_distance_m, sc.damper_gain_m_s)
        self._true_state = RobotState(loop.robot)

    def row(self) -> dict:
        row = super().row()
        s = self.loop.last_state
        self._true_state.update(s.q, s.v)
        controller_sc = self.loop.controller.self_collision
        row["truth.self_collision.distance_m"] = self._meter.compute_distances(self._true_state).copy()
        row["constraints.self_collision.active"] = bool(controller_sc is not None and controller_sc.active.any())
        return row

    @classmethod
    def metrics(cls, log: dict, cfg: RunConfig) -> dict:
        out = super().metrics(log, cfg)
        d = log["truth.self_collision.distance_m"]
        sc = cfg.controller.self_collision
        out["constraints"]["self_collision"] = {
            "enabled": sc.enabled,
            "min_distance_m": float(np.min(d)),
            "min_distance_per_pair_m": [float(x) for x in np.min(d, axis=0)],
            "safety_distance_m": sc.safety_distance_m,
            "interactive_distance_m": sc.interactive_distance_m,
            "max_violation_m": float(max(0.0, sc.safety_distance_m - np.min(d))),
            "active_fraction": float(np.mean(log["constraints.self_collision.active"])),
        }
        return out

    @classmethod
    def success_failures(cls, summary: dict) -> list[str]:
        """Balance; no pair past its safety distance; the arm brought within the dampers'
        interactive distance (else nothing was avoided: a hand task too weak or slow passed); the
        goals after the first (inside the torso, unreachable on purpose) reached as in the hand
        scenario."""
        failures = cls.balance_failures(summary)
        c = summary["constraints"]["self_collision"]
        if c["max_violation_m"] > 1e-3:
            off = "" if c["enabled"] else cls.constraint_off("controller.self_collision.enabled")
            failures.append(f"self-collision: a pair came {c['max_violation_m'] * 1000:.1f} mm past its safety distance{off}")
        if not summary["tasks"]["hand"].get("enabled", True):
            return failures + cls.task_off("hand")  # nothing pulls the arm toward the body
        d_i = c.get("interactive_distance_m")  # (not in summaries written before it was)
        goals = summary["tasks"]["hand"].get("goal_times_s", [])
        shown_s = summary["sim_time_s"] - goals[0] if goals else 0.0  # since the goal inside the body
        if d_i is not None and c["min_distance_m"] > d_i:
            if shown_s < cls.max_time_to_converge_s:  # a run too short for the arm to get there
                when = f"{shown_s:.2f} s after the first goal" if goals else "before the first goal"
                failures.append(NotShown(f"self-collision: the arm's approach not shown: the run ends {when}, "
                                         f"the criterion allows {cls.max_time_to_converge_s} s"))
            else:
                failures.append(f"self-collision: no pair came within the interactive distance ({d_i:g} m; closest "
                                f"{c['min_distance_m']:.3f} m): the arm never neared the body, nothing was avoided")
        return failures + cls.slow_convergences(summary, "hand", "goal", first=1)


SCENARIOS: dict[str, type[Scenario]] = {
    "stand": StandScenario,
    "push": PushScenario,
    "gaze": GazeScenario,
    "gaze_occlusion": VisibilityScenario,
    "fov": FieldOfViewScenario,
    "hand_pbvs_model_error": HandScenario,
    "self_collision": SelfCollisionScenario,
}


# The parts a scenario may record (Scenario.records), each with when a config has it on.
PARTS = {
    "gaze": lambda cfg: cfg.gaze.enabled and not (cfg.hand.enabled and cfg.hand.gaze_on_hand),
    "gaze on the hand": lambda cfg: cfg.gaze.enabled and cfg.hand.enabled and cfg.hand.gaze_on_hand,
    "hand": lambda cfg: cfg.hand.enabled,
    "fov": lambda cfg: cfg.fov.enabled,
    "occlusion": lambda cfg: cfg.occlusion.enabled,
    "model_error": lambda cfg: cfg.model_error.enabled,
}


def unrecorded_parts(cfg: RunConfig) -> list[str]:
    """The parts on in ``cfg`` that its scenario does not record: they act on the robot, but have
    no log columns, metrics, figure or criterion in the run."""
    records = scenario_class(cfg).records
    return [name for name, on in PARTS.items() if on(cfg) and name not in records]


def unrecorded_warning(cfg: RunConfig, part: str) -> str:
    """One line on a part that runs unrecorded, naming the scenarios that record it."""
    recording = ", ".join(sorted(name for name, cls in SCENARIOS.items() if part in cls.records))
    return (f"warning: {part} is on, but scenario {cfg.scenario} does not record it: it acts on the robot "
            f"with no log columns, metrics, figure or criterion (recorded by: {recording})")


def scenario_class(cfg: RunConfig) -> type[Scenario]:
    if cfg.scenario not in SCENARIOS:
        raise ConfigError(f"scenario: unknown scenario {cfg.scenario!r}; choose one of: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[cfg.scenario]


def make_scenario(loop: ClosedLoop) -> Scenario:
    return scenario_class(loop.cfg)(loop)
