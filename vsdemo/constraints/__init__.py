"""Hard constraints of the whole-body QP, one per file; each returns plain rows
(:class:`vsdemo.qp.Constraint`) or simple bounds (:class:`vsdemo.qp.Bounds`) with a row count
fixed at set-up (``rows``), so that the solver's sparsity pattern never changes."""

from .base import RowConstraint
from .contacts import ContactAcceleration, ContactSet, FrictionCones
from .dynamics import FloatingBaseDynamics
from .joint_limits import JointLimits
from .torque_limits import TorqueLimits

__all__ = [
    "RowConstraint",
    "ContactAcceleration",
    "ContactSet",
    "FrictionCones",
    "FloatingBaseDynamics",
    "JointLimits",
    "TorqueLimits",
]
