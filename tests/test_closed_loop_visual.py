"""Closed loop with vision in the loop, robot free-standing: gaze (IBVS) and hand (PBVS).

Light config for the gaze: a 160x120 camera (the default is 320x240). The hand scenario keeps
its 320x240 camera: solvePnP on the marker needs the resolution for 0.03 rad."""

import pytest

from conftest import run_scenario

GAZE_LIGHT = ("camera.width_px=160", "camera.height_px=120")


def gaze(*extra):
    return run_scenario("gaze", "torque", 10.0, *GAZE_LIGHT, *extra)


@pytest.mark.parametrize("use_Le_dot", [True, False])
def test_gaze_converges_after_each_step(use_Le_dot):
    s = gaze(f"gaze.use_Le_dot={str(use_Le_dot).lower()}")
    assert s["complete"] and not s["fell"], s["fall_reason"]
    assert s["qp_failures"] == 0
    g = s["tasks"]["gaze"]
    assert g["use_Le_dot"] is use_Le_dot
    assert len(g["time_to_converge_s"]) == 3
    for tc in g["time_to_converge_s"]:
        assert tc is not None and tc < 3.0          # below 0.01 (normalized) within 3 s
    assert g["final_error"] < 0.01
    assert g["lost_frames"] == 0


def test_lost_target_no_crash_no_fall_and_reacquired():
    """The target is hidden for 2 s (2.5-4.5 s) while it makes its second step (at 4 s); once it
    reappears the gaze converges on it again."""
    s = gaze("target.hidden_intervals_s=[[2.5, 4.5]]")
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    g = s["tasks"]["gaze"]
    assert g["lost_frames"] >= 55                   # ~2 s at 30 Hz without a detection
    reappear_after_move = 4.5 - 4.0
    assert g["time_to_converge_s"][1] is not None
    assert g["time_to_converge_s"][1] < reappear_after_move + 3.0
    assert g["time_to_converge_s"][2] < 3.0 and g["final_error"] < 0.01


def test_hand_pbvs_reaches_each_goal_despite_model_error():
    s = run_scenario("hand_pbvs_model_error", "position", 16.0)
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    h = s["tasks"]["hand"]
    assert h["model_error_rad"] == 0.5 and h["pose_source"] == "vision"
    assert len(h["time_to_converge_s"]) == 4        # first goal + 3 moves
    for tc in h["time_to_converge_s"]:
        assert tc is not None and tc < 5.0          # < 1 cm and < 0.03 rad within 5 s
    assert h["final_error"]["position_m"] < 0.01 and h["final_error"]["rotation_rad"] < 0.03


def test_open_loop_reach_with_the_wrong_model_misses():
    s = run_scenario("hand_pbvs_model_error", "position", 3.0, "hand.pose_source=model")
    assert not s["fell"]
    assert s["tasks"]["hand"]["final_error"]["position_m"] > 0.05
