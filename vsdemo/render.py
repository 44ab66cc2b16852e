"""Rendering the robot's camera with PyBullet: the one place that calls pybullet.getCameraImage.

Renderer: ER_TINY_RENDERER (CPU, headless, deterministic). Its image puts a point one row too
high (v = fy*Y/Z + cy - 1; see vsdemo.camera). That is compensated HERE and only here, by
rendering with the principal point shifted TINY_RENDERER_ROW_OFFSET_PX rows down; the RGB,
depth and segmentation images returned then all obey the ideal model of PinholeCamera:
``camera.project(P_camera)`` is where P is drawn. Shifting the projection rather than the
image loses no row and keeps the three buffers aligned. Measured after compensation: floor
depth matches the ideal model at every floor pixel, bottom row included, to 1.3e-5 relative;
sphere centres detected 0.07 px median / 0.2 px max from the projection, without the v bias.

What a frame costs (320x240, the gaze_occlusion head camera, 2-core machine): TinyRenderer
pays per triangle (vertex shading, even off-screen) and, for each triangle, per pixel of its
screen bounding box (a barycentric test, then a fragment shader where it is drawn). The ground,
a 40 m box whose top face is two triangles each covering the whole image, was ~3/4 of a frame;
JVRC-1 (8.7k triangles, almost always outside the head camera's view) ~10 %; clearing and
reading back the buffers ~2 ms. :class:`SceneRenderer` removes the first two without changing
the image: the ground is drawn here, in numpy (its TinyRenderer colour, its exact depth, its
body uid), and links of the robot wholly outside the view are not sent to the renderer (their
visual made transparent for the call: TinyRenderer skips zero-alpha objects). With shadows on,
both are off (the ground is shaded by shadows, off-screen links cast them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from vsdemo.camera import PinholeCamera
from vsdemo.quiet_pybullet import pybullet

_IDENTITY_QUAT = (0.0, 0.0, 0.0, 1.0)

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

    Cost is set by the number of filled pixels and of triangles (see the module docstring).
    PyBullet holds the GIL meanwhile: a thread does not make it parallel.
    """
    T = np.array(T_world_camera, dtype=float)
    return _camera_image(*_render_buffers(client_id, camera, T, shadow), T)


def _render_buffers(client_id: int, camera: PinholeCamera, T: np.ndarray, shadow: bool):
    """(rgba (H, W, 4) uint8, metric depth (H, W) float32, segmentation (H, W) int32)."""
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
    rgba = np.ascontiguousarray(np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4))
    depth_buffer = np.asarray(depth_buffer, dtype=np.float32).reshape(H, W)
    segmentation = np.asarray(segmentation, dtype=np.int32).reshape(H, W)
    return rgba, camera.depth_buffer_to_metric(depth_buffer), segmentation


def _camera_image(rgba: np.ndarray, depth_m: np.ndarray, segmentation: np.ndarray, T: np.ndarray) -> CameraImage:
    return CameraImage(
        rgb=np.stack((rgba[:, :, 0], rgba[:, :, 1], rgba[:, :, 2]), axis=-1),  # 5x faster than a strided copy
        depth_m=depth_m,
        segmentation=segmentation,
        T_world_camera=T,
    )


# ----------------------------------------------------------------------------- cheaper, same image


@dataclass(frozen=True)
class FlatGround:
    """The ground as drawn in numpy: the top face of an axis-aligned, untextured box (z =
    height_m, centre (x, y) center_xy_m, half sizes half_xy_m), body ``body_uid``, in the flat
    colour ``rgb`` TinyRenderer gives it (without shadows it is the same at every pixel and
    from every view: directional light, one normal)."""

    body_uid: int
    height_m: float
    center_xy_m: tuple[float, float]
    half_xy_m: tuple[float, float]
    rgba: tuple[float, float, float, float]  # its visual's colour, restored after each frame
    rgb: tuple[int, int, int]


def _set_alpha(client_id: int, body: int, link: int, rgba, alpha: float) -> None:
    pybullet.changeVisualShape(body, link, rgbaColor=[*rgba[:3], alpha], physicsClientId=client_id)


def flat_ground(client_id: int, body: int) -> FlatGround | None:
    """The FlatGround of a body, read from PyBullet, or None if it is not one (not a single
    untextured, unrotated box visual at the body origin, or not uniformly drawn)."""
    shapes = pybullet.getVisualShapeData(body, flags=pybullet.VISUAL_SHAPE_DATA_TEXTURE_UNIQUE_IDS,
                                         physicsClientId=client_id)
    if len(shapes) != 1:
        return None
    _, link, geometry, dims, _, local_pos, local_orn, rgba, texture = shapes[0]
    pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=client_id)
    if (link != -1 or geometry != pybullet.GEOM_BOX or texture != -1 or any(local_pos) or rgba[3] != 1.0
            or tuple(local_orn) != _IDENTITY_QUAT or tuple(orn) != _IDENTITY_QUAT):
        return None
    hx, hy, hz = (0.5 * float(d) for d in dims)
    top = float(pos[2]) + hz
    # Its colour as TinyRenderer draws it: a small view straight down onto its top face.
    camera = PinholeCamera.from_horizontal_fov(8, 8, 0.2, 0.01, 1.0)
    T = np.diag([1.0, -1.0, -1.0, 1.0])  # optical z pointing down
    T[:3, 3] = [pos[0] + 0.5 * hx, pos[1] + 0.5 * hy, top + 0.5]
    image = render_camera(client_id, camera, T)
    drawn = image.rgb[image.segmentation == body]
    if len(drawn) == 0 or np.any(drawn != drawn[0]):
        return None
    return FlatGround(body, top, (float(pos[0]), float(pos[1])), (hx, hy), tuple(float(c) for c in rgba),
                      tuple(int(c) for c in drawn[0]))


def draw_ground(rgba: np.ndarray, depth_m: np.ndarray, segmentation: np.ndarray, T_world_camera,
                camera: PinholeCamera, ground: FlatGround):
    """The buffers of a frame rendered without the ground (_render_buffers) with the ground drawn
    as TinyRenderer's z-buffer would: at each pixel whose ray (through the pixel centre) meets
    the face beyond the near plane and in front of what is there (up to the far plane where
    nothing is). Returns new (rgba, depth_m, segmentation).

    Z (metric depth along the optical axis) = (height - camera z) / (R[2] . (x, y, 1)), in
    float32 like the depth image; the face's extent is tested only where the view, out to
    the far plane, may reach beyond it. Measured against TinyRenderer drawing it, over the 360
    frames of a gaze_occlusion run: the same RGB and segmentation at every pixel but for at most
    one pixel in some frames, in the top row at the far plane (10 m), where TinyRenderer's float32
    depth rounds differently; depth within 2e-5 (relative).
    """
    T = np.asarray(T_world_camera, dtype=float)
    R, t = T[:3, :3], T[:3, 3]
    height = ground.height_m - t[2]
    if height >= 0.0:
        raise ValueError("draw_ground: the camera is not above the ground")
    f32 = np.float32
    x = ((np.arange(camera.width) - camera.cx) / camera.fx).astype(f32)   # normalized coordinates of
    y = ((np.arange(camera.height) - camera.cy) / camera.fy).astype(f32)  # the columns and the rows

    def ray(axis: int) -> np.ndarray:  # world direction component of each pixel's ray R (x, y, 1)
        return f32(R[axis, 0]) * x[None, :] + (f32(R[axis, 1]) * y[:, None] + f32(R[axis, 2]))

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        Z = f32(height) / ray(2)
        hit = (Z >= f32(camera.near_m)) & (Z <= f32(camera.far_m)) & ((segmentation < 0) | (Z < depth_m))
        reach = camera.far_m * math.sqrt(1.0 + max(x[0] ** 2, x[-1] ** 2) + max(y[0] ** 2, y[-1] ** 2))
        for axis in (0, 1):
            offset = float(t[axis]) - ground.center_xy_m[axis]
            if abs(offset) + reach > ground.half_xy_m[axis]:
                hit &= np.abs(f32(offset) + Z * ray(axis)) <= f32(ground.half_xy_m[axis])
    # np.where, not copyto(where=) or a masked assignment: 3-7x faster here
    colour = np.array([*ground.rgb, 255], dtype=np.uint8).view(np.uint32)[0]
    rgba = np.where(hit, colour, rgba.view(np.uint32)[:, :, 0])[:, :, None].view(np.uint8)
    return rgba, np.where(hit, Z, depth_m), np.where(hit, np.int32(ground.body_uid), segmentation)


@dataclass(frozen=True)
class LinkSphere:
    """A sphere enclosing one link's visual, in the link's URDF frame."""

    link: int
    rgba: tuple[float, float, float, float]  # the visual's colour, restored after each frame
    center_m: tuple[float, float, float]
    radius_m: float


def _rotation(quaternion_xyzw) -> np.ndarray:
    return np.array(pybullet.getMatrixFromQuaternion(quaternion_xyzw)).reshape(3, 3)


def link_bounding_spheres(client_id: int, body: int, margin_m: float = 0.01) -> list[LinkSphere]:
    """A sphere enclosing each link's visual (a mesh, box or sphere), grown by margin_m; links
    with several visuals or other geometries are left out (never culled)."""
    shapes = pybullet.getVisualShapeData(body, physicsClientId=client_id)
    per_link: dict[int, list] = {}
    for shape in shapes:
        per_link.setdefault(shape[1], []).append(shape)
    spheres = []
    for link, (shape, *others) in per_link.items():
        _, _, geometry, dims, filename, local_pos, local_orn, rgba = shape[:8]
        if others or rgba[3] == 0.0:
            continue
        if geometry == pybullet.GEOM_SPHERE:
            center, radius = np.zeros(3), float(dims[0])
        elif geometry == pybullet.GEOM_BOX:
            center, radius = np.zeros(3), 0.5 * float(np.linalg.norm(dims))
        elif geometry == pybullet.GEOM_MESH and filename:
            try:
                vertices = _mesh_vertices(filename.decode()) * np.asarray(dims, dtype=float)
            except (ImportError, OSError, ValueError):  # no trimesh, or a file it cannot read: not culled
                continue
            center = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
            radius = float(np.max(np.linalg.norm(vertices - center, axis=1)))
        else:
            continue
        center = np.asarray(local_pos) + _rotation(local_orn) @ center
        spheres.append(LinkSphere(link, tuple(float(c) for c in rgba), tuple(float(c) for c in center),
                                  radius + margin_m))
    return spheres


_MESH_VERTICES: dict[str, np.ndarray] = {}


def _mesh_vertices(filename: str) -> np.ndarray:
    """A mesh file's vertices (cached per process)."""
    if filename not in _MESH_VERTICES:
        import trimesh  # the UI's mesh loader (pycollada reads JVRC-1's .dae); only needed here

        _MESH_VERTICES[filename] = np.asarray(trimesh.load(filename, force="mesh").vertices, dtype=float)
    return _MESH_VERTICES[filename]


def spheres_in_view(camera: PinholeCamera, T_world_camera, centers_world: np.ndarray, radii: np.ndarray,
                    margin_px: float = 2.0) -> np.ndarray:
    """(N,) bool: which spheres (centres (N, 3) in the world, radii (N,)) may be drawn, i.e. meet
    the view frustum (image grown by margin_px, between the near and far planes)."""
    T = np.asarray(T_world_camera, dtype=float)
    P = (centers_world - T[:3, 3]) @ T[:3, :3]  # in the camera frame
    x_lo, y_lo = camera.pixel_to_normalized(-0.5 - margin_px, -0.5 - margin_px)
    x_hi, y_hi = camera.pixel_to_normalized(camera.width - 0.5 + margin_px, camera.height - 0.5 + margin_px)
    visible = (P[:, 2] + radii >= camera.near_m) & (P[:, 2] - radii <= camera.far_m)
    # side planes through the optical centre, inward normals: x >= x_lo z, x <= x_hi z, same for y
    for axis, lo, hi in ((0, x_lo, x_hi), (1, y_lo, y_hi)):
        for sign, bound in ((1.0, lo), (-1.0, hi)):
            distance = sign * (P[:, axis] - bound * P[:, 2]) / np.hypot(1.0, bound)
            visible &= distance >= -radii
    return visible


class SceneRenderer:
    """:func:`render_camera` for one world, cheaper and with the same image (module docstring).

    ground: the ground's body uid, drawn in numpy when it is a plain box (:func:`flat_ground`;
    otherwise TinyRenderer draws it); cull_bodies: bodies (the robot) whose links outside the
    view are skipped. Each render restores every colour it changed: the world is left as found.
    """

    def __init__(self, client_id: int, ground: int | None = None, cull_bodies: Sequence[int] = ()):
        self.client_id = client_id
        self.ground = flat_ground(client_id, ground) if ground is not None else None
        self._cull = [(body, link_bounding_spheres(client_id, body)) for body in cull_bodies]

    def _link_spheres_world(self, body: int, spheres: list[LinkSphere]):
        """Centres (N, 3) and radii (N,) of a body's link spheres in the world now, and the spheres
        in that order."""
        c = self.client_id
        positions, quaternions = [], []
        for s in spheres:
            if s.link == -1:
                # the base's URDF frame: PyBullet holds its inertial frame
                pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=c)
                local = pybullet.getDynamicsInfo(body, -1, physicsClientId=c)[3:5]
                pos, orn = pybullet.multiplyTransforms(pos, orn, *pybullet.invertTransform(*local), physicsClientId=c)
                positions.append(pos)
                quaternions.append(orn)
        children = [s.link for s in spheres if s.link >= 0]
        if children:
            # visual frames are given relative to the URDF link frame (states 4, 5), not the inertial one
            states = pybullet.getLinkStates(body, children, computeForwardKinematics=1, physicsClientId=c)
            positions.extend(state[4] for state in states)
            quaternions.extend(state[5] for state in states)
        order = [s for s in spheres if s.link == -1] + [s for s in spheres if s.link >= 0]
        centers = np.array([s.center_m for s in order])
        q = np.array(quaternions)  # rotate each centre by its quaternion (x, y, z, w), vectorized
        u, w = q[:, :3], q[:, 3:]
        uv = np.cross(u, centers)
        rotated = centers + 2.0 * (w * uv + np.cross(u, uv))
        return np.array(positions) + rotated, np.array([s.radius_m for s in order]), order

    def render(self, camera: PinholeCamera, T_world_camera, shadow: bool = False) -> CameraImage:
        T = np.asarray(T_world_camera, dtype=float)
        ground = self.ground if not shadow and self.ground is not None and T[2, 3] > self.ground.height_m else None
        hidden = []  # (body, link, rgba)
        if ground is not None:
            hidden.append((ground.body_uid, -1, ground.rgba))
        if not shadow:
            for body, spheres in self._cull:
                if spheres:
                    centers, radii, order = self._link_spheres_world(body, spheres)
                    visible = spheres_in_view(camera, T, centers, radii)
                    hidden.extend((body, s.link, s.rgba) for s, v in zip(order, visible) if not v)
        try:
            for body, link, rgba in hidden:
                _set_alpha(self.client_id, body, link, rgba, 0.0)
            buffers = _render_buffers(self.client_id, camera, T, shadow)
        finally:
            for body, link, rgba in hidden:
                _set_alpha(self.client_id, body, link, rgba, rgba[3])
        if ground is not None:
            buffers = draw_ground(*buffers, T, camera, ground)
        return _camera_image(*buffers, T)
