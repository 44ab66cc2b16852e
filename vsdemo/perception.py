"""Vision in the loop: when a camera frame is due, render it, detect the target, and keep a
feature estimate between frames.

Frame schedule: a frame is taken at the first control tick at or after each multiple of
1 / rate_hz (lock-step with sim time, so headless runs are deterministic); it is rendered from
the simulator's state at the start of that tick and used in the same tick (latency: 0 to one
control period). Between frames the image point is PREDICTED with the camera's own motion
(``vision.hold: predict``): x, y, Z are integrated with eq. 7 and 19 using the camera twist
from the controller's model (encoders + base estimate), never from ground truth; ``zoh`` holds
the last measurement instead. A frame without a detection flags the feature lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import PinholeCamera
from .features import point_feature_rates
from .render import CameraImage
from .vision import ColorBlobDetector, TargetMeasurement


@dataclass
class PointEstimate:
    """The controller's current belief of one image point: normalized x, y and depth Z [m]."""

    x: float = math.nan
    y: float = math.nan
    Z: float = math.nan
    visible: bool = False
    t_measured: float = -math.inf

    def correct(self, m: TargetMeasurement, t: float) -> None:
        self.visible = bool(m.detected and np.isfinite(m.Z_m) and m.Z_m > 0)
        if self.visible:
            self.x, self.y, self.Z = float(m.x), float(m.y), float(m.Z_m)
            self.t_measured = t

    def predict(self, v_camera: np.ndarray, dt: float) -> None:
        """One Euler step of a static point's image motion under camera twist v_camera (LOCAL)."""
        if not self.visible:
            return
        xdot, ydot, Zdot = point_feature_rates(self.x, self.y, self.Z, v_camera)
        self.x += xdot * dt
        self.y += ydot * dt
        self.Z = max(self.Z + Zdot * dt, 1e-3)


class Perception:
    """Camera schedule + target detection + pixel noise (seeded) for one camera."""

    def __init__(self, camera: PinholeCamera, rate_hz: float, dt: float, detector: ColorBlobDetector,
                 noise_std_px: float, hold: str, seed: int):
        self.camera = camera
        self.rate_hz = rate_hz
        self.dt = dt
        self.detector = detector
        self.noise_std_px = noise_std_px
        self.hold = hold
        self.rng = np.random.default_rng(seed)
        self.frames = 0
        self.lost_frames = 0
        self.target = PointEstimate()
        self.last_image: CameraImage | None = None
        self.last_measurement: TargetMeasurement | None = None

    def frame_due(self, tick: int) -> bool:
        """True at the first tick at or after each frame time k / rate_hz."""
        next_frame_t = self.frames / self.rate_hz
        return tick * self.dt >= next_frame_t - 1e-9

    def process(self, image: CameraImage, t: float) -> TargetMeasurement:
        """Detect the target in a new frame, add pixel noise, update the estimate."""
        self.frames += 1
        m = self.detector.detect(image.rgb, image.depth_m)
        if m.detected and self.noise_std_px > 0:
            du, dv = self.rng.normal(0.0, self.noise_std_px, size=2)
            m.u_px += du
            m.v_px += dv
            m.x, m.y = (float(c) for c in self.camera.pixel_to_normalized(m.u_px, m.v_px))
        if not m.detected:
            self.lost_frames += 1
        self.target.correct(m, t)
        self.last_image, self.last_measurement = image, m
        return m

    def between_frames(self, v_camera: np.ndarray) -> None:
        if self.hold == "predict":
            self.target.predict(v_camera, self.dt)
