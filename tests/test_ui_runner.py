"""The UI's loop side without a browser: commands in, toggles, the PBVS goal gizmo's pose, bad
values from a client, and record start/stop whose folder replays headless tick for tick.

The runner is stepped by hand here (``_apply`` then ``tick``, what its real-time loop does each
period, without the sleeping), so the tests are deterministic and fast."""

from __future__ import annotations

import json
import math
import threading

import numpy as np
import pinocchio as pin
import pytest

from vsdemo.config import load_run_config
from vsdemo.headless import run_headless
from vsdemo.logger import read_log
from vsdemo.record import prepare_output_dir
from vsdemo.ui.commands import Commands
from vsdemo.ui.runner import RealTimeRunner

LIGHT = ["camera.width_px=160", "camera.height_px=120"]


def make_runner(scenario: str, tmp_path, *extra: str) -> RealTimeRunner:
    cfg = load_run_config(scenario, assignments=[*LIGHT, *extra])
    runner = RealTimeRunner(cfg, Commands(), lambda s: None, threading.Event(), runs_dir=tmp_path / "runs")
    assert runner.build()
    return runner


def step(runner: RealTimeRunner, n: int) -> None:
    for _ in range(n):
        runner._apply()
        runner.tick()


def test_a_loop_stopped_while_it_imported_builds_nothing(tmp_path):
    """A Ctrl-C while the loop's process still imported: run() returns without a build to wait for."""
    stop = threading.Event()
    stop.set()
    published = []
    runner = RealTimeRunner(load_run_config("stand", assignments=LIGHT), Commands(), published.append, stop,
                            runs_dir=tmp_path / "runs")
    runner.run()
    assert runner.loop is None and runner.build_count == 0 and not published


@pytest.fixture(scope="module")
def occlusion_runner(tmp_path_factory):
    runner = make_runner("gaze_occlusion", tmp_path_factory.mktemp("ui"))
    yield runner
    runner.loop.close()


def test_toggles_follow_the_scenario(occlusion_runner):
    t = occlusion_runner.toggles()
    assert t["gaze"] is True and t["fov"] is False and t["occlusion"] is True and t["self_collision"] is True
    assert t["hand"] is None and t["model_error"] is None  # no hand goals in gaze_occlusion


def test_constraint_toggles_act_live_without_a_rebuild(occlusion_runner):
    r = occlusion_runner
    builds = r.build_count
    r.commands.set("occlusion", False)
    r.commands.set("self_collision", False)
    step(r, 1)
    assert r.loop.occlusion.enabled is False and r.loop.controller.self_collision.enabled is False
    assert r.toggles()["occlusion"] is False and r.build_count == builds
    # the controller writes the disabled rows as inactive: no finite bound left on them
    rows = r.loop.controller.layout.slices["occlusion"]
    p = r.loop.controller.last_problem
    assert np.all(p.u[rows] >= 1e19) and np.all(p.l[rows] <= -1e19)
    r.commands.set("occlusion", True)
    r.commands.set("self_collision", True)
    step(r, 1)
    assert r.loop.occlusion.enabled and r.loop.controller.self_collision.enabled and r.build_count == builds


def test_a_part_the_loop_lacks_is_built(occlusion_runner):
    """FoV is off in gaze_occlusion: switching it on rebuilds with fov.enabled, and a Reset keeps it."""
    r = occlusion_runner
    r.commands.set("fov", True)
    step(r, 1)
    assert r.loop.fov is not None and r.cfg.fov.enabled and r.toggles()["fov"] is True
    assert r.notice == "rebuilt with Field of view on: the scenario restarted at t = 0"  # the box's words
    r.commands.event("reset")
    step(r, 1)
    assert r.loop.fov is not None and r.loop.tick == 1


def test_bad_values_from_a_client_change_nothing(occlusion_runner):
    r = occlusion_runner
    gains = r.gains()["gaze"]
    target = r.loop.sim.target_position().copy()
    for key, value in [("target", "abc"), ("target", [math.nan, 0, 1]), ("hand_goal", [1, 2]),
                       (("gains", "gaze"), [math.inf, 1, 1]), (("gains", "nope"), [1, 1, 1]),
                       ("model_error", True), ("hand", True), (("gains",), 3), ("no such key", 1)]:
        r.commands.set(key, value)
    for name, value in [("push", "x"), ("push", [1e9, 0]), ("scenario", "../../etc"), ("record", None),
                        ("nonsense", None)]:
        r.commands.event(name, value)
    step(r, 2)
    assert r.gains()["gaze"] == gains and r.error == "" and r.recording is None
    assert np.allclose(r.loop.sim.target_position(), target)
    assert r.toggles()["model_error"] is None and r.toggles()["hand"] is None


def test_client_targets_and_pushes_are_clamped_or_refused():
    """A target (or hand goal) position is clamped into TARGET_BOX_M on every axis, both ends; a
    push keeps its direction with its norm capped at PUSH_MAX_N; anything not 3 finite numbers
    is refused (None)."""
    from vsdemo.ui.commands import PUSH_MAX_N, TARGET_BOX_M, clamp_push, clamp_target

    low = [lo for lo, _ in TARGET_BOX_M]
    high = [hi for _, hi in TARGET_BOX_M]
    assert np.array_equal(clamp_target([-1e3, -1e3, -1e3]), low)
    assert np.array_equal(clamp_target([1e3, 1e3, 1e3]), high)
    assert np.array_equal(clamp_target([0.5, -0.2, 1.0]), [0.5, -0.2, 1.0])
    f = clamp_push([3e3, -4e3, 0.0])
    assert np.linalg.norm(f) == pytest.approx(PUSH_MAX_N) and np.allclose(f / np.linalg.norm(f), [0.6, -0.8, 0.0])
    assert np.array_equal(clamp_push([0.0, 60.0, 0.0]), [0.0, 60.0, 0.0])
    for bad in ("abc", [1.0, 2.0], [math.nan, 0.0, 1.0], [math.inf, 0.0, 0.0], None):
        assert clamp_target(bad) is None and clamp_push(bad) is None


def test_gains_are_clamped_into_their_ranges(occlusion_runner):
    r = occlusion_runner
    r.commands.set(("gains", "gaze"), (1e6, -1.0, 50.0))
    step(r, 1)
    k, zeta, w = r.gains()["gaze"]
    assert k == 200.0 and zeta == 0.5 and w == 50.0  # no less damped than ζ = 0.5
    r.commands.set(("gains", "posture"), (10.0, 1.0, 3000.0))  # the posture stays below the CoM
    step(r, 1)
    assert r.gains()["posture"] == (10.0, 1.0, 10.0)
    r.commands.set(("gains", "com"), (0.0, 1.0, 0.0))  # the balance is not dismantled from the UI
    step(r, 1)
    assert r.gains()["com"] == (10.0, 1.0, 300.0)


def test_model_error_toggle_rebuilds_the_model(tmp_path):
    r = make_runner("hand_pbvs_model_error", tmp_path)
    try:
        assert r.toggles()["model_error"] is True and r.toggles()["hand"] is True
        assert r.toggles()["gaze"] is True  # the gaze keeps the hand marker centred
        assert r.toggles()["occlusion"] is None  # no wall
        assert np.count_nonzero(r.loop.model_offset) == 1
        r.commands.set("model_error", False)
        step(r, 1)
        assert r.toggles()["model_error"] is False and not np.any(r.loop.model_offset)
    finally:
        r.loop.close()


def test_the_goal_gizmo_sets_the_pbvs_goal(tmp_path):
    r = make_runner("hand_pbvs_model_error", tmp_path, "model_error.enabled=false")
    try:
        step(r, 2)
        # a quarter turn about z, 5 cm above the first goal (wxyz, as the gizmo sends it)
        w, z = math.cos(math.pi / 4), math.sin(math.pi / 4)
        r.commands.set("hand_goal", (0.38, -0.25, 1.05, w, 0.0, 0.0, z))
        step(r, 1)
        goal = r.loop.hand_goal(r.loop.t)
        assert np.allclose(goal.translation, (0.38, -0.25, 1.05))
        assert np.allclose(goal.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
        # out of the box: clamped; a zero quaternion: refused
        r.commands.set("hand_goal", (9.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0))
        step(r, 1)
        assert r.loop.hand_goal(r.loop.t).translation[0] == 3.0
        r.commands.set("hand_goal", (0.4, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0))
        step(r, 1)
        assert r.loop.hand_goal(r.loop.t).translation[0] == 3.0
    finally:
        r.loop.close()


def test_a_hand_goal_dragged_far_away_keeps_the_robot_up(tmp_path):
    """The goal gizmo dropped near the floor, 0.95 m from the hand: the hand reaches toward it at
    a bounded pace (the PBVS spring saturates). Unsaturated, the QP flung the free left arm to
    9-12 rad/s into its joint-limit damper, went infeasible at 0.6 s and the robot fell at 2.4 s."""
    r = make_runner("hand_pbvs_model_error", tmp_path)
    try:
        step(r, 2)
        w, x, y, z = pin.Quaternion(r.loop.hand_goal(r.loop.t).rotation).coeffs()[[3, 0, 1, 2]]
        r.commands.set("hand_goal", (0.40, -0.25, 0.05, w, x, y, z))
        fastest = 0.0
        for _ in range(800):  # 4 s
            step(r, 1)
            fastest = max(fastest, float(np.abs(r.loop.controller.state.v[6:]).max()))
            assert not r.loop.monitor.fall.fell, r.loop.monitor.fall.reason
        assert r.loop.controller.stats.qp_failures == 0
        assert fastest < 4.0, fastest  # rad/s (11.9 unsaturated)
    finally:
        r.loop.close()


# ------------------------------------------------------------------------------ recording


@pytest.fixture(scope="module")
def recorded_session(tmp_path_factory):
    """A recorded UI session: drags, "play script", a push, "bring the marker back"; then its
    headless replay from the saved config."""
    tmp = tmp_path_factory.mktemp("rec")
    r = make_runner("gaze_occlusion", tmp, "seed=3")
    step(r, 40)  # the session before the recording: not part of it
    r.commands.event("record", True)
    step(r, 1)
    assert r.recording is not None and r.loop.tick == 1
    for k in range(30):  # a drag, one position per tick, as the gizmo streams it
        r.commands.set("target", (1.14, -0.03 + 0.01 * k, 0.88 + 0.004 * k))
        step(r, 1)
    step(r, 100)
    r.commands.event("push", (0.0, 40.0, 0.0))
    r.commands.event("push", (0.0, 40.0, 0.0))  # a second push: refused (the config holds one)
    step(r, 1)
    refused_notice = r.notice
    step(r, 60)
    r.commands.event("play_script")
    step(r, 150)
    r.commands.set("target", (1.2, 0.3, 1.0))  # take over mid-script: later script moves are void
    r.commands.set("target_commands", 7)  # (the App's count: snapshots say what the loop applied)
    step(r, 100)
    assert r.snapshot().target_commands == 7
    r.commands.event("target_home")
    step(r, 50)
    out = r.recording.out_dir
    ticks = r.loop.tick
    r.commands.event("record", False)
    step(r, 1)
    assert r.recording is None and r.recorded == str(out)
    r.loop.close()
    cfg = load_run_config(config_file=out / "config.yaml")
    replay = run_headless(cfg, prepare_output_dir(tmp / "replay"), show_progress=False)
    return {"out": out, "ticks": ticks, "cfg": cfg, "replay_dir": tmp / "replay", "replay": replay,
            "refused_notice": refused_notice}


def test_recording_writes_a_headless_runs_outputs(recorded_session):
    out = recorded_session["out"]
    assert out.parent.name == "runs" and out.name.startswith("ui-gaze_occlusion-")
    for name in ("config.yaml", "summary.json", "fig2_image_error.png", "balance.png", "camera_frame.png"):
        assert (out / name).is_file(), name
    assert len(read_log(out / "log")["t"]) == recorded_session["ticks"]


def test_recording_saves_what_the_user_did_as_the_configs_script(recorded_session):
    cfg = recorded_session["cfg"]
    moves = cfg.target.moves
    assert len([m for m in moves if m.duration_s == 0]) == 30 + 1 + 1 + 1  # drag, script start, take-over, home
    assert moves[-1].position_m == tuple(cfg.target.start_m)  # "bring the marker back"
    assert cfg.push.enabled and cfg.push.force_N == (0.0, 40.0, 0.0)
    assert "one push" in recorded_session["refused_notice"]
    assert cfg.duration_s == pytest.approx(recorded_session["ticks"] * cfg.sim.dt_control_s)


def test_recorded_session_replays_headless_tick_for_tick(recorded_session):
    ui = read_log(recorded_session["out"] / "log")
    replay = read_log(recorded_session["replay_dir"] / "log")
    assert ui.keys() == replay.keys()
    for key in ("q", "v", "forces_N", "com_true_m"):
        np.testing.assert_array_equal(ui[key], replay[key], err_msg=key)
    assert recorded_session["replay"]["complete"] and not recorded_session["replay"]["fell"]


def test_record_into_an_unusable_folder_is_a_notice(tmp_path):
    """--runs naming a file (or a path below one): the Record button says so and nothing breaks."""
    blocker = tmp_path / "afile"
    blocker.write_text("")
    cfg = load_run_config("stand", assignments=LIGHT)
    r = RealTimeRunner(cfg, Commands(), lambda s: None, threading.Event(), runs_dir=blocker / "runs")
    assert r.build()
    r.commands.event("record", True)
    step(r, 3)
    assert r.recording is None and r.error == ""
    assert r.notice.startswith("cannot record: --runs ") and "cannot create" in r.notice, r.notice
    assert r.loop.tick == 3  # the loop runs on
    r.loop.close()


def test_recording_with_the_gaze_unticked_records_a_run_without_it(tmp_path):
    """Record after unticking the gaze: the scenario is rebuilt without the task (the recording's
    config says so) and the loop runs on; the summary says the task was off. (The scenario's log
    row read the absent task: an AttributeError on the first recorded tick.)"""
    r = make_runner("gaze_occlusion", tmp_path)
    try:
        step(r, 2)
        r.commands.set("gaze", False)
        step(r, 1)
        r.commands.event("record", True)
        step(r, 20)
        assert r.error == "" and r.recording is not None and r.loop.gaze is None
        out = r.recording.out_dir
        r.commands.event("record", False)
        step(r, 1)
        assert not load_run_config(config_file=out / "config.yaml").gaze.enabled
        summary = json.loads((out / "summary.json").read_text())
        assert summary["tasks"]["gaze"]["enabled"] is False
        assert any("gaze: the task was off" in f for f in summary["success"]["failures"]), summary["success"]
    finally:
        r.loop.close()


def test_reset_with_the_hand_unticked_rebuilds_without_the_gaze_on_it(tmp_path):
    """hand_pbvs_model_error's gaze centres the hand's marker: with the hand unticked, Reset (the
    same rebuild as Record's and the model error's) rebuilds without either (the config refused a
    gaze with nothing to look at, so the running scenario stayed: a fallen robot could not be reset)."""
    r = make_runner("hand_pbvs_model_error", tmp_path)
    try:
        step(r, 3)
        r.commands.set("hand", False)
        step(r, 1)
        for gaze in (False, True):  # the gaze unticked and ticked again, live: it still goes
            r.commands.set("gaze", gaze)
            step(r, 1)
        builds = r.build_count
        r.commands.event("reset")
        step(r, 1)
        assert r.build_count == builds + 1 and r.loop.tick == 1 and r.notice == ""
        assert r.toggles()["hand"] is False and r.toggles()["gaze"] is False
        r.commands.set("gaze", True)  # nothing to look at: refused, said why
        step(r, 1)
        assert r.toggles()["gaze"] is False and "tick the hand first" in r.notice
        r.commands.set("hand", True)  # back: the gaze with it, as the scenario has them
        step(r, 1)
        assert r.toggles()["hand"] is True and r.toggles()["gaze"] is True
    finally:
        r.loop.close()


def test_the_hand_goal_is_a_toggle_without_a_camera_when_the_pose_comes_from_the_model(tmp_path):
    """self_collision servoes the hand on the model's pose (no camera): its hand task can be
    switched and its goal gizmo shown (the UI shows the gizmo where the hand toggle exists)."""
    r = make_runner("self_collision", tmp_path)
    try:
        assert r.toggles()["hand"] is True and r.toggles()["gaze"] is None
        # torque-controlled: a model error would also corrupt the gravity compensation (and fell it)
        assert r.toggles()["model_error"] is None
    finally:
        r.loop.close()
    r = make_runner("self_collision", tmp_path, "model_error.enabled=true")  # ... unless a config has it on
    try:
        assert r.toggles()["model_error"] is True
    finally:
        r.loop.close()


def test_convergence_watch_says_not_converging_after_an_unreachable_move():
    from vsdemo.ui.snapshot import NOT_CONVERGING_AFTER_S, ConvergenceWatch

    watch = ConvergenceWatch()
    watch.target_at(0.0, np.zeros(3))
    watch.target_at(1.0, np.ones(3))  # the goal moves at t = 1 s
    dt = 0.025
    times = 1.0 + dt * np.arange(round(3 * NOT_CONVERGING_AFTER_S / dt))
    # an error that shrinks: converging, then converged
    states = [watch.state(t, 5.0 * math.exp(-(t - 1.0)), 1.0) for t in times]
    assert states[0] == "converging" and states[-1] == "converged" and "not converging" not in states
    # an error stuck above the threshold (out of reach): not converging once the delay has passed
    watch.target_at(10.0, np.zeros(3))
    stuck = [(t, watch.state(t, 3.0, 1.0)) for t in 10.0 + dt * np.arange(200)]
    assert all(s == "converging" for t, s in stuck if t < 10.0 + NOT_CONVERGING_AFTER_S)
    assert stuck[-1][1] == "not converging"
    # an error settled on the threshold (a goal at the edge of reach): once converged, it stays so
    # while within CONVERGED_HYSTERESIS of it, and a new goal starts over
    from vsdemo.ui.snapshot import CONVERGED_HYSTERESIS

    watch.target_at(20.0, np.ones(3))
    noisy = [0.9, 1.2, 0.95, 1.3, 1.1, 0.99] * 20
    on_edge = [watch.state(20.0 + dt * i, e, 1.0) for i, e in enumerate(noisy)]
    assert set(on_edge) == {"converged"}  # (without the hysteresis: converging at every 1.2)
    assert watch.state(24.0, 1.01 * CONVERGED_HYSTERESIS, 1.0) != "converged"
    watch.target_at(25.0, np.zeros(3))
    assert watch.state(25.0, 1.2, 1.0) == "converging"
    # a push on a converged gaze: the error it causes for a while is the robot recovering, not
    # a target out of reach (the target did not move since t = 25 s)
    for t in 30.0 + dt * np.arange(40):
        watch.target_at(t, np.zeros(3))
        watch.state(t, 0.5, 1.0)  # converged
    pushed = [(watch.target_at(t, np.zeros(3), push_end_s=31.2), watch.state(t, 3.0 if t < 31.6 else 0.5, 1.0))[1]
              for t in 31.0 + dt * np.arange(80)]
    assert "not converging" not in pushed and pushed[0] == "converging" and pushed[-1] == "converged"
    # a slow recovery: the error peaks after the push (0.2 s) and decays with τ 2.5 s; measured
    # from the largest error of the window it is converging all along, however slowly
    for t in 40.0 + dt * np.arange(40):
        watch.target_at(t, np.zeros(3))
        watch.state(t, 0.5, 1.0)
    slow = []
    for t in 41.0 + dt * np.arange(200):
        e = 0.5 + 2.5 * (t - 41.0) / 0.3 if t < 41.3 else 0.5 + 2.5 * math.exp(-(t - 41.3) / 2.5)
        watch.target_at(t, np.zeros(3), push_end_s=41.2)
        slow.append(watch.state(t, e, 1.0))
    assert "not converging" not in slow, slow.index("not converging")


def test_a_recording_ended_by_a_scenario_change_says_where_it_went(tmp_path, monkeypatch):
    """Choosing another scenario (or Reset) while recording finishes the recording; the notice
    with its folder and replay command outlives the rebuild (the rebuild cleared it), and a
    rebuild that fails says both."""
    r = make_runner("stand", tmp_path)
    try:
        r.commands.event("record", True)
        step(r, 5)
        out = r.recording.out_dir
        r.commands.event("scenario", "push")
        step(r, 1)
        assert r.recording is None and r.scenario_cfg.scenario == "push"
        assert r.notice.startswith(f"recorded {out}; replay: ") and (out / "summary.json").is_file()
        r.commands.event("record", True)  # again, then a scenario that does not build: both said
        step(r, 5)
        out = r.recording.out_dir

        def no_build(cfg):
            raise RuntimeError("no such thing")

        monkeypatch.setattr("vsdemo.ui.runner.ClosedLoop", no_build)
        assert not r.build(load_run_config("gaze", assignments=LIGHT))
        assert r.notice.startswith(f"recorded {out}; replay: ") and r.notice.endswith(
            "; could not build scenario 'gaze': no such thing"), r.notice
        assert r.scenario_cfg.scenario == "push" and r.error == ""  # the running scenario stays
        snapshot = r.snapshot()  # (the tabs show the running one again: test_ui_toggles)
        assert (snapshot.failed_builds, snapshot.failed_scenario, snapshot.scenario) == (1, "gaze", "push")
    finally:
        r.loop.close()
