"""Shared fixtures: the robot model, and ONE closed-loop run per scenario and command mode,
shared by every test that asserts on it (closed-loop runs are the expensive part of the suite)."""

from __future__ import annotations

import pytest

from vsdemo.config import load_run_config
from vsdemo.headless import run_headless
from vsdemo.robot import load_robot

# Physics sub-steps per command mode: position mode's stiff servos need 1 ms physics.
SUBSTEPS = {"torque": 1, "position": 5}


@pytest.fixture(scope="session")
def robot():
    return load_robot("jvrc1")


_runs: dict[tuple, dict] = {}


def run_scenario(scenario: str, command: str, duration_s: float, *extra: str) -> dict:
    """Summary of a headless run, computed once per argument set for the whole session."""
    key = (scenario, command, duration_s, extra)
    if key not in _runs:
        cfg = load_run_config(
            scenario,
            assignments=[
                f"duration_s={duration_s}",
                f"sim.command={command}",
                f"sim.physics_substeps={SUBSTEPS[command]}",
                *extra,
            ],
        )
        _runs[key] = run_headless(cfg, out_dir=None, show_progress=False)
    return _runs[key]
