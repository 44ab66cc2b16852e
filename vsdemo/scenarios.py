"""The paper's scenarios: scene, scripted events, metrics and success criteria.

A scenario is chosen by name (``configs/scenarios/<name>.yaml``, whose ``scenario`` field names
the class below). The loop calls :meth:`Scenario.before_tick` each control period, so scripted
target motion is deterministic in sim time; :meth:`metrics` adds ``tasks.*`` and
``constraints.*`` entries to the summary; :meth:`success_failures` checks the scenario's own
criteria (the same numbers the tests assert).
"""

from __future__ import annotations

from .loop import ClosedLoop


class Scenario:
    """Balance only: stand in half-sitting (a push, if configured, is applied by the loop)."""

    # Success criteria of standing (issue: CoM > 2 cm inside the support polygon, slip < 5 mm).
    min_support_margin_m = 0.02
    max_foot_slip_m = 0.005

    def __init__(self, loop: ClosedLoop):
        self.loop = loop

    def before_tick(self) -> None:
        """Scripted events at the loop's current sim time (none for standing)."""

    def metrics(self) -> dict:
        return {"tasks": {}, "constraints": {}}

    def success_failures(self, summary: dict) -> list[str]:
        failures = []
        if summary["fell"]:
            failures.append(f"fell: {summary['fall_reason']}")
        if summary["qp_failures"]:
            failures.append(f"{summary['qp_failures']} QP failures")
        if not self.loop.cfg.push.enabled:
            margin = summary["min_support_margin_m"]
            if margin is None or margin < self.min_support_margin_m:
                failures.append(f"CoM support margin {margin} m < {self.min_support_margin_m} m")
            if summary["max_foot_slip_m"] > self.max_foot_slip_m:
                failures.append(f"foot slip {summary['max_foot_slip_m']:.4f} m > {self.max_foot_slip_m} m")
        return failures


SCENARIOS: dict[str, type[Scenario]] = {
    "stand": Scenario,
    "push": Scenario,
}


def make_scenario(loop: ClosedLoop) -> Scenario:
    return SCENARIOS[loop.cfg.scenario](loop)
