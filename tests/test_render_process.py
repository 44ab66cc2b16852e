"""The camera rendered in a second process (vsdemo.render_process): bitwise the in-process image,
frames in order, a clean close, and a clear error (never a hang) when the child dies."""

import dataclasses
import gc
import multiprocessing
import os
import signal
import time

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from vsdemo.config import load_run_config
from vsdemo.loop import ClosedLoop
from vsdemo.render import SceneRenderer, render_camera
from vsdemo.render_process import (
    DetectorSpec,
    RenderProcess,
    RenderProcessError,
    SceneDescription,
    joint_ids_by_name,
    read_render_state,
    render_joint_names,
    scene_from_closed_loop,
)
from vsdemo.vision import ColorBlobDetector


@pytest.fixture(scope="module")
def loop():
    # gaze_occlusion: ground, robot, the (moving) target and a static wall with collision.
    loop = ClosedLoop(load_run_config("gaze_occlusion"))
    yield loop
    loop.close()


@pytest.fixture(scope="module")
def renderer(loop):
    sim = loop.sim
    detectors = [DetectorSpec("target", ColorBlobDetector(loop.camera, loop.cfg.target.radius_m))]
    with RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body),
                       max_in_flight=2, detectors=detectors, timeout_s=20.0) as rp:
        yield rp


def _frame_request(loop):
    """What the parent sends for one frame, read from the simulation as it is now."""
    sim = loop.sim
    names = render_joint_names(sim.client, sim.body)
    q, base = read_render_state(sim.client, sim.body, joint_ids_by_name(sim.client, sim.body, names))
    return q, base, {"target": sim.target_position()}, loop.true_camera_placement().homogeneous


def _assert_identical(a, b):
    assert a.rgb.dtype == b.rgb.dtype and a.depth_m.dtype == b.depth_m.dtype
    assert a.segmentation.dtype == b.segmentation.dtype
    assert np.array_equal(a.rgb, b.rgb), f"{int((a.rgb != b.rgb).any(axis=2).sum())} RGB pixels differ"
    assert np.array_equal(a.depth_m, b.depth_m)
    assert np.array_equal(a.segmentation, b.segmentation)
    assert np.array_equal(a.T_world_camera, b.T_world_camera)


def _assert_same_measurement(a, b):
    """Field by field, bitwise (NaN where not detected counts as equal)."""
    for name, value in dataclasses.asdict(a).items():
        other = getattr(b, name)
        assert value == other or (isinstance(value, float) and np.isnan(value) and np.isnan(other)), name


def _set_configuration(loop, seed):
    """A random configuration (joints within limits, base shifted and yawed), arms forward so
    the right hand and its marker dots enter the head camera's view."""
    rng = np.random.default_rng(seed)
    robot, sim = loop.robot, loop.sim
    q = loop.q0.copy()
    lo, hi = robot.q_lower, robot.q_upper
    q[7:] = q[7:] + 0.15 * rng.uniform(-1, 1, robot.n_joints)
    for name, angle in (("R_SHOULDER_P", -1.2), ("R_ELBOW_P", -1.0), ("R_SHOULDER_Y", 0.5), ("NECK_P", 0.3)):
        q[7 + robot.joint_names.index(name)] = angle + 0.05 * rng.uniform(-1, 1)
    q[7:] = np.clip(q[7:], lo, hi)
    q[:2] += rng.uniform(-0.2, 0.2, 2)
    yaw = rng.uniform(-0.4, 0.4)
    q[3:7] = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    sim.reset(q)
    sim.move_target(np.array([1.0, -0.2, 0.9]) + rng.uniform(-0.3, 0.3, 3))


def test_child_image_is_bitwise_the_in_process_render(loop, renderer):
    sim = loop.sim
    detector = ColorBlobDetector(loop.camera, loop.cfg.target.radius_m)
    images = []

    def check(frame_index):
        request = _frame_request(loop)
        expected = sim.render(loop.camera, loop.true_camera_placement(), loop.cfg.camera.shadows)
        renderer.submit(frame_index, *request)
        frame = renderer.result_frame(frame_index)
        _assert_identical(frame.image, expected)
        # The detector in the child gives what it gives in the parent on the same image.
        _assert_same_measurement(frame.measurements["target"], detector.detect(expected.rgb, expected.depth_m))
        images.append(expected)

    check(100)  # the initial half-sitting state (set by resets)
    for _ in range(30):
        loop.step()
    check(101)  # after physics steps: link transforms from the integrator, not from a reset
    for seed in (0, 1):
        _set_configuration(loop, seed)
        check(102 + seed)
    # The configurations do differ, and the robot's hand is in the random ones.
    assert not np.array_equal(images[0].rgb, images[2].rgb)
    assert np.count_nonzero(images[2].segmentation == sim.body) > 100


def _assert_same_as_tinyrenderer(fast, plain, body):
    """SceneRenderer's image against TinyRenderer drawing everything: RGB and segmentation equal
    but for at most 2 pixels (the ground's cut at the far plane rounds differently), every pixel
    of ``body`` equal, depth within 1e-4 (relative)."""
    differ = (fast.rgb != plain.rgb).any(axis=2) | (fast.segmentation != plain.segmentation)
    assert np.count_nonzero(differ) <= 2
    assert not np.any(differ & (plain.segmentation == body))
    assert np.allclose(fast.depth_m, plain.depth_m, rtol=1e-4, atol=0.0)


def test_scene_renderer_draws_what_tinyrenderer_draws(loop):
    """The ground drawn in numpy and the culled links change nothing that matters, the robot's
    hand, fingers and marker dots in view or not; the world's colours are left as found."""
    sim = loop.sim
    fast = SceneRenderer(sim.client, sim.ground, [sim.body])
    assert fast.ground is not None and fast.ground.body_uid == sim.ground
    colours = [pybullet.getVisualShapeData(b, physicsClientId=sim.client) for b in (sim.ground, sim.body)]
    robot_pixels = []
    for seed in range(6):
        _set_configuration(loop, seed)
        T = loop.true_camera_placement()
        if seed % 2:  # look around: other links enter and leave the view
            T = T * pin.SE3(pin.rpy.rpyToMatrix(*np.random.default_rng(seed).uniform(-0.6, 0.6, 3)), np.zeros(3))
        plain = render_camera(sim.client, loop.camera, T.homogeneous)
        _assert_same_as_tinyrenderer(fast.render(loop.camera, T.homogeneous), plain, sim.body)
        robot_pixels.append(np.count_nonzero(plain.segmentation == sim.body))
    assert sum(n > 100 for n in robot_pixels) >= 4  # the robot in most of these views
    assert [pybullet.getVisualShapeData(b, physicsClientId=sim.client) for b in (sim.ground, sim.body)] == colours
    # With shadows TinyRenderer draws everything itself: bitwise its image.
    _assert_identical(fast.render(loop.camera, T.homogeneous, shadow=True),
                      render_camera(sim.client, loop.camera, T.homogeneous, shadow=True))


def test_frames_come_back_in_order_and_queue_is_bounded(loop, renderer):
    requests = []
    T_world_camera = loop.true_camera_placement()
    for k in range(3):  # the target at three places in front of the camera
        loop.sim.move_target(T_world_camera.act(np.array([-0.2 + 0.2 * k, 0.0, 1.0])))
        requests.append(_frame_request(loop))
    renderer.submit(200, *requests[0])
    renderer.submit(201, *requests[1])
    with pytest.raises(RenderProcessError, match="in flight"):
        renderer.submit(202, *requests[2])
    with pytest.raises(ValueError, match="in order"):
        renderer.result(201)
    first = renderer.result(200)
    with pytest.raises(ValueError, match="increase"):
        renderer.submit(150, *requests[2])
    renderer.submit(202, *requests[2])
    deadline = time.perf_counter() + 20.0
    while not renderer.poll() and time.perf_counter() < deadline:  # poll() never blocks
        time.sleep(0.005)
    assert renderer.poll()
    second, third = renderer.result(201), renderer.result(202)
    assert not renderer.poll()  # nothing pending
    assert renderer.in_flight == 0
    # Each image is that of its own request: the target is where that request put it.
    detector = ColorBlobDetector(loop.camera, loop.cfg.target.radius_m)
    u = [detector.detect(image.rgb, image.depth_m).u_px for image in (first, second, third)]
    assert u[0] < u[1] < u[2]
    _assert_identical(third, _render_request_in_process(loop, requests[2]))


def _render_request_in_process(loop, request):
    """Render in the parent's world after putting it in the requested state."""
    sim = loop.sim
    q, base, moving, T = request
    names = render_joint_names(sim.client, sim.body)
    pybullet.resetBasePositionAndOrientation(sim.body, base[:3].tolist(), base[3:].tolist(),
                                             physicsClientId=sim.client)
    for jid, angle in zip(joint_ids_by_name(sim.client, sim.body, names), q):
        pybullet.resetJointState(sim.body, jid, float(angle), physicsClientId=sim.client)
    sim.move_target(moving["target"])
    return sim.render(loop.camera, pin.SE3(T), loop.cfg.camera.shadows)


def test_pipe_transport_and_close_leave_nothing_behind(loop):
    sim = loop.sim
    request = _frame_request(loop)
    expected = _render_request_in_process(loop, request)
    rp = RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body),
                       transport="pipe", max_in_flight=1, timeout_s=20.0)
    pid = rp.pid
    rp.submit(0, *request)
    image = rp.result(0)
    _assert_identical(image, expected)
    image.rgb[0, 0] = 0  # writable, owned by the caller
    rp.close()
    rp.close()  # idempotent
    assert not rp.is_alive()
    assert pid not in [p.pid for p in multiprocessing.active_children()]
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # gone and reaped
    with pytest.raises(RenderProcessError, match="closed"):
        rp.submit(1, *request)


def test_close_frees_shared_memory(loop):
    sim = loop.sim
    with RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body)) as rp:
        shm_path = f"/dev/shm/{rp._shm.name}"
        pid = rp.pid
        assert os.path.exists(shm_path)
    assert not os.path.exists(shm_path)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_killed_child_gives_a_clear_error_not_a_hang(loop):
    sim = loop.sim
    request = _frame_request(loop)
    rp = RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body), timeout_s=30.0)
    rp.submit(0, *request)
    os.kill(rp.pid, signal.SIGKILL)
    t0 = time.perf_counter()
    with pytest.raises(RenderProcessError, match=r"died \(exit code -9\)"):
        rp.result(0)
    assert time.perf_counter() - t0 < 5.0  # noticed from the process sentinel, not the timeout
    with pytest.raises(RenderProcessError, match="unusable"):
        rp.submit(1, *request)
    rp.close()
    assert not rp.is_alive()


def test_child_killed_while_idle_is_reported_at_the_next_frame(loop):
    sim = loop.sim
    request = _frame_request(loop)
    rp = RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body), timeout_s=30.0)
    os.kill(rp.pid, signal.SIGKILL)
    rp._proc.join(5.0)
    t0 = time.perf_counter()
    with pytest.raises(RenderProcessError, match=r"died \(exit code -9\)"):
        rp.submit(0, *request)  # the pipe may still take the bytes: then result() says it
        rp.result(0)
    assert time.perf_counter() - t0 < 5.0
    rp.close()


def test_child_failure_reports_its_traceback(loop):
    scene = scene_from_closed_loop(loop)
    bad = SceneDescription("/nonexistent/robot.urdf", scene.camera, scene.ground, scene.objects)
    with pytest.raises(RenderProcessError, match="failed during start-up") as info:
        RenderProcess(bad, ["NECK_P"], timeout_s=5.0, startup_timeout_s=30.0)
    assert "Traceback" in str(info.value) and "loadURDF" in str(info.value)


def test_bad_requests_are_refused_in_the_parent(loop, renderer):
    q, base, moving, T = _frame_request(loop)
    with pytest.raises(ValueError, match="angles"):
        renderer.submit(300, q[:-1], base, moving, T)
    with pytest.raises(ValueError, match="not a moving object"):
        renderer.submit(300, q, base, {"wall": [0, 0, 0]}, T)
    with pytest.raises(ValueError, match="4x4"):
        renderer.submit(300, q, base, moving, np.eye(3))
    assert renderer.in_flight == 0


def test_a_dropped_renderer_stops_its_child(loop):
    """Without close(): collecting the object (or the interpreter's exit) stops the child."""
    sim = loop.sim
    rp = RenderProcess(scene_from_closed_loop(loop), render_joint_names(sim.client, sim.body))
    proc = rp._proc
    del rp
    gc.collect()
    proc.join(5.0)
    assert not proc.is_alive()


def _report_sigint_disposition(conn) -> None:
    conn.send(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)  # before any import of ours


def test_children_start_deaf_to_ctrl_c_and_the_parent_keeps_its_handler():
    """A Ctrl-C to the process group while a spawned child still imports must not reach it
    (vsdemo.child_process); the parent's own handler is back once the child is started."""
    from vsdemo.child_process import start_deaf_to_ctrl_c

    ctx = multiprocessing.get_context("spawn")
    parent_conn, child_conn = ctx.Pipe()
    before = signal.getsignal(signal.SIGINT)
    child = ctx.Process(target=_report_sigint_disposition, args=(child_conn,))
    start_deaf_to_ctrl_c(child)
    try:
        assert parent_conn.poll(60) and parent_conn.recv() is True
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        child.join(timeout=10)
    plain = ctx.Process(target=_report_sigint_disposition, args=(child_conn,))
    signal.signal(signal.SIGINT, signal.default_int_handler)  # (pytest itself may run with SIGINT ignored)
    try:
        plain.start()  # the control: a plain start has Python's KeyboardInterrupt handler
    finally:
        signal.signal(signal.SIGINT, before)
    try:
        assert parent_conn.poll(60) and parent_conn.recv() is False
    finally:
        plain.join(timeout=10)


def test_the_render_process_starts_deaf_to_ctrl_c(loop, monkeypatch):
    import vsdemo.render_process as render_process

    started = []
    real = render_process.start_deaf_to_ctrl_c
    monkeypatch.setattr(render_process, "start_deaf_to_ctrl_c", lambda p: (started.append(p.name), real(p)))
    rp = RenderProcess(scene_from_closed_loop(loop), render_joint_names(loop.sim.client, loop.sim.body),
                       transport="pipe", max_in_flight=1, timeout_s=20.0)
    rp.close()
    assert started == ["vsdemo-render"]
