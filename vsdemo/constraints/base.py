"""The base of the row constraints: a fixed row count and an on/off switch; the dampers' shape."""

from __future__ import annotations


class RowConstraint:
    """Rows ``lower ≤ A x[cols] ≤ upper`` of the QP, ``rows`` of them, fixed at set-up.

    ``enabled`` (default True): when False the controller does not compute the rows and writes
    them as inactive instead (zero on ``cols``, infinite bounds; slack columns and layout kept),
    and :meth:`deactivate` clears what the constraint reports as acting."""

    name = "rows"
    rows = 0
    enabled = True

    def deactivate(self) -> None:
        active = getattr(self, "active", None)
        if active is not None:
            active.fill(False)  # in place: called every tick while disabled


# Where the velocity dampers start to act, in ramps (d_i − d_s) from the safety distance: at 2,
# one ramp beyond the interactive distance d_i, where the paper starts them (eq. 30: e_k > e_i).
# Their line is the paper's, continued: up to 2ξ of approach is allowed there, more than the ξ at
# d_i, so the row binds only on a faster approach and brakes it along the line. Started at d_i,
# an approach faster than ξ was braked in one tick: in gaze_occlusion a wall point asked the neck
# 231 rad/s² (1.2 rad/s of roll in 5 ms), in self_collision the shoulders 63 and 81 rad/s²; now
# the largest joint acceleration after the start is 18 and 12 rad/s².
DAMPER_REACH = 2.0


def damper_reach(safety, interactive):
    """The distance below which a damper acts: d_s + DAMPER_REACH (d_i − d_s) (floats or arrays)."""
    return safety + DAMPER_REACH * (interactive - safety)


def damper_ratio(distance: float, safety: float, interactive: float) -> float:
    """(d − d_s)/(d_i − d_s) of a velocity damper (eq. 30's avoidance function, divided by ξ):
    DAMPER_REACH where it starts to act, 1 at the interactive distance, 0 at the safety one,
    negative past it (pushing back), and clipped at −1 so that however deep, the push back asks
    at most one ξ, in the caller's units (image bounds: ξ + ξ_off per step; self-collision: ξ
    of separation speed). The joint-limit dampers do not clip their ratio (joint_limits.py)."""
    return max((distance - safety) / (interactive - safety), -1.0)
