"""The real-time loop of the UI: one ClosedLoop paced to the wall clock, driven by Commands.

:class:`RealTimeRunner` sleeps to each 5 ms deadline, counts the ticks that end after theirs
("deadline misses"; while the loop catches up after a long tick, e.g. a camera frame, the
following ticks count too), how late each tick ends ("lag": with a camera frame rendered in
the loop, ~1 period behind for a tick or two, 30 times a second) and drops a backlog over
MAX_LAG_S ("slips"). At the start of a
tick it takes the UI's :class:`~vsdemo.ui.commands.Commands` (nothing else touches the loop);
about SNAPSHOT_HZ times a second it publishes a :class:`~vsdemo.ui.snapshot.Snapshot`.

Every build of a scenario uses the scenario's config with the UI's settings folded in (task and
constraint toggles, gains): a recording made from it replays headless from its config alone.
Between builds, toggles and gains act live where the part exists in the running loop; a part
the loop was built without (or the modelling error, which changes the controller's model)
needs a rebuild.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from collections import deque
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..config import (
    ConfigError, RunConfig, available_scenarios, config_from_data, damping_from_ratio, load_run_config, merge,
    ratio_from_damping, to_plain,
)
from ..loop import ClosedLoop, hand_goal_pose
from ..record import OutputDirError
from ..targets import Move, TargetScript
from .commands import (GAIN_TASKS, PUSH_DURATION_S, TOGGLE_LABELS, TOGGLES, Commands, clamp_gains, clamp_push,
                       clamp_target, hand_goal_from_client)
from .recording import SessionRecording, replay_command
from .snapshot import (ConvergenceWatch, Snapshot, fill_balance, fill_camera, fill_contacts, fill_controller,
                       fill_gaze, fill_hand, fill_target, scene_objects)

SNAPSHOT_HZ = 40.0         # loop -> UI snapshots (wall clock)
MAX_LAG_S = 0.2            # further behind real time than this: drop the backlog (counted as a slip)
STATS_WINDOW_TICKS = 1000  # tick-time percentiles over the last ticks

# Where each toggle and each task's gains live in the config.
CONFIG_SECTION = {
    "gaze": ("gaze",), "hand": ("hand",), "fov": ("fov",), "occlusion": ("occlusion",),
    "self_collision": ("controller", "self_collision"), "model_error": ("model_error",),
    "com": ("controller", "com"), "base_orientation": ("controller", "base_orientation"),
    "posture": ("controller", "posture"),
}


def available_toggles(cfg: RunConfig) -> dict[str, bool]:
    """Which toggles make sense in a scenario: a task needs what it servoes, occlusion a wall,
    the modelling error the hand task it is about (paper IV-B)."""
    camera = cfg.camera.enabled
    hand = bool(cfg.hand.goals) and (camera or cfg.hand.pose_source == "model")  # model: no camera needed
    gaze = camera and (cfg.target.enabled or (hand and cfg.hand.gaze_on_hand))  # the target, or the hand
    return {"gaze": gaze, "hand": hand, "fov": camera and (cfg.target.enabled or cfg.landmark.enabled),
            "occlusion": camera and cfg.wall.enabled, "self_collision": True,
            # position mode, as the paper's: with torques the offset corrupts the gravity compensation
            # (a config that has it on anyway can turn it off)
            "use_Le_dot": gaze or hand,
            "model_error": hand and (cfg.sim.command == "position" or cfg.model_error.enabled)}


def gaze_needs_hand(cfg: RunConfig) -> bool:
    """The gaze centres the wrist (no target): it cannot be built without the hand."""
    return cfg.hand.gaze_on_hand and not cfg.target.enabled


def config_toggles(cfg: RunConfig) -> dict[str, bool | None]:
    """The toggles as a config sets them (None: not available in that scenario)."""
    def value(name):
        if name == "use_Le_dot":
            return cfg.gaze.use_Le_dot
        node = cfg
        for key in CONFIG_SECTION[name]:
            node = getattr(node, key)
        return node.enabled

    return {name: value(name) if on else None for name, on in available_toggles(cfg).items()}


def fold_settings(cfg: RunConfig, settings: dict) -> RunConfig:
    """``cfg`` with the UI's toggles and gains written into its fields (raises ConfigError)."""
    override: dict = {}

    def put(section, values):
        node = override
        for key in section:
            node = node.setdefault(key, {})
        node.update(values)

    for key, value in settings.items():
        if key == "use_Le_dot":
            put(("gaze",), {"use_Le_dot": value})
            put(("hand",), {"use_Le_dot": value})
        elif key in CONFIG_SECTION:
            put(CONFIG_SECTION[key], {"enabled": value})
        elif isinstance(key, tuple) and key[0] == "gains":
            k, zeta, w = value
            put(CONFIG_SECTION[key[1]], {"kp": k, "damping_ratio": zeta, "weight": w})
    if settings.get("hand") is False and gaze_needs_hand(cfg):
        put(("gaze",), {"enabled": False})  # it looks at the wrist, which goes with the hand
    return config_from_data(merge(to_plain(cfg), override)) if override else cfg


class RealTimeRunner:
    """Runs one ClosedLoop in real time, applying :class:`Commands` and publishing snapshots."""

    @property
    def notice(self) -> str:
        return self._notice

    @notice.setter
    def notice(self, text: str) -> None:
        self._notice = text
        if text:
            self.notice_count += 1

    def __init__(self, cfg: RunConfig, commands: Commands, publish: Callable[[Snapshot], None],
                 stop: threading.Event | Any, runs_dir: Path):
        self.scenario_cfg = cfg  # the scenario as started (command-line --set included)
        self.cfg = cfg           # ... with the settings folded in: what the loop was built from
        self.commands = commands
        self.publish = publish
        self.stop = stop
        self.runs_dir = Path(runs_dir)
        self.loop: ClosedLoop | None = None
        self.paused = False
        self.error = ""
        self.notice_count = 0  # notices given so far: the same text given again is a new notice
        self.notice = ""   # a non-fatal message for the UI (a scenario that did not build, ...)
        self.seq = 0
        self.target_commands = 0  # the UI's count of target commands, as last applied (snapshots carry it)
        self.settings: dict[Any, Any] = {}  # toggles and gains: folded into every build
        self.build_count = 0
        self.failed_builds = 0  # builds refused, and the scenario of the last: a tab shows its
        self.failed_scenario = ""  # choice until told it failed
        self.scene_objects: list = []
        self.recording: SessionRecording | None = None
        self.recorded = ""  # the last finished recording's folder
        self._failed_parts: set[str] = set()
        self._reset_stats()

    # ------------------------------------------------------------------ stats

    def _reset_stats(self) -> None:
        self.deadline_misses = 0
        self.slips = 0
        self.tick_s: deque[float] = deque(maxlen=STATS_WINDOW_TICKS)
        self.lag_s: deque[float] = deque(maxlen=STATS_WINDOW_TICKS)  # how late each tick ended
        self.miss_times: deque[float] = deque()
        self.rtf_samples: deque[tuple[float, float]] = deque()
        self.watch = ConvergenceWatch()       # the gaze, against target moves
        self.hand_watch = ConvergenceWatch()  # the hand, against goal moves

    def stats(self) -> dict:
        # One quantile call for both tick figures, from arrays built once: 40 times a second this
        # took 0.17 ms with a median and two percentiles of the deques, 0.09 ms with one call (session 10).
        tick_median_ms, tick_p99_ms = (np.quantile(np.fromiter(self.tick_s, float), (0.5, 0.99)) * 1e3
                                       if self.tick_s else (math.nan, math.nan))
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
            lag_ms_p99=float(np.quantile(np.fromiter(self.lag_s, float), 0.99)) * 1e3 if self.lag_s else math.nan,
            slips=self.slips, tick_ms_median=float(tick_median_ms), tick_ms_p99=float(tick_p99_ms),
        )

    # ------------------------------------------------------------------ building

    def build(self, scenario_cfg: RunConfig | None = None, settings: dict | None = None) -> bool:
        """(Re)build the loop from a scenario's config with ``settings`` folded in. On failure
        the running scenario (and its settings) stay and the notice says why; returns success."""
        scenario_cfg = scenario_cfg or self.scenario_cfg
        settings = self.settings if settings is None else settings
        stopped = self._stop_recording()  # what was recorded so far replays as it is (its notice stays)
        self._publish_now(status="building")
        try:
            cfg = fold_settings(scenario_cfg, settings)
            loop = ClosedLoop(cfg)
        except Exception as exc:
            failed = f"could not build scenario {scenario_cfg.scenario!r}: {exc}"
            self.notice = f"{stopped}; {failed}" if stopped else failed  # where a recording went, too
            traceback.print_exc()
            self.failed_builds += 1
            self.failed_scenario = scenario_cfg.scenario
            if self.loop is None:
                self.error = self.notice
            return False
        loop.target_script = None  # the scripted motion is off until "play script"
        if self.loop is not None:
            self.loop.close()
        self.loop, self.cfg, self.scenario_cfg, self.settings = loop, cfg, scenario_cfg, dict(settings)
        self.build_count += 1
        self.scene_objects = scene_objects(cfg)
        self.error, self.notice = "", stopped
        self._reset_stats()
        return True

    def _task(self, name: str):
        loop = self.loop
        c = loop.controller
        return {"gaze": loop.gaze, "hand": loop.hand, "com": c.com_task,
                "base_orientation": c.base_task, "posture": c.posture_task}.get(name)

    def gains(self) -> dict[str, tuple[float, float, float]]:
        out = {}
        for name in GAIN_TASKS:
            task = self._task(name)
            if task is not None:
                zeta = ratio_from_damping(task.kp, task.kd)
                out[name] = (float(task.kp), float(zeta), float(task.weight))
        return out

    def _live_part(self, name: str):
        """The running loop's object a toggle switches (None: not built)."""
        loop = self.loop
        return {"gaze": loop.gaze, "hand": loop.hand, "fov": loop.fov, "occlusion": loop.occlusion,
                "self_collision": loop.controller.self_collision}.get(name)

    def toggles(self) -> dict[str, bool | None]:
        """Each toggle's state in the running loop; None where the scenario cannot have it."""
        available = available_toggles(self.scenario_cfg)
        out: dict[str, bool | None] = {}
        for name in TOGGLES:
            if not available[name]:
                out[name] = None
            elif name == "model_error":
                out[name] = self.cfg.model_error.enabled
            elif name == "use_Le_dot":
                task = self.loop.gaze or self.loop.hand
                out[name] = task.use_Le_dot if task is not None else self.cfg.gaze.use_Le_dot
            else:
                part = self._live_part(name)
                out[name] = part is not None and part.enabled
        return out

    # ------------------------------------------------------------------ commands

    def _apply(self) -> None:
        settings, events = self.commands.take()
        for key, value in settings.items():
            try:
                self._apply_setting(key, value)
            except ConfigError as exc:
                self.notice = str(exc)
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
        if key == "target_commands":  # (the App's own count, sent with each target)
            self.target_commands = int(value)
            return
        if loop is None:
            return
        if key == "target":
            p = clamp_target(value)
            if p is not None and loop.cfg.target.enabled:
                loop.target_script = None  # the user took over the target
                loop.sim.move_target(p)
                if self.recording is not None:
                    self.recording.target_moved(loop.t, p)
        elif key == "hand_goal":
            goal = hand_goal_from_client(value)
            if goal is not None and loop.hand is not None:
                loop.hand_goals = [(0.0, hand_goal_pose(*goal))]  # the user's goal replaces the script
                if self.recording is not None:
                    self.recording.hand_goal_moved(loop.t, *goal)
        elif self.recording is not None and (key in TOGGLES or isinstance(key, tuple)):
            self.notice = "toggles and gains are locked while recording (the recording's config holds them)"
        elif key in TOGGLES:
            self._toggle(key, bool(value))
        elif isinstance(key, tuple) and len(key) == 2 and key[0] == "gains" and key[1] in GAIN_TASKS:
            gains = clamp_gains(value, key[1])
            task = self._task(key[1])
            if gains is None or task is None:
                return
            self.settings[key] = gains
            k, zeta, w = gains
            task.kp, task.kd, task.weight = k, damping_from_ratio(k, zeta), w

    def _toggle(self, name: str, on: bool) -> None:
        """Switch a task or constraint live; a part the loop lacks, or the model error: rebuild."""
        if not available_toggles(self.scenario_cfg)[name] or self.toggles()[name] == on:
            return
        part = self._live_part(name)
        if name == "use_Le_dot":
            self.settings[name] = on
            for task in (self.loop.gaze, self.loop.hand):
                if task is not None:
                    task.use_Le_dot = on
        elif part is not None:
            self.settings[name] = on
            part.enabled = on
        elif name == "gaze" and on and gaze_needs_hand(self.scenario_cfg) and self.loop.hand is None:
            self.notice = "the gaze centres the wrist here: tick the hand first"
        else:
            settings = {**self.settings, name: on}
            if self.build(settings=settings):
                label = TOGGLE_LABELS[name].split(" (")[0]
                self.notice = f"rebuilt with {label} {'on' if on else 'off'}: the scenario restarted at t = 0"

    def _apply_event(self, name: str, value) -> None:
        loop = self.loop
        if name == "reset":
            self.build()
        elif name == "scenario":
            if value not in available_scenarios():
                return
            cfg = self.scenario_cfg if value == self.scenario_cfg.scenario else load_run_config(value)
            self.build(cfg, settings={})  # a new scenario starts from its own config
        elif name == "record":
            self._start_recording() if value else self._stop_recording()
        elif loop is None:
            return
        elif name == "push":
            f = clamp_push(value)
            if f is None:
                return
            if self.recording is not None:
                if not self.recording.can_push:
                    self.notice = "a recording holds one push (its config has one push section)"
                    return
                self.recording.pushed(loop.t, f, PUSH_DURATION_S)
            loop.sim.push(f, PUSH_DURATION_S)
        elif name == "play_script" and loop.cfg.target.enabled:
            t, tc = loop.t, loop.cfg.target
            loop.target_script = TargetScript(tc.start_m, [Move(m.t_s + t, m.position_m, m.duration_s) for m in tc.moves])
            loop.sim.move_target(tc.start_m)
            if self.recording is not None:
                self.recording.script_played(t, tc.start_m, tc.moves)
        elif name == "target_home" and loop.cfg.target.enabled:
            loop.target_script = None
            loop.sim.move_target(loop.cfg.target.start_m)
            if self.recording is not None:
                self.recording.target_moved(loop.t, loop.cfg.target.start_m)

    # ------------------------------------------------------------------ recording

    def _start_recording(self) -> None:
        """Rebuild the scenario (a recording starts at tick 0, as its replay will) and record."""
        if self.recording is not None or not self.build():
            return
        try:
            self.recording = SessionRecording(self.loop, self.runs_dir)
        except (OSError, OutputDirError) as exc:  # e.g. --runs names a file
            self.notice = f"cannot record: {exc}"

    def _stop_recording(self, reason: str = "") -> str:
        """Finish the recording, if any; the notice saying where it went (also returned), else ""."""
        recording, self.recording = self.recording, None
        if recording is None:
            return ""
        try:
            recording.finish(reason)
            self.recorded = str(recording.out_dir)
            self.notice = f"recorded {recording.out_dir}; replay: {replay_command(recording.out_dir)}"
        except Exception as exc:
            traceback.print_exc()
            self.notice = f"the recording in {recording.out_dir} could not be finished: {exc}"
        return self.notice

    # ------------------------------------------------------------------ snapshot

    def snapshot(self, status: str | None = None) -> Snapshot:
        self.seq += 1
        loop = self.loop
        s = Snapshot(seq=self.seq, scenario=self.scenario_cfg.scenario, error=self.error, notice=self.notice,
                     notice_count=self.notice_count, recorded=self.recorded, target_commands=self.target_commands,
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
        s.build, s.scene_objects = self.build_count, self.scene_objects
        s.failed_builds, s.failed_scenario = self.failed_builds, self.failed_scenario
        if self.recording is not None:
            s.recording, s.recording_s = str(self.recording.out_dir), loop.t
            s.pushes_left = int(self.recording.can_push)
        # The rest is for display only: a part that fails must not stop the snapshots, so each
        # part is guarded and the first failure is printed once.
        parts = (self._fill_controls, fill_target, fill_camera, self._fill_gaze, self._fill_hand, fill_balance,
                 fill_contacts, fill_controller)
        for part in parts:
            try:
                part(loop, s)
            except Exception as exc:
                name = part.__name__.removeprefix("_").removeprefix("fill_")
                if name not in self._failed_parts:
                    self._failed_parts.add(name)
                    traceback.print_exc()
                s.notice = s.notice or f"display of {name} failed: {exc!r}"
        return s

    def _fill_controls(self, loop, s: Snapshot) -> None:
        s.gains, s.toggles = self.gains(), self.toggles()

    def _fill_gaze(self, loop, s: Snapshot) -> None:
        fill_gaze(loop, s, self.watch)

    def _fill_hand(self, loop, s: Snapshot) -> None:
        fill_hand(loop, s, self.hand_watch)

    def _publish_now(self, status: str | None = None) -> None:
        try:
            self.publish(self.snapshot(status))
        except Exception:
            traceback.print_exc()

    # ------------------------------------------------------------------ the loop

    def tick(self) -> None:
        """One control period of the loop (and of the recording)."""
        loop = self.loop
        loop.step()
        if self.recording is not None:
            self.recording.after_tick()
            if loop.monitor.fall.fell:
                self._stop_recording("fell")

    def run(self) -> None:
        if not self.stop.is_set():  # (a Ctrl-C while this process imported: no build to wait for)
            self.build()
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
                self.tick()
            except Exception as exc:
                self.error = f"simulation error at t = {self.loop.t:.2f} s: {exc}; press Reset"
                traceback.print_exc()
                self._stop_recording(f"error: {exc}")
                continue
            t1 = time.perf_counter()
            self.tick_s.append(t1 - t0)
            self.lag_s.append(max(t1 - deadline, 0.0))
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
        self._stop_recording()
        if self.loop is not None:
            self.loop.close()
