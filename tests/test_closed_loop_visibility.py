"""Closed loop with the visibility inequalities and self-collision avoidance, robot free-standing.

Light config: a 160x120 camera (margins stay in pixels, so they are wider in angle). One run per
setting, shared through conftest.run_scenario."""

from conftest import run_scenario

LIGHT = ("camera.width_px=160", "camera.height_px=120")


def fov(enabled: bool):
    return run_scenario("fov", "torque", 8.0, *LIGHT, f"fov.enabled={str(enabled).lower()}")


def occlusion(*extra):
    return run_scenario("gaze_occlusion", "torque", 12.0, *LIGHT, *extra)


def test_fov_keeps_every_constrained_feature_in_the_image():
    s = fov(True)
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    c = s["constraints"]["fov"]
    assert c["enabled"] and c["max_violation_px"] == 0.0   # on the TRUE projection, every tick
    assert c["active_fraction"] > 0.1                      # it did have to act
    # The landmark enters the interactive zone slower than ξ/Δt, so the row does not ask the
    # whole deceleration in one step (with ξ = 0.003 it did: a foot turned, 9 mm of slip).
    assert s["max_foot_slip_m"] < 0.005


def test_without_fov_the_same_script_pushes_the_landmark_out():
    s = fov(False)
    assert not s["fell"]
    assert s["constraints"]["fov"]["max_violation_px"] > 5.0
    # judged all the same (the landmark is there to be kept in view): the ablation fails
    assert not s["success"]["passed"]
    assert any(f.startswith("fov: a feature went") and "the constraint was off" in f for f in s["success"]["failures"])
    assert fov(True)["success"]["passed"], fov(True)["success"]


def test_gaze_occlusion_keeps_the_wall_out_by_leaning():
    s = occlusion()
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    c = s["constraints"]["occlusion"]
    assert c["enabled"] and c["max_violation_px"] == 0.0   # no sampled wall point in the image
    assert c["occluded_frames_after_first_convergence"] == 0
    assert s["tasks"]["gaze"]["error_range_last_2s"] < 0.01
    free = occlusion("wall.enabled=false", "occlusion.enabled=false")
    lean = {j: abs(s["final_joint_angles_rad"][j] - free["final_joint_angles_rad"][j])
            for j in ("WAIST_P", "L_KNEE", "R_KNEE")}
    assert max(lean.values()) >= 0.05, lean


def test_without_the_occlusion_constraint_the_wall_enters_the_image():
    s = occlusion("occlusion.enabled=false")
    assert not s["fell"]
    assert s["constraints"]["occlusion"]["max_violation_px"] > 5.0
    assert not s["success"]["passed"]  # the wall is there to be kept out: judged, and failed
    assert any(f.startswith("occlusion: a feature went") and "the constraint was off" in f
               for f in s["success"]["failures"])
    assert occlusion()["success"]["passed"], occlusion()["success"]


def test_gaze_occlusion_without_a_target_runs_and_fails_on_its_task():
    """Nothing to cover, nothing to gaze at: the run completes (the occlusion metrics without a
    target used to raise) and is judged failed, the gaze task being off."""
    s = occlusion("target.enabled=false", "gaze.enabled=false", "duration_s=1.0")
    assert s["complete"] and not s["fell"]
    assert s["constraints"]["occlusion"]["occluded_frames"] == 0
    assert "gaze: the task was off (gaze.enabled: false), its criteria cannot be met" in s["success"]["failures"]


def test_self_collision_pairs_stay_apart():
    s = run_scenario("self_collision", "torque", 7.0)
    assert s["complete"] and not s["fell"] and s["qp_failures"] == 0
    assert s["success"]["passed"], s["success"]  # the arm at the body, the second goal reached
    c = s["constraints"]["self_collision"]
    assert c["min_distance_m"] >= c["safety_distance_m"] - 1e-3
    assert c["active_fraction"] > 0.1
    # The hand holds its start pose until the first goal's time (0.5 s): the goal applied from
    # t = 0 yanked the arm in the first ticks, and the feet slipped 4.7 mm.
    assert s["max_foot_slip_m"] < 0.002
    unconstrained = run_scenario("self_collision", "torque", 7.0, "controller.self_collision.enabled=false")
    assert unconstrained["constraints"]["self_collision"]["min_distance_m"] < 0.0  # the goal IS inside
