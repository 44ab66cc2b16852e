"""Shared fixtures: the robot model, and ONE closed-loop run per scenario and command mode,
shared by every test that asserts on it (closed-loop runs are the expensive part of the suite)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from vsdemo.config import load_run_config
from vsdemo.headless import run_headless
from vsdemo.robot import load_robot

# Physics sub-steps per command mode: position mode's stiff servos need 1 ms physics.
SUBSTEPS = {"torque": 1, "position": 5}


@pytest.fixture(scope="session")
def robot():
    return load_robot("jvrc1")


def random_motion(robot, seed: int, q_scale: float, v_scale: float, a_scale: float):
    """(q, v, q̈, RobotState at (q, v)): half-sitting perturbed by q_scale, random v and q̈."""
    from vsdemo.state import RobotState

    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, robot.neutral_half_sitting(), q_scale * rng.standard_normal(robot.nv))
    v = v_scale * rng.standard_normal(robot.nv)
    a = a_scale * rng.standard_normal(robot.nv)
    state = RobotState(robot)
    state.update(q, v)
    return q, v, a, state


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
