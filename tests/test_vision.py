"""Camera model, PyBullet rendering and target detection on a bare PyBullet world (no robot).

Scene: a grey box floor (top at z = 0), a red sphere of radius 0.05 m at known poses, a grey
occluder box, and a camera 2 m up, pitched 10° down and yawed, looking at the sphere.
"""

import math

import cv2
import numpy as np
import pybullet
import pytest

from vsdemo.camera import PinholeCamera
from vsdemo.render import SceneRenderer, render_camera
from vsdemo.vision import (TARGET_HSV_HIGH, TARGET_HSV_LOW, TARGET_RGBA, ColorBlobDetector, _alpha_from_area,
                           _ellipse_area, _ellipse_area_dalpha)

RADIUS_M = 0.05
NEAR_M, FAR_M = 0.05, 10.0
JVRC_FOV_X_RAD = 1.0


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _camera_pose(position_world, yaw_rad, pitch_down_rad):
    """T_world_camera of an optical frame (x right, y down, z forward) looking along world +x
    rotated by yaw, pitched down."""
    R_look_x = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T = np.eye(4)
    T[:3, :3] = _rot_z(yaw_rad) @ _rot_y(pitch_down_rad) @ R_look_x
    T[:3, 3] = position_world
    return T


T_WORLD_CAMERA = _camera_pose([0.2, -0.1, 2.0], yaw_rad=0.3, pitch_down_rad=math.radians(10.0))


def _to_world(P_camera):
    return T_WORLD_CAMERA[:3, :3] @ np.asarray(P_camera, dtype=float) + T_WORLD_CAMERA[:3, 3]


@pytest.fixture(scope="module")
def camera():
    return PinholeCamera.from_horizontal_fov(320, 240, JVRC_FOV_X_RAD, NEAR_M, FAR_M)


@pytest.fixture(scope="module")
def world():
    client = pybullet.connect(pybullet.DIRECT)
    grey = [0.6, 0.6, 0.6, 1.0]
    floor_shape = pybullet.createVisualShape(
        pybullet.GEOM_BOX, halfExtents=[10.0, 10.0, 0.01], rgbaColor=grey, physicsClientId=client
    )
    floor = pybullet.createMultiBody(0, baseVisualShapeIndex=floor_shape, basePosition=[0, 0, -0.01],
                                     physicsClientId=client)
    sphere_shape = pybullet.createVisualShape(
        pybullet.GEOM_SPHERE, radius=RADIUS_M, rgbaColor=TARGET_RGBA, physicsClientId=client
    )
    sphere = pybullet.createMultiBody(0, baseVisualShapeIndex=sphere_shape, physicsClientId=client)
    box_shape = pybullet.createVisualShape(
        pybullet.GEOM_BOX, halfExtents=[0.15, 0.15, 0.15], rgbaColor=[0.2, 0.3, 0.8, 1.0], physicsClientId=client
    )
    box = pybullet.createMultiBody(0, baseVisualShapeIndex=box_shape, basePosition=[0, 0, -5], physicsClientId=client)
    yield {"client": client, "sphere": sphere, "box": box, "floor": floor}
    pybullet.disconnect(client)


def _place(world, body, position_world, quaternion=(0.0, 0.0, 0.0, 1.0)):
    pybullet.resetBasePositionAndOrientation(body, list(position_world), list(quaternion), physicsClientId=world["client"])


def _hide_box(world):
    _place(world, world["box"], [0.0, 0.0, -5.0])


# --- camera model -----------------------------------------------------------------------------


@pytest.mark.parametrize("width,height", [(320, 240), (160, 120), (640, 480), (400, 300)])
def test_projection_matrix_matches_pybullet_fov(width, height):
    cam = PinholeCamera.from_horizontal_fov(width, height, JVRC_FOV_X_RAD, NEAR_M, FAR_M)
    ours = np.array(cam.opengl_projection_matrix())
    theirs = np.array(pybullet.computeProjectionMatrixFOV(math.degrees(cam.fov_y_rad), width / height, NEAR_M, FAR_M))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)
    assert math.isclose(cam.fov_x_rad, JVRC_FOV_X_RAD, rel_tol=1e-12)
    if (width, height) == (320, 240):
        assert math.isclose(math.degrees(cam.fov_y_rad), 44.56, abs_tol=0.01)  # not the horizontal 57.3


def test_view_matrix_matches_pybullet_look_at():
    T = T_WORLD_CAMERA
    eye = T[:3, 3]
    ours = np.array(PinholeCamera.opengl_view_matrix(T))
    theirs = np.array(pybullet.computeViewMatrix(eye.tolist(), (eye + T[:3, 2]).tolist(), (-T[:3, 1]).tolist()))
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_pixel_normalized_round_trip(camera):
    rng = np.random.default_rng(1)
    u = rng.uniform(-10, camera.width + 10, 50)
    v = rng.uniform(-10, camera.height + 10, 50)
    x, y = camera.pixel_to_normalized(u, v)
    u2, v2 = camera.normalized_to_pixel(x, y)
    np.testing.assert_allclose(u2, u, atol=1e-9)
    np.testing.assert_allclose(v2, v, atol=1e-9)
    # eq. 28 on scalars, principal point at the centre of the image
    assert camera.pixel_to_normalized(camera.cx, camera.cy) == (0.0, 0.0)
    x1, y1 = camera.pixel_to_normalized(camera.cx + camera.fx, camera.cy - 2 * camera.fy)
    assert math.isclose(float(x1), 1.0) and math.isclose(float(y1), -2.0)


def test_project(camera):
    P = np.array([[0.0, 0.0, 2.0], [0.2, -0.1, 1.0], [0.0, 0.0, -1.0], [1.0, 1.0, 0.0]])
    uv = camera.project(P)
    np.testing.assert_allclose(uv[0], [camera.cx, camera.cy])
    np.testing.assert_allclose(uv[1], [camera.cx + 0.2 * camera.fx, camera.cy - 0.1 * camera.fy])
    assert np.all(np.isnan(uv[2:]))  # Z <= 0
    np.testing.assert_allclose(camera.project(P[1]), uv[1])


def test_depth_buffer_to_metric(camera):
    Z = camera.depth_buffer_to_metric(np.array([0.0, 1.0], dtype=np.float32))
    np.testing.assert_allclose(Z, [NEAR_M, FAR_M], rtol=1e-6)
    # inverse of the projection's depth rows
    Z_true = np.array([0.3, 1.0, 4.0])
    P = np.array(camera.opengl_projection_matrix()).reshape(4, 4, order="F")
    clip = P @ np.vstack([np.zeros((2, 3)), -Z_true, np.ones(3)])  # OpenGL eye frame looks along -z
    d = 0.5 * (clip[2] / clip[3] + 1.0)
    np.testing.assert_allclose(camera.depth_buffer_to_metric(d), Z_true, rtol=1e-5)
    # float32 arithmetic on the renderer's float32 buffer loses nothing to cancellation near the
    # far plane (the plain formula in float32 was off by 1.3e-5 there)
    d32 = np.linspace(0.0, 1.0, 100001, dtype=np.float32)
    exact = FAR_M * NEAR_M / (FAR_M - (FAR_M - NEAR_M) * d32.astype(np.float64))
    Z32 = camera.depth_buffer_to_metric(d32)
    assert Z32.dtype == np.float32
    np.testing.assert_allclose(Z32, exact, rtol=5e-7)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(width=0),
        dict(height=-1),
        dict(width=320.5),
        dict(fx=0.0),
        dict(fy=-1.0),
        dict(cx=float("nan")),
        dict(near_m=0.0),
        dict(near_m=5.0, far_m=1.0),
    ],
)
def test_camera_rejects_bad_values(kwargs):
    good = dict(width=320, height=240, fx=290.0, fy=290.0, cx=160.0, cy=120.0, near_m=0.05, far_m=10.0)
    good.update(kwargs)
    with pytest.raises(ValueError):
        PinholeCamera(**good)


def test_from_horizontal_fov_rejects_bad_fov():
    with pytest.raises(ValueError):
        PinholeCamera.from_horizontal_fov(320, 240, math.pi, NEAR_M, FAR_M)
    with pytest.raises(ValueError):
        PinholeCamera.from_horizontal_fov(320, 240, 0.0, NEAR_M, FAR_M)
    with pytest.raises(ValueError):
        PinholeCamera.from_horizontal_fov(320, 240, 1.0, 1.0, 0.5)


# --- rendering ----------------------------------------------------------------------------------


def test_render_rows_match_model_on_floor(world, camera):
    """The depth of the floor plane (z = 0) at every rendered row, including the last one,
    is where the ideal pinhole model puts it: the TinyRenderer row offset is compensated."""
    _place(world, world["sphere"], [0, 0, -5])
    _hide_box(world)
    image = render_camera(world["client"], camera, T_WORLD_CAMERA)
    assert image.rgb.shape == (240, 320, 3) and image.rgb.dtype == np.uint8
    assert image.depth_m.shape == (240, 320) and image.depth_m.dtype == np.float32
    assert image.segmentation.shape == (240, 320) and image.segmentation.dtype == np.int32
    R, t = T_WORLD_CAMERA[:3, :3], T_WORLD_CAMERA[:3, 3]
    for v in (175, 195, 215, 239):
        for u in (0, 100, 319):
            x, y = camera.pixel_to_normalized(u, v)
            ray_world = R @ np.array([x, y, 1.0])
            Z_expected = -t[2] / ray_world[2]  # ray hits z = 0 at this depth along the optical axis
            hit_world = t + Z_expected * ray_world
            assert np.all(np.abs(hit_world[:2]) < 9.9)  # on the floor box
            assert image.depth_m[v, u] == pytest.approx(Z_expected, rel=1e-3)
    assert np.all(image.segmentation[:40] == -1)  # sky: background


# --- detection ------------------------------------------------------------------------------------

DEPTHS_M = (0.5, 1.5, 3.0)
# fractions of the usable half-extent of the image: centre, four corners, four edges, one inside
IMAGE_FRACTIONS = ((0, 0), (1, 1), (-1, 1), (1, -1), (-1, -1), (1, 0), (-1, 0), (0, 1), (0, -1), (0.5, 0.3))


def _sphere_positions_camera(camera):
    x_half = 0.5 * camera.width / camera.fx
    y_half = 0.5 * camera.height / camera.fy
    for Z in DEPTHS_M:
        margin = 1.7 * RADIUS_M / Z + 3.0 / camera.fx  # keep the whole blob (and 3 px) inside the image
        for fu, fv in IMAGE_FRACTIONS:
            yield np.array([fu * (x_half - margin) * Z, fv * (y_half - margin) * Z, Z])


@pytest.mark.parametrize("renderer", ["tinyrenderer", "scene_renderer"])
def test_detection_matches_projection_and_depth(world, camera, renderer):
    """Also with vsdemo.render.SceneRenderer (the floor drawn in numpy), as the loop renders."""
    _hide_box(world)
    detector = ColorBlobDetector(camera, RADIUS_M)
    render = lambda: render_camera(world["client"], camera, T_WORLD_CAMERA)  # noqa: E731
    if renderer == "scene_renderer":
        scene = SceneRenderer(world["client"], world["floor"])
        assert scene.ground is not None and scene.ground.height_m == pytest.approx(0.0)
        render = lambda: scene.render(camera, T_WORLD_CAMERA)  # noqa: E731
    rng = np.random.default_rng(0)
    pixel_errors, depth_errors, size_errors = [], [], []
    for P_camera in _sphere_positions_camera(camera):
        P_world = _to_world(P_camera)
        assert P_world[2] > RADIUS_M  # above the floor
        # random orientations: PyBullet's sphere mesh is not perfectly symmetric
        _place(world, world["sphere"], P_world, pybullet.getQuaternionFromEuler(rng.uniform(-math.pi, math.pi, 3)))
        image = render()
        m = detector.detect(image.rgb, image.depth_m)
        u, v = camera.project(P_camera)
        assert m.detected and not m.touches_border
        assert image.segmentation[int(round(v)), int(round(u))] == world["sphere"]
        pixel_error = math.hypot(m.u_px - u, m.v_px - v)
        assert pixel_error < 1.0, (P_camera, m)
        x, y = camera.pixel_to_normalized(m.u_px, m.v_px)
        assert (m.x, m.y) == pytest.approx((x, y))
        Z = P_camera[2]
        assert m.Z_m == m.Z_depth_m  # the depth buffer is preferred when given
        assert m.Z_depth_m == pytest.approx(Z, rel=0.02)
        assert m.Z_size_m == pytest.approx(Z, rel=0.02)
        assert m.radius_px == pytest.approx(math.sqrt(m.pixel_count / math.pi))
        pixel_errors.append(pixel_error)
        depth_errors.append(abs(m.Z_depth_m / Z - 1))
        size_errors.append(abs(m.Z_size_m / Z - 1))
    assert len(pixel_errors) == len(DEPTHS_M) * len(IMAGE_FRACTIONS)
    # A left-over one-row offset would show here as a ~1 px median.
    assert np.median(pixel_errors) < 0.3
    assert np.median(depth_errors) < 0.005 and np.median(size_errors) < 0.01


def test_detection_without_depth_uses_size(world, camera):
    _hide_box(world)
    P_camera = np.array([0.2, -0.1, 1.2])
    _place(world, world["sphere"], _to_world(P_camera))
    image = render_camera(world["client"], camera, T_WORLD_CAMERA)
    m = ColorBlobDetector(camera, RADIUS_M).detect(image.rgb)
    assert m.detected
    assert m.Z_m == m.Z_size_m and math.isnan(m.Z_depth_m)
    assert m.Z_m == pytest.approx(1.2, rel=0.02)
    assert math.hypot(*(np.array([m.u_px, m.v_px]) - camera.project(P_camera))) < 1.0


@pytest.mark.parametrize(
    "P_camera",
    [
        [1.5, 0.0, 1.0],  # far right of the field of view
        [0.0, -1.0, 1.0],  # above it
        [0.0, 0.0, -1.0],  # behind the camera
    ],
)
def test_target_outside_view_not_detected(world, camera, P_camera):
    _hide_box(world)
    _place(world, world["sphere"], _to_world(P_camera))
    image = render_camera(world["client"], camera, T_WORLD_CAMERA)
    m = ColorBlobDetector(camera, RADIUS_M).detect(image.rgb, image.depth_m)
    assert not m.detected
    assert m.pixel_count == 0 and math.isnan(m.u_px) and math.isnan(m.Z_m)


def test_target_hidden_behind_box_not_detected(world, camera):
    P_camera = np.array([0.1, 0.05, 2.0])
    _place(world, world["sphere"], _to_world(P_camera))
    _place(world, world["box"], _to_world(P_camera * 0.5))  # 0.3 m box halfway: covers the sphere
    image = render_camera(world["client"], camera, T_WORLD_CAMERA)
    m = ColorBlobDetector(camera, RADIUS_M).detect(image.rgb, image.depth_m)
    _hide_box(world)
    assert not m.detected
    u, v = camera.project(P_camera)
    assert image.segmentation[int(round(v)), int(round(u))] == world["box"]


@pytest.mark.parametrize("theta", [0.0, 0.3, 0.7])
def test_silhouette_area_derivative_and_inverse(theta):
    """The Newton step's slope d(area)/d(alpha) against central differences, and the inverse
    (area -> alpha) back to the alpha it came from, from near-zero to near-grazing spheres."""
    for alpha in np.linspace(1e-3, 0.5 * math.pi - theta - 1e-2, 25):
        h = 1e-6
        fd = (_ellipse_area(alpha + h, theta) - _ellipse_area(alpha - h, theta)) / (2 * h)
        assert _ellipse_area_dalpha(alpha, theta) == pytest.approx(fd, rel=1e-6)
        area = _ellipse_area(alpha, theta)
        assert _alpha_from_area(area, theta) == pytest.approx(alpha, abs=1e-12)
        for guess in (1e-9, alpha * 1.5, 0.5 * math.pi):  # any start, even outside the bracket
            assert _alpha_from_area(area, theta, guess) == pytest.approx(alpha, abs=1e-12)


def test_hue_range_wraps_through_zero(camera):
    """A red with H near 179 (blue > green) is accepted by the default 170..10 range."""
    rgb = np.full((camera.height, camera.width, 3), 128, np.uint8)
    cv2.circle(rgb, (100, 80), 12, (255, 0, 40), thickness=-1)
    assert TARGET_HSV_LOW[0] > TARGET_HSV_HIGH[0]
    m = ColorBlobDetector(camera, RADIUS_M, silhouette_factor=1.0).detect(rgb)
    assert m.detected and m.centroid_u_px == pytest.approx(100, abs=0.05)
    assert m.centroid_v_px == pytest.approx(80, abs=0.05)


def test_largest_component_wins(camera):
    rgb = np.zeros((camera.height, camera.width, 3), np.uint8)
    cv2.circle(rgb, (60, 60), 4, (255, 0, 0), thickness=-1)
    cv2.circle(rgb, (200, 150), 15, (255, 0, 0), thickness=-1)
    m = ColorBlobDetector(camera, RADIUS_M).detect(rgb)
    assert m.centroid_u_px == pytest.approx(200, abs=0.05) and m.centroid_v_px == pytest.approx(150, abs=0.05)


def test_detector_rejects_bad_input(camera):
    detector = ColorBlobDetector(camera, RADIUS_M)
    good_rgb = np.zeros((240, 320, 3), np.uint8)
    bad_images = [
        np.zeros((240, 320, 4), np.uint8),  # RGBA
        np.zeros((240, 320), np.uint8),  # grey
        np.zeros((120, 160, 3), np.uint8),  # another camera's size
        np.zeros((240, 320, 3), np.float32),  # not uint8
        [[0, 0, 0]],  # not an array
    ]
    for rgb in bad_images:
        with pytest.raises(ValueError):
            detector.detect(rgb)
    for depth in (np.zeros((240, 320), np.uint16), np.zeros((120, 160), np.float32), np.zeros((240, 320, 1), np.float32)):
        with pytest.raises(ValueError):
            detector.detect(good_rgb, depth)
    for kwargs in (dict(target_radius_m=0.0), dict(target_radius_m=-0.05), dict(min_pixels=0), dict(hsv_low=(0, 300, 0))):
        args = dict(camera=camera, target_radius_m=RADIUS_M)
        args.update(kwargs)
        with pytest.raises(ValueError):
            ColorBlobDetector(**args)
