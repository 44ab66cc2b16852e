"""Rendering the robot's camera with PyBullet: the one place that calls pybullet.getCameraImage.

Renderer: ER_TINY_RENDERER (CPU, headless, deterministic). Its image puts a point one row too
high (v = fy*Y/Z + cy - 1; see vsdemo.camera). That is compensated HERE and only here, by
rendering with the principal point shifted TINY_RENDERER_ROW_OFFSET_PX rows down; the RGB,
depth and segmentation images returned then all obey the ideal model of PinholeCamera:
``camera.project(P_camera)`` is where P is drawn. Shifting the projection rather than the
image loses no row and keeps the three buffers aligned. Measured after compensation: floor
depth matches the ideal model at every floor pixel, bottom row included, to 1.3e-5 relative;
sphere centres detected 0.07 px median / 0.2 px max from the projection, without the v bias.

Measured cost (2-core machine, floor + sphere, no robot): 320x240 ~9 ms, 160x120 ~2.3 ms,
x2.5 with shadows; a scene with the robot and a textured floor fills more pixels (~20-30 ms).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet

from vsdemo.camera import PinholeCamera

# Rows the TinyRenderer image is shifted up by, relative to the projection matrix it was given
# (measured: (0, -1.00) px at every position and depth, and floor depth one row off).
TINY_RENDERER_ROW_OFFSET_PX = 1.0


@dataclass
class CameraImage:
    """One rendered frame.

    rgb: (H, W, 3) uint8; depth_m: (H, W) float32, metric Z along the optical axis [m]
    (camera.far_m where nothing is drawn); segmentation: (H, W) int32, the PyBullet body uid
    drawn at each pixel, -1 for background; T_world_camera: (4, 4) pose of the optical frame.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    segmentation: np.ndarray
    T_world_camera: np.ndarray


def render_camera(
    client_id: int, camera: PinholeCamera, T_world_camera, shadow: bool = False
) -> CameraImage:
    """Render what a camera with optical-frame pose T_world_camera (4x4) sees.

    Cost is set by the number of filled pixels (see the module docstring). PyBullet holds the
    GIL meanwhile: a thread does not make it parallel.
    """
    T = np.array(T_world_camera, dtype=float)
    view = PinholeCamera.opengl_view_matrix(T)
    projection = camera.opengl_projection_matrix(cy_shift_px=TINY_RENDERER_ROW_OFFSET_PX)
    W, H = camera.width, camera.height
    # Default segmentation flags: the mask holds the body uid only (no link index bits).
    _, _, rgba, depth_buffer, segmentation = pybullet.getCameraImage(
        W,
        H,
        viewMatrix=view,
        projectionMatrix=projection,
        shadow=int(bool(shadow)),
        renderer=pybullet.ER_TINY_RENDERER,
        physicsClientId=client_id,
    )
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4)
    depth_buffer = np.asarray(depth_buffer, dtype=np.float32).reshape(H, W)
    segmentation = np.asarray(segmentation, dtype=np.int32).reshape(H, W)
    return CameraImage(
        rgb=np.ascontiguousarray(rgba[:, :, :3]),
        depth_m=camera.depth_buffer_to_metric(depth_buffer),
        segmentation=segmentation,
        T_world_camera=T,
    )
