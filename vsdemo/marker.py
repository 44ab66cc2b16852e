"""Pose of a link from the image of its coloured marker dots (cv2.solvePnP), eye-to-hand.

Each dot is a small sphere of a distinct colour at a known position in the marker's parent link
frame (robot config ``markers``), so correspondences come from colour. The dot centres are
detected with :class:`vsdemo.vision.ColorBlobDetector` (sphere-centre projection, not the raw
blob centroid), then ``cv2.solvePnP`` (SQPnP, refined by Levenberg-Marquardt) gives the link's
pose in the camera frame. A reprojection error above the limit means no measurement (the
caller flags the pose lost).

A pose needs four dots or more (those found: PnP on them). With three found (one hidden, the
wrist turned so that it covers it, common on an arm stretched toward a goal out of reach) and a
predicted pose, the three still give one: three points have up to four exact poses
(``cv2.solveP3P``), and the one nearest the prediction is taken, flagged ``three_dots``. It fits
its points exactly, so the prediction is its only check (the caller's gate). Fewer dots, or three
without a prediction: no measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .config import MarkerConfig
from .vision import MARKER_HSV_RANGES, ColorBlobDetector, to_hsv


@dataclass
class MarkerPose:
    detected: bool
    T_camera_link: pin.SE3 | None = None
    reprojection_error_px: float = float("nan")
    dots_px: np.ndarray | None = None  # (n, 2) detected dot centres, NaN where missing
    three_dots: bool = False  # from three dots (one hidden), the P3P solution nearest the prediction
    # (reprojection_error_px NaN: three points fit exactly)


# P3P's solutions are compared with the prediction by translation + this × rotation angle: the
# ratio of the perception's outlier gate (3 cm against 0.15 rad, perception.LinkPoseEstimate).
P3P_M_PER_RAD = 0.2


class MarkerPoseEstimator:
    def __init__(self, camera: PinholeCamera, marker: MarkerConfig, max_reprojection_error_px: float = 2.0):
        self.camera = camera
        self.points_link = np.array([d.position_m for d in marker.dots], dtype=float)
        self.detectors = [
            ColorBlobDetector(camera, marker.dot_radius_m, *MARKER_HSV_RANGES[d.color], min_pixels=3)
            for d in marker.dots
        ]
        self.max_reprojection_error_px = max_reprojection_error_px
        self._K = camera.K
        self._no_distortion = np.zeros(5)

    def estimate(self, rgb: np.ndarray, depth_m: np.ndarray | None = None,
                 noise_px: np.ndarray | None = None, hsv: np.ndarray | None = None,
                 T_camera_link_predicted: pin.SE3 | None = None) -> MarkerPose:
        """Detect every dot, then solve PnP. ``noise_px`` (n, 2) is added to the dot centres;
        ``hsv``: ``to_hsv(rgb)`` if the caller has it (one conversion for every dot's colour);
        ``T_camera_link_predicted``: where the link is expected, to measure it from three dots."""
        dots = np.full((len(self.detectors), 2), np.nan)
        hsv = to_hsv(rgb) if hsv is None else hsv
        for i, detector in enumerate(self.detectors):
            m = detector.detect(rgb, depth_m, hsv)
            if m.detected and not m.touches_border:
                dots[i] = (m.u_px, m.v_px)
        if noise_px is not None:
            dots = dots + noise_px
        found = np.all(np.isfinite(dots), axis=1)
        n_found = int(found.sum())
        if n_found == 3 and T_camera_link_predicted is not None:
            return self._three_dots(dots, found, T_camera_link_predicted)
        if n_found < 4:
            return MarkerPose(False, dots_px=dots)
        points, seen = self.points_link[found], dots[found]
        ok, rvec, tvec = cv2.solvePnP(points, seen, self._K, self._no_distortion, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return MarkerPose(False, dots_px=dots)
        rvec, tvec = cv2.solvePnPRefineLM(points, seen, self._K, self._no_distortion, rvec, tvec)
        reprojected, _ = cv2.projectPoints(points, rvec, tvec, self._K, self._no_distortion)
        error = float(np.max(np.linalg.norm(reprojected[:, 0, :] - seen, axis=1)))
        if error > self.max_reprojection_error_px or tvec[2, 0] <= 0:
            return MarkerPose(False, reprojection_error_px=error, dots_px=dots)
        T = pin.SE3(cv2.Rodrigues(rvec)[0], tvec[:, 0].copy())
        return MarkerPose(True, T, error, dots)

    def _three_dots(self, dots: np.ndarray, found: np.ndarray, predicted: pin.SE3) -> MarkerPose:
        """The P3P pose of the three dots found nearest ``predicted`` (translation [m] plus
        P3P_M_PER_RAD × rotation angle [rad]); none in front of the camera: no measurement."""
        n, rvecs, tvecs = cv2.solveP3P(self.points_link[found], dots[found], self._K, self._no_distortion,
                                       flags=cv2.SOLVEPNP_P3P)
        best, best_distance = None, np.inf
        for rvec, tvec in zip(rvecs[:n], tvecs[:n]):
            if tvec[2, 0] <= 0:
                continue
            T = pin.SE3(cv2.Rodrigues(rvec)[0], tvec[:, 0].copy())
            delta = predicted.actInv(T)
            distance = np.linalg.norm(delta.translation) + P3P_M_PER_RAD * np.linalg.norm(pin.log3(delta.rotation))
            if distance < best_distance:
                best, best_distance = T, distance
        if best is None:
            return MarkerPose(False, dots_px=dots)
        return MarkerPose(True, best, float("nan"), dots, three_dots=True)
