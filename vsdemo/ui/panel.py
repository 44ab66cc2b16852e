"""The camera panel's image: the robot's frame with the overlay of the recorded video
(vsdemo/overlay.py: detected target, desired point, image bounds and margins, occluder points)."""

from __future__ import annotations

import cv2
import numpy as np

from ..overlay import draw_camera_overlay
from .snapshot import Snapshot


def camera_panel_image(s: Snapshot, scale: int = 2) -> np.ndarray:
    target = None if s.target_px is None else (*s.target_px, s.target_radius_px)
    return draw_camera_overlay(s.image, s.camera, scale=scale, target_px=target, desired_px=s.desired_px,
                               points=s.image_points, bounds_px=s.bounds_px, text_lines=_overlay_text(s))


def camera_legend(s: Snapshot) -> str:
    """What the overlay draws in this snapshot's scenario and settings, and in which colour
    (overlay.py); of the scenario, not of the frame (a landmark in and out of view does not
    rewrite it)."""
    items = []
    if s.target_m is not None:
        items.append("green circle: the target found by OpenCV")
    if s.desired_px is not None:
        items.append("white cross: the desired point s*")
    if any(obj[0] == "sphere" for obj in s.scene_objects):  # (a scenario's landmark)
        items.append("green dot: the landmark found by OpenCV")
    if s.gaze_on and s.gaze_on_hand:
        items.append("green dot: the wrist, from its marker's pose (the point the gaze centres)")
    if s.bounds_px:
        fov = "safety" in s.bounds_px
        items.append("yellow rectangle: the image's edges the visibility rows take"
                     + (", yellow dashed and cyan: the field of view's safety and interactive margins" if fov else "")
                     + "; red while a bound acts")
    if s.toggles.get("occlusion"):
        items.append("magenta: the wall's edge points as the controller projects them, while in the image")
    return "; ".join(items)


def _overlay_text(s: Snapshot) -> list[str]:
    lines = [f"t = {s.t:6.2f} s   frame {s.frame}"]
    if s.gaze_error_px is not None:
        ex, ey = s.gaze_error_px
        lines.append(f"gaze error ({ex:+6.1f}, {ey:+6.1f}) px  {s.gaze_state}")
    elif s.gaze_on:
        lines.append("target not detected")
    if s.recording:
        lines.append(f"REC {s.recording_s:6.1f} s")
    return lines


def placeholder_image(text: str, w: int = 640, h: int = 480) -> np.ndarray:
    img = np.full((h, w, 3), 40, np.uint8)
    cv2.putText(img, text, (30, h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (220, 220, 220), 2, cv2.LINE_AA)
    return img
