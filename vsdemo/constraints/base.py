"""The base of the row constraints: a fixed row count and an on/off switch."""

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
