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


def damper_ratio(distance: float, safety: float, interactive: float) -> float:
    """(d − d_s)/(d_i − d_s) of a velocity damper (eq. 30's avoidance function, divided by ξ):
    1 at the interactive distance, 0 at the safety one, negative past it (pushing back), and
    clipped at −1 so that however deep, at most ξ of recession is asked in one step."""
    return max((distance - safety) / (interactive - safety), -1.0)
