"""The UI's constraint checkboxes against the stream that writes the loop's state back into
them: a user's click reaches the loop even while older snapshots keep arriving, and a change the
loop does not apply is shown as the loop has it once TOGGLE_ACK_S has passed. The Shadows box
switches the browsers' shadow maps, once per change.

A raw websocket client sends the click, as a browser would (viser's own message), while a thread
plays the stream with a snapshot from before the click, as fast as it can."""

from __future__ import annotations

import contextlib
import threading
import time
from types import SimpleNamespace

import msgspec
import numpy as np
import pytest
import viser
from viser import _messages
from websockets.sync.client import connect

from vsdemo.config import load_run_config
from vsdemo.ui.commands import Commands
from vsdemo.ui.served import free_port, wait_for
from vsdemo.ui.snapshot import Snapshot
from vsdemo.ui import viser_app
from vsdemo.ui.viser_app import SHADOWS, App


def _encode(message) -> bytes:
    return msgspec.msgpack.encode(message.as_serializable_dict())


class _NoLoop:
    """The backend's side the App reads: the commands it writes, no snapshot yet."""

    def __init__(self):
        self.commands = Commands()

    def latest(self):
        return None


@pytest.fixture(scope="module")
def app():
    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    app = App(server, _NoLoop(), load_run_config("gaze_occlusion"))
    yield app, port
    server.stop()


@contextlib.contextmanager
def client_while_a_stale_stream_runs(app, port: int, write_back):
    """A raw websocket client of the app (connected: viser counts a client from its first camera
    message), while a thread calls ``write_back()`` as fast as it can, as the stream does with
    snapshots the loop took before a user's change reached it."""
    stop = threading.Event()

    def stale_stream():
        while not stop.is_set():
            write_back()
            time.sleep(0.0005)

    stream = threading.Thread(target=stale_stream, daemon=True)
    with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        camera = _messages.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (3.0, 0.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                               (0.0, 0.0, 1.0), (0.0, 0.0, 1.0))
        ws.send(_encode(camera))
        wait_for(lambda: len(app.server.get_clients()) > 0, 10, "the client to connect")
        stream.start()
        try:
            yield ws
        finally:
            stop.set()
            stream.join()


def test_a_click_reaches_the_loop_while_older_snapshots_arrive(app, monkeypatch):
    ack_s = 3.0  # TOGGLE_ACK_S, longer: the click's round trip must fit in it on a loaded machine
    monkeypatch.setattr(viser_app, "TOGGLE_ACK_S", ack_s)
    app, port = app
    before = {"self_collision": True, "occlusion": True, "fov": False, "gaze": True}
    app._show_toggles(before)
    box = app.toggles["self_collision"]
    assert box.value is True
    # the loop has not applied the click yet: every snapshot still says True
    with client_while_a_stale_stream_runs(app, port, lambda: app._show_toggles(before)) as ws:
        click = _messages.GuiUpdateMessage(box._impl.uuid, {"value": False})
        t_click = time.monotonic()
        ws.send(_encode(click))
        settings = {}
        wait_for(lambda: settings.update(app.commands.take()[0]) or "self_collision" in settings, 10,
                 "the click to become a command", interval_s=0.01)
        assert settings["self_collision"] is False
        assert box.value is False  # the older snapshots do not flip it back...
        wait_for(lambda: box.value is True, ack_s + 10, "the loop's state to be shown", interval_s=0.01)
        assert time.monotonic() - t_click >= ack_s  # ...but the loop's state wins once TOGGLE_ACK_S has passed


def test_the_loops_own_changes_are_shown(app):
    """A change of the loop's state (a rebuild, another tab's click applied) is written to the
    box; a part the scenario lacks (None) greys the box out."""
    app, _ = app
    box = app.toggles["occlusion"]
    app._show_toggles({"occlusion": True})
    assert box.value is True and not box.disabled
    app._show_toggles({"occlusion": False})
    assert box.value is False
    app._show_toggles({"occlusion": None})
    assert box.disabled


def test_the_shadows_box_switches_the_browsers_shadow_maps(app, monkeypatch):
    """Applied by the stream (the thread that writes the scene), once per change of the box."""
    app, _ = app
    sent = []
    monkeypatch.setattr(app.server.scene, "configure_default_lights", lambda **kw: sent.append(kw))
    s = Snapshot()
    assert app.show_shadows.value is SHADOWS
    app._update_scene(s)
    assert sent == []  # the box as the scene was built: nothing to send
    app.show_shadows.value = not SHADOWS
    app._update_scene(s)
    app._update_scene(s)
    assert sent == [{"cast_shadow": not SHADOWS}]
    app.show_shadows.value = SHADOWS
    app._update_scene(s)
    assert sent == [{"cast_shadow": not SHADOWS}, {"cast_shadow": SHADOWS}]


def test_the_gain_sliders_take_the_chosen_tasks_range(app):
    """Each task's sliders span its own range (vsdemo.ui.commands.gain_ranges): the posture's
    weight in tenths from 0.1 to 10, the CoM's from 300 up, the hand's stiffness to 50."""
    app, _ = app
    app._gains.update({"posture": (10.0, 1.0, 0.1), "com": (20.0, 1.0, 1000.0), "hand": (10.0, 1.0, 100.0)})
    app.gain_task.value = "posture"
    app._show_gains()
    w = app.w_slider
    assert (w.min, w.max, w.step, w.precision, w.value) == (0.1, 10.0, 0.1, 1, 0.1)
    app.gain_task.value = "com"  # its weight range lies above the posture's: max moves first
    app._show_gains()
    assert (w.min, w.max, w.step, w.precision, w.value) == (300.0, 3000.0, 1.0, 0, 1000.0)
    assert (app.k_slider.min, app.k_slider.max) == (10.0, 50.0)
    assert (app.zeta_slider.min, app.zeta_slider.max) == (0.5, 2.0)  # ζ 2.5+ at k 50 fell (commands.py)
    app.gain_task.value = "hand"
    app._show_gains()
    assert (app.k_slider.min, app.k_slider.max, w.min, w.max) == (0.0, 50.0, 0.0, 300.0)
    assert app.zeta_slider.min == 0.5


def test_the_marker_buttons_are_off_in_a_scenario_without_a_marker(app):
    """"Bring the marker back" and "Play script" (the target's moves) are greyed out when the
    scenario has no target, as the boxes of the parts it lacks are."""
    app, _ = app
    app._update_scene_objects(Snapshot(target_m=None))
    assert app.home_button.disabled and app.script_button.disabled
    app._update_scene_objects(Snapshot(target_m=np.array([1.0, 0.0, 0.8])))
    assert not app.home_button.disabled and not app.script_button.disabled


def test_a_scenario_change_leaves_nothing_of_the_last_one_on_the_panels(app, monkeypatch):
    """Boxes of parts the new scenario lacks are unticked as well as greyed out; the camera panel
    says there is no camera (naming this scenario) or no frame yet, never the last build's frame;
    an error plot's time axis runs to the present after its feature is lost, and a plot whose
    history empties is cleared."""
    app, _ = app
    app._show_toggles({"occlusion": True, "model_error": True})
    app._show_toggles({"occlusion": None, "model_error": None})
    assert app.toggles["occlusion"].disabled and not app.toggles["occlusion"].value
    assert not app.toggles["model_error"].value
    sent = []
    monkeypatch.setattr(type(app.image), "image", property(lambda self: None, lambda self, v: sent.append(v)))
    app._update_image(Snapshot(scenario="push", build=1))
    app._update_image(Snapshot(scenario="push", build=1))  # the same: not sent again
    app._update_image(Snapshot(scenario="stand", build=2))
    app._update_image(Snapshot(scenario="gaze", build=3, has_camera=True, image=None, frame=0))
    assert len(sent) == 3  # each build's own placeholder, not the first one kept
    plot = app.plots[0]
    for t in (0.2, 0.4):  # seen up to the present: no point added
        plot.add(Snapshot(t=t, gaze_error_px=(1.0, 2.0)))
    plot.draw()
    assert list(plot.handle.data[0]) == [0.2, 0.4]
    plot.add(Snapshot(t=0.0))  # (a reset: the history starts over)
    for t, seen in ((1.0, True), (1.5, True), (2.0, True), (2.5, False), (3.0, False)):  # then lost
        plot.add(Snapshot(t=t, gaze_error_px=(1.0, 2.0) if seen else None))
    plot.draw()
    assert list(plot.handle.data[0]) == [1.0, 1.5, 2.0, 3.0]  # the axis to the present, 1 s unseen...
    assert list(plot.handle.data[1][:3]) == [1.0] * 3 and np.isnan(plot.handle.data[1][3])  # ...drawn empty
    plot.add(Snapshot(t=0.0))  # (a reset starts the history over)
    for t in (8.1, 16.2):  # the last build's samples...
        plot.add(Snapshot(t=t, gaze_error_px=(1.0, 2.0)))
    plot.draw()
    plot.add(Snapshot(t=5.4))  # ...and the new build's present, without a sample
    plot.draw()
    assert np.isnan(plot.handle.data[1]).all()
    assert list(plot.handle.data[0]) == [5.4 - viser_app.PLOT_WINDOW_S, 5.4]  # its own window, empty
    plot.add(Snapshot(t=7.0))  # still no sample: the empty window runs on with the sim time
    plot.draw()
    assert list(plot.handle.data[0]) == [7.0 - viser_app.PLOT_WINDOW_S, 7.0]
    running = app._shown_scenario  # (the module's app stays on its scenario for the other tests)
    app._update_status(Snapshot(scenario=running, status="running", toggles={"gaze": None, "hand": None}))
    assert not plot.handle.visible  # no gaze task: no gaze plot
    app._update_status(Snapshot(scenario=running, status="running", toggles={"gaze": True, "hand": None}))
    assert plot.handle.visible


def test_a_gain_typed_while_recording_is_shown_back_as_the_loop_has_it(app):
    app, _ = app
    app.gain_task.value = "com"
    app._show_gains()
    before = (app.k_slider.value, app.zeta_slider.value, app.w_slider.value)
    app._recording = True
    try:
        app.k_slider.value = before[0] + 5.0  # (its on_update runs _on_gain)
        app._on_gain(None)
        assert (app.k_slider.value, app.zeta_slider.value, app.w_slider.value) == before
        assert app.commands.take()[0].get(("gains", "com")) is None
    finally:
        app._recording = False


def test_a_scenario_choice_reaches_the_loop_while_the_stream_writes_the_old_one_back(app):
    """The dropdown, as the checkboxes: the stream writes the loop's scenario back into it until
    the loop has switched; a choice must still become the command (once it was lost)."""
    app, port = app
    shown = app._shown_scenario
    app.commands.take()
    # the loop still runs the old scenario: every snapshot says so
    with client_while_a_stale_stream_runs(app, port, lambda: app._update_status(Snapshot(scenario=shown,
                                                                                        status="running"))) as ws:
        for name in ("stand", "push", "gaze", shown):  # the race was rare: each choice must arrive
            ws.send(_encode(_messages.GuiUpdateMessage(app.scenario._impl.uuid, {"value": name})))
            events = []
            wait_for(lambda: events.extend(app.commands.take()[1]) or ("scenario", name) in events, 10,
                     f"the choice of {name} to become a command", interval_s=0.01)
            time.sleep(0.3)  # the old scenario's snapshots keep coming: the choice is not undone
            assert app.scenario.value == name and ("scenario", shown) not in app.commands.take()[1]


def test_a_slider_moved_right_after_a_gains_of_choice_changes_that_gain_only(app):
    """"Gains of" set to the CoM, then its stiffness slider moved at once: the CoM's command is
    the new k with the CoM's own ζ and w, never the values the sliders still held for the gaze."""
    app, port = app
    app._recording = False
    com = app._gains["com"]
    for k in (25.0, 30.0, 35.0):  # (the race needs the slider's message before the dropdown's effect)
        app.gain_task.value = "gaze"
        app._show_gains()
        app.commands.take()
        with client_while_a_stale_stream_runs(app, port, lambda: None) as ws:
            ws.send(_encode(_messages.GuiUpdateMessage(app.gain_task._impl.uuid, {"value": "com"})))
            ws.send(_encode(_messages.GuiUpdateMessage(app.k_slider._impl.uuid, {"value": k})))
            sent = wait_for(lambda: app.commands.take()[0].get(("gains", "com")), 10, "the CoM's gains")
        assert sent == (k, com[1], com[2]), (sent, com)
        com = sent


def test_a_push_force_out_of_range_is_clamped_as_the_gains_are(app):
    app, _ = app
    for typed, shown in ((1000.0, 300.0), (-50.0, 0.0), (float("nan"), 60.0), (120.0, 120.0)):
        app.push_force.value = typed
        app._sanitize_gui()
        assert app.push_force.value == shown, typed


def test_a_scenario_that_fails_to_build_is_not_left_shown(app):
    """A choice the runner cannot build leaves the old loop running: once a snapshot counts the
    failure, the dropdown, the gain sliders and the gizmo show the running scenario again. Until
    then (the choice on its way) the old scenario's snapshots do not undo the choice."""
    app, _ = app
    running = app._shown_scenario
    running_gains = {"com": (21.0, 1.5, 900.0)}
    target = np.array([1.1, -0.2, 0.9])
    app._update_status(Snapshot(scenario=running, status="running"))
    app.scenario.value = "stand"
    app._on_scenario(SimpleNamespace(client=object()))  # a user's choice
    assert app._shown_scenario == "stand" and ("scenario", "stand") in app.commands.take()[1]
    stale = Snapshot(scenario=running, status="running", gains=running_gains, target_m=target)
    app._update_status(stale)
    assert app.scenario.value == "stand"  # not refused yet: on its way
    failed = Snapshot(scenario=running, status="running", gains=running_gains, target_m=target,
                      target_radius_m=0.07, failed_builds=stale.failed_builds + 1, failed_scenario="stand")
    app._update_status(failed)
    assert app.scenario.value == running and app._shown_scenario == running
    app.gain_task.value = "com"
    app._show_gains()
    assert (app.k_slider.value, app.zeta_slider.value, app.w_slider.value) == running_gains["com"]
    assert np.allclose(app.gizmo.position, target) and app.gizmo.visible and app.target_sphere.radius == 0.07
    # a newer choice on its way is not undone by that failure's snapshots, nor by another
    # scenario's failure
    app.scenario.value = "push"
    app._on_scenario(SimpleNamespace(client=object()))
    app._update_status(failed)
    app._update_status(Snapshot(scenario=running, status="building"))
    app._update_status(Snapshot(scenario=running, status="running", failed_builds=failed.failed_builds + 1,
                                failed_scenario="gaze"))
    assert app.scenario.value == "push" and app._shown_scenario == "push"
    app._update_status(Snapshot(scenario=running, status="building", failed_builds=failed.failed_builds + 2,
                                failed_scenario="push"))
    assert app.scenario.value == "push"  # (still building: not refused yet)
    app._update_status(Snapshot(scenario=running, status="running", failed_builds=failed.failed_builds + 2,
                                failed_scenario="push"))
    assert app.scenario.value == running


def test_a_drag_past_the_target_box_leaves_the_gizmo_on_the_target_in_every_tab(app, monkeypatch):
    """A tab drags the gizmo out of TARGET_BOX_M: the target stops at the box, and at the drag's
    end the last position viser sends for the gizmo goes to every tab, the dragging one included,
    and is the clamped one (once the dragging tab kept the gizmo where the drag left it: viser's
    echo of the pose, which excludes that tab, superseded the clamped position)."""
    from vsdemo.ui.commands import TARGET_BOX_M

    app, port = app
    scene = app.server.scene
    sent = []
    queue = scene._queue_scene_message

    def spy(message):
        if isinstance(message, _messages.SetPositionMessage) and message.name == app.gizmo._impl.name:
            sent.append((tuple(message.position), message.excluded_self_client))
        queue(message)

    monkeypatch.setattr(scene, "_queue_scene_message", spy)
    name = app.gizmo._impl.name
    far = (TARGET_BOX_M[0][1] + 1.0, 0.0, 0.9)
    clamped = (TARGET_BOX_M[0][1], 0.0, 0.9)
    app.commands.take()
    with client_while_a_stale_stream_runs(app, port, lambda: None) as ws:
        for message in (_messages.TransformControlsDragStartMessage(name),
                        _messages.TransformControlsUpdateMessage(name, (1.0, 0.0, 0.0, 0.0), far),
                        _messages.TransformControlsDragEndMessage(name)):
            ws.send(_encode(message))
        # (a bool: wait_for takes an empty list for an answer; the echo's message comes before the end)
        wait_for(lambda: bool(not app._dragging and any(excluded is not None for _, excluded in sent)
                              and sent[-1][1] is None and np.allclose(sent[-1][0], clamped)),
                 10, "the drag's end", interval_s=0.01)
    assert any(excluded is not None for _, excluded in sent)  # viser's echo to the other tabs ran
    position, excluded = sent[-1]
    assert excluded is None and np.allclose(position, clamped)
    assert np.allclose(app.commands.take()[0]["target"], clamped)


def test_the_page_says_where_record_saves():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        app = App(server, _NoLoop(), load_run_config("stand"), runs_dir="/data/my-runs")
        assert "under /data/my-runs/ as a headless run" in app.instructions.content
    finally:
        server.stop()


def test_the_gizmo_stays_where_the_user_put_the_target_when_older_snapshots_still_play_the_script(app):
    """Play script: the gizmo follows the scripted target. Bring the marker back (or Reset) while
    it plays: snapshots the loop took before the command still show the script's target, and must
    not pull the gizmo back there (it was left beside the wall, and a drag then threw the target
    out of view)."""
    app, _ = app
    home = np.array(app.cfg.target.start_m)
    scripted = np.array([1.3, 1.0, 0.9])

    def playing(target, build=None):  # a snapshot of the script playing, of the shown build
        return Snapshot(target_m=target, script_playing=True, build=app._shown_build if build is None else build)
    app._on_play_script()
    app._update_scene(playing(scripted))
    np.testing.assert_allclose(app.gizmo.position, scripted)  # following the script
    for press in (app._on_home, app._on_reset):
        app._on_play_script()
        app._update_scene(playing(scripted))
        press()
        np.testing.assert_allclose(app.gizmo.position, home)
        app._update_scene(playing(scripted))  # taken before the command
        np.testing.assert_allclose(app.gizmo.position, home)
    # a drag while the script plays: not moved by snapshots during it, nor by older ones after it
    app._on_play_script()
    app._update_scene(playing(scripted))
    dragged = np.array([1.0, 0.2, 1.0])
    for phase in ("start", "update", "end"):
        app.gizmo.position = tuple(dragged)  # (as the client's drag sets it)
        app._on_gizmo(SimpleNamespace(phase=phase))
        app._update_scene(playing(scripted))
        np.testing.assert_allclose(app.gizmo.position, dragged)
    # a new build (another scenario, a rebuild) plays no script: the gizmo stops following
    app._on_play_script()
    app._update_scene(playing(scripted, build=app._shown_build + 1))
    app._update_scene(playing(scripted))
    assert not app._gizmo_follows_script
    app.commands.take()


def test_a_new_build_puts_the_gizmo_on_its_target(app):
    """A rebuild that is no Reset (a toggle the loop must rebuild for, Record) starts the target
    at its start: the gizmo goes there too (it stayed where the user had dragged it, and the next
    small drag threw the target back there, into the recording too). Not while a drag is on."""
    app, _ = app
    start, dragged = np.array(app.cfg.target.start_m), np.array([1.12, -0.3, 1.05])
    app.gizmo.position = tuple(dragged)
    app._update_scene(Snapshot(target_m=dragged, build=app._shown_build, target_commands=app._target_commands))
    np.testing.assert_allclose(app.gizmo.position, dragged)  # the same build: the user's
    app._update_scene(Snapshot(target_m=start, build=app._shown_build + 1, target_commands=app._target_commands))
    np.testing.assert_allclose(app.gizmo.position, start)
    app.gizmo.position = tuple(dragged)
    app._on_gizmo(SimpleNamespace(phase="start"))
    app._update_scene(Snapshot(target_m=start, build=app._shown_build + 1, target_commands=app._target_commands))
    np.testing.assert_allclose(app.gizmo.position, dragged)  # the hand on it wins
    app._on_gizmo(SimpleNamespace(phase="end"))  # a drag sent during the build, not applied yet:
    sent = app._target_commands
    app._update_scene(Snapshot(target_m=start, build=app._shown_build + 1, target_commands=sent - 1))
    np.testing.assert_allclose(app.gizmo.position, dragged)  # the target goes there next, the gizmo stays
    app._update_scene(Snapshot(target_m=start, build=app._shown_build + 1, target_commands=sent))
    np.testing.assert_allclose(app.gizmo.position, start)  # applied before the build: the build's start
    settings, _ = app.commands.take()
    assert settings["target_commands"] == sent and np.allclose(settings["target"], dragged)


def test_a_script_is_playing_until_its_last_move_has_ended():
    from vsdemo.targets import Move, TargetScript

    script = TargetScript((1.0, 0.0, 0.8), [Move(1.0, (1.0, 0.2, 0.8), 0.5), Move(4.0, (1.0, -0.2, 0.8), 0.0)])
    assert script.end_s == 4.0
    assert TargetScript((1.0, 0.0, 0.8), [Move(1.0, (1.0, 0.2, 0.8), 2.5)]).end_s == 3.5
    assert TargetScript((1.0, 0.0, 0.8), []).end_s == -np.inf
    # overlapping moves: the target settles on the last move's goal when that move ends
    overlap = TargetScript((1.0, 0.0, 0.8), [Move(1.0, (1.0, 0.2, 0.8), 10.0), Move(2.0, (1.0, -0.2, 0.8), 0.0)])
    assert overlap.end_s == 2.0
    np.testing.assert_array_equal(overlap.position(2.0), overlap.position(9.0))


def test_a_slider_moved_for_a_task_the_scenario_lacks_raises_nothing(app):
    """"Gains of" holding a task the running scenario has no gains for (a client's value, or the
    stream replacing the gains meanwhile): the sliders' values are taken as they are."""
    app, _ = app
    app._recording = False
    gains = app._gains
    try:
        app._gains = {k: v for k, v in gains.items() if k != "com"}
        app.gain_task.value = "com"
        app._on_gain(SimpleNamespace(client=object(), target=app.k_slider))
        sent = app.commands.take()[0].get(("gains", "com"))
        assert sent == (app.k_slider.value, app.zeta_slider.value, app.w_slider.value)
    finally:
        app._gains = gains
        app.gain_task.value = "gaze"
        app._show_gains()


def test_the_camera_caption_names_only_what_the_overlay_draws(app):
    """Of the scenario and its settings, not of the frame: the landmark's dot named in fov whether
    or not it is in view; no legend under the placeholder of a scenario without a camera."""
    from vsdemo.ui.panel import camera_legend

    bounds = {"image": (0.0, 0.0, 1.0, 1.0), "active": False}
    occlusion = camera_legend(Snapshot(target_m=np.zeros(3), desired_px=(160.0, 120.0), toggles={"occlusion": True},
                                       bounds_px=bounds))
    assert "green circle" in occlusion and "magenta" in occlusion and "red while a bound acts" in occlusion
    assert "field of view" not in occlusion and "landmark" not in occlusion
    off = camera_legend(Snapshot(target_m=np.zeros(3), desired_px=(160.0, 120.0), toggles={"occlusion": False}))
    assert "magenta" not in off and "rectangle" not in off
    fov = camera_legend(Snapshot(target_m=np.zeros(3), desired_px=(160.0, 120.0), toggles={"fov": True},
                                 scene_objects=[("sphere", (1.2, -0.25, 0.7), 0.04, (0, 255, 255))],
                                 bounds_px={**bounds, "safety": (1, 1, 2, 2), "interactive": (2, 2, 3, 3)}))
    assert "field of view's safety and interactive margins" in fov and "landmark" in fov and "magenta" not in fov
    hand = camera_legend(Snapshot(desired_px=(160.0, 120.0), toggles={"hand": True, "gaze": True},
                                  gaze_on=True, gaze_on_hand=True))
    assert hand == ("white cross: the desired point s*; green dot: the wrist, from its marker's pose "
                    "(the point the gaze centres)")
    app, _ = app
    image = np.zeros((120, 160, 3), np.uint8)
    from vsdemo.camera import PinholeCamera

    camera = PinholeCamera.from_horizontal_fov(160, 120, 1.0, 0.05, 10.0)
    app._update_image(Snapshot(build=90, has_camera=True, image=image, camera=camera, frame=1,
                               target_m=np.zeros(3), toggles={"occlusion": True}))
    assert "magenta" in app.camera_caption.content
    app._update_image(Snapshot(build=91, scenario="stand"))  # no camera: no caption (the placeholder says so)
    assert app.camera_caption.content == ""
