"""The interactive web UI (``python app.py`` without --headless): viser in the browser.

What it shows: the simulated JVRC-1 with its meshes (ViserUrdf, live from PyBullet's joint
state), the floor, the red target and a transform gizmo to drag it, the head camera's frustum,
the CoM with the support polygon, the QP's contact forces; panels with the robot's own camera
image (detected target and desired point drawn on it), a live plot of the gaze error and the
loop's numbers (sim time, real-time factor, deadline misses, tick times, QP failures, balance
margin). Controls: scenario, pause/resume, reset, scripted target motion, task toggles and
gains, a push.

Threads and processes:

- The simulation + controller (one :class:`vsdemo.loop.ClosedLoop`) run in a CHILD PROCESS
  (multiprocessing, spawn) by default, paced in real time by :class:`RealTimeRunner`: it
  sleeps to each 5 ms deadline, counts the ticks that end after theirs ("deadline misses";
  while the loop catches up after a long tick, e.g. a camera frame, the following ticks
  count too) and drops a backlog over MAX_LAG_S ("slips"). PyBullet (stepping, the camera
  render) and the scene streaming (ViserUrdf.update_cfg ~11 ms per call for JVRC-1, ~5 ms
  with :class:`_FastViserUrdf`) all hold the GIL, so in one process the streaming takes the
  loop's time. Measured on the project's 2-core machine (other jobs running; ``gaze``; 12 s
  windows in one run; clients that receive the whole stream without rendering it):
  loop in a thread: real-time factor 0.86 / 0.70 / 0.56 with 0 / 1 / 2 clients, tick p99
  33 / 41 / 66 ms, the loop getting 0.97 / 0.79 / 0.69 of a core; loop in a child process:
  0.93 / 0.87 / 0.79, p99 29 / 36 / 35 ms, 0.93-1.0 core. (``gaze`` alone needs ~1.1 CPU
  seconds per simulated second here, most of it the 30 Hz camera render, so it runs a little
  below real time even headless; ``stand`` holds 1.00 in the child process with 0-2 clients.)
  A headless Chromium on the same 2 cores (software WebGL) takes ~0.9 core itself, which
  slows either design. ``backend="thread"`` keeps one process (comparison, debugging).
- UI callbacks never touch the loop: they write a small locked :class:`Commands` object
  (latest value wins for settings, a list for one-shot events); the loop takes it at the start
  of a tick. Across processes the commands travel on a queue into the child's own Commands.
- The loop publishes a latest-only :class:`Snapshot` (~40 Hz wall): in the child a sender
  thread ships the newest one through a pipe whenever the previous one is through, so the loop
  never waits for the UI; the UI process keeps only the newest it received.
- The UI process streams the scene at its own rate (30 Hz robot, 12 Hz camera image, 5 Hz
  plots and status) from one thread, batched in ``server.atomic()``; with no browser
  connected it does not stream at all. All tabs share one scene and one set of controls;
  a tab closing, or a client sending garbage, only ends that client's connection (viser) and
  every value a client sends is range-checked here before it reaches the loop.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing as mp
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import cv2
import numpy as np

from .config import ConfigError, RunConfig, available_scenarios, load_run_config

# ------------------------------------------------------------------------------- rates, limits

SNAPSHOT_HZ = 40.0        # loop -> UI snapshots (wall clock)
SCENE_HZ = 30.0           # robot, target, CoM, forces in the 3D view
IMAGE_HZ = 12.0           # camera panel
STATUS_HZ = 5.0           # status text and the gaze error plot
PLOT_WINDOW_S = 10.0      # sim seconds shown in the plot
MAX_LAG_S = 0.2           # further behind real time than this: drop the backlog (counted as a slip)
STATS_WINDOW_TICKS = 1000  # tick-time percentiles over the last ticks
TARGET_BOX_M = ((-3.0, 3.0), (-3.0, 3.0), (0.0, 2.5))  # the target is clamped into this box
PUSH_MAX_N = 300.0
PUSH_DURATION_S = 0.2
FORCE_ARROW_M_PER_N = 0.002
NOT_CONVERGING_AFTER_S = 1.5  # after a target move, an error that stopped shrinking for this long
INITIAL_CAMERA_POSITION = (3.7, -0.25, 1.6)  # the browser's initial view (tests project with it)
INITIAL_CAMERA_LOOK_AT = (0.7, 0.5, 0.8)
INITIAL_CAMERA_FOV_RAD = math.radians(50.0)

# Gains the UI may set: (k range, damping ratio range, weight range).
GAIN_RANGES = {"k": (0.0, 200.0), "zeta": (0.0, 3.0), "w": (0.0, 3000.0)}
GAIN_TASKS = ("gaze", "hand", "com", "base_orientation", "posture")

INSTRUCTIONS = (
    "**Drag the gizmo** (arrows or planes) to move the red target: the robot's gaze "
    "follows it with its whole body while balance stays a hard constraint. Targets out of "
    "reach or behind the robot are fine: the status says the gaze is not converging. "
    "Orbit: left-drag · pan: right-drag · zoom: wheel."
)


# ============================================================================ commands (UI -> loop)


class Commands:
    """The only thing UI callbacks write: settings (latest value wins) and one-shot events.

    Thread-safe; :meth:`take` hands both to the loop at the start of a tick and clears the
    events. Keys: see :meth:`RealTimeRunner._apply`.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._settings: dict[Any, Any] = {}
        self._events: list[tuple[str, Any]] = []

    def set(self, key, value) -> None:
        with self._lock:
            self._settings[key] = value

    def event(self, name: str, value: Any = None) -> None:
        with self._lock:
            self._events.append((name, value))

    def put(self, message: tuple) -> None:
        """Apply one ("set", key, value) or ("event", name, value) message (from a queue)."""
        kind, key, value = message
        if kind == "set":
            self.set(key, value)
        elif kind == "event":
            self.event(key, value)

    def take(self) -> tuple[dict, list]:
        with self._lock:
            settings, events = dict(self._settings), self._events
            self._settings, self._events = {}, []
            return settings, events


class QueueCommands:
    """The UI side of :class:`Commands` when the loop runs in a child process."""

    def __init__(self, queue):
        self._queue = queue

    def set(self, key, value) -> None:
        self._queue.put(("set", key, value))

    def event(self, name: str, value: Any = None) -> None:
        self._queue.put(("event", name, value))


# ============================================================================ snapshot (loop -> UI)


@dataclass
class Snapshot:
    """What the UI needs of one moment of the loop; plain data (pickled across processes)."""

    seq: int = 0
    scenario: str = ""
    status: str = "starting"           # starting | running | paused | building | error
    error: str = ""                     # fatal for this scenario: Reset or choose another
    notice: str = ""                    # non-fatal (e.g. a scenario that did not build)
    t: float = 0.0
    q: np.ndarray | None = None         # sim truth: base position, quaternion xyzw, joints
    target_m: np.ndarray | None = None  # the sphere's position in the simulator
    target_home_m: tuple = (0.0, 0.0, 0.0)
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
    gaze_state: str = "off"             # off | converged | converging | not converging | not visible
    com_m: np.ndarray | None = None
    support_hull_xy: np.ndarray | None = None
    balance_margin_m: float = float("nan")
    contact_points_m: np.ndarray | None = None  # (n, 3) sole corners (controller's model)
    contact_forces_N: np.ndarray | None = None  # (n, 3) the QP's forces at them
    hand_goal: np.ndarray | None = None         # (4, 4) PBVS goal frame, when the hand task is on
    fell: bool = False
    fall_reason: str = ""
    rtf: float = float("nan")
    deadline_misses: int = 0
    misses_last_s: int = 0
    slips: int = 0
    tick_ms_median: float = float("nan")
    tick_ms_p99: float = float("nan")
    controller_ms: float = float("nan")
    qp_failures: int = 0
    gains: dict = field(default_factory=dict)   # task -> (k, zeta, w) currently in the loop
    camera: Any = None                          # the PinholeCamera (for the overlay)
    image_points: list = field(default_factory=list)  # other detected spheres (u, v, colour, label)
    bounds_px: dict | None = None               # field-of-view constraint rectangles, if any
    build: int = 0                              # counts scenario (re)builds
    scene_objects: list = field(default_factory=list)  # static bodies: ("box", centre, half, rgba) |
                                                # ("sphere", centre, radius, rgba)


# ============================================================================ the real-time loop


def _finite_vec(value, n: int) -> np.ndarray | None:
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        return None
    return a


def clamp_target(p) -> np.ndarray | None:
    """A target position from a client, clamped into TARGET_BOX_M; None if not 3 finite numbers."""
    a = _finite_vec(p, 3)
    if a is None:
        return None
    return np.array([min(max(a[i], lo), hi) for i, (lo, hi) in enumerate(TARGET_BOX_M)])


def clamp_gains(value) -> tuple[float, float, float] | None:
    a = _finite_vec(value, 3)
    if a is None:
        return None
    return tuple(float(min(max(x, lo), hi)) for x, (lo, hi) in zip(a, GAIN_RANGES.values()))


def _scene_objects(cfg: RunConfig) -> list:
    """The static bodies a scenario adds to the world (wall, landmark), for the 3D view."""
    objects = []
    wall = getattr(cfg, "wall", None)
    if wall is not None and wall.enabled:
        objects.append(("box", tuple(wall.center_m), tuple(wall.half_extents_m), (217, 209, 191)))
    landmark = getattr(cfg, "landmark", None)
    if landmark is not None and landmark.enabled:
        try:
            from .vision import MARKER_RGB

            rgb = tuple(int(round(255 * c)) if max(MARKER_RGB[landmark.color]) <= 1 else int(c)
                        for c in MARKER_RGB[landmark.color])
        except Exception:
            rgb = (0, 200, 0)
        objects.append(("sphere", tuple(landmark.position_m), float(landmark.radius_m), rgb))
    return objects


class RealTimeRunner:
    """Runs one ClosedLoop in real time, applying :class:`Commands` and publishing snapshots."""

    def __init__(self, cfg: RunConfig, commands: Commands, publish: Callable[[Snapshot], None],
                 stop: threading.Event | Any):
        self.base_cfg = cfg
        self.cfg = cfg
        self.commands = commands
        self.publish = publish
        self.stop = stop
        self.loop = None
        self.paused = False
        self.error = ""
        self.seq = 0
        self.gains: dict[str, tuple[float, float, float]] = {}
        self.persistent: dict[Any, Any] = {}   # settings re-applied after a rebuild
        self.build_count = 0
        self.scene_objects: list = []
        self.notice = ""   # a non-fatal message for the UI (a scenario that did not build)
        self._failed_parts: set[str] = set()
        self._reset_stats()

    # ------------------------------------------------------------------ stats

    def _reset_stats(self) -> None:
        self.deadline_misses = 0
        self.slips = 0
        self.tick_s: deque[float] = deque(maxlen=STATS_WINDOW_TICKS)
        self.miss_times: deque[float] = deque()
        self.rtf_samples: deque[tuple[float, float]] = deque()
        self.err_hist: deque[tuple[float, float]] = deque()
        self.last_target_move_t = 0.0
        self._last_target = None

    def stats(self) -> dict:
        ticks = np.asarray(self.tick_s) * 1e3
        now = time.perf_counter()
        while self.miss_times and self.miss_times[0] < now - 1.0:
            self.miss_times.popleft()
        rtf = float("nan")
        if len(self.rtf_samples) >= 2:
            (w0, s0), (w1, s1) = self.rtf_samples[0], self.rtf_samples[-1]
            if w1 - w0 > 0.2:
                rtf = (s1 - s0) / (w1 - w0)
        return dict(
            rtf=rtf, deadline_misses=self.deadline_misses, misses_last_s=len(self.miss_times),
            slips=self.slips,
            tick_ms_median=float(np.median(ticks)) if len(ticks) else float("nan"),
            tick_ms_p99=float(np.percentile(ticks, 99)) if len(ticks) else float("nan"),
        )

    # ------------------------------------------------------------------ building

    def build(self, cfg: RunConfig) -> None:
        from .loop import ClosedLoop

        self._publish_now(status="building")
        try:
            loop = ClosedLoop(cfg)
        except Exception as exc:  # keep the running scenario, say why
            self.notice = f"could not build scenario {cfg.scenario!r}: {exc}"
            traceback.print_exc()
            if self.loop is None:
                self.error = self.notice
            return
        loop.target_script = None  # the scripted motion is off until "play script"
        if self.loop is not None:
            self.loop.close()
        self.loop, self.cfg, self.notice = loop, cfg, ""
        self.build_count += 1
        self.scene_objects = _scene_objects(cfg)
        self.error = ""
        self.gains = {name: self._task_gains(name) for name in GAIN_TASKS if self._task(name) is not None}
        self._reset_stats()
        for key, value in self.persistent.items():
            self._apply_setting(key, value)

    def _task(self, name: str):
        loop = self.loop
        c = loop.controller
        return {"gaze": loop.gaze, "hand": loop.hand, "com": c.com_task,
                "base_orientation": c.base_task, "posture": c.posture_task}.get(name)

    def _task_gains(self, name: str) -> tuple[float, float, float]:
        task = self._task(name)
        zeta = task.kd / (2.0 * math.sqrt(task.kp)) if task.kp > 0 else 0.0
        return (float(task.kp), float(zeta), float(task.weight))

    # ------------------------------------------------------------------ commands

    def _apply(self) -> None:
        settings, events = self.commands.take()
        for key, value in settings.items():
            try:
                self._apply_setting(key, value)
            except Exception as exc:  # a bad value from a client changes nothing
                print(f"vsdemo ui: ignored setting {key!r}: {exc}", file=sys.stderr)
        for name, value in events:
            try:
                self._apply_event(name, value)
            except ConfigError as exc:
                self.notice = str(exc)
            except Exception as exc:
                print(f"vsdemo ui: ignored event {name!r}: {exc}", file=sys.stderr)

    def _apply_setting(self, key, value) -> None:
        loop = self.loop
        if key == "paused":
            self.paused = bool(value)
            return
        if loop is None:
            return
        if key == "target":
            p = clamp_target(value)
            if p is not None and loop.cfg.target.enabled:
                loop.target_script = None  # the user took over the target
                loop.sim.move_target(p)
            return
        if key == "gaze_enabled":
            self.persistent[key] = bool(value)
            if loop.gaze is not None:
                loop.gaze.enabled = bool(value)
        elif key == "use_Le_dot":
            self.persistent[key] = bool(value)
            if loop.gaze is not None:
                loop.gaze.use_Le_dot = bool(value)
        elif isinstance(key, tuple) and len(key) == 2 and key[0] == "gains" and key[1] in GAIN_TASKS:
            gains = clamp_gains(value)
            task = self._task(key[1])
            if gains is None or task is None:
                return
            self.persistent[key] = gains
            k, zeta, w = gains
            task.kp, task.kd, task.weight = k, 2.0 * zeta * math.sqrt(k), w
            self.gains[key[1]] = gains
        # Future: ("hand_goal", 4x4) from the PBVS goal gizmo lands here.

    def _apply_event(self, name: str, value) -> None:
        loop = self.loop
        if name == "reset":
            self.build(self.cfg)
        elif name == "scenario":
            if value not in available_scenarios():
                return
            cfg = self.base_cfg if value == self.base_cfg.scenario else load_run_config(value)
            persistent, self.persistent = self.persistent, {}
            self.build(cfg)
            if self.loop is None or self.cfg is not cfg:  # it did not build: keep the old settings
                self.persistent = persistent
        elif loop is None:
            return
        elif name == "push":
            f = _finite_vec(value, 3)
            if f is not None:
                n = float(np.linalg.norm(f))
                if n > PUSH_MAX_N:
                    f = f * (PUSH_MAX_N / n)
                loop.sim.push(f, PUSH_DURATION_S)
        elif name == "play_script" and loop.cfg.target.enabled:
            from .targets import Move, TargetScript

            t, tc = loop.t, loop.cfg.target
            loop.target_script = TargetScript(
                tc.start_m, [Move(m.t_s + t, m.position_m, m.duration_s) for m in tc.moves]
            )
            loop.sim.move_target(tc.start_m)
        elif name == "target_home" and loop.cfg.target.enabled:
            loop.target_script = None
            loop.sim.move_target(loop.cfg.target.start_m)

    # ------------------------------------------------------------------ snapshot

    def _gaze_state(self, loop) -> tuple[str, tuple | None]:
        g = loop.gaze
        if g is None or not g.enabled:
            return "off", None
        cam = loop.camera
        if not g.visible:
            return "not visible", None
        e = g.error()
        e_px = (float(e[0] * cam.fx), float(e[1] * cam.fy))
        t = loop.t
        hist = self.err_hist
        norm = float(np.max(np.abs(e)))
        hist.append((t, norm))
        while hist and hist[0][0] < t - NOT_CONVERGING_AFTER_S:
            hist.popleft()
        if norm < loop.cfg.gaze.converged_below:
            return "converged", e_px
        if t - self.last_target_move_t < NOT_CONVERGING_AFTER_S or len(hist) < 2:
            return "converging", e_px
        # The error has had NOT_CONVERGING_AFTER_S since the last target move: shrinking?
        oldest = hist[0][1]
        return ("converging" if norm < 0.8 * oldest else "not converging"), e_px

    def _track_target(self, loop) -> None:
        if not loop.cfg.target.enabled:
            return
        p = loop.sim.target_position()
        if self._last_target is None or np.linalg.norm(p - self._last_target) > 1e-4:
            self.last_target_move_t = loop.t
            self.err_hist.clear()
        self._last_target = p

    def snapshot(self, status: str | None = None) -> Snapshot:
        self.seq += 1
        loop = self.loop
        s = Snapshot(seq=self.seq, scenario=self.cfg.scenario, error=self.error, notice=self.notice,
                     **self.stats())
        if status is not None:
            s.status = status
        elif self.error:
            s.status = "error"
        else:
            s.status = "paused" if self.paused else "running"
        if loop is None:
            return s
        s.t = loop.t
        state = loop.last_state if loop.last_state is not None else loop.sim.read_state()
        s.q = state.q.copy()
        s.gains = dict(self.gains)
        s.build, s.scene_objects = self.build_count, self.scene_objects
        # The rest is for display only: a part that fails (the loop's internals change) must not
        # stop the snapshots, so each part is guarded and the first failure is shown once.
        for part in (self._snap_target, self._snap_camera, self._snap_gaze, self._snap_balance,
                     self._snap_contacts, self._snap_misc):
            try:
                part(loop, s)
            except Exception as exc:
                name = part.__name__
                if name not in self._failed_parts:
                    self._failed_parts.add(name)
                    traceback.print_exc()
                s.notice = s.notice or f"display of {name[6:]} failed: {exc!r}"
        return s

    def _snap_target(self, loop, s: Snapshot) -> None:
        if loop.cfg.target.enabled:
            s.target_m = loop.sim.target_position()
            s.target_home_m = tuple(loop.cfg.target.start_m)
            s.script_playing = loop.target_script is not None

    def _snap_camera(self, loop, s: Snapshot) -> None:
        if loop.camera is None:
            return
        s.has_camera = True
        s.camera = loop.camera
        s.T_world_camera = loop.true_camera_placement().homogeneous
        per = loop.perception
        if per.last_image is not None:
            s.image, s.frame = per.last_image.rgb, per.frames
        measurements = getattr(per, "measurements", None)
        if measurements is None:  # older Perception: one target measurement
            measurements = {"target": getattr(per, "last_measurement", None)}
        m = measurements.get("target")
        if m is not None and m.detected:
            s.target_px, s.target_radius_px = (float(m.u_px), float(m.v_px)), float(m.radius_px)
        s.image_points = [(float(m.u_px), float(m.v_px), "green", name)
                          for name, m in measurements.items()
                          if name != "target" and m is not None and m.detected]
        # The visibility constraints (paper Sec. III): their margins, and the occluder's edge
        # points where the controller's model projects them (in the image, they are about to
        # be pushed out).
        bounds = [b for b in (getattr(loop, "fov", None), getattr(loop, "occlusion", None)) if b is not None]
        if bounds:
            W, H = loop.camera.width, loop.camera.height

            def inset(d):
                return (d, d, W - 1 - d, H - 1 - d)

            b = bounds[0]
            s.bounds_px = {"image": inset(0.0), "safety": inset(b.safety_px), "interactive": inset(b.interactive_px),
                           "active": any(bool(np.any(c.active)) for c in bounds)}
        occlusion = getattr(loop, "occlusion", None)
        if occlusion is not None:
            for x, y, Z in np.asarray(occlusion.projected, dtype=float):
                if np.isfinite(x) and np.isfinite(y) and Z > 0:
                    u, v = (float(c) for c in loop.camera.normalized_to_pixel(x, y))
                    if -0.5 <= u <= loop.camera.width - 0.5 and -0.5 <= v <= loop.camera.height - 0.5:
                        s.image_points.append((u, v, "magenta", ""))

    def _snap_gaze(self, loop, s: Snapshot) -> None:
        if loop.gaze is not None:
            s.gaze_on = loop.gaze.enabled
            s.gaze_use_Le_dot = loop.gaze.use_Le_dot
            s.desired_px = tuple(float(c) for c in loop.camera.normalized_to_pixel(*loop.gaze.desired_xy))
            s.gaze_state, s.gaze_error_px = self._gaze_state(loop)

    def _snap_balance(self, loop, s: Snapshot) -> None:
        from .loop import signed_distance_in_hull

        sim = loop.sim
        s.com_m = sim.com_position()
        corners = sim.sole_corner_positions_in_contact()
        if len(corners) >= 3:
            s.support_hull_xy = cv2.convexHull(corners[:, :2].astype(np.float32))[:, 0, :].astype(float)
            s.balance_margin_m = signed_distance_in_hull(s.com_m[:2], corners[:, :2])
        s.fell, s.fall_reason = loop.monitor.fall.fell, loop.monitor.fall.reason

    def _snap_contacts(self, loop, s: Snapshot) -> None:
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

    def _snap_misc(self, loop, s: Snapshot) -> None:
        if loop.hand is not None:
            s.hand_goal = loop.hand_goal(loop.t).homogeneous
        stats = loop.controller.stats
        timings = stats.timings
        if timings:  # median of the last 200 ticks (one tick's value jumps with the machine's load)
            recent = [timings[-i].total_s for i in range(1, min(len(timings), 200) + 1)]
            s.controller_ms = float(np.median(recent)) * 1e3
            # (the history is a bounded ring: a UI session may run for hours)
        s.qp_failures = stats.qp_failures

    def _publish_now(self, status: str | None = None) -> None:
        try:
            self.publish(self.snapshot(status))
        except Exception:
            traceback.print_exc()

    # ------------------------------------------------------------------ the loop

    def run(self) -> None:
        try:
            self.build(self.cfg)
        except Exception as exc:
            self.error = f"could not build the scenario: {exc}"
            traceback.print_exc()
        period_pub = 1.0 / SNAPSHOT_HZ
        next_pub = time.perf_counter()
        deadline = None
        while not self.stop.is_set():
            self._apply()
            now = time.perf_counter()
            if self.loop is None or self.paused or self.error:
                deadline = None
                if now >= next_pub:
                    self._publish_now()
                    next_pub = now + period_pub
                time.sleep(0.01)
                continue
            if deadline is None:  # (re)start the clock
                deadline = now + self.loop.dt
                self.rtf_samples.clear()
            t0 = time.perf_counter()
            try:
                self.loop.step()
            except Exception as exc:
                self.error = f"simulation error at t = {self.loop.t:.2f} s: {exc}; press Reset"
                traceback.print_exc()
                continue
            t1 = time.perf_counter()
            self.tick_s.append(t1 - t0)
            self._track_target(self.loop)
            if t1 > deadline:
                self.deadline_misses += 1
                self.miss_times.append(t1)
                if t1 - deadline > MAX_LAG_S:  # hopelessly behind: drop the backlog
                    self.slips += 1
                    deadline = t1
            if t1 >= next_pub:
                self.rtf_samples.append((t1, self.loop.t))
                while len(self.rtf_samples) > 2 and self.rtf_samples[0][0] < t1 - 2.0:
                    self.rtf_samples.popleft()
                self._publish_now()
                next_pub = t1 + period_pub
            wait = deadline - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            deadline += self.loop.dt
        if self.loop is not None:
            self.loop.close()


# ============================================================================ backends


class LatestSlot:
    """Holds the newest item only; ``wait_newer`` blocks until one newer than a given seq."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._count = 0

    def put(self, item) -> None:
        with self._cond:
            self._item = item
            self._count += 1
            self._cond.notify_all()

    def get(self):
        with self._cond:
            return self._item

    def wait_new(self, count: int, timeout: float):
        """(item, count) once more than ``count`` items were put (or after timeout)."""
        with self._cond:
            self._cond.wait_for(lambda: self._count > count, timeout)
            return self._item, self._count


class ThreadBackend:
    """The loop in a thread of the UI process (one GIL for the loop and the scene streaming)."""

    name = "thread"

    def __init__(self, cfg: RunConfig):
        self.commands = Commands()
        self.slot = LatestSlot()
        self._stop = threading.Event()
        self.runner = RealTimeRunner(cfg, self.commands, self.slot.put, self._stop)
        self._thread = threading.Thread(target=self.runner.run, name="vsdemo-loop", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def latest(self) -> Snapshot | None:
        return self.slot.get()

    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)


def _child_main(cfg: RunConfig, queue, conn, stop) -> None:
    """The loop's process: commands from ``queue``, newest snapshot out through ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the UI, which stops us
    commands = Commands()
    slot = LatestSlot()
    done = threading.Event()
    parent = mp.parent_process()

    def receive() -> None:
        while not done.is_set():
            try:
                commands.put(queue.get(timeout=0.2))
            except Exception:  # queue.Empty, or a closed queue at shutdown
                if parent is not None and not parent.is_alive():
                    stop.set()
                    done.set()

    def send() -> None:
        count, sent = 0, None
        while not done.is_set():
            item, new_count = slot.wait_new(count, timeout=0.2)
            if new_count == count or item is None:
                continue
            count = new_count
            if item.image is not None and (item.build, item.frame) == sent:
                item = dataclasses.replace(item, image=None)  # the UI has this frame already
            elif item.image is not None:
                sent = (item.build, item.frame)
            try:
                conn.send(item)
            except (BrokenPipeError, EOFError, OSError):
                stop.set()
                done.set()

    threads = [threading.Thread(target=f, daemon=True) for f in (receive, send)]
    for th in threads:
        th.start()
    runner = RealTimeRunner(cfg, commands, slot.put, stop)
    try:
        runner.run()
    finally:
        done.set()
        for th in threads:
            th.join(timeout=1.0)
        conn.close()


class ProcessBackend:
    """The loop in a child process (spawn): it keeps its own core and its own GIL."""

    name = "process"

    def __init__(self, cfg: RunConfig):
        ctx = mp.get_context("spawn")
        self._queue = ctx.Queue()
        self._recv, send = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_child_main, args=(cfg, self._queue, send, self._stop),
                                 name="vsdemo-loop", daemon=True)
        self._send_end = send
        self.commands = QueueCommands(self._queue)
        self.slot = LatestSlot()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="vsdemo-snapshots", daemon=True)

    def start(self) -> None:
        self._proc.start()
        self._send_end.close()  # the child holds the only writer: EOF when it exits
        self._thread.start()

    def _receive(self) -> None:
        image, frame, build = None, None, None
        while not self._done.is_set():
            try:
                if not self._recv.poll(0.2):
                    continue
                s = self._recv.recv()
            except (EOFError, OSError):
                return
            if s.image is not None:
                image, frame, build = s.image, s.frame, s.build
            elif s.has_camera and s.frame == frame and s.build == build:
                s.image = image  # the child sends each camera frame once
            self.slot.put(s)

    def latest(self) -> Snapshot | None:
        return self.slot.get()

    def alive(self) -> bool:
        return self._proc.is_alive()

    def stop(self) -> None:
        self._stop.set()
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        self._done.set()
        self._thread.join(timeout=1.0)
        self._queue.close()
        self._queue.cancel_join_thread()


# ============================================================================ camera overlay


def camera_panel_image(s: Snapshot, scale: int = 2) -> np.ndarray:
    """The robot's camera frame with the detected target and the desired point drawn on it."""
    lines = _overlay_text(s)
    overlay = _overlay_module()
    if overlay is not None and s.camera is not None:
        draw_camera_overlay = overlay.draw_camera_overlay
        target = None if s.target_px is None else (*s.target_px, s.target_radius_px)
        try:
            return draw_camera_overlay(s.image, s.camera, scale=scale, target_px=target,
                                       desired_px=s.desired_px, points=s.image_points,
                                       bounds_px=s.bounds_px, text_lines=lines)
        except Exception:
            traceback.print_exc()  # and fall back to the minimal overlay below
    return _draw_overlay(s.image, scale, s.target_px, s.target_radius_px, s.desired_px, lines)


def _overlay_module():
    """vsdemo.overlay (the overlay shared with the recorded video) if present, else None: then
    :func:`_draw_overlay` below draws the minimal marks."""
    try:
        from . import overlay
    except ImportError:
        return None
    return overlay if hasattr(overlay, "draw_camera_overlay") else None


def _overlay_text(s: Snapshot) -> list[str]:
    lines = [f"t = {s.t:6.2f} s   frame {s.frame}"]
    if s.gaze_error_px is not None:
        ex, ey = s.gaze_error_px
        lines.append(f"gaze error ({ex:+6.1f}, {ey:+6.1f}) px  {s.gaze_state}")
    elif s.gaze_on:
        lines.append("target not detected")
    return lines


def _draw_overlay(rgb: np.ndarray, scale: int, target_px, target_r, desired_px, lines) -> np.ndarray:
    h, w = rgb.shape[:2]
    img = cv2.resize(rgb, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)
    sh = 4  # sub-pixel drawing
    def pt(p):  # camera pixel centre (u, v) -> the upscaled image, fixed point
        return tuple(int(round(((c + 0.5) * scale - 0.5) * (1 << sh))) for c in p[:2])
    if desired_px is not None:
        c = pt(desired_px)
        for dx, dy in ((1, 0), (0, 1)):
            a = (c[0] - dx * (12 * scale << sh), c[1] - dy * (12 * scale << sh))
            b = (c[0] + dx * (12 * scale << sh), c[1] + dy * (12 * scale << sh))
            cv2.line(img, a, b, (40, 220, 60), 2, cv2.LINE_AA, sh)
    if target_px is not None:
        r = int(max(target_r, 3.0) * scale * (1 << sh)) + (3 << sh)
        cv2.circle(img, pt(target_px), r, (255, 230, 0), 2, cv2.LINE_AA, sh)
        cv2.circle(img, pt(target_px), 3 << sh, (255, 230, 0), -1, cv2.LINE_AA, sh)
        if desired_px is not None:
            cv2.line(img, pt(desired_px), pt(target_px), (255, 230, 0), 1, cv2.LINE_AA, sh)
    y = 22
    for text in lines:
        cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        y += 24
    return img


def _placeholder_image(text: str, w: int = 640, h: int = 480) -> np.ndarray:
    img = np.full((h, w, 3), 40, np.uint8)
    cv2.putText(img, text, (30, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (220, 220, 220), 2, cv2.LINE_AA)
    return img


# ============================================================================ the viser app


def _wxyz(quat_xyzw) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return np.array([w, x, y, z])


def _rot_to_wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(R).wxyz


class _FastViserUrdf:
    """ViserUrdf with a cheaper update_cfg: only the frames of movable joints (JVRC-1: 44 of 63),
    quaternions computed for all of them at once, and a frame is sent only when it moved.

    ViserUrdf.update_cfg sets every frame (fixed joints included) one by one: ~11 ms per call
    for JVRC-1, of which ~7 ms are viser's setters and ~4 ms per-frame rotation conversions.
    """

    POSITION_TOL_M = 1e-5
    ANGLE_TOL_RAD = 1e-4

    def __init__(self, server, urdf, root_node_name: str):
        from viser.extras import ViserUrdf

        self.viser_urdf = ViserUrdf(server, urdf, root_node_name=root_node_name)
        self.urdf = urdf
        self._moving = [
            (joint, frame)
            for joint, frame in zip(self.viser_urdf._joint_map_values, self.viser_urdf._joint_frames)
            if joint.type != "fixed"
        ]
        self._pos = None
        self._quat = None

    def update_cfg(self, cfg: np.ndarray) -> int:
        """Set the joint angles (yourdfpy's actuated order); returns how many frames were sent."""
        from scipy.spatial.transform import Rotation

        urdf = self.urdf
        urdf.update_cfg(cfg)
        T = np.stack([urdf.get_transform(joint.child, joint.parent) for joint, _ in self._moving])
        pos = T[:, :3, 3]
        xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        wxyz = np.c_[xyzw[:, 3], xyzw[:, :3]]
        if self._pos is None:
            changed = np.ones(len(pos), dtype=bool)
        else:
            dot = np.abs(np.einsum("ij,ij->i", wxyz, self._quat))
            changed = (np.abs(pos - self._pos).max(axis=1) > self.POSITION_TOL_M) | (
                dot < math.cos(self.ANGLE_TOL_RAD / 2))
        for i in np.flatnonzero(changed):
            frame = self._moving[i][1]
            frame.wxyz = wxyz[i]
            frame.position = pos[i]
        if self._pos is None:
            self._pos, self._quat = pos, wxyz
        else:
            self._pos[changed], self._quat[changed] = pos[changed], wxyz[changed]
        return int(changed.sum())


class App:
    """The scene, the GUI and the streaming thread of one viser server."""

    def __init__(self, server, backend, cfg: RunConfig):
        import viser
        import yourdfpy

        from .robot import load_robot

        self.server = server
        self.backend = backend
        self.cfg = cfg
        self.commands = backend.commands
        self._lock = threading.Lock()
        robot = load_robot(cfg.robot)
        self.joint_names = list(robot.joint_names)
        self.camera_fov_y = 2.0 * math.atan(math.tan(robot.cfg.camera_horizontal_fov_rad / 2) * 3 / 4)

        scene, gui = server.scene, server.gui
        scene.configure_environment_map(hdri=None)  # the HDRI freezes software WebGL for seconds
        # Without the environment map only the directional lights remain: faces turned away from
        # them (the wall) render black. A hemisphere light gives every face some light.
        scene.add_light_hemisphere("/hemisphere_light", sky_color=(255, 255, 255), ground_color=(150, 150, 150),
                                   intensity=1.2)
        scene.set_up_direction("+z")
        server.initial_camera.position = INITIAL_CAMERA_POSITION
        server.initial_camera.look_at = INITIAL_CAMERA_LOOK_AT
        server.initial_camera.fov = INITIAL_CAMERA_FOV_RAD
        gui.configure_theme(control_width="large", show_share_button=False,
                            brand_color=(200, 60, 40),
                            titlebar_content=None)

        # ---------------------------------------------------------------- scene
        scene.add_box("/floor", dimensions=(8.0, 8.0, 0.02), color=(188, 190, 196), position=(0, 0, -0.0105),
                      cast_shadow=False, receive_shadow=True)
        scene.add_grid("/floor_grid", width=8.0, height=8.0, cell_size=0.25, section_size=1.0,
                       position=(0, 0, 0.001), cell_color=(170, 172, 178), section_color=(120, 122, 128),
                       shadow_opacity=0.0)
        self.robot_root = scene.add_frame("/robot", show_axes=False)
        urdf = yourdfpy.URDF.load(
            str(robot.urdf_path), build_scene_graph=True, load_meshes=True,
            build_collision_scene_graph=False, load_collision_meshes=False,
            filename_handler=lambda fname: fname if os.path.isabs(fname) else str(robot.urdf_path.parent / fname),
        )
        self.urdf = _FastViserUrdf(server, urdf, "/robot")
        names = list(urdf.actuated_joint_names)
        index = {n: i for i, n in enumerate(self.joint_names)}
        self._urdf_from_robot = np.array([index.get(n, -1) for n in names])
        self._urdf_cfg = np.zeros(len(names))
        self.target_sphere = scene.add_icosphere("/target", radius=cfg.target.radius_m, color=(230, 20, 20),
                                                 subdivisions=3, visible=cfg.target.enabled,
                                                 position=cfg.target.start_m)
        self.gizmo = scene.add_transform_controls(
            "/target_gizmo", scale=0.3, disable_rotations=True, position=cfg.target.start_m,
            visible=cfg.target.enabled, depth_test=False, line_width=3.0,
        )
        self._dragging = False
        self.gizmo.on_update(self._on_gizmo)
        # The PBVS hand goal: shown as axes for now; its gizmo (a second transform control
        # sending ("hand_goal", pose) through self.commands) is the next step.
        self.hand_goal = scene.add_frame("/hand_goal", axes_length=0.12, axes_radius=0.006, visible=False)
        self.frustum = scene.add_camera_frustum("/head_camera", fov=self.camera_fov_y, aspect=4 / 3, scale=0.12,
                                                color=(30, 110, 230), thickness=0.006, visible=False)
        self.com_sphere = scene.add_icosphere("/com", radius=0.025, color=(250, 200, 0), visible=False)
        self.com_ground = scene.add_icosphere("/com_ground", radius=0.015, color=(250, 200, 0), visible=False)
        self.com_line = scene.add_line_segments("/com_line", np.zeros((1, 2, 3)), (250, 200, 0), thickness=2.0,
                                                thickness_units="screen", visible=False)
        self.polygon = scene.add_line_segments("/support_polygon", np.zeros((1, 2, 3)), (20, 160, 60),
                                               thickness=3.0, thickness_units="screen", visible=False)
        self.forces = scene.add_arrows("/contact_forces", np.zeros((1, 2, 3)), (40, 90, 255),
                                       shaft_radius=0.004, head_radius=0.010, head_length=0.025, visible=False)
        self.gaze_line = scene.add_line_segments("/gaze_line", np.zeros((1, 2, 3)), (230, 20, 20),
                                                 thickness=2.0, thickness_units="screen", visible=False)

        # ---------------------------------------------------------------- left panel: camera, plot, status
        panel = gui.add_panel()
        with panel.add_tab("Robot camera", viser.Icon.CAMERA):
            self.image = gui.add_image(_placeholder_image("starting the simulation..."), label=None,
                                       format="jpeg", jpeg_quality=85)
            legend = ("green circle: the target found by OpenCV; white cross: the desired point s*"
                      if _overlay_module() is not None else
                      "yellow circle: the target found by OpenCV; green cross: the desired point s*")
            self.camera_caption = gui.add_markdown(
                f"<sub>The robot's head camera as the controller sees it (PyBullet CPU renderer, "
                f"shown x2); {legend}.</sub>")
            self.status_md = gui.add_markdown("")
            self.plot = gui.add_uplot(
                data=(np.zeros(2), np.full(2, np.nan), np.full(2, np.nan)),
                series=({"label": "t [s]"}, {"label": "e_u [px]", "stroke": "#d62728", "width": 2},
                        {"label": "e_v [px]", "stroke": "#1f77b4", "width": 2}),
                title="Gaze error (image point − desired)",
                scales={"x": {"time": False}},
                aspect=2.2,
            )
        panel.dock_left()
        panel.set_width(400)
        gui.main_panel.dock_right()  # the 3D view gets the space between the two panels
        gui.main_panel.set_width(380)

        # ---------------------------------------------------------------- right panel: controls
        gui.add_markdown("#### Visual servoing in a whole-body QP\n<sub>Agravante et al., RA-L 2017 · JVRC-1 "
                         "in PyBullet · pinocchio + DAQP QP every 5 ms</sub>")
        self.alert = gui.add_markdown("")
        gui.add_markdown(f"<sub>{INSTRUCTIONS}</sub>")
        with gui.add_folder("Run"):
            scenarios = available_scenarios()
            self.scenario = gui.add_dropdown("Scenario", options=scenarios,
                                             initial_value=cfg.scenario if cfg.scenario in scenarios else scenarios[0])
            self.scenario.on_update(self._on_scenario)
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.pause_button.on_click(self._on_pause)
            self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, color="red")
            self.reset_button.on_click(lambda _: self._on_reset())
            self.home_button = gui.add_button("Bring the marker back", icon=viser.Icon.TARGET)
            self.home_button.on_click(lambda _: self._on_home())
            self.script_button = gui.add_button("Play script", icon=viser.Icon.PLAYER_PLAY)
            self.script_button.on_click(lambda _: self.commands.event("play_script"))
        with gui.add_folder("Tasks"):
            self.gaze_enabled = gui.add_checkbox("Gaze task (IBVS)", initial_value=cfg.gaze.enabled)
            self.gaze_enabled.on_update(lambda _: self.commands.set("gaze_enabled", bool(self.gaze_enabled.value)))
            self.le_dot = gui.add_checkbox("L̇e term (eq. 14)", initial_value=cfg.gaze.use_Le_dot)
            self.le_dot.on_update(lambda _: self.commands.set("use_Le_dot", bool(self.le_dot.value)))
            self.gain_task = gui.add_dropdown("Gains of", options=GAIN_TASKS, initial_value="gaze")
            self.gain_task.on_update(lambda _: self._show_gains())
            (klo, khi), (zlo, zhi), (wlo, whi) = GAIN_RANGES.values()
            self.k_slider = gui.add_slider("Stiffness k [1/s²]", min=klo, max=khi, step=0.5, initial_value=20.0)
            self.zeta_slider = gui.add_slider("Damping ratio ζ", min=zlo, max=zhi, step=0.05, initial_value=1.0)
            self.w_slider = gui.add_slider("Weight w", min=wlo, max=whi, step=1.0, initial_value=100.0)
            for s in (self.k_slider, self.zeta_slider, self.w_slider):
                s.on_update(self._on_gain)
        with gui.add_folder("Push the robot"):
            self.push_dir = gui.add_dropdown("Direction", options=("left", "right", "forward", "backward"),
                                             initial_value="left")
            self.push_force = gui.add_slider("Force [N]", min=0.0, max=PUSH_MAX_N, step=5.0, initial_value=60.0)
            self.push_button = gui.add_button("Push (0.2 s on the torso)", icon=viser.Icon.HAND_STOP)
            self.push_button.on_click(lambda _: self._on_push())
        with gui.add_folder("Show", expand_by_default=False):
            self.show_forces = gui.add_checkbox("Contact forces (QP)", initial_value=True)
            self.show_com = gui.add_checkbox("CoM and support polygon", initial_value=True)
            self.show_frustum = gui.add_checkbox("Camera frustum", initial_value=True)

        self._gains: dict[str, tuple[float, float, float]] = self._config_gains(cfg)
        self._suppress_gain_events = False
        self._show_gains()
        self._paused = False
        self._last_scene_seq = -1
        self._last_frame = -1
        self._last_status = 0.0
        self._last_image_t = 0.0
        self._plot_hist: deque = deque()
        self._plot_last_t = -1.0
        self._shown_scenario = cfg.scenario
        self._shown_build = -1
        self._object_handles: list = []
        self._stop = threading.Event()
        self.scene_update_s: deque[float] = deque(maxlen=300)
        self.updates = {"scene": 0, "image": 0, "status": 0}  # counts (rates for tests/measurements)
        self._thread = threading.Thread(target=self._stream, name="vsdemo-stream", daemon=True)

    # ------------------------------------------------------------------ callbacks (write commands only)

    def _on_gizmo(self, event) -> None:
        phase = getattr(event, "phase", "update")
        self._dragging = phase != "end"
        p = clamp_target(self.gizmo.position)
        if p is None:  # garbage from a client: put the gizmo back where the target is
            s = self.backend.latest()
            if s is not None and s.target_m is not None:
                self.gizmo.position = tuple(s.target_m)
            return
        if not np.allclose(p, self.gizmo.position):
            self.gizmo.position = tuple(p)
        self.commands.set("target", tuple(p))

    def _on_home(self) -> None:
        s = self.backend.latest()
        home = s.target_home_m if s is not None else self.cfg.target.start_m
        self.gizmo.position = tuple(home)
        self.commands.event("target_home")

    def _on_pause(self, _event) -> None:
        import viser

        with self._lock:
            self._paused = not self._paused
            paused = self._paused
        self.commands.set("paused", paused)
        self.pause_button.label = "Resume" if paused else "Pause"
        self.pause_button.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE

    def _on_reset(self) -> None:
        self.commands.event("reset")
        self.gizmo.position = tuple(self._home())

    def _home(self):
        s = self.backend.latest()
        return s.target_home_m if s is not None and s.target_m is not None else self.cfg.target.start_m

    def _on_scenario(self, _event) -> None:
        name = self.scenario.value
        if name not in available_scenarios() or name == self._shown_scenario:
            return
        try:
            cfg = self.cfg if name == self.cfg.scenario else load_run_config(name)
        except ConfigError as exc:
            self.alert.content = f"**error:** {exc}"
            return
        self._shown_scenario = name
        self.commands.event("scenario", name)
        self._gains = self._config_gains(cfg)
        self.gaze_enabled.value = cfg.gaze.enabled
        self.le_dot.value = cfg.gaze.use_Le_dot
        self._show_gains()
        self.gizmo.position = tuple(cfg.target.start_m)
        self.gizmo.visible = cfg.target.enabled
        self.target_sphere.radius = cfg.target.radius_m

    @staticmethod
    def _config_gains(cfg: RunConfig) -> dict:
        c = cfg.controller
        src = {"gaze": cfg.gaze, "hand": cfg.hand, "com": c.com, "base_orientation": c.base_orientation,
               "posture": c.posture}
        return {k: (float(g.kp), float(g.damping_ratio), float(g.weight)) for k, g in src.items()}

    def _show_gains(self) -> None:
        task = self.gain_task.value
        if task not in self._gains:
            if task not in GAIN_TASKS:
                self.gain_task.value = "gaze"
            return
        k, zeta, w = self._gains[task]
        self._suppress_gain_events = True
        try:
            self.k_slider.value, self.zeta_slider.value, self.w_slider.value = k, zeta, w
        finally:
            self._suppress_gain_events = False

    def _on_gain(self, _event) -> None:
        if self._suppress_gain_events:
            return
        task = self.gain_task.value
        if task not in GAIN_TASKS:  # a bad value from a client
            self.gain_task.value = "gaze"
            return
        raw = (self.k_slider.value, self.zeta_slider.value, self.w_slider.value)
        gains = clamp_gains(raw)
        if gains is None:
            self._show_gains()  # NaN or garbage from a client: every tab shows the valid values again
            return
        self._gains[task] = gains
        if gains != tuple(raw):
            self._show_gains()  # clamped into the slider ranges
        self.commands.set(("gains", task), gains)

    def _on_push(self) -> None:
        direction = {"left": (0, 1, 0), "right": (0, -1, 0), "forward": (1, 0, 0), "backward": (-1, 0, 0)}
        d = direction.get(self.push_dir.value)
        force = float(self.push_force.value)
        if d is None or not math.isfinite(force):
            return
        self.commands.event("push", tuple(min(max(force, 0.0), PUSH_MAX_N) * np.asarray(d, float)))

    # ------------------------------------------------------------------ streaming

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3.0)

    def _stream(self) -> None:
        period = 1.0 / SCENE_HZ
        next_t = time.perf_counter()
        while not self._stop.is_set():
            now = time.perf_counter()
            if now < next_t:
                time.sleep(next_t - now)
            next_t = max(next_t + period, time.perf_counter())
            try:
                if not self.server.get_clients():
                    continue
                s = self.backend.latest()
                if s is None:
                    continue
                self._update(s)
            except Exception:  # never let one bad frame stop the stream
                traceback.print_exc()
                time.sleep(0.5)

    def _update(self, s: Snapshot) -> None:
        now = time.perf_counter()
        if s.seq != self._last_scene_seq:
            self._last_scene_seq = s.seq
            self._sample_plot(s)
            t0 = time.perf_counter()
            with self.server.atomic():
                self._update_scene(s)
            self.scene_update_s.append(time.perf_counter() - t0)
            self.updates["scene"] += 1
        if now - self._last_image_t >= 1.0 / IMAGE_HZ:
            self._last_image_t = now
            self._update_image(s)
        if now - self._last_status >= 1.0 / STATUS_HZ:
            self._last_status = now
            with self.server.atomic():
                self._update_status(s)
            self.updates["status"] += 1

    def _update_scene_objects(self, s: Snapshot) -> None:
        for handle in self._object_handles:
            handle.remove()
        self._object_handles = []
        for i, obj in enumerate(s.scene_objects):
            if obj[0] == "box":
                _, centre, half, rgb = obj
                h = self.server.scene.add_box(f"/objects/box{i}", color=rgb, dimensions=tuple(2 * np.asarray(half)),
                                              position=centre)
            else:
                _, centre, radius, rgb = obj
                h = self.server.scene.add_icosphere(f"/objects/sphere{i}", radius=radius, color=rgb, position=centre)
            self._object_handles.append(h)

    def _update_scene(self, s: Snapshot) -> None:
        if s.build != self._shown_build:
            self._shown_build = s.build
            self._update_scene_objects(s)
        if s.q is not None:
            self.robot_root.position = s.q[:3]
            self.robot_root.wxyz = _wxyz(s.q[3:7])
            joints = s.q[7:]
            m = self._urdf_from_robot
            self._urdf_cfg[m >= 0] = joints[m[m >= 0]]
            self.urdf.update_cfg(self._urdf_cfg)
        has_target = s.target_m is not None
        self.target_sphere.visible = has_target
        self.gizmo.visible = has_target
        if has_target:
            self.target_sphere.position = s.target_m
            if s.script_playing and not self._dragging:
                self.gizmo.position = tuple(s.target_m)
        show_cam = s.T_world_camera is not None and self.show_frustum.value
        self.frustum.visible = show_cam
        if show_cam:
            T = s.T_world_camera
            self.frustum.position = T[:3, 3]
            self.frustum.wxyz = _rot_to_wxyz(T[:3, :3])
        self.gaze_line.visible = bool(show_cam and has_target and s.gaze_on)
        if self.gaze_line.visible:
            self.gaze_line.points = np.array([[s.T_world_camera[:3, 3], s.target_m]], dtype=np.float32)
            self.gaze_line.colors = np.array([[[230, 20, 20], [230, 20, 20]]], dtype=np.uint8)
        show_com = self.show_com.value and s.com_m is not None
        for h in (self.com_sphere, self.com_ground, self.com_line):
            h.visible = show_com
        if show_com:
            com = s.com_m
            self.com_sphere.position = com
            self.com_ground.position = (com[0], com[1], 0.003)
            self.com_line.points = np.array([[com, (com[0], com[1], 0.003)]], dtype=np.float32)
        hull = s.support_hull_xy
        self.polygon.visible = bool(show_com and hull is not None)
        if self.polygon.visible:
            a = np.c_[hull, np.full(len(hull), 0.003)]
            segs = np.stack([a, np.roll(a, -1, axis=0)], axis=1).astype(np.float32)
            color = (20, 160, 60) if s.balance_margin_m > 0 else (220, 40, 40)
            self.polygon.points = segs
            self.polygon.colors = np.tile(np.array(color, np.uint8), (len(segs), 2, 1))
        show_f = self.show_forces.value and s.contact_forces_N is not None
        self.forces.visible = bool(show_f)
        if show_f:
            p = s.contact_points_m
            f = s.contact_forces_N
            loaded = np.linalg.norm(f, axis=1) > 1.0
            if loaded.any():
                pts = np.stack([p[loaded], p[loaded] + FORCE_ARROW_M_PER_N * f[loaded]], axis=1)
                self.forces.points = pts.astype(np.float32)
                self.forces.colors = np.tile(np.array((40, 90, 255), np.uint8), (len(pts), 1))
            else:
                self.forces.visible = False
        self.hand_goal.visible = s.hand_goal is not None
        if s.hand_goal is not None:
            self.hand_goal.position = s.hand_goal[:3, 3]
            self.hand_goal.wxyz = _rot_to_wxyz(s.hand_goal[:3, :3])

    def _update_image(self, s: Snapshot) -> None:
        if not s.has_camera:
            if self._last_frame != -2:
                self._last_frame = -2
                self.image.image = _placeholder_image(f"no camera in scenario '{s.scenario}'")
            return
        if s.image is None or s.frame == self._last_frame:
            return
        self._last_frame = s.frame
        self.image.image = camera_panel_image(s)
        self.updates["image"] += 1

    def _sample_plot(self, s: Snapshot) -> None:
        """One gaze error sample per new snapshot (up to SCENE_HZ); plotted at STATUS_HZ."""
        hist = self._plot_hist
        if s.t < self._plot_last_t - 1e-9:  # a reset: start over
            hist.clear()
        if s.t != self._plot_last_t:
            e = s.gaze_error_px if s.gaze_error_px is not None else (math.nan, math.nan)
            hist.append((s.t, e[0], e[1]))
            self._plot_last_t = s.t
        while hist and hist[0][0] < s.t - PLOT_WINDOW_S:
            hist.popleft()

    def _update_status(self, s: Snapshot) -> None:
        hist = self._plot_hist
        # Samples without a measurement (target not seen) are left out: uPlot bridges the gap (a
        # NaN at the start of the window would break its auto range); the status says "not visible".
        valid = [h for h in hist if math.isfinite(h[1]) and math.isfinite(h[2])]
        if len(valid) >= 2:
            a = np.array(valid, dtype=float)
            self.plot.data = (a[:, 0], a[:, 1], a[:, 2])
        tasks = tuple(t for t in GAIN_TASKS if t in s.gains)  # the tasks this scenario has
        if tasks and tuple(self.gain_task.options) != tasks and s.status != "building":
            self.gain_task.options = tasks
            self._show_gains()
        self._update_alert(s)
        self._sanitize_gui()
        self.status_md.content = self._status_text(s)
        if s.scenario and s.status != "building" and self.scenario.value != s.scenario \
                and self._shown_scenario == s.scenario:
            self.scenario.value = s.scenario

    def _sanitize_gui(self) -> None:
        """Put back valid values where a client wrote garbage into a GUI element.

        viser stores (and shows every tab) a value a client sends even when it is not one of a
        dropdown's options or is NaN, and it runs no callback for a client it has not finished
        registering; the loop never sees such values (callbacks range-check everything), this
        only keeps what the tabs show valid."""
        for dropdown in (self.gain_task, self.push_dir, self.scenario):
            if dropdown.value not in dropdown.options:
                dropdown.value = dropdown.options[0] if dropdown is not self.scenario else self._shown_scenario
        for slider, (lo, hi) in ((self.push_force, (0.0, PUSH_MAX_N)),):
            v = slider.value
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                slider.value = 60.0
        task = self.gain_task.value
        shown = (self.k_slider.value, self.zeta_slider.value, self.w_slider.value)
        if task in self._gains and clamp_gains(shown) != tuple(shown):
            self._show_gains()

    def _update_alert(self, s: Snapshot) -> None:
        if s.status == "error":
            fell = f"The robot fell ({s.fall_reason}). " if s.fell else ""
            text = f"⛔ **{fell}{s.error}**"
        elif s.status == "building":
            text = "⏳ **Building the scenario...**"
        elif s.fell:
            text = f"⛔ **The robot fell** ({s.fall_reason}, t = {s.t:.2f} s). Press **Reset**."
        elif s.gaze_state == "not converging":
            text = ("⚠️ **The gaze task is not converging**: the target is out of the gaze's reach "
                    "while balance keeps priority (or its gains are too low). Bring the marker back.")
        elif s.gaze_state == "not visible":
            text = ("⚠️ **Target not in the camera image**: the gaze task faded out "
                    "(the robot just stands). Bring the marker back.")
        elif s.notice:
            text = f"⚠️ {s.notice}"
        elif s.status == "paused":
            text = "⏸ **Paused**"
        else:
            text = ""
        if self.alert.content != text:
            self.alert.content = text

    def _status_text(self, s: Snapshot) -> str:
        def f(x, fmt):
            return fmt.format(x) if x is not None and math.isfinite(x) else "–"

        gaze = s.gaze_state
        if s.gaze_error_px is not None:
            gaze += f" · {math.hypot(*s.gaze_error_px):.1f} px"
        target = "–" if s.target_m is None else "({:.2f}, {:.2f}, {:.2f}) m".format(*s.target_m)
        rows = [
            ("state", s.status + (" · script playing" if s.script_playing else "")),
            ("sim time", f"{s.t:.2f} s"),
            ("real-time factor", f(s.rtf, "{:.2f}")),
            ("deadline misses", f"{s.deadline_misses} (last 1 s: {s.misses_last_s}, slips: {s.slips})"),
            ("loop tick median / p99", f"{f(s.tick_ms_median, '{:.2f}')} / {f(s.tick_ms_p99, '{:.1f}')} ms"),
            ("controller tick (median)", f(s.controller_ms, "{:.2f} ms")),
            ("QP failures", str(s.qp_failures)),
            ("balance margin", f(s.balance_margin_m * 1e3 if s.balance_margin_m is not None else None, "{:.0f} mm")),
            ("gaze", gaze),
            ("gaze error", "–" if s.gaze_error_px is None else "{:.1f} px".format(math.hypot(*s.gaze_error_px))),
            ("target (sim)", target),
            ("loop runs in", "a child process" if self.backend.name == "process" else "a thread"),
        ]
        return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


# ============================================================================ entry point


def port_available(host: str, port: int) -> bool:
    """True if (host, port) can be bound now (viser would silently take the next port)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror:
        return False
    for family, socktype, proto, _, addr in infos:
        with socket.socket(family, socktype, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError:
                return False
    return True


def run_ui(cfg: RunConfig, host: str = "127.0.0.1", port: int = 8080, *, backend: str = "process",
           ready: Callable[[App], None] | None = None, stop: threading.Event | None = None) -> int:
    """Serve the interactive UI until Ctrl-C (exit 0). A port in use: one line, exit 2.

    backend: "process" (the loop in a child process, the default) or "thread" (one process).
    ready(app) is called once the server is up; setting ``stop`` ends the UI like Ctrl-C
    (both for tests and measurements that run the UI in a thread).
    """
    if not 0 < port < 65536:
        print(f"error: --port must be in 1..65535, got {port}", file=sys.stderr)
        return 2
    if not port_available(host, port):
        print(f"error: cannot serve the UI on {host}:{port}: the port is in use (or the address is "
              "not this machine's); choose another with --port", file=sys.stderr)
        return 2
    import viser

    sim = server = app = None
    previous = {}
    if threading.current_thread() is threading.main_thread():
        # Ctrl-C and SIGTERM end the UI cleanly (KeyboardInterrupt below), also when the shell
        # started it with SIGINT ignored (a background job of a non-interactive shell).
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, signal.default_int_handler)
    try:
        sim = ProcessBackend(cfg) if backend == "process" else ThreadBackend(cfg)
        sim.start()
        server = viser.ViserServer(host=host, port=port, verbose=False)
        if server.get_port() != port:  # lost a race for the port
            print(f"error: cannot serve the UI on {host}:{port}: the port is in use; choose another "
                  "with --port", file=sys.stderr)
            return 2
        app = App(server, sim, cfg)
        app.start()
        shown = "localhost" if host in ("127.0.0.1", "::1") else host
        where = "a child process" if sim.name == "process" else "a thread"
        print(f"vsdemo UI: http://{shown}:{port}  (scenario {cfg.scenario}, loop in {where}; Ctrl-C to quit)",
              flush=True)
        if ready is not None:
            ready(app)
        while sim.alive():
            if stop is not None and stop.wait(0.2):
                return 0
            if stop is None:
                time.sleep(0.2)
        print("error: the simulation process stopped unexpectedly", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    finally:
        if app is not None:
            app.stop()
        if sim is not None:
            sim.stop()
        if server is not None:
            server.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    """``python -m vsdemo.ui [--scenario gaze] [--port 8080]`` (app.py wires the same entry point)."""
    p = argparse.ArgumentParser(prog="python -m vsdemo.ui")
    p.add_argument("--scenario", default="gaze")
    p.add_argument("--set", dest="assignments", action="append", default=[])
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--backend", choices=("process", "thread"), default="process")
    args = p.parse_args(argv)
    try:
        cfg = load_run_config(args.scenario, assignments=args.assignments)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_ui(cfg, args.host, args.port, backend=args.backend)


if __name__ == "__main__":
    sys.exit(main())
