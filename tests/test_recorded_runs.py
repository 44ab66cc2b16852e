"""Headless recorded runs: every output, determinism, nothing lost on SIGKILL or Ctrl-C,
repeatability from the saved config, report and compare."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import run_scenario
from vsdemo.config import available_scenarios, load_run_config
from vsdemo.headless import TIMING_FIELDS, run_headless
from vsdemo.logger import read_log

APP = Path(__file__).resolve().parent.parent / "app.py"
LIGHT = ["--set", "camera.width_px=160", "--set", "camera.height_px=120"]
FIGURES = {
    "stand": ["balance.png"],
    "push": ["balance.png"],
    "gaze": ["balance.png", "fig2_image_error.png"],
    "gaze_occlusion": ["balance.png", "fig2_image_error.png", "visibility.png"],
    "fov": ["balance.png", "fig2_image_error.png", "visibility.png"],
    "hand_pbvs_model_error": ["balance.png", "fig4_pose_error.png"],
    "self_collision": ["balance.png", "fig4_pose_error.png"],
}
TIMING_COLUMNS = ("tick_ms", "qp.model_ms", "qp.assembly_ms", "qp.solve_ms", "wall_s")


def app(*args, **kw):
    return subprocess.run([sys.executable, str(APP), *args], capture_output=True, text=True, timeout=600, **kw)


def test_every_scenario_has_figures_listed():
    assert set(FIGURES) == set(available_scenarios())


@pytest.mark.parametrize("scenario", sorted(FIGURES))
def test_each_scenario_produces_every_output(tmp_path, scenario):
    out = tmp_path / scenario
    r = app("--headless", "--scenario", scenario, "--duration", "0.6", "--out", str(out), "--quiet", *LIGHT)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] and not s["fell"] and s["sim_time_s"] == pytest.approx(0.6)
    assert "not_recorded" not in s  # the scenario records all its config has on
    assert load_run_config(config_file=out / "config.yaml").scenario == scenario
    log = read_log(out / "log")
    assert len(log["t"]) == 120 and {"q", "com_true_m", "forces_N", "qp.ok"} <= set(log)
    for figure in FIGURES[scenario]:
        assert (out / figure).stat().st_size > 10_000, figure


def test_every_scenario_records_each_part_its_config_has_on():
    from vsdemo.scenarios import unrecorded_parts

    for scenario in available_scenarios():
        assert unrecorded_parts(load_run_config(scenario)) == [], scenario


def test_a_part_switched_on_where_its_scenario_does_not_record_it_is_said(tmp_path):
    """The gaze on in stand (--set, or a --config of a gaze run): it acts, unrecorded, and the run
    says so: a warning line and the summary's not_recorded."""
    out = tmp_path / "stand"
    r = app("--headless", "--scenario", "stand", "--duration", "0.2", "--out", str(out), "--quiet", *LIGHT,
            "--set", "camera.enabled=true", "--set", "target.enabled=true", "--set", "gaze.enabled=true")
    assert r.returncode == 0, r.stderr
    assert r.stderr.splitlines() == [
        "warning: gaze is on, but scenario stand does not record it: it acts on the robot with no log columns, "
        "metrics, figure or criterion (recorded by: fov, gaze, gaze_occlusion)"]
    s = json.loads((out / "summary.json").read_text())
    assert s["not_recorded"] == ["gaze"] and s["tasks"] == {}
    from vsdemo.scenarios import unrecorded_parts  # the model error, which changes the controller's angles
    assert unrecorded_parts(load_run_config("gaze", assignments=["model_error.enabled=true"])) == ["model_error"]


@pytest.mark.parametrize("scenario,duration,command", [
    ("stand", 10.0, "torque"), ("gaze", 10.0, "torque"), ("hand_pbvs_model_error", 16.0, "position"),
])
def test_full_runs_pass_their_own_success_criteria(scenario, duration, command):
    # Same arguments as the closed-loop tests: the run is shared, not repeated.
    extra = ("camera.width_px=160", "camera.height_px=120", "gaze.use_Le_dot=true") if scenario == "gaze" else ()
    s = run_scenario(scenario, command, duration, *extra)
    assert s["success"]["passed"], s["success"]["failures"]
    if scenario != "stand":  # the serial camera: every image used in the tick it was taken
        assert s["camera"]["pipeline"] == "serial" and s["camera"]["frames"] >= 30 * duration - 1
        assert s["camera"]["image_age_ms"] == {"median": 0.0, "max": 0.0}
    else:
        assert "camera" not in s


def test_video_outputs(tmp_path):
    out = tmp_path / "v"
    r = app("--headless", "--scenario", "gaze", "--duration", "1.0", "--out", str(out), "--quiet", "--video", *LIGHT)
    assert r.returncode == 0, r.stderr
    import imageio_ffmpeg

    for name, frames in (("camera.mp4", 30), ("external.mp4", 30)):
        info = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-i", str(out / name)], capture_output=True, text=True).stderr
        assert "h264" in info, info
        n = imageio_ffmpeg.count_frames_and_secs(str(out / name))[0]
        assert abs(n - frames) <= 1, (name, n)                # real-time speed: 1 s of sim = 1 s of video
    assert (out / "preview.gif").stat().st_size > 10_000


def deterministic_log(tmp_path, name, seed):
    cfg = load_run_config("gaze", assignments=["duration_s=1.5", f"seed={seed}", "camera.width_px=160",
                                               "camera.height_px=120", "vision.pixel_noise_std_px=0.3"])
    out = tmp_path / name
    out.mkdir()
    summary = run_headless(cfg, out, show_progress=False)
    return read_log(out / "log"), summary


def test_same_seed_same_log_bitwise(tmp_path):
    a, sa = deterministic_log(tmp_path, "a", 7)
    b, sb = deterministic_log(tmp_path, "b", 7)
    c, _ = deterministic_log(tmp_path, "c", 8)
    assert set(a) == set(b)
    for k in a:
        if k not in TIMING_COLUMNS:
            assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert not np.array_equal(a["features.target.px"], c["features.target.px"], equal_nan=True)  # seed matters
    strip = lambda s: {k: v for k, v in s.items() if k not in TIMING_FIELDS}
    assert strip(sa) == strip(sb)


def test_rerun_from_saved_config_reproduces_the_summary(tmp_path):
    first = tmp_path / "first"
    assert app("--headless", "--scenario", "push", "--duration", "2.5", "--out", str(first), "--quiet").returncode == 0
    again = tmp_path / "again"
    r = app("--headless", "--config", str(first / "config.yaml"), "--out", str(again), "--quiet")
    assert r.returncode == 0, r.stderr
    strip = lambda d: {k: v for k, v in json.loads((d / "summary.json").read_text()).items() if k not in TIMING_FIELDS}
    assert strip(first) == strip(again)
    # compare prints the differences: here only timing fields differ
    r = app("compare", str(first), str(again))
    assert r.returncode == 0 and "realtime_factor" in r.stdout and "max_foot_slip_m" not in r.stdout
    # report regenerates the summary and figures from the log alone
    (first / "balance.png").unlink()
    before = json.loads((first / "summary.json").read_text())
    r = app("report", str(first))
    assert r.returncode == 0, r.stderr
    after = json.loads((first / "summary.json").read_text())
    assert (first / "balance.png").is_file()
    for key in ("max_foot_slip_m", "min_support_margin_m", "max_com_error_m", "qp_failures", "fell"):
        assert after[key] == pytest.approx(before[key]), key
    # ...even without summary.json: the run judged again, complete as its log runs to the end
    (first / "summary.json").unlink()
    assert app("report", str(first)).returncode == 0
    again = json.loads((first / "summary.json").read_text())
    assert again["complete"] and again["success"] == before["success"] and before["success"]["passed"]
    assert again["tick_ms"]["median"] == pytest.approx(before["tick_ms"]["median"], rel=0.05)  # from the log
    for part in ("model", "assembly", "solve"):  # and its parts, and the wall time, logged too
        assert again["tick_split_ms"][part] == pytest.approx(before["tick_split_ms"][part], rel=0.05)
    assert again["wall_time_s"] == pytest.approx(before["wall_time_s"], rel=0.02)
    assert again["realtime_factor"] == pytest.approx(before["realtime_factor"], rel=0.02)


def test_report_without_summary_tells_a_fall_from_the_log(tmp_path):
    out = tmp_path / "fell"
    r = app("--headless", "--scenario", "push", "--duration", "3", "--set", "push.force_N=[0, 300, 0]",
            "--out", str(out), "--quiet", *LIGHT)
    assert r.returncode == 1 and "stopped (fell)" in r.stdout, r.stdout + r.stderr
    before = json.loads((out / "summary.json").read_text())
    (out / "summary.json").unlink()
    assert app("report", str(out)).returncode == 0
    after = json.loads((out / "summary.json").read_text())
    assert not after["complete"] and after["stopped_reason"] == "fell" and after["fell"]
    assert after["fall_time_s"] == pytest.approx(before["fall_time_s"], abs=0.006)
    assert after["success"]["failures"][0] == "fell: reason unknown: no summary.json"


def start_run(out: Path, duration: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(APP), "--headless", "--scenario", "stand", "--duration",
                             str(duration), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_chunks(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.time() + timeout_s
    while not (out / "log" / f"chunk_{n - 1:06d}.npz").exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() < deadline, "no log chunk appeared"
        time.sleep(0.02)


def test_sigkill_leaves_a_readable_log(tmp_path):
    out = tmp_path / "killed"
    proc = start_run(out, 60.0)
    wait_for_chunks(out, 3, proc)          # chunk 2 is written when sim time reaches 3 s
    proc.kill()
    proc.wait()
    log = read_log(out / "log")            # every chunk complete, no half file under a final name
    assert log["t"][-1] >= 3.0 - 1.0 - 0.01
    assert np.all(np.diff(log["t"]) > 0)
    assert not (out / "summary.json").exists() or json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_stop_signal_finishes_summary_and_figures(tmp_path, sig):
    out = tmp_path / "interrupted"
    proc = start_run(out, 60.0)
    wait_for_chunks(out, 2, proc)
    proc.send_signal(sig)
    stdout, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert proc.returncode == 1 and "stopped (interrupted)" in stdout, stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["stopped_reason"] == "interrupted"
    assert 2.0 <= s["sim_time_s"] < 60.0
    assert s["success"]["passed"] is False  # what it would have shown after the stop is unknown
    assert s["success"]["not_shown"] == [f"the run stopped at {s['sim_time_s']:.2f} s (interrupted), before its end"]
    assert (out / "balance.png").is_file()
    assert len(read_log(out / "log")["t"]) == round(s["sim_time_s"] / 0.005)


def test_a_run_that_reached_its_end_but_did_not_finish_is_not_said_to_stop_before_it():
    """A full disk at the last log chunk: every tick ran, the outputs did not all get written."""
    from vsdemo.scenarios import Scenario

    summary = {"fell": False, "complete": False, "qp_failures": 0, "sim_time_s": 3.0, "duration_s": 3.0,
               "stopped_reason": "the output could not be written: [Errno 28] No space left on device"}
    assert Scenario.balance_failures(summary) == [
        "the run reached its end (3.00 s) but did not finish (the output could not be written: [Errno 28] "
        "No space left on device)"]
    assert "before its end" in Scenario.balance_failures({**summary, "sim_time_s": 2.5})[0]
    del summary["duration_s"]  # a summary of an older version: as before
    assert "before its end" in Scenario.balance_failures(summary)[0]


def test_camera_metrics_of_a_log_recorded_before_the_image_age_column():
    """``report DIR`` on an older run: the frames are counted, no latency is made up."""
    from vsdemo.headless import camera_metrics

    cfg = load_run_config("gaze")
    frames = np.array([True, False, True])
    assert camera_metrics(cfg, {"camera.frame": frames}) == {"camera": {"pipeline": "serial", "frames": 2}}
    assert camera_metrics(cfg, {"camera.frame": np.zeros(3, bool)}) == {}


def test_lockstep_pipeline_is_deterministic_and_converges(tmp_path):
    """The second-process renderer (camera.pipeline=lockstep): frame k is used when frame k+1
    is taken, so runs stay reproducible bit for bit, the latency is explicit (each image's age
    when used: the 5 ms ticks between two 30 Hz frames), and the gaze still converges."""
    logs = []
    for name in ("a", "b"):
        cfg = load_run_config("gaze", assignments=["duration_s=3.0", "camera.width_px=160", "camera.height_px=120",
                                                   "camera.pipeline=lockstep"])
        out = tmp_path / name
        out.mkdir()
        summary = run_headless(cfg, out, show_progress=False)
        logs.append(read_log(out / "log"))
    assert not summary["fell"] and summary["qp_failures"] == 0
    assert summary["tasks"]["gaze"]["time_to_converge_s"][0] < 3.0
    for k in ("q", "tasks.gaze.error", "features.target.px"):
        assert np.array_equal(logs[0][k], logs[1][k], equal_nan=True), k
    log = logs[0]
    t_frames, age_ms = log["t"][log["camera.frame"]], log["camera.image_age_ms"][log["camera.frame"]]
    assert np.all(np.isnan(log["camera.image_age_ms"][~log["camera.frame"]]))
    np.testing.assert_allclose(age_ms[1:], np.diff(t_frames) * 1e3, atol=1e-9)  # taken one frame before
    assert set(np.round(age_ms, 6)) <= {30.0, 35.0} and summary["camera"]["image_age_ms"]["max"] == pytest.approx(35.0)


def test_the_gaze_settling_criterion_says_when_a_run_is_too_short_to_show_it():
    from vsdemo.scenarios import VisibilityScenario

    def failures(end_s, converged_s, error_range, moves=(0.0,)):
        return VisibilityScenario.success_failures({
            "scenario": "gaze_occlusion", "fell": False, "qp_failures": 0, "sim_time_s": end_s, "complete": True,
            "tasks": {"gaze": {"time_to_converge_s": list(converged_s), "move_times_s": list(moves),
                               "error_range_last_2s": error_range}},
            "constraints": {"occlusion": {"enabled": True, "max_violation_px": 0.0,
                                          "occluded_frames_after_first_convergence": 0}},
        })

    assert failures(12.0, [2.085], 1e-4) == []
    assert failures(12.0, [2.085], 0.1398) == ["gaze did not settle: error range 0.14 over the last 2 s"]
    assert failures(4.0, [2.085], 0.1398) == [
        "gaze settling not shown: the run ends 1.92 s after the convergence on the last move, "
        "the criterion needs the last 2 s"]
    assert failures(12.0, [None], 0.1398) == ["gaze never converged after the move at 0.00 s"]
    # a later move's transient in the last 2 s of a shortened run (gaze_occlusion --duration 6)
    assert failures(6.0, [1.085, None], 0.239, moves=(1.0, 5.0)) == [
        "gaze settling not shown: the run ends 1.00 s after the last move"]
    assert failures(12.0, [1.085, 3.3], 1e-4, moves=(1.0, 5.0)) == []


def test_a_scenario_with_its_task_or_constraint_off_fails_and_says_so():
    """fov with the gaze off, self_collision with the hand off: nothing is servoed, the run
    fails (as gaze's and the hand scenario's do); a constraint switched off is named."""
    from vsdemo.scenarios import SCENARIOS, SelfCollisionScenario

    base = {"fell": False, "qp_failures": 0, "sim_time_s": 8.0, "complete": True}
    fov = {**base, "scenario": "fov", "tasks": {"gaze": {"enabled": False}},
           "constraints": {"fov": {"enabled": True, "max_violation_px": 0.0, "features": ["target", "landmark"]}}}
    assert SCENARIOS["fov"].success_failures(fov) == [
        "gaze: the task was off (gaze.enabled: false), its criteria cannot be met"]
    collision = {**base, "scenario": "self_collision", "tasks": {"hand": {"enabled": False}},
                 "constraints": {"self_collision": {"enabled": False, "max_violation_m": 0.0854}}}
    assert SelfCollisionScenario.success_failures(collision) == [
        "self-collision: a pair came 85.4 mm past its safety distance (the constraint was off: "
        "controller.self_collision.enabled: false)",
        "hand: the task was off (hand.enabled: false), its criteria cannot be met"]


def test_self_collision_fails_when_the_arm_never_nears_the_body_or_misses_its_reachable_goal():
    """The first goal is inside the torso (unreachable on purpose: not judged); the arm must come
    within the dampers' interactive distance (a hand task too weak passed without), and the
    second goal must be reached as the hand scenario's are."""
    from vsdemo.scenarios import NotShown, SelfCollisionScenario

    def failures(min_distance_m, times, end_s=7.0):
        return SelfCollisionScenario.success_failures({
            "scenario": "self_collision", "fell": False, "qp_failures": 0, "sim_time_s": end_s, "complete": True,
            "tasks": {"hand": {"enabled": True, "time_to_converge_s": times,
                               "goal_times_s": [g for g in (0.5, 3.0) if g < end_s],
                               "goal_times_after_end_s": [g for g in (0.5, 3.0) if g >= end_s]}},
            "constraints": {"self_collision": {"enabled": True, "max_violation_m": 0.0, "min_distance_m": min_distance_m,
                                               "interactive_distance_m": 0.06}}})

    assert failures(0.02, [None, 1.96]) == []
    assert failures(0.13, [None, 1.96]) == [
        "self-collision: no pair came within the interactive distance (0.06 m; closest 0.130 m): the arm never "
        "neared the body, nothing was avoided"]
    assert failures(0.02, [None, None]) == ["hand goal 1: never converged (in the 4.00 s until the end)"]
    assert failures(0.02, [None, 3.2]) == ["hand goal 1: converged in 3.20 s (> 3.0 s)"]
    # a run shortened before the arm can get there: not shown, not failed
    short = failures(0.13, [], end_s=0.4)
    assert short == ["self-collision: the arm's approach not shown: the run ends before the first goal, "
                     "the criterion allows 3.0 s", "hand: the goals at 0.5, 3 s are not in the run (it ends at 0.40 s)"]
    assert all(isinstance(f, NotShown) for f in short)
    assert failures(0.13, [None, None], end_s=4.0)[0].startswith(  # 3.5 s: time enough, so failed
        "self-collision: no pair came within the interactive distance")
    assert not isinstance(failures(0.13, [None, None], end_s=4.0)[0], NotShown)
    late = failures(0.13, [None], end_s=2.0)  # 1.5 s after the goal inside the body
    assert late[0] == ("self-collision: the arm's approach not shown: the run ends 1.50 s after the first goal, "
                       "the criterion allows 3.0 s") and all(isinstance(f, NotShown) for f in late)


def test_a_standing_run_that_sways_or_slips_fails():
    """stand's own criteria: a CoM support margin under 2 cm, more than 5 mm of foot slip or a QP
    failure fails the run; a scenario that moves on purpose is not held to the margin."""
    from vsdemo.scenarios import SCENARIOS

    def failures(scenario="stand", **fields):
        summary = {"scenario": scenario, "fell": False, "complete": True, "sim_time_s": 10.0, "qp_failures": 0,
                   "min_support_margin_m": 0.05, "max_foot_slip_m": 0.001, **fields}
        return SCENARIOS[scenario].success_failures(summary)

    assert failures() == []
    assert failures(min_support_margin_m=0.01) == ["CoM support margin 0.01 m < 0.02 m"]
    assert failures(max_foot_slip_m=0.006) == ["foot slip 0.0060 m > 0.005 m"]
    assert failures(qp_failures=2) == ["2 QP failures"]
    assert failures("push", min_support_margin_m=0.01, max_foot_slip_m=0.006,
                    push={"time_s": 2.0, "duration_s": 0.2, "force_N": [0.0, 60.0, 0.0]}) == []


def test_a_push_the_run_ends_before_is_not_judged_and_push_needs_one():
    """A push not over before the run's end (a run shortened with --duration) is not shown, so
    not judged; the push scenario without its push fails: nothing of what it is for is shown."""
    from vsdemo.scenarios import SCENARIOS, NotShown

    base = {"scenario": "push", "fell": False, "complete": True, "sim_time_s": 4.0, "qp_failures": 0,
            "push": {"time_s": 2.0, "duration_s": 0.2, "force_N": [0.0, 60.0, 0.0]}}
    assert SCENARIOS["push"].success_failures(base) == []
    (late,) = SCENARIOS["push"].success_failures({**base, "sim_time_s": 2.1})
    assert isinstance(late, NotShown) and late == "push: the push at 2 s is not in the run (it ends at 2.10 s)"
    off = {k: v for k, v in base.items() if k != "push"}
    assert SCENARIOS["push"].success_failures(off) == [
        "push: the push was off (push.enabled: false), the scenario's criteria cannot be met"]


def test_a_feature_one_pixel_past_its_bound_fails():
    from vsdemo.scenarios import SCENARIOS

    summary = {"scenario": "fov", "fell": False, "qp_failures": 0, "sim_time_s": 8.0, "complete": True,
               "tasks": {"gaze": {"enabled": True, "time_to_converge_s": [], "move_times_s": []}},
               "constraints": {"fov": {"enabled": True, "max_violation_px": 1.0, "features": ["target", "landmark"]}}}
    assert SCENARIOS["fov"].success_failures(summary) == ["fov: a feature went 1.0 px past its bound"]
    summary["constraints"]["fov"]["max_violation_px"] = 0.0
    assert SCENARIOS["fov"].success_failures(summary) == []
    summary["constraints"]["fov"]["features"] = ["target"]  # fov is for its landmark
    assert SCENARIOS["fov"].success_failures(summary) == [
        "fov: the landmark was off (landmark.enabled: false), nothing for the field of view to keep in the image"]


def test_an_unseen_target_is_not_converged():
    """time_to_converge: NaN errors (the target not seen) break a converged run, as errors above
    the threshold do; converged means below it for CONVERGED_HOLD_S."""
    from vsdemo.scenarios import CONVERGED_HOLD_S, convergence_times, time_to_converge

    t = np.arange(0.0, 4.0, 0.005)
    err = np.where(t < 1.5, 0.1, 0.001)
    assert time_to_converge(t, err, 1.0, 4.0, 0.01) == pytest.approx(0.5)
    hidden = err.copy()
    hidden[(t >= 1.0) & (t < 2.5)] = np.nan  # hidden until 2.5 s: not converged before it is seen
    assert time_to_converge(t, hidden, 1.0, 4.0, 0.01) == pytest.approx(1.5)
    assert time_to_converge(t, hidden, 1.0, 2.5 + CONVERGED_HOLD_S / 2, 0.01) is None  # seen too briefly
    assert time_to_converge(t, np.full_like(t, np.nan), 0.0, 4.0, 0.01) is None
    assert convergence_times(t, hidden, [0.0, 1.0, 9.0], 0.01) == [None, pytest.approx(1.5)]


def test_compare_lists_the_metrics_that_differ_or_says_none_does(tmp_path):
    from vsdemo.headless import compare

    for name, slip in (("a", 0.001), ("b", 0.003), ("c", 0.001)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps({"max_foot_slip_m": slip, "fell": False}))
    table = compare(tmp_path / "a", tmp_path / "b").splitlines()
    assert len(table) == 2 and table[1].split()[0] == "max_foot_slip_m" and table[1].split()[-1] == "+0.002"
    assert compare(tmp_path / "a", tmp_path / "c") == "no metric differs (the joint angles are not compared)"
    # The machine's timings differ between any two runs: apart, after the behaviour.
    for name, rtf in (("d", 2.0), ("e", 3.0)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps({"fell": False, "realtime_factor": rtf,
                                                                 "tick_ms": {"median": rtf / 10}}))
    table = compare(tmp_path / "d", tmp_path / "e").splitlines()
    assert table[0] == "no metric differs (the joint angles are not compared), but the timings:"
    assert table[2].startswith("timings") and [row.split()[0] for row in table[4:]] == ["realtime_factor",
                                                                                       "tick_ms.median"]


def test_a_move_the_run_ends_too_soon_after_is_not_shown_not_failed():
    from vsdemo.scenarios import GazeScenario, NotShown

    def failures(end_s, times, after_end=()):
        return GazeScenario.success_failures({
            "scenario": "gaze", "fell": False, "qp_failures": 0, "sim_time_s": end_s, "complete": True,
            "tasks": {"gaze": {"time_to_converge_s": times, "move_times_s": [0.0, 3.5][:len(times)],
                               "move_times_after_end_s": list(after_end)}}})

    assert failures(7.0, [1.0, 1.2]) == []
    assert failures(7.0, [1.0, 3.4]) == ["gaze move 1: converged in 3.40 s (> 3.0 s)"]
    assert failures(7.0, [None, 1.2]) == ["gaze move 0: never converged (in the 3.50 s until the next move)"]
    assert failures(8.0, [1.0, None]) == ["gaze move 1: never converged (in the 4.50 s until the end)"]
    for end_s in (4.5, 6.8):  # less than the 3 s allowed, or than the 0.5 s hold after them, left
        assert failures(end_s, [1.0, None]) == [
            f"gaze move 1: convergence not shown: the run ends {end_s - 3.5:.2f} s after the move, "
            "the criterion allows 3.0 s"]
    # a run shortened (--duration) before some moves of its script: not shown, not passed
    not_shown = failures(3.0, [1.0], after_end=[3.5, 7.0])
    assert not_shown == ["gaze: the moves at 3.5, 7 s are not in the run (it ends at 3.00 s)"]
    assert isinstance(not_shown[0], NotShown)


def test_a_criterion_the_run_cannot_show_is_not_judged_rather_than_failed():
    from vsdemo.cli import verdict as line
    from vsdemo.scenarios import GazeScenario, verdict

    summary = {"scenario": "gaze", "fell": False, "qp_failures": 0, "sim_time_s": 4.5, "complete": True,
               "tasks": {"gaze": {"time_to_converge_s": [1.0, None], "move_times_s": [0.0, 3.5]}}}
    summary["success"] = verdict(GazeScenario.success_failures(summary))
    assert summary["success"]["passed"] is False and summary["success"]["failures"] == []
    assert summary["success"]["not_shown"] == [
        "gaze move 1: convergence not shown: the run ends 1.00 s after the move, the criterion allows 3.0 s"]
    assert line(summary).startswith("success not judged: gaze move 1: convergence not shown")
    summary["tasks"]["gaze"]["time_to_converge_s"] = [3.4, None]  # and one that failed
    summary["success"] = verdict(GazeScenario.success_failures(summary))
    assert line(summary) == ("success FAILED: gaze move 0: converged in 3.40 s (> 3.0 s) (not judged: gaze move 1: "
                             "convergence not shown: the run ends 1.00 s after the move, the criterion allows 3.0 s)")
    summary["complete"], summary["stopped_reason"] = False, "interrupted"
    assert line(summary).startswith("stopped (interrupted), FAILED: gaze move 0")
