"""Loop -> UI: the plain-data :class:`Snapshot` of one moment of the loop (pickled across
processes, newest only)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..overlay import bound_rectangles


@dataclass
class Snapshot:
    """What the UI needs of one moment of the loop; plain data (pickled across processes)."""

    seq: int = 0
    scenario: str = ""
    status: str = "starting"           # starting | running | paused | building | error
    error: str = ""                     # fatal for this scenario: Reset or choose another
    notice: str = ""                    # non-fatal (e.g. a scenario that did not build)
    notice_count: int = 0               # counts notices: the same text given again is a new one
    t: float = 0.0
    q: np.ndarray | None = None         # sim truth: base position, quaternion xyzw, joints
    target_m: np.ndarray | None = None  # the sphere's position in the simulator
    target_home_m: tuple = (0.0, 0.0, 0.0)
    target_commands: int = 0            # the UI's target commands (drags) the loop has applied
    target_radius_m: float = 0.05
    script_playing: bool = False
    has_camera: bool = False
    image: np.ndarray | None = None     # (H, W, 3) uint8, the robot's latest camera frame
    frame: int = 0
    T_world_camera: np.ndarray | None = None
    target_px: tuple | None = None      # detected target centre [px] in the latest frame
    target_radius_px: float = 0.0
    desired_px: tuple | None = None
    gaze_on: bool = False
    gaze_use_Le_dot: bool = True
    gaze_error_px: tuple | None = None  # the controller's current feature error, in pixels
    gaze_state: str = "off"             # off | waiting (no frame yet) | converged | converging |
                                        # not converging | not visible
    gaze_on_hand: bool = False          # the gaze centres the wrist's marker, not the target
    com_m: np.ndarray | None = None
    support_hull_xy: np.ndarray | None = None
    balance_margin_m: float = float("nan")
    contact_points_m: np.ndarray | None = None  # (n, 3) sole corners (controller's model)
    contact_forces_N: np.ndarray | None = None  # (n, 3) the QP's forces at them
    hand_goal: np.ndarray | None = None         # (4, 4) PBVS goal frame, when the hand task is on
    hand_state: str = "off"                     # off | converged | converging | not visible
    hand_error: tuple | None = None             # (position [m], angle [rad]) from the camera's estimate
    toggles: dict = field(default_factory=dict)  # TOGGLES name -> on/off, None: not in this scenario
    recording: str = ""                         # the folder being recorded into ("" = not recording)
    recording_s: float = 0.0                    # sim seconds recorded so far
    recorded: str = ""                          # the folder of the last finished recording
    pushes_left: int = 1                        # pushes a recording can still take (its config holds one)
    fell: bool = False
    fall_reason: str = ""
    fall_t: float | None = None                 # sim time of the fall
    rtf: float = float("nan")
    deadline_misses: int = 0
    misses_last_s: int = 0
    lag_ms_p99: float = float("nan")            # p99 of how late ticks ended (last 1000 ticks)
    slips: int = 0
    tick_ms_median: float = float("nan")
    tick_ms_p99: float = float("nan")
    controller_ms: float = float("nan")
    qp_failures: int = 0
    qp_relaxed_ticks: int = 0   # ticks whose hard visibility bounds gave way
    gains: dict = field(default_factory=dict)   # task -> (k, zeta, w) currently in the loop
    camera: Any = None                          # the PinholeCamera (for the overlay)
    image_points: list = field(default_factory=list)  # other detected spheres (u, v, colour, label)
    bounds_px: dict | None = None               # field-of-view constraint rectangles, if any
    wall_pixels: int | None = None              # the wall's pixels in the last frame (its segmentation:
                                                # truth); None without a wall
    build: int = 0                              # counts scenario (re)builds
    failed_builds: int = 0                      # counts builds that failed (the old loop runs on)
    failed_scenario: str = ""                   # the scenario of the last one
    scene_objects: list = field(default_factory=list)  # static bodies: ("box", centre, half, rgba) |
                                                # ("sphere", centre, radius, rgba)


# ------------------------------------------------------------------------------ filling one


NOT_CONVERGING_AFTER_S = 1.5  # after a target move, an error that stopped shrinking for this long
CONVERGED_HYSTERESIS = 1.5    # once converged, until the error exceeds 1.5 × the threshold


class ConvergenceWatch:
    """Says whether a task is converging: after its target (or goal) moved, an error not 20 %
    below the largest of the last NOT_CONVERGING_AFTER_S is "not converging" (out of reach, or
    balance wins). "Converged" below the threshold, and stays so until the error exceeds it by
    CONVERGED_HYSTERESIS: an error settled on the threshold (a goal at the edge of reach) flipped
    the status and the alert several times a second. A push restarts it as a move does, until the
    push ends: the error it causes is the robot recovering, not a target out of reach (it said
    "not converging, bring the marker back"); measured from the window's largest error, a slow
    recovery whose peak came after the push is not taken for a stall. Fed at snapshot time (a
    move is noticed within a snapshot period, ~25 ms)."""

    def __init__(self):
        self.history: deque[tuple[float, float]] = deque()
        self.last_move_t = 0.0
        self._last_target = None
        self._converged = False

    def target_at(self, t: float, position_m: np.ndarray, push_end_s: float = -math.inf) -> None:
        """Where the target (goal) is at ``t``; ``push_end_s``: when the last push on the robot ends."""
        moved = self._last_target is None or np.linalg.norm(position_m - self._last_target) > 1e-4
        if moved or push_end_s > self.last_move_t:
            self.restart(t)
        self._last_target = position_m

    def restart(self, t: float) -> None:
        """Judge afresh from ``t`` (a move, a push; a task switched off: switched back on, its first
        second had been judged against the target's move long before, "not converging")."""
        self.last_move_t = t
        self.history.clear()
        self._converged = False

    def state(self, t: float, error_norm: float, converged_below: float) -> str:
        hist = self.history
        hist.append((t, error_norm))
        while hist and hist[0][0] < t - NOT_CONVERGING_AFTER_S:
            hist.popleft()
        self._converged = error_norm < converged_below * (CONVERGED_HYSTERESIS if self._converged else 1.0)
        if self._converged:
            return "converged"
        if t - self.last_move_t < NOT_CONVERGING_AFTER_S or len(hist) < 2:
            return "converging"
        return "converging" if error_norm < 0.8 * max(e for _, e in hist) else "not converging"


def scene_objects(cfg) -> list:
    """The static bodies a scenario adds to the world (wall, landmark), for the 3D view."""
    from ..loop import WALL_RGBA
    from ..vision import MARKER_RGB

    def rgb(c):
        return tuple(int(round(255 * x)) for x in c[:3])

    objects = []
    if cfg.wall.enabled:
        objects.append(("box", tuple(cfg.wall.center_m), tuple(cfg.wall.half_extents_m), rgb(WALL_RGBA)))
    lm = cfg.landmark
    if lm.enabled:
        objects.append(("sphere", tuple(lm.position_m), float(lm.radius_m), rgb(MARKER_RGB[lm.color])))
    return objects


def fill_target(loop, s: Snapshot) -> None:
    if loop.cfg.target.enabled:
        s.target_m = loop.sim.target_position()
        s.target_radius_m = loop.cfg.target.radius_m
        s.target_home_m = tuple(loop.cfg.target.start_m)
        s.script_playing = loop.target_script is not None and loop.t <= loop.target_script.end_s


def fill_camera(loop, s: Snapshot) -> None:
    """The robot's camera frame, what OpenCV found in it, and the visibility constraints'
    margins and projected occluder points (paper Sec. III) for the overlay."""
    if loop.camera is None:
        return
    s.has_camera = True
    s.camera = loop.camera
    s.T_world_camera = loop.true_camera_placement().homogeneous
    per = loop.perception
    if loop.camera_image is not None:
        s.image, s.frame = loop.camera_image.rgb, per.frames
        if loop.wall_body is not None:  # (the edge's sampled points can be out while the wall between shows)
            s.wall_pixels = loop.wall_pixels_in_frame()
    m = per.measurements.get("target")
    if m is not None and m.detected:
        s.target_px, s.target_radius_px = (float(m.u_px), float(m.v_px)), float(m.radius_px)
    s.image_points = [(float(m.u_px), float(m.v_px), "green", name) for name, m in per.measurements.items()
                      if name != "target" and m is not None and m.detected]
    s.bounds_px = bound_rectangles(loop.camera, loop.fov, loop.occlusion)
    if loop.occlusion is not None and loop.occlusion.enabled:
        # the occluder's edge points where the controller's model projects them: in the image,
        # they are about to be pushed out
        for x, y, Z in np.asarray(loop.occlusion.projected, dtype=float):
            if np.isfinite(x) and np.isfinite(y) and Z > 0:
                u, v = (float(c) for c in loop.camera.normalized_to_pixel(x, y))
                if -0.5 <= u <= loop.camera.width - 0.5 and -0.5 <= v <= loop.camera.height - 0.5:
                    s.image_points.append((u, v, "magenta", ""))


def fill_gaze(loop, s: Snapshot, watch: ConvergenceWatch) -> None:
    g = loop.gaze
    if g is None:
        return
    if loop.gaze_on_wrist:  # it follows the hand, which follows its goal: a goal move restarts it
        # (the whole pose: a turn of the goal alone moves the wrist too, and said "not converging")
        watch.target_at(loop.t, loop.hand_goal(loop.t).homogeneous.ravel(), loop.sim.last_push_end_s)
    elif loop.cfg.target.enabled:
        watch.target_at(loop.t, loop.sim.target_position(), loop.sim.last_push_end_s)
    s.gaze_on, s.gaze_use_Le_dot, s.gaze_on_hand = g.enabled, g.use_Le_dot, bool(loop.gaze_on_wrist)
    s.desired_px = tuple(float(c) for c in loop.camera.normalized_to_pixel(*g.desired_xy))
    if not g.enabled:
        watch.restart(loop.t)
        return
    if not g.visible:
        s.gaze_state = "not visible" if loop.perception.frames else "waiting"
        return
    e = g.error()
    s.gaze_error_px = (float(e[0] * loop.camera.fx), float(e[1] * loop.camera.fy))
    s.gaze_state = watch.state(loop.t, float(np.max(np.abs(e))), loop.cfg.gaze.converged_below)
    if loop.gaze_on_wrist:  # the point it centres, from the marker's pose (the target has its circle)
        u, v = loop.camera.normalized_to_pixel(g.feature.x, g.feature.y)
        s.image_points.append((float(u), float(v), "green", "wrist"))


def fill_hand(loop, s: Snapshot, watch: ConvergenceWatch) -> None:
    h = loop.hand
    if h is None:
        return
    s.hand_goal = loop.hand_goal(loop.t).homogeneous
    watch.target_at(loop.t, s.hand_goal.ravel(), loop.sim.last_push_end_s)
    if not h.enabled:
        watch.restart(loop.t)
        return
    if not h.visible:
        s.hand_state = "not visible"
        return
    e = h.error()
    s.hand_error = (float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])))
    c = loop.cfg.hand
    # in units of the convergence thresholds: converged below 1 (position and rotation)
    s.hand_state = watch.state(loop.t, max(s.hand_error[0] / c.converged_below_m,
                                           s.hand_error[1] / c.converged_below_rad), 1.0)


def fill_balance(loop, s: Snapshot) -> None:
    balance = loop.monitor.truth()  # of this tick's physics state
    s.com_m = balance.com.copy()
    if balance.support_hull_xy is not None:
        s.support_hull_xy = balance.support_hull_xy.copy()
        s.balance_margin_m = balance.support_margin_m
    s.fell, s.fall_reason, s.fall_t = loop.monitor.fall.fell, loop.monitor.fall.reason, loop.monitor.fall.t


def fill_contacts(loop, s: Snapshot) -> None:
    cmd = loop.last_command
    if cmd is None:
        return
    c = loop.controller
    pts = []
    for foot in c.contacts.feet:
        cp = c.contacts.points[foot]
        T = c.state.placement(cp.frame_id)
        pts.extend(T.act(np.asarray(corner)) for corner in cp.corners_in_frame)
    s.contact_points_m = np.array(pts)
    s.contact_forces_N = np.asarray(cmd.forces_N).reshape(-1, 3).copy()


def fill_controller(loop, s: Snapshot) -> None:
    stats = loop.controller.stats
    recent = stats.timings.last(200)  # median of the last 200 ticks: one tick jumps with the load
    if len(recent):
        s.controller_ms = float(np.median(recent.sum(axis=1))) * 1e3
    s.qp_failures = stats.qp_failures
    s.qp_relaxed_ticks = stats.relaxed_ticks
