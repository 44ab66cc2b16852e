"""The closed loop of one run: sensors -> controller -> command -> physics, once per control period.

This is the only place that joins the simulator and the controller. What crosses from the
simulator to the controller is a :class:`vsdemo.sim.SimState` (encoders, base estimate, force
sensors); the ground truth the loop also reads (true CoM, contacts with the ground, sole
positions) goes to :class:`vsdemo.balance.BalanceMonitor` for metrics and fall detection only.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pinocchio as pin

from .balance import BalanceMonitor
from .camera import PinholeCamera
from .config import ConfigError, RunConfig
from .constraints.image_bounds import FieldOfView, OcclusionAvoidance
from .controller import Command, WholeBodyController
from .marker import MarkerPoseEstimator
from .perception import Perception, PointEstimate, frame_due
from .render import CameraImage
from .robot import Robot, load_robot
from .sim import Simulation, SimState
from .targets import Move, TargetScript
from .tasks.ibvs import ImagePointTask
from .tasks.pbvs import PoseTask
from .vision import MARKER_HSV_RANGES, MARKER_RGB, ColorBlobDetector

WALL_RGBA = (0.85, 0.82, 0.75, 1.0)
FOV_HOLD_LOST_S = 1.0  # how long a lost feature stays constrained (predicted) [s]
# How long the hand's pose is predicted on from its last measurement (the model's motion since;
# its age by the frame's time) when frames miss the marker, before the PBVS task fades out: an
# arm stretched toward a goal out of reach loses its marker for single frames, and fading the
# task out and in at each one made the hand and the gaze on it oscillate.
HAND_HOLD_LOST_S = 0.15
# Where a hidden target goes: under the floor, out of every view.
HIDDEN_TARGET_POSITION_M = (0.0, 0.0, -5.0)


def _point_in_camera(T_world_camera: pin.SE3, T_world_point: pin.SE3 | None) -> PointEstimate:
    """The image point (eq. 16) of a frame origin, as a feature estimate (lost when None)."""
    if T_world_point is None:
        return PointEstimate()
    X, Y, Z = T_world_camera.actInv(T_world_point.translation)
    if Z <= 0:
        return PointEstimate()
    return PointEstimate(X / Z, Y / Z, Z, visible=True)


def fov_features(cfg: RunConfig) -> list[str]:
    """The features the field of view keeps in the image, in row order."""
    return [n for n, on in (("target", cfg.target.enabled), ("landmark", cfg.landmark.enabled)) if on]


def hand_goal_pose(position_m, rpy_rad) -> pin.SE3:
    """The PBVS goal frame d of a config goal (hand.goals: position, roll-pitch-yaw)."""
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy_rad), np.array(position_m, dtype=float))


def check_against_robot(cfg: RunConfig, robot: Robot) -> None:
    """The config's fields that name a part of the robot: ConfigError (one line) for a part it
    lacks. Checked whether or not their section is on: a saved config must not carry a name that
    fails only once its section is switched on (e.g. by the UI's box)."""
    if cfg.model_error.joint not in robot.joint_names:
        raise ConfigError(f"model_error.joint: unknown joint {cfg.model_error.joint!r}")
    for i, j in enumerate(cfg.initial_posture):
        if j.joint not in robot.joint_names:
            raise ConfigError(f"initial_posture[{i}].joint: unknown joint {j.joint!r}")
    if cfg.hand.hand not in robot.hand_frame_ids:
        raise ConfigError(f"hand.hand: robot {robot.cfg.name} has no hand {cfg.hand.hand!r}")
    if cfg.camera.enabled and cfg.hand.pose_source == "vision" and cfg.hand.hand not in robot.cfg.markers:
        raise ConfigError(f"hand.hand: robot {robot.cfg.name} has no marker {cfg.hand.hand!r}")


class ClosedLoop:
    """Simulator + perception + controller + command interface for one run of a config."""

    def __init__(self, cfg: RunConfig, robot: Robot | None = None):
        self.cfg = cfg
        self.robot = robot or load_robot(cfg.robot)
        check_against_robot(cfg, self.robot)
        self.q0 = self.robot.neutral_half_sitting({j.joint: j.angle_rad for j in cfg.initial_posture})
        # Paper IV-B: a joint offset in the controller's model only (an encoder/calibration error).
        self.model_offset = np.zeros(self.robot.n_joints)
        if cfg.model_error.enabled:
            self.model_offset[self.robot.joint_names.index(cfg.model_error.joint)] = cfg.model_error.offset_rad
        q0_model = self.q0.copy()
        q0_model[7:] += self.model_offset
        self.sim = Simulation(self.robot, cfg, self.q0)
        self.controller = WholeBodyController(self.robot, cfg.controller, cfg.sim.dt_control_s, q0_model)
        self.monitor = BalanceMonitor(self.sim, cfg)
        self.dt = cfg.sim.dt_control_s
        self.tick = 0
        # Position mode: the integrated joint references (the QP runs on them, as mc_rtc does),
        # in the controller's model coordinates.
        self.q_ref = q0_model[7:].copy()
        self.v_ref = np.zeros(self.robot.n_joints)
        self.last_state: SimState | None = None
        self.last_command: Command | None = None
        self.wall_time_s = 0.0
        self.camera_frame_this_tick = False
        self.camera_image_age_s = math.nan  # age of the image processed this tick (the latency)
        # The last frame processed, with the true pose and segmentation it was rendered with, and
        # the target's true world position then (lockstep: a frame earlier than now): for the
        # metrics and the display; the perception gets its pixels and depth only.
        self.camera_image: CameraImage | None = None
        self.camera_image_target_m: np.ndarray | None = None
        self._build_vision()
        self.renderer = None
        if self.perception is not None and cfg.camera.pipeline == "lockstep":
            self._start_renderer()

    def _build_vision(self) -> None:
        cfg, robot = self.cfg, self.robot
        self.camera: PinholeCamera | None = None
        self.perception: Perception | None = None
        self.target_script: TargetScript | None = None
        self.gaze: ImagePointTask | None = None
        if cfg.target.enabled:
            t = cfg.target
            self.target_script = TargetScript(t.start_m, [Move(m.t_s, m.position_m, m.duration_s) for m in t.moves])
            self.sim.add_target(t.radius_m, t.start_m)
        if cfg.camera.enabled:
            c = cfg.camera
            self.camera = PinholeCamera.from_horizontal_fov(
                c.width_px, c.height_px, robot.cfg.camera_horizontal_fov_rad,
                robot.cfg.camera_near_m, robot.cfg.camera_far_m,
            )
            detectors = {}
            if cfg.target.enabled:
                detectors["target"] = ColorBlobDetector(self.camera, cfg.target.radius_m)
            if cfg.landmark.enabled:
                detectors["landmark"] = ColorBlobDetector(
                    self.camera, cfg.landmark.radius_m, *MARKER_HSV_RANGES[cfg.landmark.color]
                )
            marker = None
            if cfg.hand.enabled and cfg.hand.pose_source == "vision":
                marker = MarkerPoseEstimator(self.camera, robot.cfg.markers[cfg.hand.hand])
            self.perception = Perception(
                self.camera, c.rate_hz, self.dt, detectors, cfg.vision.pixel_noise_std_px, cfg.vision.hold,
                cfg.seed, marker,
            )
        self.hand: PoseTask | None = None
        if cfg.hand.enabled:
            h = cfg.hand
            self.hand_frame_id = robot.hand_frame_ids[h.hand]
            self.hand_goals = [(g.t_s, hand_goal_pose(g.position_m, g.rpy_rad)) for g in h.goals]
            # Until the first goal's time the hand holds where it starts: the first goal applied
            # from t = 0 yanked the arm at the first ticks (self_collision: q̈ up to 228 rad/s²,
            # 4.7 mm of foot slip in 15 ms). Where it starts is the model's pose; with the pose
            # from vision, the first measured one replaces it (with a modelling error the two
            # differ by the error, and holding the model's pose moved the real hand by it).
            self.hand_hold = self.controller.state.placement(self.hand_frame_id).copy()
            self._hold_until_seen = h.pose_source == "vision"
            self.hand = PoseTask(
                "hand", self.hand_frame_id, h.kp, h.kd, h.weight, self.controller.qdd_cols,
                robot.nv, h.use_Le_dot, h.fade_s, self.dt, h.max_pull_m_s2, h.max_pull_rad_s2,
            )
            self.controller.add_task(self.hand)
        self._build_visibility()
        if cfg.gaze.enabled:
            g = cfg.gaze
            u, v = g.desired_px if g.desired_px is not None else (self.camera.cx, self.camera.cy)
            desired = tuple(float(c) for c in self.camera.pixel_to_normalized(u, v))
            on_hand = self.hand is not None and cfg.hand.gaze_on_hand  # eye-to-hand: the point moves with the arm
            self.gaze = ImagePointTask(
                "gaze", robot.camera_frame_id, g.kp, g.kd, g.weight, self.controller.qdd_cols,
                robot.nv, desired, g.use_Le_dot, g.fade_s, self.dt,
                point_frame_id=self.hand_frame_id if on_hand else None,
            )
            self.controller.add_task(self.gaze)

    def _build_visibility(self) -> None:
        """Scene objects of the visibility constraints, and the constraints (Sec. III)."""
        cfg, robot = self.cfg, self.robot
        self.landmark_body = self.wall_body = None
        if cfg.landmark.enabled:
            lm = cfg.landmark
            self.landmark_body = self.sim.add_sphere(lm.radius_m, lm.position_m, (*MARKER_RGB[lm.color], 1.0))
        self.wall_points_world = np.zeros((0, 3))
        if cfg.wall.enabled:
            w = cfg.wall
            self.wall_body = self.sim.add_box(w.center_m, w.half_extents_m, WALL_RGBA)
            s = np.linspace(0.0, 1.0, w.edge_points)[:, None]
            self.wall_points_world = (1 - s) * np.asarray(w.edge_start_m) + s * np.asarray(w.edge_end_m)
        self.fov_features = fov_features(cfg)
        self.fov: FieldOfView | None = None
        self.occlusion: OcclusionAvoidance | None = None
        qdd = self.controller.qdd_cols
        if cfg.fov.enabled:
            b = cfg.fov
            self.fov = FieldOfView(self.camera, robot.camera_frame_id, qdd, len(self.fov_features), self.dt,
                                   b.safety_px, b.interactive_px, b.xi, b.xi_off, b.use_Le_dot)
            self.controller.add_constraint(self.fov, slack_weight=b.slack_weight, hard=b.hard)
        if cfg.occlusion.enabled:
            b = cfg.occlusion
            self.occlusion = OcclusionAvoidance(self.camera, robot.camera_frame_id, qdd, self.wall_points_world,
                                                self.dt, b.safety_px, b.interactive_px, b.xi, b.xi_off, b.use_Le_dot)
            self.controller.add_constraint(self.occlusion, slack_weight=b.slack_weight, hard=b.hard)

    def slack(self, constraint) -> np.ndarray:
        """The slack the last valid QP solution used on a constraint's rows (eq. 15)."""
        x = self.controller.last_x
        if x is None or constraint.slack_cols is None:
            return np.zeros(0)
        return x[constraint.slack_cols]

    @property
    def t(self) -> float:
        return self.tick * self.dt

    # ------------------------------------------------------------------ ground truth (metrics)

    def true_camera_placement(self) -> pin.SE3:
        return self.sim.frame_placement(self.robot.cfg.camera_frame)

    def target_hidden(self, t: float) -> bool:
        return any(t0 <= t < t1 for t0, t1 in self.cfg.target.hidden_intervals_s)

    @property
    def gaze_on_wrist(self) -> bool:
        """The gaze servoes the wrist's image point (eye-to-hand), not the target."""
        return self.gaze is not None and self.gaze.point_frame_id is not None

    def hand_goal(self, t: float) -> pin.SE3:
        """The goal frame d of the hand task at time t: the last goal whose t_s has passed (before
        a scenario's first goal, the hold pose: where the hand starts)."""
        goal = self.hand_hold
        for t_s, T in self.hand_goals:
            if t >= t_s:
                goal = T
        return goal

    def true_hand_placement(self) -> pin.SE3:
        return self.sim.frame_placement(self.robot.cfg.hands[self.cfg.hand.hand])

    def wall_pixels_in_frame(self) -> int:
        """The wall's pixels in the frame held (its segmentation: metrics and display only)."""
        return int(np.count_nonzero(self.camera_image.segmentation == self.wall_body))

    def true_target_in_camera(self) -> np.ndarray:
        """The target centre in the true camera frame [m] (ground truth, metrics only)."""
        return self.true_camera_placement().actInv(self.sim.target_position())

    # ------------------------------------------------------------------ one tick

    def _move_target(self) -> None:
        if self.target_script is None:
            return
        p = self.target_script.position(self.t)
        if self.target_hidden(self.t):
            p = HIDDEN_TARGET_POSITION_M
        self.sim.move_target(p)

    def _start_renderer(self) -> None:
        """Lock-step pipeline: a second process renders frame k while the loop runs on."""
        from .render_process import (RenderProcess, joint_ids_by_name, render_joint_names,
                                     scene_from_closed_loop)

        names = render_joint_names(self.sim.client, self.sim.body)
        self._render_joint_ids = joint_ids_by_name(self.sim.client, self.sim.body, names)
        self.renderer = RenderProcess(scene_from_closed_loop(self), names, max_in_flight=2)
        self._frames_submitted = 0
        self._pending = None  # (frame, t, T_world_camera_model, T_world_hand_model, true target position)
        self._twists_since: list[np.ndarray] = []

    def _take_frame(self, T_world_camera_model, T_world_hand_model) -> None:
        """A camera frame is due: render it now (serial) or submit it and use the previous one
        (lockstep), so that the perception always gets (image, time, model poses of that time)."""
        p = self.perception
        if self.renderer is None:
            image = self.sim.render(self.camera, self.true_camera_placement(), self.cfg.camera.shadows)
            p.process(image.rgb, image.depth_m, self.t, T_world_camera_model, T_world_hand_model)
            self.camera_image, self.camera_image_target_m = image, self._true_target_position()
            self.camera_frame_this_tick, self.camera_image_age_s = True, 0.0
            return
        from .render_process import read_render_state

        q, base = read_render_state(self.sim.client, self.sim.body, self._render_joint_ids)
        k, target = self._frames_submitted, self._true_target_position()
        self.renderer.submit(k, q, base, {"target": target} if target is not None else None,
                             self.true_camera_placement().homogeneous)
        self._frames_submitted += 1
        previous, self._pending = self._pending, (k, self.t, pin.SE3(T_world_camera_model),
                                                  pin.SE3(T_world_hand_model) if T_world_hand_model is not None else None,
                                                  target)
        if previous is not None:
            frame, t, T_cam, T_hand, target_then = previous
            image = self.renderer.result(frame)
            p.process(image.rgb, image.depth_m, t, T_cam, T_hand, twists_since=self._twists_since)
            self.camera_image, self.camera_image_target_m = image, target_then
            self.camera_frame_this_tick, self.camera_image_age_s = True, self.t - t
        self._twists_since = []  # the twists after the frame just submitted

    def _true_target_position(self) -> np.ndarray | None:
        return self.sim.target_position() if self.cfg.target.enabled else None

    def _frame_due(self) -> bool:
        if self.renderer is None:
            return self.perception.frame_due(self.tick)
        return frame_due(self.tick, self.dt, self._frames_submitted, self.cfg.camera.rate_hz)

    def _see(self) -> None:
        """Camera frame if due (rendered from the true state), else predict the features.
        Everything the controller gets here comes from the image and its own model."""
        s = self.controller.state  # already updated for this tick
        T_world_camera_model = s.placement(self.robot.camera_frame_id)
        T_world_hand_model = s.placement(self.hand_frame_id) if self.hand is not None else None
        self.camera_frame_this_tick, self.camera_image_age_s = False, math.nan
        if self.perception is not None:
            # Every point is predicted to this tick, frame or not; a frame then corrects the
            # points it sees, and the ones it misses keep their prediction.
            v_camera = s.twist(self.robot.camera_frame_id)  # LOCAL, cached for the tick
            self.perception.between_frames(v_camera)
            if self.renderer is not None:
                self._twists_since.append(v_camera)
            if self._frame_due():
                self._take_frame(T_world_camera_model, T_world_hand_model)
        hand_pose = None
        if self.hand is not None:
            if self.cfg.hand.pose_source == "model":  # open loop: the model's forward kinematics
                hand_pose = T_world_hand_model
            elif self.perception.link_pose.recent(self.t, HAND_HOLD_LOST_S):
                hand_pose = self.perception.link_pose.current(T_world_hand_model)
                if self._hold_until_seen:  # the hold pose: where the hand is first seen
                    self.hand_hold, self._hold_until_seen = hand_pose.copy(), False
            goal = self.hand_goal(self.t)
            self.hand.set_relative_pose(goal.actInv(hand_pose) if hand_pose is not None else None)
        if self.fov is not None:
            # A feature lost near the border is still predicted and kept in for a while: losing
            # it is what the bound prevents, not a reason to let go.
            points = [self.perception.points[name] for name in self.fov_features]
            valid = np.array([p.recent(self.t, FOV_HOLD_LOST_S) for p in points])
            self.fov.set_points(*(np.array([getattr(p, a) for p in points]) for a in ("x", "y", "Z")), valid)
        if self.gaze is not None:
            if self.gaze_on_wrist:
                self.gaze.set_feature(_point_in_camera(T_world_camera_model, hand_pose))
            else:
                self.gaze.set_feature(self.perception.target)

    def step(self) -> None:
        t_wall = time.perf_counter()
        cfg = self.cfg
        if cfg.push.enabled and self.tick == round(cfg.push.time_s / self.dt):
            self.sim.push(np.array(cfg.push.force_N), cfg.push.duration_s)
        self._move_target()
        state = self.sim.read_state()
        state.t = self.t
        q, v = state.q.copy(), state.v
        if cfg.sim.command == "position":  # the joints' state is the references the servos track
            v = v.copy()
            q[7:], v[6:] = self.q_ref, self.v_ref
        else:
            q[7:] += self.model_offset
        self.controller.update_model(q, v, self.t)
        self._see()
        command = self.controller.solve()
        if cfg.sim.command == "torque":
            self.sim.apply_torques(command.tau_Nm)
        else:
            self._integrate_references(command.qdd[6:])
            self.sim.apply_joint_references(self.q_ref - self.model_offset, self.v_ref)
        self.sim.step()
        self.tick += 1
        self.monitor.update(state)
        self.last_state, self.last_command = state, command
        self.wall_time_s += time.perf_counter() - t_wall

    def _integrate_references(self, qdd_joints: np.ndarray) -> None:
        """Position mode: the joint references integrated from the QP's q̈ (model coordinates), held
        inside the TRUE joint limits (the model's shifted by the model error). A reference held at
        a limit has its velocity stopped too: the controller takes q̇ from the references, and its
        dampers know only the model's limits (0.5 rad off on the erroneous joint), so it would see
        that joint still moving (0.6 rad/s) while it is held."""
        lower, upper = self.robot.q_lower + self.model_offset, self.robot.q_upper + self.model_offset
        v = self.v_ref + qdd_joints * self.dt
        q = self.q_ref + v * self.dt
        self.q_ref = np.clip(q, lower, upper)
        v[self.q_ref != q] = 0.0
        self.v_ref = v

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
        self.sim.close()
