"""The robot's camera rendered in a second process, off the control loop's critical path.

Why: PyBullet holds the GIL in ``getCameraImage`` (a 320x240 frame of the head camera costs
~20-30 ms on the 2-core machine) and in ``stepSimulation``, so a thread does not help. A
``spawn`` child with its own DIRECT client holds a copy of the scene (ground, robot, static and
moving objects); for each frame the parent sends the robot's exact PyBullet state (base pose as
PyBullet holds it, every movable joint's angle), the moving objects' poses and the camera pose,
and gets the rendered :class:`vsdemo.render.CameraImage` back through shared memory.

Exactness: the child renders with :class:`vsdemo.render.SceneRenderer`, as Simulation.render
does (same projection, row-offset compensation, depth conversion, ground drawn in numpy, culled
links), on a world built in the same order, so its
images are bitwise IDENTICAL to the in-process render for the same state, RGB, depth and
segmentation (same body uids) alike; tests/test_render_process.py checks it. That needs the
exact state: the base pose of ``getBasePositionAndOrientation`` (PyBullet's inertial frame, NOT
the URDF link frame: converting would round) and the angles of every movable joint:
:func:`read_render_state` reads exactly that. Fixed links (cameras, marker dots, the locked
fingers) follow.

Protocol (lock-step, deterministic): ``submit(k, ...)`` returns at once (~0.1 ms); the child
renders frames in submission order; ``result(k)`` returns frame k, waiting if it is not done.
Which frame the controller uses at which tick is therefore decided by the caller's schedule,
never by timing: headless runs stay deterministic. At most ``max_in_flight`` frames are pending.

Failure: a child that dies or stops answering raises :class:`RenderProcessError` (a
RuntimeError) in the parent, with the child's traceback when it has one; every wait has a
timeout, nothing hangs. ``close()`` (also a context manager and atexit) stops the child.

Optionally the child also runs detectors (``detectors=[DetectorSpec(...)]``, any picklable
object with ``detect(rgb, depth_m)``, e.g. :class:`vsdemo.vision.ColorBlobDetector`): the
measurements (noise-free; add pixel noise in the parent to keep its random stream) come back
with the frame (:meth:`RenderProcess.result_frame`).

No pinocchio here (the child imports this module: keep its start-up light).
"""

from __future__ import annotations

import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import time
import traceback
import weakref
from collections import deque
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any, Mapping, Sequence

import numpy as np

from vsdemo.camera import PinholeCamera
from vsdemo.child_process import start_deaf_to_ctrl_c
from vsdemo.quiet_pybullet import pybullet
from vsdemo.render import CameraImage, SceneRenderer

# vsdemo.sim.Simulation._make_ground's visual (a thin box; its collision is a plane). Kept equal
# to it by hand; scene_from_simulation reads the real values from PyBullet instead.
GROUND_HALF_EXTENTS_M = (20.0, 20.0, 0.001)
GROUND_RGBA = (0.55, 0.57, 0.6, 1.0)

_CMD_CLOSE = 0
_CMD_RENDER = 1
_IDENTITY_QUAT = (0.0, 0.0, 0.0, 1.0)


class RenderProcessError(RuntimeError):
    """The render process died, failed, or did not answer in time."""


# ----------------------------------------------------------------------------- scene description


@dataclass(frozen=True)
class SceneObject:
    """A body of the scene other than the ground and the robot.

    kind: "sphere" (size = (radius,)) or "box" (size = half extents (hx, hy, hz)) [m].
    rgba: colour as given to createVisualShape. position_m, orientation_xyzw: initial pose.
    moving: its pose is sent with every frame (``submit(..., moving_object_positions)``).
    collision: created with a collision shape too (as Simulation.add_box); no effect on images.
    body_uid: its uid in the parent's world; the child checks it gets the same (segmentation).
    """

    name: str
    kind: str
    size: tuple[float, ...]
    rgba: tuple[float, float, float, float]
    position_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation_xyzw: tuple[float, float, float, float] = _IDENTITY_QUAT
    moving: bool = False
    collision: bool = False
    body_uid: int | None = None

    def __post_init__(self) -> None:
        expected = {"sphere": 1, "box": 3}
        if self.kind not in expected:
            raise ValueError(f"SceneObject {self.name!r}: kind must be 'sphere' or 'box', got {self.kind!r}")
        if len(self.size) != expected[self.kind] or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ValueError(
                f"SceneObject {self.name!r}: a {self.kind} needs {expected[self.kind]} positive size(s), got {self.size!r}"
            )
        if len(self.rgba) != 4 or len(self.position_m) != 3 or len(self.orientation_xyzw) != 4:
            raise ValueError(f"SceneObject {self.name!r}: rgba/orientation need 4 numbers, position 3")


@dataclass(frozen=True)
class GroundSpec:
    """The ground as Simulation._make_ground builds it: a collision plane, a thin visual box."""

    half_extents_m: tuple[float, float, float] = GROUND_HALF_EXTENTS_M
    rgba: tuple[float, float, float, float] = GROUND_RGBA
    collision_plane: bool = True


@dataclass(frozen=True)
class SceneDescription:
    """Everything the child needs to rebuild the rendered world (picklable).

    Bodies are created in uid order (ground_uid, robot_uid and each object's body_uid; when
    the uids are None: ground, robot, then the objects as listed), as in the parent's world, so
    that the segmentation images (body uids) agree.
    """

    urdf_path: str
    camera: PinholeCamera
    ground: GroundSpec | None = field(default_factory=GroundSpec)
    objects: tuple[SceneObject, ...] = ()
    shadows: bool = False
    ground_uid: int | None = 0
    robot_uid: int | None = 1

    def __post_init__(self) -> None:
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise ValueError(f"SceneDescription: object names must be unique, got {names}")

    @property
    def moving_names(self) -> list[str]:
        return [o.name for o in self.objects if o.moving]


@dataclass(frozen=True)
class DetectorSpec:
    """A detector the child runs on each frame: ``detector.detect(rgb, depth_m or None)``."""

    name: str
    detector: Any
    use_depth: bool = True


def _quantized_rgba(rgba) -> tuple[float, ...]:
    return tuple(float(c) for c in rgba)


def scene_from_simulation(
    sim,
    camera: PinholeCamera,
    shadows: bool = False,
    names: Mapping[int, str] | None = None,
    moving: Sequence[str] = ("target",),
) -> SceneDescription:
    """The scene of a :class:`vsdemo.sim.Simulation`, read from PyBullet itself (shapes,
    colours, poses, uids), so that it cannot drift from what sim.py builds.

    names: body uid -> object name (default: ``sim.target`` -> "target", others "body<uid>");
    moving: names of the objects whose poses will be sent with each frame.
    """
    client = sim.client
    names = dict(names or {})
    if getattr(sim, "target", None) is not None:
        names.setdefault(sim.target, "target")
    ground = None
    objects = []
    for i in range(pybullet.getNumBodies(physicsClientId=client)):
        uid = pybullet.getBodyUniqueId(i, physicsClientId=client)
        if uid == sim.body:
            continue
        shapes = pybullet.getVisualShapeData(uid, physicsClientId=client)
        if len(shapes) != 1:
            raise ValueError(f"body {uid}: expected one visual shape, got {len(shapes)}")
        _, link, geometry, dims, _, local_pos, local_orn, rgba = shapes[0]
        if link != -1 or any(local_pos) or tuple(local_orn) != _IDENTITY_QUAT:
            raise ValueError(f"body {uid}: only base visuals at the body origin are supported")
        has_collision = len(pybullet.getCollisionShapeData(uid, -1, physicsClientId=client)) > 0
        if uid == sim.ground:
            if geometry != pybullet.GEOM_BOX:
                raise ValueError(f"ground: expected a visual box, got geometry {geometry}")
            ground = GroundSpec(tuple(0.5 * float(d) for d in dims), _quantized_rgba(rgba), has_collision)
            continue
        pos, orn = pybullet.getBasePositionAndOrientation(uid, physicsClientId=client)
        if geometry == pybullet.GEOM_SPHERE:
            kind, size = "sphere", (float(dims[0]),)
        elif geometry == pybullet.GEOM_BOX:
            kind, size = "box", tuple(0.5 * float(d) for d in dims)
        else:
            raise ValueError(f"body {uid}: unsupported visual geometry {geometry}")
        name = names.get(uid, f"body{uid}")
        objects.append(
            SceneObject(name, kind, size, _quantized_rgba(rgba), tuple(pos), tuple(orn), name in moving,
                        has_collision, uid)
        )
    unknown = set(moving) - {o.name for o in objects} - {"target"}  # "target": the default, may be absent
    if unknown:
        raise ValueError(f"moving objects not in the scene: {sorted(unknown)}")
    return SceneDescription(str(sim.robot.sim_urdf_path), camera, ground, tuple(objects), bool(shadows),
                            sim.ground, sim.body)


def scene_from_closed_loop(loop) -> SceneDescription:
    """The scene of a :class:`vsdemo.loop.ClosedLoop` (call it once every object is added,
    i.e. after the constructor): target (moving), landmark, wall; its camera and shadows."""
    names = {}
    for attr, name in (("landmark_body", "landmark"), ("wall_body", "wall")):
        uid = getattr(loop, attr, None)
        if uid is not None:
            names[uid] = name
    return scene_from_simulation(loop.sim, loop.camera, loop.cfg.camera.shadows, names)


def render_joint_names(client_id: int, body: int) -> list[str]:
    """Every movable (non-fixed) joint of a body, in PyBullet's index order: the joints to
    mirror for an exact image."""
    out = []
    for j in range(pybullet.getNumJoints(body, physicsClientId=client_id)):
        info = pybullet.getJointInfo(body, j, physicsClientId=client_id)
        if info[2] != pybullet.JOINT_FIXED:
            out.append(info[1].decode())
    return out


def joint_ids_by_name(client_id: int, body: int, joint_names: Sequence[str]) -> list[int]:
    index = {}
    for j in range(pybullet.getNumJoints(body, physicsClientId=client_id)):
        index[pybullet.getJointInfo(body, j, physicsClientId=client_id)[1].decode()] = j
    missing = [n for n in joint_names if n not in index]
    if missing:
        raise ValueError(f"joints not in the robot: {missing}")
    return [index[n] for n in joint_names]


def read_render_state(client_id: int, body: int, joint_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(joint angles (n,) of ``joint_ids``, base pose (7,) xyz + quaternion xyzw) exactly as
    PyBullet holds them (the base pose is that of its inertial frame: pass it to submit as is)."""
    pos, quat = pybullet.getBasePositionAndOrientation(body, physicsClientId=client_id)
    states = pybullet.getJointStates(body, joint_ids, physicsClientId=client_id)
    return np.array([s[0] for s in states]), np.array([*pos, *quat])


# ----------------------------------------------------------------------------- buffers


def _layout(camera: PinholeCamera) -> tuple[list[tuple[str, tuple, np.dtype, int]], int]:
    """[(name, shape, dtype, byte offset)], bytes per frame (64-byte aligned fields)."""
    H, W = camera.height, camera.width
    fields, offset = [], 0
    for name, shape, dtype in (("rgb", (H, W, 3), np.uint8), ("depth_m", (H, W), np.float32),
                               ("segmentation", (H, W), np.int32)):
        fields.append((name, shape, np.dtype(dtype), offset))
        offset += -(-int(np.prod(shape)) * np.dtype(dtype).itemsize // 64) * 64
    return fields, offset


def _views(buffer, base: int, fields) -> dict[str, np.ndarray]:
    return {name: np.ndarray(shape, dtype, buffer=buffer, offset=base + off) for name, shape, dtype, off in fields}


# ----------------------------------------------------------------------------- the child


def _build_world(client: int, scene: SceneDescription) -> tuple[int, dict[str, int], int | None]:
    """Create the scene's bodies in uid order; return the robot's uid, object name -> uid and the
    ground's uid (None without a ground)."""
    items = []
    if scene.ground is not None:
        items.append((scene.ground_uid, "ground", scene.ground))
    items.append((scene.robot_uid, "robot", None))
    items.extend((o.body_uid, "object", o) for o in scene.objects)
    if all(uid is not None for uid, _, _ in items):
        items.sort(key=lambda item: item[0])
    robot, uids, ground = -1, {}, None
    for expected_uid, what, spec in items:
        if what == "ground":
            collision = (pybullet.createCollisionShape(pybullet.GEOM_PLANE, physicsClientId=client)
                         if spec.collision_plane else -1)
            visual = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=list(spec.half_extents_m),
                                                rgbaColor=list(spec.rgba), physicsClientId=client)
            uid = ground = pybullet.createMultiBody(0, collision, visual, basePosition=[0, 0, 0], physicsClientId=client)
        elif what == "robot":
            uid = robot = pybullet.loadURDF(scene.urdf_path, flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
                                            physicsClientId=client)
        else:
            if spec.kind == "sphere":
                shape = dict(shapeType=pybullet.GEOM_SPHERE, radius=spec.size[0])
            else:
                shape = dict(shapeType=pybullet.GEOM_BOX, halfExtents=list(spec.size))
            collision = pybullet.createCollisionShape(**shape, physicsClientId=client) if spec.collision else -1
            visual = pybullet.createVisualShape(**shape, rgbaColor=list(spec.rgba), physicsClientId=client)
            uid = pybullet.createMultiBody(0, collision, visual, basePosition=list(spec.position_m),
                                           baseOrientation=list(spec.orientation_xyzw), physicsClientId=client)
            uids[spec.name] = uid
        if expected_uid is not None and uid != expected_uid:
            raise RuntimeError(f"render process: {what} got body uid {uid}, the parent's world has {expected_uid}")
    return robot, uids, ground


def _child_main(conn, scene: SceneDescription, joint_names: list[str], shm_name: str | None, slots: int,
                detectors: list[DetectorSpec]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle (also when
    # started from another thread than the main one: see vsdemo.child_process)
    shm, slot_views, views = None, [], None
    try:
        if detectors:
            import cv2

            cv2.setNumThreads(1)  # one core is the parent's
        client = pybullet.connect(pybullet.DIRECT)
        robot, uids, ground = _build_world(client, scene)
        joint_ids = joint_ids_by_name(client, robot, joint_names)
        # Movable joints not mirrored stay at 0 (nothing steps this world: they never move).
        for j in range(pybullet.getNumJoints(robot, physicsClientId=client)):
            if pybullet.getJointInfo(robot, j, physicsClientId=client)[2] != pybullet.JOINT_FIXED:
                pybullet.resetJointState(robot, j, 0.0, 0.0, physicsClientId=client)
        moving_uids = [uids[name] for name in scene.moving_names]
        renderer = SceneRenderer(client, ground, [robot])
        fields, frame_bytes = _layout(scene.camera)
        if shm_name is not None:
            shm = shared_memory.SharedMemory(name=shm_name)
            slot_views = [_views(shm.buf, s * frame_bytes, fields) for s in range(slots)]
        n = len(joint_ids)
        m = len(moving_uids)
        conn.send(("ready", os.getpid()))
        while True:
            try:
                message = conn.recv_bytes()
            except EOFError:
                return  # the parent went away
            header = np.frombuffer(message, dtype=np.int64, count=3)
            if header[0] == _CMD_CLOSE:
                return
            frame_index, slot = int(header[1]), int(header[2])
            payload = np.frombuffer(message, dtype=np.float64, offset=24)
            t0 = time.perf_counter()
            base = payload[:7]
            pybullet.resetBasePositionAndOrientation(robot, base[:3].tolist(), base[3:7].tolist(),
                                                     physicsClientId=client)
            q = payload[7 : 7 + n]
            pybullet.resetJointStatesMultiDof(robot, joint_ids, [[a] for a in q.tolist()],
                                              physicsClientId=client)
            poses = payload[7 + n : 7 + n + 7 * m].reshape(m, 7)
            for uid, pose in zip(moving_uids, poses):
                if np.all(np.isfinite(pose)):
                    pybullet.resetBasePositionAndOrientation(uid, pose[:3].tolist(), pose[3:].tolist(),
                                                             physicsClientId=client)
            T = payload[7 + n + 7 * m :].reshape(4, 4)
            t1, c1 = time.perf_counter(), time.thread_time()
            image = renderer.render(scene.camera, T, shadow=scene.shadows)
            t2, c2 = time.perf_counter(), time.thread_time()
            measurements = {}
            for spec in detectors:
                measurements[spec.name] = spec.detector.detect(image.rgb, image.depth_m if spec.use_depth else None)
            t3 = time.perf_counter()
            timings = {"mirror_s": t1 - t0, "render_s": t2 - t1, "render_cpu_s": c2 - c1, "detect_s": t3 - t2}
            if shm is not None:
                views = slot_views[slot]
                views["rgb"][...] = image.rgb
                views["depth_m"][...] = image.depth_m
                views["segmentation"][...] = image.segmentation
                timings["copy_s"] = time.perf_counter() - t3
                timings["done_perf_counter"] = time.perf_counter()  # same clock as the parent's
                conn.send(("done", frame_index, timings, measurements))
            else:
                timings["done_perf_counter"] = time.perf_counter()
                conn.send(("done", frame_index, timings, measurements))
                conn.send_bytes(b"".join((image.rgb.tobytes(), image.depth_m.tobytes(), image.segmentation.tobytes())))
    except BaseException:  # noqa: BLE001 - everything goes back to the parent
        try:
            conn.send(("error", traceback.format_exc()))
        except Exception:  # noqa: BLE001
            pass
    finally:
        if shm is not None:
            slot_views = views = None  # no view may outlive the mapping
            try:
                shm.close()
            except BufferError:
                pass


# ----------------------------------------------------------------------------- the parent


@dataclass
class RenderedFrame:
    """One frame back from the child: the image, the detections (if detectors were given,
    noise-free) and the child's timings [s] (mirror_s, render_s and its CPU time render_cpu_s,
    detect_s, copy_s with "shm";
    done_perf_counter: when it finished, on the parent's time.perf_counter clock)."""

    frame_index: int
    image: CameraImage
    measurements: dict[str, Any]
    timings: dict[str, float]


def _close_process(proc, conn, shm, timeout_s: float) -> None:
    """Stop the child (ask, then terminate, then kill) and free the shared memory. Idempotent."""
    try:
        if proc is not None and proc.is_alive() and conn is not None:
            try:
                conn.send_bytes(np.array([_CMD_CLOSE, 0, 0], dtype=np.int64).tobytes())
            except (OSError, ValueError):
                pass
            proc.join(timeout_s)
        if proc is not None and proc.is_alive():
            proc.terminate()
            proc.join(timeout_s)
        if proc is not None and proc.is_alive():
            proc.kill()
            proc.join(timeout_s)
    finally:
        if conn is not None:
            conn.close()
        if shm is not None:
            try:
                shm.close()
            except BufferError:
                pass  # views still alive in the parent object (atexit): unlinking is what matters
            try:
                shm.unlink()
            except FileNotFoundError:
                pass


class RenderProcess:
    """Renders a scene's camera in a ``spawn`` child process (see the module docstring).

    scene: the world to rebuild (see scene_from_closed_loop / scene_from_simulation);
    joint_names: the PyBullet joints whose angles each submit() carries, in that order
    (render_joint_names gives all movable joints, which an exact image needs);
    max_in_flight: frames submitted and not yet collected (1 = strictly one at a time);
    transport: "shm" (shared memory, default) or "pipe" (image bytes through the pipe);
    detectors: run in the child on every frame (results in result_frame().measurements);
    timeout_s: longest wait for one frame (or the start-up, ``startup_timeout_s``) before
    RenderProcessError; wait_ready: block in the constructor until the child has built its world.
    """

    def __init__(
        self,
        scene: SceneDescription,
        joint_names: Sequence[str],
        max_in_flight: int = 2,
        transport: str = "shm",
        detectors: Sequence[DetectorSpec] = (),
        timeout_s: float = 10.0,
        startup_timeout_s: float = 60.0,
        wait_ready: bool = True,
    ):
        if transport not in ("shm", "pipe"):
            raise ValueError(f"transport must be 'shm' or 'pipe', got {transport!r}")
        if int(max_in_flight) < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight!r}")
        self.scene = scene
        self.camera = scene.camera
        self.joint_names = list(joint_names)
        self.max_in_flight = int(max_in_flight)
        self.transport = transport
        self.timeout_s = float(timeout_s)
        self.startup_timeout_s = float(startup_timeout_s)
        self._moving = scene.moving_names
        self._fields, self._frame_bytes = _layout(scene.camera)
        self._pending: deque[tuple[int, int, np.ndarray]] = deque()  # (frame_index, slot, T)
        self._submitted = 0
        self._last_index: int | None = None
        self._ready = False
        self._broken: str | None = None
        self._shm = None
        self._proc = None
        self._conn = None
        ctx = multiprocessing.get_context("spawn")
        if transport == "shm":
            self._shm = shared_memory.SharedMemory(create=True, size=self._frame_bytes * self.max_in_flight)
        self._slot_views = [_views(self._shm.buf, s * self._frame_bytes, self._fields)
                            for s in range(self.max_in_flight)] if self._shm is not None else []
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        self._conn = parent_conn
        self._proc = ctx.Process(
            target=_child_main,
            args=(child_conn, scene, self.joint_names, self._shm.name if self._shm else None,
                  self.max_in_flight, list(detectors)),
            name="vsdemo-render",
            daemon=True,
        )
        try:
            start_deaf_to_ctrl_c(self._proc)
        except BaseException:
            del self._slot_views
            _close_process(None, parent_conn, self._shm, 0.0)
            raise
        finally:
            child_conn.close()
        # Runs at close(), when the object is collected, or at interpreter exit (finalize's atexit),
        # whichever comes first; it holds no reference to self.
        self._finalizer = weakref.finalize(self, _close_process, self._proc, self._conn, self._shm, 2.0)
        if wait_ready:
            self.wait_ready()

    # --------------------------------------------------------------- life cycle

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def is_alive(self) -> bool:
        return self._proc is not None and self._proc.is_alive()

    def wait_ready(self, timeout_s: float | None = None) -> None:
        """Block until the child has built its world (raises RenderProcessError if it fails)."""
        if self._ready:
            return
        message = self._receive(self.startup_timeout_s if timeout_s is None else timeout_s, "start-up")
        if message[0] != "ready":
            self._fail(f"unexpected start-up message {message[0]!r}")
        self._ready = True

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the child and free the shared memory (idempotent). Frames in flight are dropped."""
        self._pending.clear()
        if hasattr(self, "_slot_views"):
            del self._slot_views  # views must go before the shared memory is closed
        self._finalizer.detach()
        _close_process(self._proc, self._conn, self._shm, timeout_s)
        self._broken = self._broken or "closed"

    def __enter__(self) -> "RenderProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --------------------------------------------------------------- frames

    @property
    def in_flight(self) -> int:
        return len(self._pending)

    def submit(
        self,
        frame_index: int,
        joint_positions: Sequence[float] | Mapping[str, float],
        base_pose_xyzquat: Sequence[float],
        moving_object_positions: Mapping[str, Sequence[float]] | None,
        T_world_camera,
    ) -> None:
        """Queue frame ``frame_index`` (strictly increasing); returns at once.

        joint_positions: angles [rad] in the order of ``joint_names`` (or name -> angle for all
        of them); base_pose_xyzquat: the robot base as PyBullet holds it (read_render_state);
        moving_object_positions: name -> xyz [m] or xyz + quaternion xyzw (objects left out keep
        their last pose); T_world_camera: 4x4 pose of the optical frame.
        """
        self._check_usable()
        if len(self._pending) >= self.max_in_flight:
            raise RenderProcessError(
                f"{len(self._pending)} frames already in flight (max_in_flight={self.max_in_flight}): call result() first"
            )
        frame_index = int(frame_index)
        if self._last_index is not None and frame_index <= self._last_index:
            raise ValueError(f"frame indices must increase: {frame_index} after {self._last_index}")
        if not self._ready:
            self.wait_ready()
        n, m = len(self.joint_names), len(self._moving)
        payload = np.empty(7 + n + 7 * m + 16)
        base = np.asarray(base_pose_xyzquat, dtype=float)
        if base.shape != (7,):
            raise ValueError(f"base_pose_xyzquat must have 7 numbers, got shape {base.shape}")
        payload[:7] = base
        if isinstance(joint_positions, Mapping):
            if set(joint_positions) != set(self.joint_names):
                raise ValueError("joint_positions: the mapping must give exactly the joints of joint_names")
            payload[7 : 7 + n] = [joint_positions[name] for name in self.joint_names]
        else:
            q = np.asarray(joint_positions, dtype=float)
            if q.shape != (n,):
                raise ValueError(f"joint_positions must have {n} angles (joint_names), got shape {q.shape}")
            payload[7 : 7 + n] = q
        poses = payload[7 + n : 7 + n + 7 * m].reshape(m, 7)
        poses[:] = np.nan
        for name, pose in (moving_object_positions or {}).items():
            if name not in self._moving:
                raise ValueError(f"{name!r} is not a moving object of the scene (moving: {self._moving})")
            pose = np.asarray(pose, dtype=float)
            i = self._moving.index(name)
            if pose.shape == (3,):
                poses[i, :3], poses[i, 3:] = pose, _IDENTITY_QUAT
            elif pose.shape == (7,):
                poses[i] = pose
            else:
                raise ValueError(f"pose of {name!r} must have 3 or 7 numbers, got shape {pose.shape}")
        T = np.array(T_world_camera, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"T_world_camera must be a finite 4x4 matrix, got shape {T.shape}")
        payload[7 + n + 7 * m :] = T.ravel()
        if not np.all(np.isfinite(payload[: 7 + n])):
            raise ValueError("joint_positions and base_pose_xyzquat must be finite")
        slot = self._submitted % self.max_in_flight
        header = np.array([_CMD_RENDER, frame_index, slot], dtype=np.int64)
        try:
            self._conn.send_bytes(header.tobytes() + payload.tobytes())
        except (OSError, ValueError) as e:
            self._fail_lost(f"sending frame {frame_index}", e)
        self._pending.append((frame_index, slot, T))
        self._submitted += 1
        self._last_index = frame_index

    def poll(self) -> bool:
        """True when the oldest pending frame is rendered (result() will not wait for it)."""
        self._check_usable()
        return bool(self._pending) and self._conn.poll(0)

    def result(self, frame_index: int) -> CameraImage:
        """The image of frame ``frame_index`` (the oldest pending one); waits until it is rendered."""
        return self.result_frame(frame_index).image

    def result_frame(self, frame_index: int) -> RenderedFrame:
        """Like result(), with the child's detections and timings."""
        self._check_usable()
        if not self._pending:
            raise ValueError(f"frame {frame_index} was not submitted (nothing in flight)")
        index, slot, T = self._pending[0]
        if int(frame_index) != index:
            raise ValueError(f"frames come back in order: the next one is {index}, not {frame_index}")
        message = self._receive(self.timeout_s, f"frame {index}")
        if message[0] != "done" or message[1] != index:
            self._fail(f"unexpected answer {message[:2]!r} while waiting for frame {index}")
        _, _, timings, measurements = message
        if self.transport == "shm":
            views = self._slot_views[slot]
            arrays = {name: views[name].copy() for name in ("rgb", "depth_m", "segmentation")}
        else:
            buffer = bytearray(self._frame_bytes)
            size = self._receive_bytes_into(buffer, f"frame {index}")
            arrays = {}
            offset = 0
            for name, shape, dtype, _ in self._fields:
                count = int(np.prod(shape))
                arrays[name] = np.frombuffer(buffer, dtype=dtype, count=count, offset=offset).reshape(shape)
                offset += count * dtype.itemsize
            if offset != size:
                self._fail(f"frame {index}: got {size} bytes of image, expected {offset}")
        self._pending.popleft()
        image = CameraImage(rgb=arrays["rgb"], depth_m=arrays["depth_m"], segmentation=arrays["segmentation"],
                            T_world_camera=T)
        return RenderedFrame(index, image, measurements, timings)

    # --------------------------------------------------------------- plumbing

    def _check_usable(self) -> None:
        if self._broken is not None:
            raise RenderProcessError(f"render process unusable: {self._broken}")

    def _fail(self, reason: str):
        self._broken = reason
        self._pending.clear()
        if hasattr(self, "_slot_views"):
            del self._slot_views
        if self._finalizer.detach() is not None:
            _close_process(self._proc, self._conn, self._shm, 1.0)
        raise RenderProcessError(f"render process (pid {self.pid}): {reason}")

    def _wait_readable(self, timeout_s: float, what: str) -> None:
        ready = multiprocessing.connection.wait([self._conn, self._proc.sentinel], timeout_s)
        if self._conn in ready:
            return
        if self._proc.sentinel in ready:
            self._fail_lost(what, None)
        self._fail(f"no answer for {what} within {timeout_s:g} s")

    def _fail_lost(self, what: str, error: BaseException | None):
        """The child is gone (or its end of the pipe is): say how, with its exit code."""
        self._proc.join(1.0)
        detail = f" ({error!r})" if error is not None else ""
        if self._proc.exitcode is not None:
            self._fail(f"died (exit code {self._proc.exitcode}) while the parent waited for {what}{detail}")
        self._fail(f"connection lost while waiting for {what}{detail}")

    def _receive(self, timeout_s: float, what: str):
        self._wait_readable(timeout_s, what)
        try:
            message = self._conn.recv()
        except (EOFError, OSError) as e:
            self._fail_lost(what, e)
        if message[0] == "error":
            self._fail(f"failed during {what}:\n{message[1]}")
        return message

    def _receive_bytes_into(self, buffer: bytearray, what: str) -> int:
        self._wait_readable(self.timeout_s, what)
        try:
            return self._conn.recv_bytes_into(buffer)
        except (EOFError, OSError) as e:
            self._fail_lost(what, e)
