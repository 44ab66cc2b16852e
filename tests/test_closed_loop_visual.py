"""Closed loop with vision in the loop, robot free-standing: gaze (IBVS) and hand (PBVS).

Light config for the gaze: a 160x120 camera (the default is 320x240). The hand scenario keeps
its 320x240 camera: solvePnP on the marker needs the resolution for 0.03 rad."""

import numpy as np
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
    reappear_after_move = 4.5 - 4.0  # not converged while it is not seen
    assert g["time_to_converge_s"][1] is not None
    assert reappear_after_move <= g["time_to_converge_s"][1] < reappear_after_move + 3.0
    assert g["time_to_converge_s"][2] < 3.0 and g["final_error"] < 0.01


@pytest.mark.parametrize("pipeline", ["serial", "lockstep"])
def test_a_hidden_target_is_predicted_where_the_camera_would_see_it(pipeline):
    """The target steps at 1 s and is hidden from 1.1 s, while the gaze still turns the head
    toward it: its predicted image point, from the camera twist of the controller's model
    alone, stays where the true camera would see the (static) target, to a tenth of how far
    that moved. (Until session 15 a lost point missed the frame ticks' prediction steps,
    0.85 of the motion in the serial pipeline, and got the lockstep frame's replay on top of
    its own steps, 1.8 of it.)"""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop

    cfg = load_run_config("gaze", assignments=[
        "duration_s=2.0", *GAZE_LIGHT, f"camera.pipeline={pipeline}",
        "target.moves=[{t_s: 1.0, position_m: [1.14, -0.23, 0.88], duration_s: 0.0}]",
        "target.hidden_intervals_s=[[1.1, 2.0]]",
    ])
    loop = ClosedLoop(cfg)
    gaps, truths = [], []
    try:
        while loop.t < 1.95:
            # the truth at the state this tick reads (ground truth: the test's, never the loop's)
            p = loop.true_camera_placement().actInv(loop.target_script.position(loop.t))
            truth = p[:2] / p[2]
            loop.step()
            if loop.t > 1.25:  # the last frame that saw the target is in
                point = loop.perception.target
                assert not point.visible
                gaps.append(np.hypot(point.x - truth[0], point.y - truth[1]))
                truths.append(truth)
    finally:
        loop.close()
    moved = np.max(np.linalg.norm(np.array(truths) - truths[0], axis=1))
    assert moved > 0.02, moved  # the head turned while the target was hidden
    assert max(gaps) < 0.1 * moved, (max(gaps), moved)


def test_hand_pbvs_reaches_each_goal_despite_model_error():
    s = run_scenario("hand_pbvs_model_error", "position", 16.0)
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    h = s["tasks"]["hand"]
    assert h["model_error_rad"] == 0.5 and h["pose_source"] == "vision"
    assert len(h["time_to_converge_s"]) == 4        # first goal + 3 moves
    for tc in h["time_to_converge_s"]:
        assert tc is not None and tc < 3.0          # < 1 cm and < 0.03 rad within 3 s
    assert h["final_error"]["position_m"] < 0.01 and h["final_error"]["rotation_rad"] < 0.03
    assert s["success"]["passed"], s["success"]  # every goal judged, the last one too


def test_before_its_first_goal_the_hand_holds_where_it_is_seen():
    """A first goal at 0.9 s, the pose from vision, the 0.5 rad modelling error: until the goal the
    hand holds where the camera first sees it, within 1 cm (holding the model's start pose, off
    by the error, moved the real hand 18 cm)."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop

    cfg = load_run_config("hand_pbvs_model_error", assignments=[
        "duration_s=1.0", "hand.goals=[{t_s: 0.9, position_m: [0.38, -0.25, 1.00], rpy_rad: [-2.886, -1.354, 2.726]}]"])
    loop = ClosedLoop(cfg)
    try:
        start, moved = loop.true_hand_placement(), 0.0  # ground truth: the test's, not the loop's
        while loop.t < 0.85:
            loop.step()
            moved = max(moved, float(np.linalg.norm(start.actInv(loop.true_hand_placement()).translation)))
        assert not loop.monitor.fall.fell and loop.perception.link_pose.visible
    finally:
        loop.close()
    assert moved < 0.01, moved


def test_open_loop_reach_with_the_wrong_model_misses():
    s = run_scenario("hand_pbvs_model_error", "position", 3.0, "hand.pose_source=model")
    assert not s["fell"]
    assert s["tasks"]["hand"]["final_error"]["position_m"] > 0.05
    assert s["tasks"]["hand"]["lost_frames"] == 0  # no marker looked for: none lost


def test_frames_that_miss_the_marker_briefly_do_not_fade_the_hand_task():
    """Frames without the marker for less than HAND_HOLD_LOST_S: the hand's pose is predicted
    on from its last measurement and the PBVS task stays on at full weight (fading it out and in
    at each missed frame made the hand oscillate on a goal out of reach); lost for longer, the
    task fades out."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import HAND_HOLD_LOST_S, ClosedLoop
    from vsdemo.marker import MarkerPose

    loop = ClosedLoop(load_run_config("hand_pbvs_model_error", assignments=["duration_s=2.0"]))
    try:
        while loop.t < 0.5:
            loop.step()
        assert loop.hand.visible and loop.hand.fade == 1.0
        link = loop.perception.link_pose
        last_seen, last_pose = link.t_measured, link.T_world_link.copy()
        loop.perception.marker.estimate = lambda *a, **k: MarkerPose(False)  # every frame misses it
        while loop.t < last_seen + HAND_HOLD_LOST_S - loop.dt:
            loop.step()
            assert loop.hand.visible and loop.hand.fade == 1.0, loop.t
            # on the pose predicted from the model's motion since, not the last one measured
            T_model = loop.controller.state.placement(loop.hand_frame_id)
            predicted = loop.hand_goal(loop.t - loop.dt).actInv(link.current(T_model))
            assert np.allclose(loop.hand.T_d_p.homogeneous, predicted.homogeneous, atol=1e-12)
        assert np.linalg.norm(last_pose.actInv(link.current(T_model)).translation) > 1e-4  # it moved
        assert loop.perception.marker_lost_frames >= 3
        while loop.t < last_seen + HAND_HOLD_LOST_S + loop.cfg.hand.fade_s + 0.05:
            loop.step()
        assert not loop.hand.visible and loop.hand.fade == 0.0
        assert not loop.monitor.fall.fell
    finally:
        loop.close()


@pytest.mark.parametrize("pipeline", ["serial", "lockstep"])
def test_the_frame_held_for_the_metrics_comes_with_the_target_where_it_was_rendered(pipeline):
    """The metrics pair a frame's segmentation with the target's position when that frame was
    rendered: now (serial), or where it was one frame ago (lockstep), not where it is now."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop

    cfg = load_run_config("gaze", assignments=[
        "duration_s=1.0", *GAZE_LIGHT, f"camera.pipeline={pipeline}",
        "target.moves=[{t_s: 0.0, position_m: [1.14, -0.43, 0.88], duration_s: 1.0}]"])
    loop = ClosedLoop(cfg)
    submitted, lag_m = [], []  # the target's position at each frame rendered (lockstep: submitted)
    try:
        while loop.t < 0.5:
            frames_before = getattr(loop, "_frames_submitted", 0)
            loop.step()
            if getattr(loop, "_frames_submitted", 0) > frames_before or (pipeline == "serial" and loop.camera_frame_this_tick):
                submitted.append(loop.sim.target_position())  # (the target moves before the frame, in step)
            if loop.camera_frame_this_tick:
                held = submitted[-1] if pipeline == "serial" else submitted[-2]
                np.testing.assert_array_equal(loop.camera_image_target_m, held)
                lag_m.append(np.linalg.norm(held - submitted[-1]))
    finally:
        loop.close()
    assert len(lag_m) >= 10
    assert max(lag_m) == 0.0 if pipeline == "serial" else max(lag_m) > 5e-3  # (lockstep: it moved since)


def test_target_covered_reads_the_frame_where_the_target_was_when_rendered():
    """'Covered' is the frame's segmentation at the target's projection as the frame was rendered
    (loop.camera_image_target_m), never at where the target is now."""
    from types import SimpleNamespace

    from vsdemo.camera import PinholeCamera
    from vsdemo.scenarios import VisibilityScenario

    camera = PinholeCamera.from_horizontal_fov(160, 120, 1.0, 0.05, 10.0)
    wall = 7
    segmentation = np.full((120, 160), -1, dtype=np.int32)
    segmentation[:, :80] = wall  # the wall covers the image's left half
    image = SimpleNamespace(segmentation=segmentation, T_world_camera=np.eye(4))
    left, right = np.array([-0.3, 0.0, 1.0]), np.array([0.3, 0.0, 1.0])  # (camera axes: x right)

    def covered(target_then, target_now):
        loop = SimpleNamespace(camera=camera, camera_image=image, camera_image_target_m=target_then, wall_body=wall,
                               sim=SimpleNamespace(target_position=lambda: target_now), cfg=SimpleNamespace(
                                   target=SimpleNamespace(enabled=True)))
        return VisibilityScenario(loop)._target_covered()

    assert covered(left, right) and not covered(right, left)
    assert not covered(None, left)  # no target in the frame
