"""Pinhole camera model: intrinsics, pixel <-> normalized coordinates, OpenGL matrices.

Conventions
-----------
* Camera frame = optical frame: x right, y down, z forward (JVRC-1's ``rcamera`` link is one).
* Pixel coordinates (u, v) [px]: u along image columns (left -> right), v along rows
  (top -> bottom), the centre of pixel (row i, column j) at (u, v) = (j, i), as in OpenCV and as
  image moments computed with integer indices give it.
* Normalized coordinates (x, y) = (X/Z, Y/Z), paper eq. 16; pixels <-> normalized by eq. 28:
  x = (u - cx)/fx, y = (v - cy)/fy.

PyBullet's TinyRenderer (CPU renderer) and this model
-----------------------------------------------------
Rendered with the projection matrix of :meth:`PinholeCamera.opengl_projection_matrix`, the
TinyRenderer image places a point at u = fx*X/Z + cx exactly, but at v = fy*Y/Z + cy - 1: one
row is lost when it flips its framebuffer to image order (measured: a constant (0, -1) px bias
over the whole image, at every depth). This module keeps the ideal model; the offset is
compensated in exactly one place, :func:`vsdemo.render.render_camera`, which renders with the
principal point shifted one row down so that the image it returns obeys this model:
``PinholeCamera.project(P)`` lands where P is drawn (RGB, depth and segmentation alike).

No pybullet import here: the model is plain math, usable by the controller and the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Optical frame (x right, y down, z forward) -> OpenGL eye frame (x right, y up, z backward).
_OPTICAL_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


def _finite_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")


def image_edges_px(width: int, height: int) -> tuple[float, float, float, float]:
    """(u_min, v_min, u_max, v_max) [px]: an image's outer edges, half a pixel beyond the centres
    of its border pixels (pixel centres at integers). The image bounds of eq. 28-31, their
    metrics, their overlay and the config's checks all use these."""
    return -0.5, -0.5, width - 0.5, height - 0.5


@dataclass(frozen=True)
class PinholeCamera:
    """Ideal pinhole camera, no distortion.

    width, height [px]; fx, fy focal lengths [px]; cx, cy principal point [px] (see the module
    docstring for the pixel convention); near_m, far_m clipping planes [m] of the renderer.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    near_m: float
    far_m: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"{name} must be a positive integer number of pixels, got {value!r}")
        for name in ("fx", "fy", "near_m", "far_m"):
            _finite_positive(name, getattr(self, name))
        for name in ("cx", "cy"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer)) and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number of pixels, got {value!r}")
        if not self.near_m < self.far_m:
            raise ValueError(f"near_m ({self.near_m}) must be smaller than far_m ({self.far_m})")

    @classmethod
    def from_horizontal_fov(
        cls, width: int, height: int, fov_x_rad: float, near_m: float, far_m: float
    ) -> "PinholeCamera":
        """Square pixels, principal point at (width/2, height/2).

        The JVRC-1 URDF camera has fov_x_rad = 1.0. (width/2 rather than (width-1)/2 is what
        PyBullet's centred projection matrix, computeProjectionMatrixFOV, corresponds to.)
        """
        _finite_positive("fov_x_rad", fov_x_rad)
        if not fov_x_rad < math.pi:
            raise ValueError(f"fov_x_rad must be below pi, got {fov_x_rad!r}")
        _finite_positive("width", width)
        f_px = 0.5 * width / math.tan(0.5 * fov_x_rad)
        return cls(width, height, f_px, f_px, 0.5 * width, 0.5 * height, near_m, far_m)

    @property
    def fov_x_rad(self) -> float:
        """Horizontal field of view [rad] (exact for a centred principal point)."""
        return 2.0 * math.atan(0.5 * self.width / self.fx)

    @property
    def fov_y_rad(self) -> float:
        """Vertical field of view [rad] (exact for a centred principal point).

        This, in degrees, is the ``fov`` that pybullet.computeProjectionMatrixFOV expects.
        """
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (OpenCV layout)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def edges_px(self) -> tuple[float, float, float, float]:
        """:func:`image_edges_px` of this camera's image."""
        return image_edges_px(self.width, self.height)

    # --- eq. 28 ---------------------------------------------------------------------------
    def pixel_to_normalized(self, u_px, v_px):
        """Eq. 28: (u, v) [px] -> (x, y) = ((u - cx)/fx, (v - cy)/fy). Scalars or arrays."""
        return (np.asarray(u_px, dtype=float) - self.cx) / self.fx, (
            np.asarray(v_px, dtype=float) - self.cy
        ) / self.fy

    def normalized_to_pixel(self, x, y):
        """Inverse of eq. 28: (x, y) -> (u, v) = (fx*x + cx, fy*y + cy) [px]."""
        return self.fx * np.asarray(x, dtype=float) + self.cx, self.fy * np.asarray(
            y, dtype=float
        ) + self.cy

    def project(self, P_camera) -> np.ndarray:
        """Points in the camera (optical) frame [m], shape (3,) or (N, 3) -> pixels (2,) or (N, 2).

        Eq. 16 then eq. 28. Points with Z <= 0 (behind or on the camera plane) give NaN.
        Points in front but outside the image are projected normally (u, v outside the image).
        """
        P = np.asarray(P_camera, dtype=float)
        if P.shape == (3,):
            return self.project(P[None, :])[0]
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"P_camera must have shape (3,) or (N, 3), got {P.shape}")
        Z = P[:, 2]
        in_front = Z > 0.0
        safe_Z = np.where(in_front, Z, 1.0)
        uv = np.empty((P.shape[0], 2))
        uv[:, 0] = self.fx * P[:, 0] / safe_Z + self.cx
        uv[:, 1] = self.fy * P[:, 1] / safe_Z + self.cy
        uv[~in_front] = np.nan
        return uv

    # --- OpenGL / PyBullet ----------------------------------------------------------------
    def opengl_projection_matrix(self, cy_shift_px: float = 0.0) -> list[float]:
        """OpenGL projection matrix as 16 floats, column-major (PyBullet's layout).

        Built from fx, fy, cx, cy, near, far so that an image rendered with it, read top row
        first, has u = fx*X/Z + cx and v = fy*Y/Z + cy (before TinyRenderer's row offset):
        P00 = 2fx/W, P02 = 1 - 2cx/W, P11 = 2fy/H, P12 = 2cy/H - 1, usual depth rows. For square
        pixels and a centred principal point it equals computeProjectionMatrixFOV(degrees(fov_y),
        W/H, near, far). ``cy_shift_px`` renders with cy + cy_shift_px (used only by vsdemo.render to undo
        TinyRenderer's one-row offset).
        """
        W, H = float(self.width), float(self.height)
        n, f = float(self.near_m), float(self.far_m)
        cy = self.cy + cy_shift_px
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * self.fx / W
        P[0, 2] = 1.0 - 2.0 * self.cx / W
        P[1, 1] = 2.0 * self.fy / H
        P[1, 2] = 2.0 * cy / H - 1.0
        P[2, 2] = (f + n) / (n - f)
        P[2, 3] = 2.0 * f * n / (n - f)
        P[3, 2] = -1.0
        return [float(a) for a in P.flatten(order="F")]

    @staticmethod
    def opengl_view_matrix(T_world_camera) -> list[float]:
        """View matrix, 16 floats column-major, for a camera whose optical frame has pose
        T_world_camera (4x4 homogeneous, camera -> world): diag(1, -1, -1, 1) · inv(T_world_camera).
        """
        T = np.asarray(T_world_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_world_camera must be a finite 4x4 matrix, got shape {T.shape}")
        R = T[:3, :3]
        T_camera_world = np.eye(4)
        T_camera_world[:3, :3] = R.T
        T_camera_world[:3, 3] = -R.T @ T[:3, 3]
        view = _OPTICAL_TO_OPENGL @ T_camera_world
        return [float(a) for a in view.flatten(order="F")]

    def depth_buffer_to_metric(self, depth_buffer) -> np.ndarray:
        """OpenGL depth buffer values d in [0, 1] -> metric depth Z [m] along the optical axis.

        Inverts the projection's depth rows: Z = far*near / (far - (far - near)*d), written
        Z = far*near / (far*(1 - d) + near*d): the same, but without the cancellation near d = 1
        (1 - d is exact in floats there), so float32, the renderer's own precision, loses
        nothing: within 1.5e-7 (relative) of the float64 formula, in 0.05 ms instead of
        float64's 0.47 ms for a 320x240 image. d = 1 (far plane, nothing drawn) maps to far_m.
        Returns float32 for arrays, a float for a scalar.
        """
        n, f = float(self.near_m), float(self.far_m)
        if np.ndim(depth_buffer) == 0:
            d = float(depth_buffer)
            return f * n / (f * (1.0 - d) + n * d)
        d = np.asarray(depth_buffer, dtype=np.float32)
        f32 = np.float32
        return f32(f * n) / (f32(f) * (f32(1.0) - d) + f32(n) * d)


def points_in_camera(T_world_camera, P_world) -> np.ndarray:
    """World points (N, 3) expressed in the camera frame: Rᵀ (P − t) for T_world_camera = (R, t)
    (a pinocchio SE3, or anything with .rotation and .translation)."""
    P = np.asarray(P_world, dtype=float).reshape(-1, 3)
    return (P - T_world_camera.translation) @ T_world_camera.rotation
