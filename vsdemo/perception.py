"""Vision in the loop: when a camera frame is due, render it, detect the target, and keep a
feature estimate between frames.

Frame schedule: a frame is taken at the first control tick at or after each multiple of
1 / rate_hz (lock-step with sim time, so headless runs are deterministic); it is rendered from
the simulator's state at the start of that tick and used in the same tick (latency: 0 to one
control period; the lockstep pipeline, ``camera.pipeline``, uses it one frame later, its points
predicted on to the present with the camera twists since). Between frames the image point is
PREDICTED with the camera's own motion (``vision.hold: predict``): x, y, Z are integrated with
eq. 7 and 19 using the camera twist from the controller's model (encoders + base estimate),
never from ground truth; ``zoh`` holds the last measurement instead. A frame without a detection flags the feature lost.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .features import point_feature_rates
from .marker import MarkerPose, MarkerPoseEstimator
from .vision import ColorBlobDetector, TargetMeasurement, to_hsv


MAX_PREDICTED_XY = 100.0  # normalized image coordinates (89.4° off the optical axis): no longer a view
MIN_PREDICTED_Z_M = 0.01  # a point predicted closer than this to the camera is no longer a view either


@dataclass
class PointEstimate:
    """The controller's belief of one image point: normalized x, y and depth Z [m].

    ``visible``: seen in the last frame; when it is not, the point is still predicted, as
    between frames, and :meth:`recent` says whether it was seen lately. (A blob cut by the image
    border still corrects: its centre is biased inward by a fraction of its radius, while a
    prediction alone drifts within a second.)
    """

    x: float = math.nan
    y: float = math.nan
    Z: float = math.nan
    visible: bool = False
    t_measured: float = -math.inf

    def correct(self, m: TargetMeasurement, t: float) -> None:
        self.visible = bool(m.detected and math.isfinite(m.x) and math.isfinite(m.y)
                            and math.isfinite(m.Z_m) and m.Z_m > 0)
        if self.visible:
            self.x, self.y, self.Z = float(m.x), float(m.y), float(m.Z_m)
            self.t_measured = t

    def recent(self, t: float, horizon_s: float) -> bool:
        return t - self.t_measured <= horizon_s

    def predict(self, v_camera: np.ndarray, dt: float) -> None:
        """One Euler step of a static point's image motion under camera twist v_camera (LOCAL).

        A point long out of sight may be predicted off toward infinity (the camera turning away)
        or onto the camera (a depth going to zero, where eq. 17's 1/Z explodes): beyond
        MAX_PREDICTED_XY, or closer than MIN_PREDICTED_Z_M, it becomes unknown (NaN) until it is
        seen again, which the tasks take for no feature (the prediction overflowed there, then
        raised on the infinite point and stopped the loop)."""
        if not (math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.Z)):
            return
        xdot, ydot, Zdot = point_feature_rates(self.x, self.y, self.Z, v_camera)
        self.x += xdot * dt
        self.y += ydot * dt
        self.Z += Zdot * dt
        if not (abs(self.x) < MAX_PREDICTED_XY and abs(self.y) < MAX_PREDICTED_XY and self.Z >= MIN_PREDICTED_Z_M):
            self.x = self.y = self.Z = math.nan


class LinkPoseEstimate:
    """The controller's belief of a link's world pose ᵂT_p from its marker (eye-to-hand).

    At a frame: ᵂT_p = ᵂT_c · ᶜT_p with ᶜT_p from solvePnP and ᵂT_c the camera pose of the
    controller's model (encoders + base estimate; the head chain). Between frames (hold
    ``predict``) the link's motion since the frame is taken from the model:
    ᵂT_p(t) = ᵂT_p(frame) · ᵂT_p,model(frame)⁻¹ · ᵂT_p,model(t).
    Outliers: a 4-point PnP occasionally returns a pose far from the prediction (a dot partly
    hidden by the hand biases its centre); a measurement more than ``gate_m`` / ``gate_rad``
    from the prediction is rejected, unless ``reacquire_after`` four-dot frames in a row disagree
    (then the prediction, not the camera, is taken to be wrong). A pose from three dots (one
    hidden) has the prediction as its only check: outside the gate it is always rejected, and it
    does not count toward re-acquiring.
    """

    def __init__(self, hold: str, gate_m: float = 0.03, gate_rad: float = 0.15, reacquire_after: int = 3):
        self.hold = hold
        self.gate_m, self.gate_rad, self.reacquire_after = gate_m, gate_rad, reacquire_after
        self.visible = False       # seen (and accepted) in the last frame
        self.t_measured = -math.inf  # time of the last accepted measurement [s]
        self.rejected = 0          # outliers rejected so far
        self._disagreeing = 0      # consecutive rejections
        self.T_world_link: pin.SE3 | None = None
        self._T_world_link_model_at_frame: pin.SE3 | None = None

    def correct(self, pose: MarkerPose, T_world_camera_model: pin.SE3, T_world_link_model: pin.SE3,
                t: float) -> None:
        """A frame taken at time ``t``: its marker pose, accepted unless an outlier."""
        self.visible = pose.detected
        if not pose.detected:
            return
        measured = T_world_camera_model * pose.T_camera_link
        predicted = self.current(T_world_link_model)
        # (a three-dot pose is checked by the prediction only: never taken against it)
        if predicted is not None and (self._disagreeing < self.reacquire_after or pose.three_dots):
            delta = predicted.actInv(measured)
            if np.linalg.norm(delta.translation) > self.gate_m or np.linalg.norm(pin.log3(delta.rotation)) > self.gate_rad:
                self._disagreeing += not pose.three_dots  # (only four-dot poses vote to re-acquire)
                self.rejected += 1
                self.visible = False
                return
        self._disagreeing = 0
        self.T_world_link, self.t_measured = measured, t
        # A COPY: the model's placement is a view of pinocchio's data, updated in place each tick.
        self._T_world_link_model_at_frame = pin.SE3(T_world_link_model)

    def recent(self, t: float, horizon_s: float) -> bool:
        """Measured within ``horizon_s`` before ``t`` (the pose :meth:`current` predicts on)."""
        return t - self.t_measured <= horizon_s

    def current(self, T_world_link_model: pin.SE3) -> pin.SE3 | None:
        if self.T_world_link is None:
            return None
        if self.hold == "zoh":
            return self.T_world_link
        return self.T_world_link * (self._T_world_link_model_at_frame.actInv(T_world_link_model))


def frame_due(tick: int, dt: float, frames_so_far: int, rate_hz: float) -> bool:
    """The camera's schedule: True at the first control tick at or after frame time k / rate_hz,
    k the number of frames taken so far."""
    return tick * dt >= frames_so_far / rate_hz - 1e-9


class Perception:
    """Camera schedule + detection of named spheres (target, landmark) and of a link marker,
    with seeded pixel noise, and the features' estimates between frames."""

    def __init__(self, camera: PinholeCamera, rate_hz: float, dt: float, detectors: dict[str, ColorBlobDetector],
                 noise_std_px: float, hold: str, seed: int, marker: MarkerPoseEstimator | None = None):
        self.camera = camera
        self.rate_hz = rate_hz
        self.dt = dt
        self.detectors = detectors
        self.noise_std_px = noise_std_px
        self.hold = hold
        self.rng = np.random.default_rng(seed)
        self.frames = 0
        self.points = {name: PointEstimate() for name in detectors}
        self.lost_frames = {name: 0 for name in detectors}
        self.measurements: dict[str, TargetMeasurement] = {}
        self.marker = marker
        self.link_pose = LinkPoseEstimate(hold)
        self.marker_lost_frames = 0
        self.last_marker_pose: MarkerPose | None = None

    @property
    def target(self) -> PointEstimate:
        return self.points["target"]

    def frame_due(self, tick: int) -> bool:
        """True at the first tick at or after each frame time k / rate_hz."""
        return frame_due(tick, self.dt, self.frames, self.rate_hz)

    def process(self, rgb: np.ndarray, depth_m: np.ndarray | None, t: float,
                T_world_camera_model: pin.SE3 | None = None, T_world_link_model: pin.SE3 | None = None,
                twists_since: Sequence[np.ndarray] = ()) -> None:
        """A new frame, taken at time ``t``: detect every sphere and the marker (with seeded pixel
        noise). The points it sees are set to their measurements; the others keep their
        prediction, which :meth:`between_frames` has already brought to this tick.

        Only the pixels and the depth image come in (an RGB-D camera's output): the rendered
        frame's true pose and segmentation stay with the loop, for the metrics.

        ``twists_since``: the camera twists of the ticks after the frame's, up to this one (the
        lockstep pipeline's frame is one frame old): the points this frame sees are predicted on
        with them, to the present."""
        self.frames += 1
        hsv = to_hsv(rgb)  # one conversion for every colour looked for
        for name, detector in self.detectors.items():
            m = detector.detect(rgb, depth_m, hsv)
            if m.detected and self.noise_std_px > 0:
                du, dv = self.rng.normal(0.0, self.noise_std_px, size=2)
                m.u_px += du
                m.v_px += dv
                m.x, m.y = (float(c) for c in self.camera.pixel_to_normalized(m.u_px, m.v_px))
            if not m.detected:
                self.lost_frames[name] += 1
            point = self.points[name]
            point.correct(m, t)
            if point.visible and self.hold == "predict":
                for v_camera in twists_since:
                    point.predict(v_camera, self.dt)
            self.measurements[name] = m
        if self.marker is not None:
            noise = self.rng.normal(0.0, self.noise_std_px, size=(len(self.marker.detectors), 2))
            predicted = self.link_pose.current(T_world_link_model) if T_world_link_model is not None else None
            pose = self.marker.estimate(rgb, noise_px=noise if self.noise_std_px > 0 else None, hsv=hsv,
                                        T_camera_link_predicted=(T_world_camera_model.actInv(predicted)
                                                                 if predicted is not None else None))
            if not pose.detected:
                self.marker_lost_frames += 1
            self.link_pose.correct(pose, T_world_camera_model, T_world_link_model, t)
            self.last_marker_pose = pose

    def between_frames(self, v_camera: np.ndarray) -> None:
        """Every point one control period on, under the camera twist of this tick (LOCAL): called
        every tick, before a frame's correction."""
        if self.hold == "predict":
            for point in self.points.values():
                point.predict(v_camera, self.dt)
