"""Closed loop, free-floating robot, both command interfaces: standing and pushes."""

import pytest

from conftest import run_scenario


@pytest.mark.parametrize("command", ["torque", "position"])
def test_stand_10s(command):
    s = run_scenario("stand", command, 10.0)
    assert s["complete"] and not s["fell"], s["fall_reason"]
    assert s["sim_time_s"] == pytest.approx(10.0)
    assert s["qp_failures"] == 0
    assert s["min_support_margin_m"] > 0.02       # CoM inside the support polygon, > 2 cm margin
    assert s["max_foot_slip_m"] < 0.005
    assert s["max_com_error_m"] < 0.01
    assert s["success"]["passed"], s["success"]["failures"]


@pytest.mark.parametrize("command", ["torque", "position"])
@pytest.mark.parametrize("force", [[0.0, 60.0, 0.0], [60.0, 0.0, 0.0]], ids=["sideways", "forward"])
def test_push_60N(command, force):
    s = run_scenario("push", command, 4.0, f"push.force_N={force}")
    assert s["complete"] and not s["fell"], s["fall_reason"]
    assert s["qp_failures"] == 0
    # The push moved the robot: the CoM left its start by more than it does standing still.
    assert s["max_com_error_m"] > 0.002
