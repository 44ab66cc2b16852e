"""The UI's alert line: which message wins, and the slow-motion notice with its delay."""

import math
import time
from types import SimpleNamespace

import viser

from vsdemo.config import load_run_config
from vsdemo.ui import viser_app
from vsdemo.ui.commands import Commands
from vsdemo.ui.served import free_port
from vsdemo.ui.snapshot import Snapshot
from vsdemo.ui.viser_app import SLOW_ALERT_S, SLOW_RTF, App, alert_text


def running(**fields) -> Snapshot:
    return Snapshot(status="running", **fields)


def test_a_loop_slower_than_real_time_says_so_after_the_delay():
    s = running(rtf=0.82)
    assert SLOW_RTF > 0.82
    assert alert_text(s, slow_for_s=SLOW_ALERT_S - 0.1) == ""
    text = alert_text(s, slow_for_s=SLOW_ALERT_S)
    assert "Slower than real time" in text and "0.82" in text and "tabs" not in text  # one tab: no advice on tabs
    assert "2 tabs or windows show this page" in alert_text(s, slow_for_s=SLOW_ALERT_S, tabs=2)
    assert alert_text(running(rtf=1.0)) == ""


def test_the_slow_alert_counts_each_spell_and_each_recovery_afresh(monkeypatch):
    """Slow 2 s (never shown), kept up 0.5 s, slow 1.5 s: 1.5 s of slowness, not shown. Shown,
    kept up 2 s, a slow dip, kept up 2 s: still shown (the recovery starts over at the dip)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoSnapshots(), load_run_config("gaze_occlusion"))
        clock = [100.0]
        monkeypatch.setattr(viser_app, "time", SimpleNamespace(perf_counter=lambda: clock[0], sleep=time.sleep))
        slow, ok = running(rtf=0.8), running(rtf=1.0)
        for snapshot, then_s in ((slow, 2.0), (ok, 0.5), (slow, 1.5)):
            app._update_alert(snapshot)
            clock[0] += then_s
        app._update_alert(slow)
        assert app.alert.content == ""
        clock[0] += SLOW_ALERT_S
        app._update_alert(slow)
        assert "Slower than real time** (real-time factor 0.80)" in app.alert.content
        for snapshot, then_s in ((ok, 2.0), (slow, 0.0), (ok, 2.0)):
            app._update_alert(snapshot)
            clock[0] += then_s
        app._update_alert(ok)
        assert "Slower than real time** (real-time factor back to 1.00)" in app.alert.content
    finally:
        server.stop()


def test_a_fall_a_task_in_trouble_or_a_notice_comes_before_slowness():
    assert "fell" in alert_text(running(rtf=0.5, fell=True, fall_reason="base below 0.5 m"), SLOW_ALERT_S + 1)
    assert "not converging" in alert_text(running(rtf=0.5, gaze_state="not converging"), SLOW_ALERT_S + 1)
    assert "did not build" in alert_text(running(rtf=0.5, notice="fov did not build"), SLOW_ALERT_S + 1)
    assert "Recording" in alert_text(running(rtf=0.5, recording="runs/x", recording_s=2.0), SLOW_ALERT_S + 1)
    assert "Slower" in alert_text(running(rtf=0.5, recording="runs/x", recording_s=2.0), SLOW_ALERT_S + 1)


class _NoSnapshots:
    commands = Commands()

    @staticmethod
    def latest():
        return None


def test_the_app_shows_slowness_once_it_has_lasted(monkeypatch):
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoSnapshots(), load_run_config("gaze_occlusion"))
        clock = [100.0]
        monkeypatch.setattr(viser_app, "time", SimpleNamespace(perf_counter=lambda: clock[0], sleep=time.sleep))
        slow = running(rtf=0.8)
        app._update_alert(slow)
        assert app.alert.content == ""
        clock[0] += SLOW_ALERT_S
        app._update_alert(slow)
        assert "Slower than real time" in app.alert.content
        app._update_alert(running(rtf=1.0))  # shown, it stays until the loop has kept up SLOW_ALERT_S
        assert "Slower than real time" in app.alert.content
        clock[0] += SLOW_ALERT_S - 0.1
        app._update_alert(running(rtf=1.0))
        assert "Slower than real time" in app.alert.content
        clock[0] += 0.1
        app._update_alert(running(rtf=1.0))
        assert app.alert.content == ""
        clock[0] += SLOW_ALERT_S
        app._update_alert(slow)  # slow again: the delay starts over
        assert app.alert.content == ""
        clock[0] += 1.0
        app._update_alert(running(rtf=1.0))  # slow for less than the delay, never shown: nothing held
        clock[0] += SLOW_ALERT_S
        app._update_alert(running(rtf=1.0))
        assert app.alert.content == ""
    finally:
        server.stop()


def test_the_alert_names_what_is_lost_and_when_the_robot_fell():
    fell = alert_text(running(fell=True, fall_reason="base tilt 0.61 rad", fall_t=12.5, t=40.0))
    assert "at t = 12.50 s" in fell and "40.00" not in fell  # the fall's time, not the clock's
    on_hand = alert_text(running(gaze_state="not visible", gaze_on_hand=True))
    assert "hand's marker is not in the camera image" in on_hand and "Bring the marker back" not in on_hand
    assert "Target not in the camera image" in alert_text(running(gaze_state="not visible"))
    assert alert_text(running(gaze_state="waiting")) == ""  # no frame yet: nothing lost


def test_an_app_stopped_before_it_started_stops():
    """A Ctrl-C between building the App and starting its stream: stop() returns (it had raised
    joining a thread never started, and the loop's process was left running)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        App(server, _NoSnapshots(), load_run_config("gaze_occlusion")).stop()
    finally:
        server.stop()


def test_a_notice_leaves_the_alert_after_a_while(monkeypatch):
    from vsdemo.ui.viser_app import NOTICE_S

    assert "recorded runs/x" in alert_text(running(notice="recorded runs/x"), notice_for_s=NOTICE_S - 1)
    assert alert_text(running(notice="recorded runs/x"), notice_for_s=NOTICE_S) == ""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoSnapshots(), load_run_config("gaze_occlusion"))
        clock = [100.0]
        monkeypatch.setattr(viser_app, "time", SimpleNamespace(perf_counter=lambda: clock[0], sleep=time.sleep))
        app._update_alert(running(rtf=1.0, notice="rebuilt the scenario with fov on"))
        assert "rebuilt" in app.alert.content
        clock[0] += NOTICE_S
        app._update_alert(running(rtf=1.0, notice="rebuilt the scenario with fov on"))
        assert app.alert.content == ""
        app._update_alert(running(rtf=1.0, notice="recorded runs/y"))  # a new notice is shown afresh
        assert "recorded runs/y" in app.alert.content
        clock[0] += NOTICE_S
        app._update_alert(running(rtf=1.0, notice="recorded runs/y", notice_count=1))  # the same text again
        assert "recorded runs/y" in app.alert.content
        # Hidden behind a more urgent alert, a notice's time does not run: it is still shown after.
        hidden = dict(rtf=1.0, notice="rebuilt the scenario", notice_count=2)
        app._update_alert(running(**hidden, gaze_state="not converging"))
        clock[0] += 2 * NOTICE_S
        app._update_alert(running(**hidden, gaze_state="not converging"))
        assert "not converging" in app.alert.content
        app._update_alert(running(**hidden))
        assert "rebuilt the scenario" in app.alert.content
        clock[0] += NOTICE_S - 1.0
        app._update_alert(running(**hidden))
        assert "rebuilt the scenario" in app.alert.content
        clock[0] += 2.0
        app._update_alert(running(**hidden))
        assert app.alert.content == ""
    finally:
        server.stop()


def test_while_building_the_status_shows_no_numbers_of_the_last_build():
    """The building snapshot comes from the loop being replaced: its time and errors are not the
    new scenario's, so the status table shows none (the rows stay, so the panel does not jump)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoSnapshots(), load_run_config("gaze_occlusion"))
        old = running(t=253.89, gaze_state="converging", gaze_error_px=(9.1, 0.0), hand_state="not converging",
                      hand_error=(0.029, 0.35))
        shown = dict(app._status_rows(old))
        assert shown["sim time"] == "253.89 s" and shown["gaze"] == "converging · 9.1 px"
        old.status = "building"
        building = app._status_rows(old)
        assert building[0] == ("state", "building") and {v for _, v in building[1:]} == {"–"}
        assert [k for k, _ in building] == list(shown)
        assert "wall in the camera image" not in shown
        old.status, old.wall_pixels = "running", 3900
        assert dict(app._status_rows(old))["wall in the camera image"] == "3900 px"
        old.wall_pixels, old.hand_error = 0, (0.029, math.radians(30.0))
        shown = dict(app._status_rows(old))
        assert shown["wall in the camera image"] == "0 px" and shown["hand"] == "not converging · 2.9 cm, 30.0°"
    finally:
        server.stop()


def test_the_status_says_fell_and_paused_gives_no_real_time_factor():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoSnapshots(), load_run_config("gaze_occlusion"))
        rows = dict(app._status_rows(running(rtf=0.97, fell=True, fall_t=12.5, t=40.0)))
        assert rows["state"] == "fell at t = 12.50 s · press Reset" and rows["real-time factor"] == "0.97"
        rows = dict(app._status_rows(Snapshot(status="paused", rtf=0.28)))  # frozen at the pause: not shown
        assert rows["state"] == "paused" and rows["real-time factor"] == "–"
        bounds = {"image": (0, 0, 1, 1), "active": True, "acting": ("occlusion",)}
        assert dict(app._status_rows(running(bounds_px=bounds)))["image bound acting"] == "occlusion"
        assert dict(app._status_rows(running(bounds_px={**bounds, "acting": ()})))["image bound acting"] == "none"
        assert dict(app._status_rows(running()))["image bound acting"] == "–"  # no image bound on
        assert "target (sim)" not in dict(app._status_rows(running()))  # a scenario without a target
        all_on = running(toggles={"fov": True, "occlusion": True, "self_collision": True})
        assert dict(app._status_rows(all_on))["active constraints"] == "field of view, occlusion, self-collision"
        assert dict(app._status_rows(running(target_m=(1.0, 0.0, 0.8))))["target (sim)"] == "(1.00, 0.00, 0.80) m"
    finally:
        server.stop()


def test_the_status_table_has_fixed_columns_and_one_line_values():
    """Its columns do not follow the values' lengths (a markdown table's did, and the plots below
    jumped); text is escaped."""
    table = viser_app.status_html([("state", "running"), ("a <b>", 'x & "y"')])
    assert "table-layout:fixed" in table and '<col style="width:44%">' in table
    assert table.count("white-space:nowrap") == 2 and "a &lt;b&gt;" in table
    assert table.count("x &amp; &quot;y&quot;") == 2  # the cell and its tooltip (an attribute)


def test_the_gaze_on_the_hand_is_judged_from_the_hand_goals_moves():
    """Centring the wrist, the gaze follows a hand that moves every tick: its convergence is
    judged from the moves of the hand's goal (it said "converging" for ever), and when it stalls
    the alert is the hand's, not the target's "bring the marker back"."""
    import numpy as np
    import pinocchio as pin

    from vsdemo.ui.snapshot import NOT_CONVERGING_AFTER_S, ConvergenceWatch, fill_gaze

    goal = [pin.SE3(np.eye(3), np.array([0.4, -0.2, 1.0]))]
    gaze = SimpleNamespace(enabled=True, use_Le_dot=True, visible=True, desired_xy=(0.0, 0.0),
                           feature=SimpleNamespace(x=0.05, y=0.0),
                           error=lambda: np.array([0.05, 0.0]))  # stalled at 0.05 (threshold 0.01)
    loop = SimpleNamespace(gaze=gaze, gaze_on_wrist=True, t=0.0, hand_goal=lambda t: goal[0],
                           cfg=load_run_config("hand_pbvs_model_error"), perception=SimpleNamespace(frames=1),
                           sim=SimpleNamespace(last_push_end_s=-np.inf),
                           camera=SimpleNamespace(fx=300.0, fy=300.0, normalized_to_pixel=lambda x, y: (160.0, 120.0)))
    watch = ConvergenceWatch()
    states = []
    for k in range(round(2 * NOT_CONVERGING_AFTER_S / 0.025)):
        loop.t = 0.025 * k
        s = running()
        fill_gaze(loop, s, watch)
        states.append(s.gaze_state)
        assert s.image_points == [(160.0, 120.0, "green", "wrist")]  # the point it centres, drawn
    assert states[0] == "converging" and states[-1] == "not converging"
    goal[0] = pin.SE3(np.eye(3), np.array([0.4, -0.1, 1.0]))  # the goal moves: converging again
    s = running()
    fill_gaze(loop, s, watch)
    assert s.gaze_state == "converging"
    for k in range(round(2 * NOT_CONVERGING_AFTER_S / 0.025)):
        loop.t += 0.025
        fill_gaze(loop, s := running(), watch)
    assert s.gaze_state == "not converging"
    goal[0] = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, 0.6), goal[0].translation)  # turned only: the wrist moves too
    fill_gaze(loop, s := running(), watch)
    assert s.gaze_state == "converging"
    gaze.enabled = False  # switched off a while, then on: judged afresh, not against the old move
    for k in range(round(2 * NOT_CONVERGING_AFTER_S / 0.025)):
        loop.t += 0.025
        fill_gaze(loop, running(), watch)
    gaze.enabled = True
    for k in range(3):
        loop.t += 0.025
        fill_gaze(loop, s := running(), watch)
        assert s.gaze_state == "converging"
    stalled = alert_text(running(gaze_state="not converging", gaze_on_hand=True, hand_state="not converging"))
    assert "hand task is not converging" in stalled and "Bring the marker back" not in stalled
