"""RobotState: the pinocchio quantities of one control tick, computed once, read-only after.

Frame quantities (Jacobian, twist, drifts) are computed on first use and cached until the next
:meth:`RobotState.update`: the camera frame's Jacobian and drift serve the gaze task and every
image-bound row, each foot's Jacobian the contact rows, at one pinocchio call per tick each.
Cached arrays are read-only (a caller writing into one would corrupt the others' terms). What
``placement`` returns, and ``M``, ``h``, ``com*`` and ``J_com``, are rewritten in place by the
next update: copy what must outlive the tick (``pin.SE3(T)``, ``a.copy()``).

Conventions (pinocchio's): v = [base linear, base angular (both in the BASE frame), joints].
A frame's Jacobian in the LOCAL frame maps v to the frame's twist [v; w] in its own frame; in
LOCAL_WORLD_ALIGNED, to the velocity of its origin and its angular velocity, both in world axes.
"Drift" is the frame/CoM acceleration at zero joint acceleration (the J̇ q̇ term). For a frame in
LOCAL it is pinocchio's *spatial* acceleration (no ω × v term), the derivative of the LOCAL twist:
what eq. 8/14 need, and what a foot's 6D contact rows need (they hold that twist at zero). The
classical acceleration of a point (LOCAL_WORLD_ALIGNED) includes ω × v: the acceleration of the
point itself, what the base orientation task and the CoM (pinocchio's own) use.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .robot import Robot

LOCAL = pin.ReferenceFrame.LOCAL
WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotState:
    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        nv = robot.nv
        self.q = pin.neutral(self.model)
        self.v = np.zeros(nv)
        self.M = np.zeros((nv, nv))
        self._lower = np.tri(nv, k=-1, dtype=bool)  # strictly lower triangle
        self.h = np.zeros(nv)
        self.com = np.zeros(3)
        self.com_velocity = np.zeros(3)
        self.com_drift = np.zeros(3)
        self.J_com = np.zeros((3, nv))
        self.t = 0.0
        self._frames: dict[tuple, np.ndarray] = {}  # (quantity, frame, ref) -> this tick's value

    def update(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """All per-tick pinocchio work, in one place (eq. 6 terms for every task)."""
        model, data = self.model, self.data
        self.q, self.v, self.t = q, v, t
        self._frames.clear()
        # One pass for the joints' placements, velocities and drift accelerations (qdd = 0),
        # their Jacobians, M (upper triangle), h, the CoM, its velocity and Jacobian: the same
        # values as forwardKinematics, computeJointJacobians, crba, nonLinearEffects, centerOfMass
        # and jacobianCenterOfMass called one by one (each a pass over the tree): 17 µs, not 22.
        pin.computeAllTerms(model, data, q, v)
        pin.updateFramePlacements(model, data)
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION, False)  # from data.a: the drift
        self.M[:] = data.M
        np.copyto(self.M, self.M.T, where=self._lower)  # symmetric (some versions fill only the upper part)
        self.h[:] = data.nle
        self.com[:] = data.com[0]
        self.com_velocity[:] = data.vcom[0]
        self.com_drift[:] = data.acom[0]
        self.J_com[:] = data.Jcom

    # -------------------------------------------------------------- frames

    def placement(self, frame_id: int) -> pin.SE3:
        return self.data.oMf[frame_id]

    def _frame(self, kind: str, frame_id: int, ref, compute) -> np.ndarray:
        """This tick's value of a frame quantity, computed once (read-only array)."""
        key = (kind, frame_id, ref)
        value = self._frames.get(key)
        if value is None:
            value = compute(self.model, self.data, frame_id, ref)
            if not isinstance(value, np.ndarray):
                value = value.vector  # pin.Motion
            value.flags.writeable = False
            self._frames[key] = value
        return value

    def jacobian(self, frame_id: int, ref=LOCAL) -> np.ndarray:
        """(6, nv) frame Jacobian, [linear; angular] rows."""
        return self._frame("J", frame_id, ref, pin.getFrameJacobian)

    def twist(self, frame_id: int, ref=LOCAL) -> np.ndarray:
        return self._frame("v", frame_id, ref, pin.getFrameVelocity)

    def spatial_drift(self, frame_id: int, ref=LOCAL) -> np.ndarray:
        """J̇ q̇ as pinocchio's spatial acceleration at qdd = 0 (eq. 8's Jp-dot qd)."""
        return self._frame("a", frame_id, ref, pin.getFrameAcceleration)

    def classical_drift(self, frame_id: int, ref=WORLD_ALIGNED) -> np.ndarray:
        """J̇ q̇ as the classical acceleration of the frame origin (includes ω × v)."""
        return self._frame("a_classical", frame_id, ref, pin.getFrameClassicalAcceleration)
