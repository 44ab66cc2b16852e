"""Videos of a run (``--video``): the robot's camera with overlays, a fixed external view, a GIF.

Both videos play at real-time speed: the camera video has one frame per camera frame (its rate
in sim time), the external view is rendered every 1/EXTERNAL_FPS s of sim time. Rendering the
external view costs as much as the robot's camera; it is only done when asked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera, points_in_camera
from .overlay import bound_rectangles, draw_camera_overlay
from .video import Mp4Writer, write_gif

EXTERNAL_FPS = 30.0
EXTERNAL_SIZE_PX = (480, 360)
EXTERNAL_EYE_M = (1.9, -1.7, 1.5)      # fixed viewpoint, front-right of the robot
EXTERNAL_LOOK_AT_M = (0.45, 0.35, 0.75)  # the robot, the wall and gaze_occlusion's target all in view
GIF_FPS, GIF_SECONDS = 10.0, 8.0


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> pin.SE3:
    """Optical-frame pose (x right, y down, z forward) of a camera at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), eye)


def camera_overlay(loop, rgb: np.ndarray, scale: int = 2) -> np.ndarray:
    """The robot's camera image with what the controller sees and constrains drawn on it."""
    cam: PinholeCamera = loop.camera
    target_px = desired_px = None
    points = []
    bounds = None
    lines = [f"t = {loop.t:5.2f} s"]
    if loop.gaze is not None:
        f = loop.gaze.feature
        if f.visible:
            target_px = cam.normalized_to_pixel(f.x, f.y)
        desired_px = cam.normalized_to_pixel(*loop.gaze.desired_xy)
        e = loop.gaze.error()
        lines.append(f"gaze e = ({e[0]:+.3f}, {e[1]:+.3f})")
    bounds = bound_rectangles(cam, loop.fov, loop.occlusion)
    if len(loop.wall_points_world):
        # The occluder's sampled points as the controller projects them (its own camera model).
        P = points_in_camera(loop.controller.state.placement(loop.robot.camera_frame_id), loop.wall_points_world)
        uv = cam.project(P)
        active = loop.occlusion.active if loop.occlusion is not None else np.zeros(len(uv), bool)
        points += [(u, v, "red" if a else "magenta", "") for (u, v), a in zip(uv, active)]
    if loop.hand is not None and loop.perception is not None and loop.perception.last_marker_pose is not None:
        dots = loop.perception.last_marker_pose.dots_px
        points += [(u, v, "cyan", "") for u, v in dots]
        e = loop.hand.error()
        lines.append(f"hand |t| = {np.linalg.norm(e[:3]) * 100:.1f} cm, |θu| = {np.linalg.norm(e[3:]):.3f} rad")
    return draw_camera_overlay(rgb, cam, scale=scale, target_px=target_px, desired_px=desired_px,
                               points=points, bounds_px=bounds, text_lines=lines)


class RunVideos:
    def __init__(self, loop, out_dir: Path):
        self.loop = loop
        self.out_dir = Path(out_dir)
        w, h = EXTERNAL_SIZE_PX
        self.external_camera = PinholeCamera.from_horizontal_fov(w, h, 1.0, 0.05, 20.0)
        self.T_world_external = look_at(EXTERNAL_EYE_M, EXTERNAL_LOOK_AT_M)
        self.external = Mp4Writer(self.out_dir / "external.mp4", EXTERNAL_FPS, w, h)
        self.camera = None
        if loop.camera is not None:
            self.camera = Mp4Writer(self.out_dir / "camera.mp4", loop.cfg.camera.rate_hz,
                                    2 * loop.camera.width, 2 * loop.camera.height)
        self.gif_frames: list[np.ndarray] = []
        self._external_frames = 0

    def after_tick(self) -> None:
        loop = self.loop
        if self.camera is not None and loop.camera_frame_this_tick:
            self.camera.write(camera_overlay(loop, loop.camera_image.rgb))
        t = loop.t - loop.dt
        if t >= self._external_frames / EXTERNAL_FPS - 1e-9:
            self._external_frames += 1
            rgb = loop.sim.render(self.external_camera, self.T_world_external).rgb
            self.external.write(rgb)
            if t < GIF_SECONDS and (self._external_frames - 1) % round(EXTERNAL_FPS / GIF_FPS) == 0:
                self.gif_frames.append(rgb)

    def close(self) -> None:
        self.external.close()
        if self.camera is not None:
            self.camera.close()
        if self.gif_frames:
            write_gif(self.gif_frames, self.out_dir / "preview.gif", GIF_FPS)
