"""Closed loop, free-floating robot, both command interfaces: standing and pushes."""

import numpy as np
import pytest

from conftest import run_scenario
from vsdemo.config import load_run_config
from vsdemo.balance import signed_distance_in_polygon, support_polygon, tilt_rad
from vsdemo.loop import ClosedLoop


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
    # The push moved the robot: the CoM left its start by more than it does standing still (the
    # same run as test_stand_10s). Least in position mode sideways, where the stiff servos and
    # the wide stance give ~2x the standing error; 15 mm and more in torque mode.
    standing = run_scenario("stand", command, 10.0)["max_com_error_m"]
    assert s["max_com_error_m"] > 1.5 * standing
    # ... and the robot took it on its feet: no slip, the CoM well inside the support polygon
    # (10 cm measured, both modes and directions), the run judged passed.
    assert s["max_foot_slip_m"] < 0.005 and s["min_support_margin_m"] > 0.05
    assert s["success"]["passed"], s["success"]["failures"]


def test_support_margin_of_a_known_polygon():
    """The margin the balance checks use: distance to the nearest edge inside, negative outside."""
    corners = np.array([[1.0, 0.0], [0.0, 0.0], [1.0, 2.0], [0.0, 2.0], [0.5, 1.0]])  # any order, one inside
    hull = support_polygon(corners)
    assert len(hull) == 4
    assert signed_distance_in_polygon(np.array([0.25, 1.0]), hull) == pytest.approx(0.25)
    assert signed_distance_in_polygon(np.array([0.5, 1.9]), hull) == pytest.approx(0.1)
    assert signed_distance_in_polygon(np.array([1.5, 1.0]), hull) == pytest.approx(-0.5)
    assert support_polygon(corners[:2]) is None  # one foot edge is no polygon


def test_the_balance_truth_is_of_the_current_physics_state(robot):
    """Measured when asked, once per physics state: never a step behind, never twice."""
    loop = ClosedLoop(load_run_config("push", assignments=["push.time_s=0.0", "push.force_N=[0, 150, 0]"]), robot)
    try:
        before = loop.monitor.truth()
        assert loop.monitor.truth() is before  # the same state: not measured again
        for _ in range(20):
            loop.step()
        after = loop.monitor.truth()
        assert after is not before
        assert np.linalg.norm(after.com[:2] - before.com[:2]) > 1e-3  # pushed sideways
        assert loop.sim.last_push_end_s == loop.cfg.push.duration_s  # (the UI's convergence watch: until then)
        assert after.support_hull_xy is not None and 0.0 < after.support_margin_m < 0.2
        loop.sim._queries.clear()  # measured afresh on the same state: the same, so not a step behind
        fresh = loop.monitor.truth()
        assert fresh is not after
        np.testing.assert_array_equal(fresh.com, after.com)
        np.testing.assert_array_equal(fresh.support_hull_xy, after.support_hull_xy)
        assert (fresh.support_margin_m, fresh.foot_slip_m) == (after.support_margin_m, after.foot_slip_m)
        with pytest.raises(ValueError):  # shared by all who ask: read-only
            fresh.com[0] = 0.0
        loop.sim.reset(loop.q0)
        assert loop.monitor.truth() is not fresh
    finally:
        loop.close()


def test_tilt_of_a_quaternion():
    half = np.sqrt(0.5)
    assert tilt_rad([0.0, 0.0, 0.0, 1.0]) == 0.0
    assert tilt_rad([0.0, 0.0, half, half]) == pytest.approx(0.0)        # a yaw: upright
    assert tilt_rad([half, 0.0, 0.0, half]) == pytest.approx(np.pi / 2)  # a quarter roll
    assert tilt_rad([0.0, 1.0, 0.0, 0.0]) == pytest.approx(np.pi)        # upside down


def test_a_joint_reference_held_at_its_true_limit_stops_moving(robot):
    """Position mode with the model error (+0.5 rad on the shoulder pitch): its reference reaches
    the TRUE lower limit (−2.64 in model angles) where the model's own damper (at −3.14) still lets
    it approach. Held there, the reference's velocity is stopped too: the controller, which reads
    q̇ from the references, must not see the held joint moving."""
    cfg = load_run_config("stand", assignments=["sim.command=position", "sim.physics_substeps=5",
                                                "model_error.enabled=true"])
    loop = ClosedLoop(cfg, robot)
    try:
        j = robot.joint_names.index(cfg.model_error.joint)
        lower = robot.q_lower[j] + cfg.model_error.offset_rad
        loop.q_ref[j], loop.v_ref[j] = lower + 1e-3, -0.6
        loop.step()
        assert loop.q_ref[j] == lower and loop.v_ref[j] == 0.0
        loop.step()  # the controller saw it held: the posture task brings it back, inward
        assert loop.q_ref[j] > lower and loop.v_ref[j] > 0.0
        free = [k for k in range(robot.n_joints) if k != j]
        assert np.count_nonzero(loop.v_ref[free]) > 0  # the others move as the QP asks
    finally:
        loop.close()
