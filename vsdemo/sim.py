"""The PyBullet world: ground, the free-floating robot, stepping and the command interface.

What the controller may read from here is what a real robot has: joint encoders (q, qd), foot
contact forces (as force sensors would give), and the base pose and twist. The base state is
PyBullet's own: it STANDS IN for an IMU + kinematic state estimator (an approximation: a real
estimator drifts and lags). Everything else (contacts positions of other bodies, the true CoM)
is ground truth for the recorder and the tests, never for the controller.

Command interfaces (``sim.command``):
- ``torque``: joint torques from the QP (inverse dynamics with the QP's contact forces);
- ``position``: joint position/velocity references (the QP's qdd integrated) tracked by
  PyBullet's joint servos, as HRP-4 and Romeo are driven.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .config import RunConfig
from .quiet_pybullet import pybullet
from .render import CameraImage, SceneRenderer
from .robot import Robot, link_hosts
from .vision import TARGET_RGBA


@dataclass
class SimState:
    """One reading of the robot's sensors, in pinocchio's layout."""

    t: float
    q: np.ndarray                 # (nq,) base position, base quaternion (x, y, z, w), joints
    v: np.ndarray                 # (nv,) base linear, angular velocity in the BASE frame, joints
    foot_forces_N: dict[str, np.ndarray] = field(default_factory=dict)  # world frame, per foot


class Simulation:
    def __init__(self, robot: Robot, cfg: RunConfig, q0: np.ndarray):
        self.robot = robot
        self.cfg = cfg
        self.dt = cfg.sim.dt_control_s
        self.substeps = cfg.sim.physics_substeps
        self._physics_steps = 0
        self._queries: dict = {}  # this physics state's queries (see query)
        self.client = pybullet.connect(pybullet.DIRECT)
        p = self._p = _Client(self.client)
        p.setGravity(0, 0, -9.81)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt / self.substeps, numSolverIterations=cfg.sim.solver_iterations
        )
        self.ground = self._make_ground()
        base_pos, base_quat = q0[:3], q0[3:7]
        self.body = p.loadURDF(
            str(robot.sim_urdf_path),
            basePosition=base_pos.tolist(),
            baseOrientation=base_quat.tolist(),
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        )
        self.link_index = {p.getBodyInfo(self.body)[0].decode(): -1}  # PyBullet's links (fixed ones merged)
        self.joint_index: dict[str, int] = {}
        for i in range(p.getNumJoints(self.body)):
            info = p.getJointInfo(self.body, i)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.frame_links = self._frame_links(robot)
        self.joint_ids = [self.joint_index[name] for name in robot.joint_names]
        self.foot_frames = {foot: c.frame for foot, c in robot.contacts.items()}
        self.foot_link_ids = {foot: self.frame_links[frame][0] for foot, frame in self.foot_frames.items()}
        self.torso_link_id = self.frame_links[robot.cfg.torso_link][0]
        for link in self.foot_link_ids.values():
            # Friction anchors stop the slow creep of PyBullet's iterative friction under a
            # standing load (4.3 mm in 8 s without, 0.7 mm with, at 10 solver iterations).
            p.changeDynamics(self.body, link, lateralFriction=cfg.sim.ground_friction, frictionAnchor=1)
        # PyBullet reports the base's inertial frame; keep its offset to return the link frame.
        dyn = p.getDynamicsInfo(self.body, -1)
        self._T_link_inertial = pin.XYZQUATToSE3(np.r_[dyn[3], dyn[4]])
        self._all_links = list(range(p.getNumJoints(self.body)))
        self._link_masses = np.array([p.getDynamicsInfo(self.body, i)[0] for i in [-1, *self._all_links]])
        self.reset(q0)
        # Built here, not at the first frame: its set-up (~0.3-0.8 s: the meshes' bounds) must not
        # land inside a timed run.
        self._renderer = SceneRenderer(self.client, self.ground, [self.body])
        self._external_force: tuple[np.ndarray, float] | None = None  # (force_N, until_t)
        self.last_push_end_s = -math.inf  # when the last push ends (sim time)

    def _frame_links(self, robot: Robot) -> dict[str, tuple[int, pin.SE3]]:
        """Every URDF link -> (the PyBullet link that holds it, its pose in that link's frame).

        A fixed joint's child was merged into the link of the movable joint above it
        (robot.simulator_urdf_text), whose frame is that joint's frame, as in pinocchio."""
        return {name: (-1 if joint is None else self.joint_index[joint], T)
                for name, (joint, T) in link_hosts(robot.model).items()}

    # ------------------------------------------------------------------ world

    def _make_ground(self) -> int:
        p = self._p
        collision = p.createCollisionShape(pybullet.GEOM_PLANE)
        visual = p.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[20, 20, 0.001], rgbaColor=[0.55, 0.57, 0.6, 1]
        )
        ground = p.createMultiBody(0, collision, visual, basePosition=[0, 0, 0])
        p.changeDynamics(ground, -1, lateralFriction=self.cfg.sim.ground_friction)
        return ground

    def reset(self, q0: np.ndarray) -> None:
        """Put the robot at configuration q0 at rest, and set up the motors for the command mode."""
        p = self._p
        # PyBullet places the base's inertial frame: compose the link pose with its offset.
        T_world_inertial = pin.XYZQUATToSE3(q0[:7]) * self._T_link_inertial
        xyzquat = pin.SE3ToXYZQUAT(T_world_inertial)
        p.resetBasePositionAndOrientation(self.body, xyzquat[:3].tolist(), xyzquat[3:].tolist())
        p.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        for jid, angle in zip(self.joint_ids, q0[7:]):
            p.resetJointState(self.body, jid, float(angle), 0.0)
        n = len(self.joint_ids)
        if self.cfg.sim.command == "torque":
            # The default velocity motors must be off or they fight the torques.
            p.setJointMotorControlArray(
                self.body, self.joint_ids, pybullet.VELOCITY_CONTROL, forces=[0.0] * n
            )
        self._physics_steps = 0
        self._queries.clear()

    @property
    def t(self) -> float:
        """Simulated time [s], counted in physics steps (no drift from summing floats)."""
        return self._physics_steps * self.dt / self.substeps

    # ------------------------------------------------------------------ sensors

    def query(self, key, compute):
        """``compute()`` of the current physics state, computed on the first ask of ``key`` and
        kept until the next step or reset (``compute`` must not return None). Why: the force
        sensors and the balance monitor read the same ground contacts several times a tick, and
        the true CoM and the feet's and camera's frames come from one forward-kinematics pass (it
        was one pass for the CoM and one per link frame asked: the monitor took 188 µs a tick on
        gaze_occlusion, now 173, logs bitwise the same); the monitor's balance truth is one such
        query."""
        value = self._queries.get(key)
        if value is None:
            value = self._queries[key] = compute()
        return value

    def _ground_contacts(self) -> tuple:
        return self.query("contacts", lambda: self._p.getContactPoints(bodyA=self.body, bodyB=self.ground))

    def _link_states(self) -> tuple:
        """Every link's state after one forward-kinematics pass (the CoM and each link frame:
        one call instead of one tree walk per link asked)."""
        return self.query("link_states", lambda: self._p.getLinkStates(
            self.body, self._all_links, computeForwardKinematics=1))

    def read_state(self) -> SimState:
        p = self._p
        pos, quat = p.getBasePositionAndOrientation(self.body)
        lin_world, ang_world = p.getBaseVelocity(self.body)
        T_world_inertial = pin.XYZQUATToSE3(np.concatenate([pos, quat]))
        T_world_base = T_world_inertial * self._T_link_inertial.inverse()
        R = T_world_base.rotation
        omega_world = np.asarray(ang_world)
        # Velocity of the base link origin from that of the inertial frame origin.
        # (pin.skew: np.cross costs ~10 µs on 3-vectors)
        v_origin_world = np.asarray(lin_world) + pin.skew(omega_world) @ (
            T_world_base.translation - T_world_inertial.translation
        )
        joint_states = p.getJointStates(self.body, self.joint_ids)
        q = np.empty(self.robot.model.nq)
        v = np.empty(self.robot.model.nv)
        q[:7] = pin.SE3ToXYZQUAT(T_world_base)
        q[7:] = [s[0] for s in joint_states]
        v[:3] = R.T @ v_origin_world
        v[3:6] = R.T @ omega_world
        v[6:] = [s[1] for s in joint_states]
        return SimState(self.t, q, v, self.foot_forces())

    def foot_forces(self) -> dict[str, np.ndarray]:
        """Total contact force on each foot from the ground, world frame [N] (force sensors)."""
        sums = {link: [0.0, 0.0, 0.0] for link in self.foot_link_ids.values()}
        for c in self._ground_contacts():
            total = sums.get(c[3])
            if total is None:
                continue
            # Normal c[7] (from B, the ground, to A, the robot) with force c[9]; friction
            # directions c[11], c[13] with forces c[10], c[12]. Plain floats: a few contacts.
            fn, f1, f2, n, d1, d2 = c[9], c[10], c[12], c[7], c[11], c[13]
            for i in range(3):
                total[i] += fn * n[i] + f1 * d1[i] + f2 * d2[i]
        return {foot: np.array(sums[link]) for foot, link in self.foot_link_ids.items()}

    # ------------------------------------------------------------------ ground truth (recorder, tests)

    def links_touching_ground(self) -> set[int]:
        return {c[3] for c in self._ground_contacts()}

    def non_foot_ground_contact(self) -> bool:
        return bool(self.links_touching_ground() - set(self.foot_link_ids.values()))

    def link_placement(self, link_id: int) -> pin.SE3:
        """World pose of a link's URDF frame (ground truth)."""
        if link_id == -1:
            pos, quat = self._p.getBasePositionAndOrientation(self.body)
            return pin.XYZQUATToSE3(np.concatenate([pos, quat])) * self._T_link_inertial.inverse()

        def compute():
            state = self._link_states()[link_id]  # PyBullet's link i is joint i's child
            return pin.XYZQUATToSE3(np.concatenate([state[4], state[5]]))
        return self.query(("link", link_id), compute).copy()

    def frame_placement(self, name: str) -> pin.SE3:
        """World pose of any URDF link's frame, merged ones included (ground truth)."""
        link, T_link_frame = self.frame_links[name]
        return self.link_placement(link) * T_link_frame

    def sole_centers(self) -> dict[str, np.ndarray]:
        """World position of each sole's bottom-face centre (ground truth: slip metric)."""
        centre = np.asarray(self.robot.cfg.sole.center_in_ankle_m)
        return {foot: self.frame_placement(frame).act(centre) for foot, frame in self.foot_frames.items()}

    def sole_corner_positions_in_contact(self) -> np.ndarray:
        """(k, 3) world positions of the sole corners of the feet touching the ground."""
        touching = self.links_touching_ground()
        points = []
        for foot, link in self.foot_link_ids.items():
            if link in touching:
                T = self.frame_placement(self.foot_frames[foot])
                points.append(self.robot.contacts[foot].corners_in_frame @ T.rotation.T + T.translation)
        return np.concatenate(points) if points else np.zeros((0, 3))

    def com_position(self) -> np.ndarray:
        """The simulated robot's true centre of mass [m] (ground truth, for tests/metrics)."""
        base_com = self._p.getBasePositionAndOrientation(self.body)[0]
        link_coms = [s[0] for s in self._link_states()]
        return self._link_masses @ np.array([base_com, *link_coms]) / self._link_masses.sum()

    def total_mass(self) -> float:
        return float(self._link_masses.sum())

    # ------------------------------------------------------------------ scene objects, camera

    def add_sphere(self, radius_m: float, position_m, rgba) -> int:
        """A visual-only sphere (no mass, no collision), e.g. a target or a landmark."""
        visual = self._p.createVisualShape(pybullet.GEOM_SPHERE, radius=radius_m, rgbaColor=list(rgba))
        return self._p.createMultiBody(0, -1, visual, basePosition=list(position_m))

    def add_box(self, center_m, half_extents_m, rgba) -> int:
        """A static box with collision (a wall)."""
        collision = self._p.createCollisionShape(pybullet.GEOM_BOX, halfExtents=list(half_extents_m))
        visual = self._p.createVisualShape(pybullet.GEOM_BOX, halfExtents=list(half_extents_m), rgbaColor=list(rgba))
        return self._p.createMultiBody(0, collision, visual, basePosition=list(center_m))

    def add_target(self, radius_m: float, position_m, rgba=TARGET_RGBA) -> int:
        """The target the camera looks at (the paper's interactive marker)."""
        self.target = self.add_sphere(radius_m, position_m, rgba)
        return self.target

    def move_target(self, position_m) -> None:
        self._p.resetBasePositionAndOrientation(self.target, list(position_m), [0, 0, 0, 1])

    def body_position(self, body: int) -> np.ndarray:
        return np.asarray(self._p.getBasePositionAndOrientation(body)[0])

    def target_position(self) -> np.ndarray:
        return self.body_position(self.target)

    def render(self, camera: PinholeCamera, T_world_camera: pin.SE3, shadows: bool = False) -> CameraImage:
        """The image render_camera gives, made cheaper (vsdemo.render.SceneRenderer: the ground
        drawn in numpy, the robot's links outside the view skipped)."""
        return self._renderer.render(camera, T_world_camera.homogeneous, shadow=shadows)

    # ------------------------------------------------------------------ actuation

    def apply_torques(self, tau_Nm: np.ndarray) -> None:
        self._p.setJointMotorControlArray(
            self.body, self.joint_ids, pybullet.TORQUE_CONTROL, forces=tau_Nm.tolist()
        )

    def apply_joint_references(self, q_ref: np.ndarray, v_ref: np.ndarray) -> None:
        n = len(self.joint_ids)
        self._p.setJointMotorControlArray(
            self.body, self.joint_ids, pybullet.POSITION_CONTROL,
            targetPositions=q_ref.tolist(), targetVelocities=v_ref.tolist(),
            positionGains=[self.robot.cfg.position_gain] * n,
            velocityGains=[self.robot.cfg.velocity_gain] * n,
            forces=self.robot.tau_max.tolist(),
        )

    def push(self, force_N: np.ndarray, duration_s: float) -> None:
        """Apply a force at the torso's centre of mass for ``duration_s`` (world frame)."""
        self._external_force = (np.asarray(force_N, dtype=float), self.t + duration_s)
        self.last_push_end_s = self.t + duration_s

    def step(self) -> None:
        """Advance one control period (``physics_substeps`` physics steps)."""
        try:
            for _ in range(self.substeps):
                if self._external_force is not None:
                    force, until = self._external_force
                    if self.t < until - 1e-9:
                        pos = self._p.getLinkState(self.body, self.torso_link_id)[0]
                        self._p.applyExternalForce(
                            self.body, self.torso_link_id, force.tolist(), pos, pybullet.WORLD_FRAME
                        )
                    else:
                        self._external_force = None
                self._p.stepSimulation()
                self._physics_steps += 1
        finally:  # a failed step too: the queries were of a state that is gone
            self._queries.clear()

    def close(self) -> None:
        if pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)


class _Client:
    """Binds every pybullet call to one physics client (several worlds may coexist)."""

    def __init__(self, client: int):
        self._client = client

    def __getattr__(self, name):  # called once per name: the bound call is kept as an attribute
        bound = functools.partial(getattr(pybullet, name), physicsClientId=self._client)
        setattr(self, name, bound)
        return bound
