"""Objectives of the whole-body QP, one task per file; each returns a :class:`vsdemo.qp.Objective`.

The tracking tasks (eq. 12; the posture's form is eq. 13) ask the task acceleration
ë = J q̈ + J̇q̇ to follow the mass-spring-damper law

    ë* = k (e_des − e) + b (ė_des − ė) + ë_des,        b = 2 ζ √k  (ζ = 1: critically damped)

which, as a least-squares term on q̈, is ``w/2 ‖J q̈ − (ë* − J̇q̇)‖²``; the regularizers are
small least-squares terms toward zero accelerations and evenly shared contact forces.
"""

from .base import Task, tracking_acceleration
from .com import CoMTask
from .orientation import OrientationTask
from .posture import PostureTask
from .regularization import Regularization, ForceRegularization

__all__ = [
    "Task",
    "tracking_acceleration",
    "CoMTask",
    "OrientationTask",
    "PostureTask",
    "Regularization",
    "ForceRegularization",
]
