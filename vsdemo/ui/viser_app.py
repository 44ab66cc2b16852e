"""The viser app: the 3D scene, the panels and the controls of one server, and the thread that
streams the newest snapshot to the browsers at its own rates (robot SCENE_HZ, camera IMAGE_HZ,
plot and status STATUS_HZ), batched in ``server.atomic()``; with no browser connected it does not
stream at all. All tabs share one scene and one set of controls. Callbacks only write commands
(range-checked first: a client may send anything)."""

from __future__ import annotations

import html
import math
import os
import threading
import time
import traceback
from collections import deque
from pathlib import Path

import numpy as np

from ..config import ConfigError, RunConfig, available_scenarios, load_run_config
from .commands import (GAIN_TASKS, PUSH_MAX_N, TARGET_BOX_M, TOGGLE_LABELS, TOGGLES, clamp_gains, clamp_target,
                       gain_ranges)
from .panel import camera_legend, camera_panel_image, placeholder_image
from .runner import config_toggles
from .snapshot import Snapshot

SCENE_HZ = 20.0           # robot, target, CoM, forces in the 3D view. Not what a browser's drawing costs:
                          # viser's client draws continuously for 250 ms after each scene message, so
                          # at any rate above 4 Hz it draws every animation frame (a headless
                          # software-WebGL Chromium took 1.05 cores at 10 and at 20 Hz, shadows on
                          # or off, in session 6; in session 7, 1.27 streaming, 0.22 paused)
IMAGE_HZ = 12.0           # camera panel
STATUS_HZ = 5.0           # status text and the gaze error plot
TOGGLE_ACK_S = 1.0        # how long a user's checkbox change waits for the loop to apply it
SLOW_RTF = 0.9            # the loop below this real-time factor ...
SLOW_ALERT_S = 3.0        # ... for this long (wall clock): the alert says the run is in slow motion
NOTICE_S = 30.0           # a notice (the answer to a user's action) stays this long in the alert
# The constraints' short names in the status (on one line in its value column)
SHORT_LABELS = {"fov": "field of view", "occlusion": "occlusion", "self_collision": "self-collision"}
PLOT_WINDOW_S = 10.0      # sim seconds shown in the plot
FORCE_ARROW_M_PER_N = 0.002
SHADOWS = False           # the Shadows checkbox's start: viser's shadow maps (3 extra render passes a
                          # frame) took a software-WebGL Chromium from 10.8-11.0 to 4.8-5.9 frames drawn
                          # a second (gaze_occlusion, one 1280x720 client, two runs of bench_ui in
                          # session 8); a GPU draws either at its display's rate
INITIAL_CAMERA_POSITION = (3.7, -0.25, 1.6)  # the browser's initial view (tests project with it)
INITIAL_CAMERA_LOOK_AT = (0.7, 0.5, 0.8)
INITIAL_CAMERA_FOV_RAD = math.radians(50.0)
INSTRUCTIONS = (
    "**Drag the gizmo** (arrows or planes) to move the red target, in the scenarios with one: the robot's gaze "
    "follows it with its whole body while balance stays a hard constraint. Targets out of "
    "reach or behind the robot are fine: the status says the gaze is not converging, or the "
    "target not visible. "
    "With the hand task on, the second gizmo (with rings) is the hand's goal pose. "
    "**Record** restarts the scenario and saves the session under {runs}/ as a headless run "
    "(replayable). Orbit: left-drag · pan: right-drag · zoom: wheel."
)


def _wxyz(quat_xyzw) -> np.ndarray:
    x, y, z, w = quat_xyzw
    return np.array([w, x, y, z])


def _rot_to_wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(R).wxyz


def camera_caption(legend: str) -> str:
    return ("<sub>The robot's head camera as the controller sees it (PyBullet CPU renderer, shown "
            f"x2){'; ' + legend if legend else ''}.</sub>")


def status_html(rows: list[tuple[str, str]]) -> str:
    """The status table with fixed columns, each value on one line: a markdown table sized its
    columns to the longest value, and the column and the plots below jumped as values changed."""
    cells = "".join(f'<tr><td style="{_LABEL_CELL}">{html.escape(k)}</td><td style="{_VALUE_CELL}" '
                    f'title="{html.escape(v)}">{html.escape(v)}</td></tr>' for k, v in rows)
    return (f'<table style="width:100%;table-layout:fixed;border-collapse:collapse;font-size:0.8em">'
            f'<colgroup><col style="width:44%"><col></colgroup>{cells}</table>')


_LABEL_CELL = "padding:1px 4px;vertical-align:top;opacity:0.75"
_VALUE_CELL = "padding:1px 4px;white-space:nowrap;overflow:hidden;text-overflow:ellipsis"


def _on_event_loop(callback):
    """``callback`` as an async viser callback: viser awaits it on its event loop as the client's
    message arrives, so the value a handle holds then is the client's. A plain callback runs
    later in viser's thread pool, after the stream may have written the loop's older state back
    into the handle (a checkbox click was lost that way, and once a scenario choice), and would
    send that instead."""
    async def run(event) -> None:
        callback(event)

    return run


def alert_text(s: Snapshot, slow_for_s: float = 0.0, notice_for_s: float = 0.0, tabs: int = 1) -> str:
    """The alert atop the left panel: the most urgent of fall, error, task trouble, notice (the
    answer to something the user did, for NOTICE_S of display: ``notice_for_s`` it has been shown),
    slowness (the loop below SLOW_RTF for ``slow_for_s`` ≥ SLOW_ALERT_S; with more than one of
    ``tabs`` connected, that each draws the 3D view), pause; a recording's
    banner. Its signs are in DejaVu Sans (emoji showed as empty boxes where no emoji font is)."""
    if s.status == "error":
        fell = f"The robot fell ({s.fall_reason}). " if s.fell else ""
        text = f"✖ **{fell}{s.error}**"
    elif s.status == "building":
        text = "**Building the scenario...**"
    elif s.fell:
        when = f", at t = {s.fall_t:.2f} s" if s.fall_t is not None else ""
        text = f"✖ **The robot fell** ({s.fall_reason}{when}). Press **Reset**."
    elif s.gaze_state == "not converging" and not s.gaze_on_hand:  # (on the hand: the hand's alert)
        text = ("⚠️ **The gaze task is not converging**: the target is out of the gaze's reach "
                "while balance keeps priority (or its gains are too low). Bring the marker back.")
    elif s.gaze_state == "not visible" and s.gaze_on_hand:
        text = ("⚠️ **The hand's marker is not in the camera image**: the gaze and hand tasks faded "
                "out. Move the hand's goal back into view.")
    elif s.gaze_state == "not visible":
        text = ("⚠️ **Target not in the camera image**: the gaze task faded out "
                "(the robot just stands). Bring the marker back.")
    elif s.hand_state == "not converging":
        text = ("⚠️ **The hand task is not converging**: its goal is out of the arm's reach (or "
                "behind a constraint: balance, limits, self-collision keep priority). Move the goal back.")
    elif s.hand_state == "not visible":
        text = "⚠️ **The hand marker is not in the camera image**: the hand task faded out."
    elif s.notice and notice_for_s < NOTICE_S:
        text = f"⚠️ {s.notice}"
    elif slow_for_s >= SLOW_ALERT_S:
        rate = f"real-time factor {s.rtf:.2f}" if s.rtf < SLOW_RTF else f"real-time factor back to {s.rtf:.2f}"
        text = (f"⚠️ **Slower than real time** ({rate}): the simulation, its camera "
                "and the browsers' 3D views share this machine's cores. The robot does the same, in slow motion."
                + (f" {tabs} tabs or windows show this page, and each visible one draws the 3D view: close the "
                   "ones you do not watch." if tabs > 1 else ""))
    elif s.status == "paused":
        text = "❚❚ **Paused**"
    else:
        text = ""
    if s.recording:
        text = f"● **Recording** {s.recording_s:.1f} s into `{s.recording}`\n\n" + text
    return text


class _FastViserUrdf:
    """ViserUrdf with a cheaper update_cfg: only the frames of movable joints (JVRC-1: 32 of 63),
    their rotations computed for all at once, and a frame is sent only when it moved.

    A revolute joint's frame in its parent is its fixed origin turned by the angle about its
    axis: the position never changes, the quaternion is q_origin ⊗ (cos(θ/2), sin(θ/2) axis),
    with θ = multiplier · cfg[source] + offset (the source is the joint itself, or the joint it
    mimics). ViserUrdf.update_cfg instead walks yourdfpy's scene graph and sets every frame one
    by one (~11 ms per call for JVRC-1); through yourdfpy's forward kinematics, as this class did
    before, it was ~10 ms in the UI's streaming (5 of them the kinematics) with a browser attached.

    ViserUrdf creates every joint's frame at the identity and places it in its own update_cfg
    only, so the constant parts are set here, once: each frame's position (its joint origin's)
    and, for a fixed joint, its rotation.
    """

    ANGLE_TOL_RAD = 1e-4

    def __init__(self, server, urdf, root_node_name: str):
        from viser.extras import ViserUrdf

        self.viser_urdf = ViserUrdf(server, urdf, root_node_name=root_node_name)
        pairs = list(zip(self.viser_urdf._joint_map_values, self.viser_urdf._joint_frames))
        origins = {joint.name: np.eye(4) if joint.origin is None else joint.origin for joint, _ in pairs}
        for joint, frame in pairs:  # yourdfpy: no <origin> tag, origin None (the identity)
            frame.position = origins[joint.name][:3, 3]
            if joint.type == "fixed":
                frame.wxyz = _rot_to_wxyz(origins[joint.name][:3, :3])
        moving = [(joint, frame) for joint, frame in pairs if joint.type != "fixed"]
        if any(joint.type not in ("revolute", "continuous") for joint, _ in moving):
            raise ValueError("the UI's robot view handles revolute joints only")
        names = list(urdf.actuated_joint_names)
        self._frames = [frame for _, frame in moving]
        self._source = np.array([names.index(j.mimic.joint if j.mimic else j.name) for j, _ in moving])
        self._multiplier = np.array([j.mimic.multiplier if j.mimic else 1.0 for j, _ in moving])
        self._offset = np.array([j.mimic.offset if j.mimic else 0.0 for j, _ in moving])
        self._axis = np.array([j.axis / np.linalg.norm(j.axis) for j, _ in moving])
        self._origin_wxyz = np.array([_rot_to_wxyz(origins[j.name][:3, :3]) for j, _ in moving])
        self._quat = None  # the quaternions last sent (the positions never change)
        self.update_cfg(np.zeros(len(names)))  # every frame placed before the first snapshot

    def frame_quaternions(self, cfg: np.ndarray) -> np.ndarray:
        """(k, 4) wxyz of each movable joint's frame in its parent, for yourdfpy's actuated cfg."""
        half = 0.5 * (self._multiplier * cfg[self._source] + self._offset)
        w2, v2 = np.cos(half), self._axis * np.sin(half)[:, None]
        w1, v1 = self._origin_wxyz[:, 0], self._origin_wxyz[:, 1:]
        return np.c_[w1 * w2 - np.einsum("ij,ij->i", v1, v2),
                     w1[:, None] * v2 + w2[:, None] * v1 + np.cross(v1, v2)]

    def update_cfg(self, cfg: np.ndarray) -> int:
        """Set the joint angles (yourdfpy's actuated order); returns how many frames were sent."""
        wxyz = self.frame_quaternions(cfg)
        if self._quat is None:
            changed = np.ones(len(wxyz), dtype=bool)
        else:
            changed = np.abs(np.einsum("ij,ij->i", wxyz, self._quat)) < math.cos(self.ANGLE_TOL_RAD / 2)
        for i in np.flatnonzero(changed):
            self._frames[i].wxyz = wxyz[i]
        if self._quat is None:
            self._quat = wxyz
        else:
            self._quat[changed] = wxyz[changed]
        return int(changed.sum())


class ErrorPlot:
    """A live uPlot of one task's error (two components) over the last PLOT_WINDOW_S sim seconds:
    one sample per new snapshot (up to SCENE_HZ), drawn at STATUS_HZ. Samples without a
    measurement (the feature not seen) are left out: uPlot bridges the gap (a NaN at the start of
    the window would break its auto range); the status says "not visible". After the last sample
    the time axis still runs to the present (one NaN point there, which draws nothing), so a lost
    feature's last samples are not spread over the whole plot as if they were current."""

    def __init__(self, gui, title: str, labels: tuple[str, str], sample, visible: bool = True):
        self.sample = sample  # Snapshot -> (a, b) or None
        self.hist: deque = deque()
        self._drawn_t = math.nan  # the sim time the plot was last drawn to
        self.last_t = -1.0
        self.handle = gui.add_uplot(
            data=(np.zeros(2), np.full(2, np.nan), np.full(2, np.nan)),
            series=({"label": "t [s]"}, {"label": labels[0], "stroke": "#d62728", "width": 2},
                    {"label": labels[1], "stroke": "#1f77b4", "width": 2}),
            title=title, scales={"x": {"time": False}}, aspect=2.2, visible=visible,
        )

    def add(self, s: Snapshot) -> None:
        hist = self.hist
        if s.t < self.last_t - 1e-9:  # a reset: start over
            hist.clear()
        if s.t != self.last_t:
            e = self.sample(s)
            if e is not None and all(math.isfinite(c) for c in e):
                hist.append((s.t, *e))
            self.last_t = s.t
        while hist and hist[0][0] < s.t - PLOT_WINDOW_S:
            hist.popleft()

    def draw(self) -> None:
        """The window to the present: the samples in it, or none (a reset, another scenario, a
        feature long lost: an empty plot whose axis still runs with the sim time)."""
        t = max(self.last_t, 0.0)
        if t == self._drawn_t:  # nothing new (paused)
            return
        if len(self.hist) >= 2:
            a = np.array(self.hist, dtype=float)
            if a[-1, 0] < t:  # no sample since: the axis to the present all the same
                a = np.vstack([a, (t, np.nan, np.nan)])
            self.handle.data = (a[:, 0], a[:, 1], a[:, 2])
        else:  # (the x range of its own window: a zero-width one left uPlot on the last build's times)
            self.handle.data = (np.array([t - PLOT_WINDOW_S, t]), np.full(2, np.nan), np.full(2, np.nan))
        self._drawn_t = t


class App:
    """The scene, the GUI and the streaming thread of one viser server."""

    def __init__(self, server, backend, cfg: RunConfig, runs_dir: Path | str = "runs"):
        from ..robot import load_robot

        self.runs_dir = runs_dir  # where Record saves (the page says so)
        self.server = server
        self.backend = backend
        self.cfg = cfg
        self.commands = backend.commands
        self._lock = threading.Lock()
        robot = load_robot(cfg.robot)
        self.joint_names = list(robot.joint_names)
        self.camera_fov_y = 2.0 * math.atan(math.tan(robot.cfg.camera_horizontal_fov_rad / 2) * 3 / 4)

        self._setup_view(server)
        self._add_scene(server, robot, cfg)
        self._add_camera_panel(server.gui)
        self._add_controls(server.gui, cfg)
        self._gains: dict[str, tuple[float, float, float]] = self._config_gains(cfg)
        self._show_gains()
        self._paused = False
        self._last_scene_seq = -1
        self._last_frame = -1
        self._last_status = 0.0
        self._last_image_t = 0.0
        self._shown_scenario = self._loop_scenario = cfg.scenario  # chosen here / run by the loop
        self._shown_build = -1
        self._failed_builds = 0  # the runner's count of refused builds, as last seen
        self._object_handles: list = []
        self._stop = threading.Event()
        self.scene_update_s: deque[float] = deque(maxlen=300)
        self.updates = {"scene": 0, "image": 0, "status": 0}  # counts (rates for tests/measurements)
        self._thread = threading.Thread(target=self._stream, name="vsdemo-stream", daemon=True)

    # ------------------------------------------------------------------ set-up (from __init__)

    @staticmethod
    def _setup_view(server) -> None:
        """Lights, the initial viewpoint and the GUI theme."""
        scene, gui = server.scene, server.gui
        scene.configure_environment_map(hdri=None)  # the HDRI freezes software WebGL for seconds
        # Without the environment map only the directional lights remain: faces turned away from
        # them (the wall) render black. A hemisphere light gives every face some light.
        scene.add_light_hemisphere("/hemisphere_light", sky_color=(255, 255, 255), ground_color=(150, 150, 150),
                                   intensity=1.2)
        scene.configure_default_lights(cast_shadow=SHADOWS)
        scene.set_up_direction("+z")
        server.initial_camera.position = INITIAL_CAMERA_POSITION
        server.initial_camera.look_at = INITIAL_CAMERA_LOOK_AT
        server.initial_camera.fov = INITIAL_CAMERA_FOV_RAD
        gui.configure_theme(control_width="large", show_share_button=False,
                            brand_color=(200, 60, 40),
                            titlebar_content=None)

    def _add_scene(self, server, robot, cfg: RunConfig) -> None:
        """The floor, the robot's meshes, the marker and hand-goal gizmos and the overlays."""
        import yourdfpy

        scene = server.scene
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
        self._gizmo_clamped = False  # a drag went outside TARGET_BOX_M (sent back at its end)
        # The gizmo follows the target from Play script until the user moves the target (a drag,
        # Bring the marker back, Reset) or a new build comes: snapshots the loop took before such
        # a command still show the script's target, and must not pull the gizmo back to it. The
        # lock orders the stream's check-and-write against the callbacks' clear-and-write.
        self._gizmo_follows_script = False
        self._target_commands = 0  # target commands sent; a snapshot says how many the loop applied
        self._gizmo_lock = threading.Lock()
        self.gizmo.on_update(_on_event_loop(self._on_gizmo))
        # The PBVS hand goal frame d: its own gizmo, with rotations (a pose goal).
        self.hand_gizmo = scene.add_transform_controls(
            "/hand_goal", scale=0.18, visible=False, depth_test=False, line_width=2.5,
        )
        scene.add_frame("/hand_goal/axes", axes_length=0.1, axes_radius=0.005)
        self._dragging_hand = False
        self.hand_gizmo.on_update(_on_event_loop(self._on_hand_gizmo))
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

    def _add_camera_panel(self, gui) -> None:
        """Left panel: the alert, the robot's camera image, the status table and the error plots."""
        import viser

        panel = gui.add_panel()
        with panel.add_tab("Robot camera", viser.Icon.CAMERA):
            # The alert heads this panel, which holds no control: in the right panel every button
            # below it moved by up to 94 px as it came and went (a second click missed its button).
            self.alert = gui.add_markdown("")
            self.image = gui.add_image(placeholder_image("starting the simulation..."), label=None,
                                       format="jpeg", jpeg_quality=85)
            self.camera_caption = gui.add_markdown("")
            self._caption = ""  # (written at the first frame)
            self.status_html = gui.add_html("")
            # The task errors as in the paper's Fig. 2 (image point) and Fig. 4 (hand pose).
            self.plots = [
                ErrorPlot(gui, "Gaze error (image point − desired)", ("e_u [px]", "e_v [px]"),
                          lambda s: s.gaze_error_px),
                ErrorPlot(gui, "Hand error (PBVS, hand − goal)", ("position [cm]", "rotation [deg]"),
                          lambda s: None if s.hand_error is None else
                          (100.0 * s.hand_error[0], math.degrees(s.hand_error[1])), visible=False),
            ]
        panel.dock_left()
        panel.set_width(400)
        gui.main_panel.dock_right()  # the 3D view gets the space between the two panels
        gui.main_panel.set_width(380)

    def _add_controls(self, gui, cfg: RunConfig) -> None:
        """Right panel: run buttons, task/constraint toggles and gains, push, display options."""
        import viser

        gui.add_markdown("#### Visual servoing in a whole-body QP\n<sub>Agravante et al., RA-L 2017 · JVRC-1 "
                         "in PyBullet · pinocchio + DAQP QP every 5 ms</sub>")
        self._slow_since: float | None = None  # wall time the loop fell below SLOW_RTF (None: it is not)
        self._kept_up_since: float | None = None  # ...and, the slow alert shown, since it kept up again
        self._notice: tuple[str, int] = ("", 0)  # the snapshot's notice (text, count)...
        self._notice_shown_s = 0.0  # ...and how long it has been on screen [s]
        self._notice_on_screen = False
        self._alert_t = 0.0  # when the alert was last updated (perf_counter)
        self.instructions = gui.add_markdown(f"<sub>{INSTRUCTIONS.format(runs=self.runs_dir)}</sub>")
        with gui.add_folder("Run"):
            scenarios = available_scenarios()
            self.scenario = gui.add_dropdown("Scenario", options=scenarios,
                                             initial_value=cfg.scenario if cfg.scenario in scenarios else scenarios[0])
            self.scenario.on_update(_on_event_loop(self._on_scenario))  # (the stream writes it back too)
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.pause_button.on_click(self._on_pause)
            self.reset_button = gui.add_button("Reset", icon=viser.Icon.REFRESH, color="red")
            self.reset_button.on_click(lambda _: self._on_reset())
            self.home_button = gui.add_button("Bring the marker back", icon=viser.Icon.TARGET)
            self.home_button.on_click(lambda _: self._on_home())
            self.script_button = gui.add_button("Play script", icon=viser.Icon.PLAYER_PLAY)
            self.script_button.on_click(lambda _: self._on_play_script())
            self.record_button = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD)
            self.record_button.on_click(lambda _: self._on_record())
        self._recording = False
        with gui.add_folder("Tasks and constraints"):
            self.toggles = {}
            # The loop's toggles as last shown, and the user's changes it has not shown yet:
            # name -> (value, time.monotonic()); written on viser's event loop, read by the stream.
            self._toggles_shown: dict[str, bool | None] = {}
            self._toggles_sent: dict[str, tuple[bool, float]] = {}
            self._toggles_lock = threading.Lock()
            for name in TOGGLES:
                box = gui.add_checkbox(TOGGLE_LABELS[name], initial_value=False, disabled=True)
                box.on_update(_on_event_loop(lambda event, name=name: self._on_toggle(name, event)))
                self.toggles[name] = box
            self._show_toggles(config_toggles(cfg))
            self.gain_task = gui.add_dropdown("Gains of", options=GAIN_TASKS, initial_value="gaze")
            self.gain_task.on_update(_on_event_loop(lambda _: self._show_gains()))
            (klo, khi), (zlo, zhi), (wlo, whi) = gain_ranges("gaze")  # the first shown; per task: _show_gains
            self.k_slider = gui.add_slider("Stiffness k [1/s²]", min=klo, max=khi, step=0.5, initial_value=20.0)
            self.zeta_slider = gui.add_slider("Damping ratio ζ", min=zlo, max=zhi, step=0.05, initial_value=1.0)
            self.w_slider = gui.add_slider("Weight w", min=wlo, max=whi, step=1.0, initial_value=100.0)
            for s in (self.k_slider, self.zeta_slider, self.w_slider):
                s.on_update(_on_event_loop(self._on_gain))
        with gui.add_folder("Push the robot"):
            self.push_dir = gui.add_dropdown("Direction", options=("left", "right", "forward", "backward"),
                                             initial_value="left")
            self.push_force = gui.add_slider("Force [N]", min=0.0, max=PUSH_MAX_N, step=5.0, initial_value=60.0)
            self.push_button = gui.add_button("Push (0.2 s on the torso)", icon=viser.Icon.HAND_STOP)
            self.push_button.on_click(lambda _: self._on_push())
        with gui.add_folder("Show", expand_by_default=False):
            self.show_forces = gui.add_checkbox("Contact forces (QP)", initial_value=True)
            self.show_com = gui.add_checkbox("CoM and support polygon", initial_value=True)
            self.show_frustum = gui.add_checkbox("Camera frustum and gaze line", initial_value=True)
            self.show_shadows = gui.add_checkbox(
                "Shadows", initial_value=SHADOWS,
                hint="Shadow maps: cheap with a GPU; a browser drawing in software redraws the view "
                     "about half as often with them")
            self._shadows_shown = SHADOWS

    # ------------------------------------------------------------------ callbacks (write commands only)

    def _on_gizmo(self, event) -> None:
        phase = getattr(event, "phase", "update")
        with self._gizmo_lock:
            self._dragging = phase != "end"
            self._gizmo_follows_script = False
        p = clamp_target(self.gizmo.position)
        if p is None:  # garbage from a client: put the gizmo back where the target is
            s = self.backend.latest()
            if s is not None and s.target_m is not None:
                self.gizmo.position = tuple(s.target_m)
            return
        if not np.allclose(p, self.gizmo.position):
            self.gizmo.position = tuple(p)
            self._gizmo_clamped = True
        if phase == "end" and self._gizmo_clamped:
            self._gizmo_clamped = False
            self._resend_gizmo_position()
        with self._gizmo_lock:
            self._target_commands += 1
            count = self._target_commands
        self.commands.set("target", tuple(p))
        self.commands.set("target_commands", count)  # (after the target: the loop counts what it applied)

    def _resend_gizmo_position(self) -> None:
        """The clamped position to every tab, the dragging one included. During a drag viser
        echoes the pose to the other tabs after this callback, a message that excludes the dragging
        tab and supersedes the clamped one; and it sends nothing for a position it already holds.
        Nudged (1 mm toward the box's centre, so never out of it) and put back, the gizmo lands
        where the target is in every tab."""
        p = np.array(self.gizmo.position)
        centre = np.mean(TARGET_BOX_M, axis=1)
        self.gizmo.position = tuple(p + 1e-3 * np.sign(centre - p))
        self.gizmo.position = tuple(p)

    def _on_hand_gizmo(self, event) -> None:
        self._dragging_hand = getattr(event, "phase", "update") != "end"
        # as the client sent it: the runner range-checks it (hand_goal_from_client)
        self.commands.set("hand_goal", (*self.hand_gizmo.position, *self.hand_gizmo.wxyz))

    def _on_toggle(self, name: str, event) -> None:
        if event.client is None:  # set by the stream from the loop's state, not by a user
            return
        value = bool(self.toggles[name].value)
        with self._toggles_lock:
            self._toggles_sent[name] = (value, time.monotonic())
        self.commands.set(name, value)

    def _show_toggles(self, toggles: dict) -> None:
        """Checkboxes as the loop has them (None: greyed out, the scenario has no such part).
        A box is written when the loop's state of it changes, not from every snapshot: one taken
        before a click reached the loop would undo the click. A click the loop has not taken
        after TOGGLE_ACK_S (refused) is undone once."""
        now = time.monotonic()
        with self._toggles_lock:
            for name, box in self.toggles.items():
                state = toggles.get(name)
                box.disabled = state is None or self._recording
                changed = name not in self._toggles_shown or self._toggles_shown[name] != state
                self._toggles_shown[name] = state
                sent = self._toggles_sent.get(name)
                refused = sent is not None and sent[0] != state and now - sent[1] >= TOGGLE_ACK_S
                if sent is not None and (refused or sent[0] == state):
                    del self._toggles_sent[name]  # settled: the loop has it, or refused it
                pending = name in self._toggles_sent  # a click on its way: leave the box alone
                if not pending and (changed or refused):
                    box.value = bool(state)  # (None: unticked, as well as greyed out)

    def _on_record(self) -> None:
        s = self.backend.latest()
        self.commands.event("record", not (s is not None and s.recording))

    def _on_play_script(self) -> None:
        with self._gizmo_lock:
            self._gizmo_follows_script = True
        self.commands.event("play_script")

    def _on_home(self) -> None:
        s = self.backend.latest()
        home = s.target_home_m if s is not None else self.cfg.target.start_m
        with self._gizmo_lock:
            self._gizmo_follows_script = False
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
        with self._gizmo_lock:
            self._gizmo_follows_script = False
            self.gizmo.position = tuple(self._home())

    def _home(self):
        s = self.backend.latest()
        return s.target_home_m if s is not None and s.target_m is not None else self.cfg.target.start_m

    def _on_scenario(self, event) -> None:
        if event.client is None:  # the stream writing the loop's scenario back, not a user's choice
            return
        name = self.scenario.value
        if name not in available_scenarios() or name == self._shown_scenario:
            return
        try:
            cfg = self.cfg if name == self.cfg.scenario else load_run_config(name)
        except ConfigError as exc:
            self.alert.content = f"**error:** {exc}"
            self.scenario.value = self._shown_scenario  # the one still running
            return
        self.commands.event("scenario", name)
        with self._toggles_lock:  # the new scenario's toggles replace any change not yet applied
            self._toggles_shown.clear()
            self._toggles_sent.clear()
        self._show_toggles(config_toggles(cfg))
        self._show_scenario(name, self._config_gains(cfg),
                            cfg.target.start_m if cfg.target.enabled else None, cfg.target.radius_m)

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
        for slider, (lo, hi) in zip((self.k_slider, self.zeta_slider, self.w_slider), gain_ranges(task)):
            if lo > slider.max:  # keep min <= max in every message the browsers get
                slider.max, slider.min = hi, lo
            else:
                slider.min, slider.max = lo, hi
        fine = self.w_slider.max <= 10.0  # the posture's 0.1-10: tenths (viser rounds to precision)
        self.w_slider.step, self.w_slider.precision = (0.1, 1) if fine else (1.0, 0)
        self.k_slider.value, self.zeta_slider.value, self.w_slider.value = k, zeta, w  # (_on_gain: no client)

    def _on_gain(self, event) -> None:
        if event is not None and event.client is None:
            return  # the server's own write (_show_gains, from any thread), not a user's
        if self._recording:  # the loop takes no gain while recording (its number box stays editable)
            self._show_gains()
            return
        task = self.gain_task.value
        if task not in GAIN_TASKS:  # a bad value from a client
            self.gain_task.value = "gaze"
            return
        sliders = (self.k_slider, self.zeta_slider, self.w_slider)
        raw = tuple(s.value for s in sliders)
        known = self._gains.get(task)  # (once: the stream thread may replace the dict meanwhile)
        if event is not None and known is not None:
            # Only the slider the client moved: the other two as this task has them. Moved right
            # after a "Gains of" choice, before the sliders show that task, the other two still
            # held the previous task's values, which became this task's.
            raw = tuple(s.value if s is event.target else g for s, g in zip(sliders, known))
        gains = clamp_gains(raw, task)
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
        if self._thread.ident is not None:  # started (a Ctrl-C may come between build and start)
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
            for plot in self.plots:
                plot.add(s)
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
        self.home_button.disabled = self.script_button.disabled = s.target_m is None  # no marker to move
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
        if bool(self.show_shadows.value) != self._shadows_shown:  # bool: whatever a client sent
            self._shadows_shown = bool(self.show_shadows.value)
            self.server.scene.configure_default_lights(cast_shadow=self._shadows_shown)
        if s.build != self._shown_build:
            self._shown_build = s.build
            self._update_scene_objects(s)
            with self._gizmo_lock:  # a new build plays no script, and starts the target at its start:
                self._gizmo_follows_script = False  # the gizmo goes there (after a toggle that rebuilds
                # or Record it had stayed, and the next drag threw the target back), unless a drag is on
                # or one the loop has not applied yet was sent (during the build: it moves the target next)
                if s.target_m is not None and not self._dragging and s.target_commands == self._target_commands:
                    self.gizmo.position = tuple(s.target_m)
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
            with self._gizmo_lock:
                if self._gizmo_follows_script and not self._dragging:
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
            # One colour for all segments: viser 1.1.1's client draws per-vertex line colours washed
            # out (its tuple-coloured lines are the colour given).
            self.polygon.colors = np.array(color, np.uint8)
        show_f = self.show_forces.value and s.contact_forces_N is not None
        self.forces.visible = bool(show_f)
        if show_f:
            p = s.contact_points_m
            f = s.contact_forces_N
            loaded = np.linalg.norm(f, axis=1) > 1.0
            if loaded.any():
                pts = np.stack([p[loaded], p[loaded] + FORCE_ARROW_M_PER_N * f[loaded]], axis=1)
                self.forces.points = pts.astype(np.float32)  # one colour for all, set at creation
            else:
                self.forces.visible = False
        self.hand_gizmo.visible = s.hand_goal is not None and bool(s.toggles.get("hand"))
        if s.hand_goal is not None and not self._dragging_hand:
            self.hand_gizmo.position = tuple(s.hand_goal[:3, 3])
            self.hand_gizmo.wxyz = tuple(_rot_to_wxyz(s.hand_goal[:3, :3]))

    def _update_image(self, s: Snapshot) -> None:
        shown = (s.build, s.frame if s.has_camera and s.image is not None else None)
        if shown == self._last_frame:
            return
        self._last_frame = shown
        if not s.has_camera or s.image is None:  # (a new build's first frame is not taken yet)
            why = f"no camera in scenario '{s.scenario}'" if not s.has_camera else "waiting for the first frame"
            self.image.image = placeholder_image(why)
        else:
            self.image.image = camera_panel_image(s)
            self.updates["image"] += 1
        legend = camera_legend(s) if s.has_camera and s.image is not None else ""
        caption = camera_caption(legend) if s.has_camera else ""
        if caption != self._caption:  # what this scenario's overlay draws (written on a change only)
            self._caption = caption
            self.camera_caption.content = caption

    def _update_status(self, s: Snapshot) -> None:
        self.plots[0].handle.visible = s.toggles.get("gaze") is not None  # (hidden without the task)
        self.plots[1].handle.visible = s.toggles.get("hand") is not None
        for plot in self.plots:
            plot.draw()
        tasks = tuple(t for t in GAIN_TASKS if t in s.gains)  # the tasks this scenario has
        if tasks and tuple(self.gain_task.options) != tasks and s.status != "building":
            self.gain_task.options = tasks
            self._show_gains()
        self._recording = bool(s.recording)
        if s.toggles and s.status != "building":
            self._show_toggles(s.toggles)
        for slider in (self.k_slider, self.zeta_slider, self.w_slider):
            slider.disabled = self._recording
        self.record_button.label = "Stop recording" if s.recording else "Record"
        self.record_button.color = "red" if s.recording else None
        self.push_button.disabled = bool(s.recording) and s.pushes_left == 0
        self._update_alert(s)
        self._sanitize_gui()
        table = status_html(self._status_rows(s))
        if self.status_html.content != table:
            self.status_html.content = table
        if s.scenario and s.status != "building" and s.scenario != self._loop_scenario:
            # The loop switched (this tab's choice, another tab's, a replay): shown. Written on a
            # change only, as the checkboxes are: written from every snapshot, the old name raced
            # a choice on its way and undid it.
            self._loop_scenario = self._shown_scenario = s.scenario
            if self.scenario.value != s.scenario:
                self.scenario.value = s.scenario
        if s.failed_builds != self._failed_builds and s.status != "building":
            self._failed_builds = s.failed_builds
            if s.failed_scenario == self._shown_scenario != s.scenario:  # the choice shown did not
                self._show_scenario(s.scenario, s.gains, s.target_m, s.target_radius_m)  # build

    def _show_scenario(self, name: str, gains: dict, target_m, target_radius_m: float) -> None:
        """The dropdown, the gain sliders and the target gizmo for scenario ``name``: a user's
        choice (its config's), or the running one again after a choice failed to build (the
        loop's); ``target_m`` None: no target."""
        self._shown_scenario = name
        if self.scenario.value != name:
            self.scenario.value = name
        self._gains = dict(gains)
        self._show_gains()
        self.gizmo.visible = target_m is not None
        if target_m is not None:
            self.gizmo.position = tuple(target_m)
            self.target_sphere.radius = target_radius_m

    def _sanitize_gui(self) -> None:
        """Put back valid values where a client wrote garbage into a GUI element.

        viser stores (and shows every tab) a value a client sends even when it is not one of a
        dropdown's options or is NaN, and it runs no callback for a client it has not finished
        registering; the loop never sees such values (callbacks range-check everything), this
        only keeps what the tabs show valid."""
        for dropdown in (self.gain_task, self.push_dir, self.scenario):
            if dropdown.value not in dropdown.options:
                dropdown.value = dropdown.options[0] if dropdown is not self.scenario else self._shown_scenario
        v = self.push_force.value  # clamped into its range, as the gains are (garbage: the default)
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            self.push_force.value = 60.0
        elif not 0.0 <= v <= PUSH_MAX_N:
            self.push_force.value = min(max(float(v), 0.0), PUSH_MAX_N)
        task = self.gain_task.value
        shown = (self.k_slider.value, self.zeta_slider.value, self.w_slider.value)
        if task in self._gains and clamp_gains(shown, task) != tuple(shown):
            self._show_gains()

    def _update_alert(self, s: Snapshot) -> None:
        now = time.perf_counter()
        if s.status == "running" and s.rtf < SLOW_RTF:  # (a NaN rtf, no estimate yet, is not slow)
            self._slow_since = self._slow_since if self._slow_since is not None else now
            self._kept_up_since = None
        elif s.status == "running" and self._slow_since is not None and now - self._slow_since >= SLOW_ALERT_S:
            # Shown, it goes once the loop has kept up for SLOW_ALERT_S as well: with the real-time
            # factor hovering at SLOW_RTF it came and went every few seconds.
            self._kept_up_since = self._kept_up_since if self._kept_up_since is not None else now
            if now - self._kept_up_since >= SLOW_ALERT_S:
                self._slow_since = self._kept_up_since = None
        else:
            self._slow_since = self._kept_up_since = None
        notice = (s.notice, s.notice_count)
        if notice != self._notice:
            self._notice, self._notice_shown_s = notice, 0.0
        elif self._notice_on_screen:  # NOTICE_S counts the time it is shown, not hidden by alerts
            self._notice_shown_s += now - self._alert_t
        self._alert_t = now
        text = alert_text(s, 0.0 if self._slow_since is None else now - self._slow_since, self._notice_shown_s,
                          len(self.server.get_clients()))
        self._notice_on_screen = bool(s.notice) and text.endswith(f"⚠️ {s.notice}")
        if self.alert.content != text:
            self.alert.content = text

    @staticmethod
    def _active_constraints(s: Snapshot) -> str:
        return ", ".join(SHORT_LABELS[n] for n in ("fov", "occlusion", "self_collision") if s.toggles.get(n)) or "–"

    def _status_rows(self, s: Snapshot) -> list[tuple[str, str]]:
        """The status table's (label, value) rows: the same rows all through a scenario."""
        def f(x, fmt):
            return fmt.format(x) if x is not None and math.isfinite(x) else "–"

        gaze = s.gaze_state
        if s.gaze_error_px is not None:
            gaze += f" · {math.hypot(*s.gaze_error_px):.1f} px"
        state = s.status + (" · script playing" if s.script_playing else "")
        if s.fell and s.status in ("running", "paused"):  # (running: the robot lies on the floor)
            state = ("fell" + (f" at t = {s.fall_t:.2f} s" if s.fall_t is not None else "") + " · press Reset"
                     + (" · paused" if s.status == "paused" else ""))
        rows = [
            ("state", state),
            ("sim time", f"{s.t:.2f} s"),
            ("real-time factor", f(s.rtf if s.status == "running" else None, "{:.2f}")),  # (paused: none)
            ("deadline misses", f"{s.deadline_misses} (last 1 s: {s.misses_last_s}, slips: {s.slips})"),
            ("lag behind real time, p99", f(s.lag_ms_p99, "{:.1f} ms")),
            ("loop tick median / p99", f"{f(s.tick_ms_median, '{:.2f}')} / {f(s.tick_ms_p99, '{:.1f}')} ms"),
            ("controller tick (median)", f(s.controller_ms, "{:.2f} ms")),
            ("QP failures / visibility relaxed", f"{s.qp_failures} / {s.qp_relaxed_ticks} ticks"),
            ("balance margin", f(s.balance_margin_m * 1e3 if s.balance_margin_m is not None else None, "{:.0f} mm")),
            ("gaze", gaze),
            ("hand", s.hand_state + ("" if s.hand_error is None else
                                     # (in the plot's units)
                                     " · {:.1f} cm, {:.1f}°".format(s.hand_error[0] * 100, math.degrees(s.hand_error[1])))),
            ("active constraints", self._active_constraints(s)),
            ("image bound acting", "–" if s.bounds_px is None else
             ", ".join(SHORT_LABELS[n] for n in s.bounds_px.get("acting", ())) or "none"),
        ]
        if s.target_m is not None:  # (the scenarios with a target)
            rows.append(("target (sim)", "({:.2f}, {:.2f}, {:.2f}) m".format(*s.target_m)))
        if s.wall_pixels is not None or s.toggles.get("occlusion") is not None:  # (a wall: before its first
            # frame too) the occlusion's outcome in the image (the constraint holds the edge's sampled
            # points out; between them the wall can show: wall.edge_points)
            rows.append(("wall in the camera image", "–" if s.wall_pixels is None else f"{s.wall_pixels} px"))
        if s.status == "building":  # the numbers are the last build's, not the coming one's
            rows = [rows[0]] + [(k, "–") for k, _ in rows[1:]]
        return rows
