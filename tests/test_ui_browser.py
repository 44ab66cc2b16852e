"""The web UI (vsdemo/ui/) in a real browser: Debian's headless Chromium (software WebGL),
driven by Python Playwright with executable_path=/usr/bin/chromium (no browser download).

One UI runs for the whole browser test (its loop in a child process, as in ``python app.py``),
the page connects, and then, with checks by pixels and by the simulator's ground truth:
the 3D view shows the robot (orange pixels where the robot projects, none when it is hidden;
its head and shins where the simulated robot has them);
"Pause" stops sim time and "Resume" restarts it; a mouse drag on the target gizmo's z arrow
moves the target in PyBullet, the gaze error jumps and then converges; the camera panel
image changes as the robot moves its head; a second tab closing and a client sending
garbage change nothing for the first tab; a constraint checkbox switches the constraint in the
loop; Record, then Stop recording, writes a run folder. The command line part (a port in use: one line,
exit 2; Ctrl-C: exit 0) needs no browser.

Timing: everything polls with generous deadlines (a loaded 2-core machine renders WebGL in
software and may run the loop below real time); typically ~40 s in all.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from vsdemo.config import load_run_config
from vsdemo.robot import load_robot
from vsdemo.ui.served import ServedUI, chromium_missing, free_port, launch_chromium, wait_for

ROOT = Path(__file__).resolve().parent.parent
needs_chromium = pytest.mark.skipif(chromium_missing() is not None, reason=str(chromium_missing()))


def poll(predicate, timeout_s: float, what: str, interval_s: float = 0.2, detail=None):
    try:
        return wait_for(predicate, timeout_s, what, interval_s, detail)
    except TimeoutError as exc:
        raise AssertionError(str(exc)) from None


_T0 = time.monotonic()


def log(message: str) -> None:
    """Progress with timestamps (shown with pytest -s; the browser test's phases take seconds)."""
    print(f"[{time.monotonic() - _T0:6.1f} s] {message}", flush=True)


def describe(s) -> str:
    """The loop's state in one line, for failure messages."""
    if s is None:
        return "no snapshot"
    e = None if s.gaze_error_px is None else tuple(round(v, 1) for v in s.gaze_error_px)
    target = None if s.target_m is None else tuple(round(float(v), 3) for v in s.target_m)
    return (f"t={s.t:.2f} status={s.status} gaze={s.gaze_state} error_px={e} target={target} "
            f"rtf={s.rtf:.2f} fell={s.fell} {s.error}")


# ----------------------------------------------------------------------------- command line


def start_ui_process(port: int) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "app.py", "--scenario", "gaze", "--port", str(port)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("vsdemo UI: http://"):
            return proc
        if not line and proc.poll() is not None:
            raise AssertionError(f"the UI exited early ({proc.returncode}): {proc.stderr.read()}")
    proc.kill()
    raise AssertionError("the UI printed no URL within 90 s")


def test_wait_for_takes_numpys_false_as_not_yet():
    """``a[2] > b and a`` is numpy's False until the comparison holds: not a value to return."""
    values = iter([np.False_, None, False, np.array([1.0, 2.0])])
    np.testing.assert_array_equal(wait_for(lambda: next(values), 5.0, "a value", interval_s=0.0), [1.0, 2.0])
    assert wait_for(lambda: 0, 5.0, "zero") == 0  # 0 is a value
    with pytest.raises(TimeoutError, match="numpy's True"):
        wait_for(lambda: np.False_, 0.05, "numpy's True", interval_s=0.01)


def test_port_in_use_is_one_line_exit_2_and_ctrl_c_exits_0():
    port = free_port()
    proc = start_ui_process(port)
    try:
        r = subprocess.run([sys.executable, "app.py", "--port", str(port)], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and str(port) in lines[0], r.stderr
        assert "in use" in lines[0] and "Traceback" not in r.stderr
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert rc == 0, proc.stderr.read()


def test_ctrl_c_during_start_up_stops_the_ui_at_once_without_a_traceback():
    """A terminal's Ctrl-C reaches the whole process group: here as soon as viser's banner is
    out, while the loop's process still imports and the UI loads the robot's meshes (trimesh
    swallowed the KeyboardInterrupt there, and the UI went on serving)."""
    proc = subprocess.Popen([sys.executable, "app.py", "--scenario", "gaze", "--port", str(free_port())],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    out = []
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not any("HTTP" in line for line in out):
        out.append(proc.stdout.readline())
        assert out[-1] or proc.poll() is None, "".join(out)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        rest, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError("the UI still ran 20 s after one Ctrl-C")
    text = "".join(out) + rest
    assert proc.returncode == 0 and "Traceback" not in text and "unexpectedly" not in text, text


class _FakeBackend:
    def __init__(self, cfg, runs_dir):
        self.stopped = False

    def start(self):
        pass

    def alive(self):
        return not self.stopped

    def stop(self):
        self.stopped = True


class _FakeServer:
    def __init__(self, host, port, verbose):
        self.port = port

    def get_port(self):
        return self.port

    def stop(self):
        pass


def _ctrl_c_swallowed():
    """A Ctrl-C that a library swallows (trimesh's `except BaseException` around a mesh load)."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
    except BaseException:  # noqa: BLE001 - what the library does
        pass


@pytest.mark.parametrize("where", ["building the app", "serving"])
def test_a_ctrl_c_a_library_swallows_still_stops_the_ui(monkeypatch, tmp_path, where):
    """run_ui's handler notes the Ctrl-C as well as raising it: swallowed while the App is built,
    the App is not started and run_ui returns 0; swallowed while serving, it returns 0 too."""
    import viser

    from vsdemo.ui import backends, server as ui_server, viser_app

    started = []

    class App:
        def __init__(self, *args):
            if where == "building the app":
                _ctrl_c_swallowed()

        def start(self):
            started.append(True)

        def stop(self):
            pass

    monkeypatch.setattr(backends, "ProcessBackend", _FakeBackend)
    monkeypatch.setattr(viser, "ViserServer", _FakeServer)
    monkeypatch.setattr(viser_app, "App", App)
    monkeypatch.setattr(ui_server, "why_not_bindable", lambda host, port: None)
    hang = threading.Timer(10.0, lambda: os.kill(os.getpid(), signal.SIGTERM))  # (a hang ends as a failure)
    hang.start()
    t0 = time.monotonic()
    try:
        rc = ui_server.run_ui(load_run_config("stand"), "127.0.0.1", free_port(), runs_dir=tmp_path,
                              ready=(lambda app: _ctrl_c_swallowed()) if where == "serving" else None)
    finally:
        hang.cancel()
    assert rc == 0 and time.monotonic() - t0 < 5.0
    assert started == ([] if where == "building the app" else [True])
    assert signal.getsignal(signal.SIGINT) is not None  # the previous handler restored


def test_the_printed_url_is_one_to_open():
    from vsdemo.ui.server import browser_url

    assert browser_url("127.0.0.1", 8080) == "http://127.0.0.1:8080"
    assert browser_url("::1", 8080) == "http://[::1]:8080"
    assert browser_url("0.0.0.0", 8080).startswith("http://127.0.0.1:8080 (bound to all addresses, 0.0.0.0")
    assert browser_url("::", 8080).startswith("http://[::1]:8080 (bound to all addresses, ::")


# ----------------------------------------------------------------------------- the browser test


def page_text(page) -> str:
    return page.evaluate("() => document.body.innerText")


def status_value(page_or_text, label: str, pattern: str = r"(-?[\d.]+)"):
    text = page_or_text if isinstance(page_or_text, str) else page_text(page_or_text)
    m = re.search(re.escape(label) + r"\s+" + pattern, text)
    return float(m.group(1)) if m else None


def sim_time(page) -> float:
    return poll(lambda: status_value(page, "sim time"), 60, "sim time on the page")


def click_button(page, text: str) -> None:
    page.get_by_role("button", name=re.compile(rf"^{re.escape(text)}$")).click()


class PeakGazeError:
    """The largest ‖gaze error‖ (px) among the loop's snapshots while the block runs, each one
    read in a thread (snapshots come at 40 Hz), whatever the test's thread is waiting on."""

    def __init__(self, ui):
        self.ui, self.px = ui, 0.0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self):
        while not self._done.wait(0.005):
            s = self.ui.snapshot()
            if s is not None and s.gaze_error_px is not None:
                self.px = max(self.px, math.hypot(*s.gaze_error_px))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


def canvas_box(page) -> dict:
    """The 3D view's canvas (the largest one; uPlot draws on a small one)."""
    boxes = [b for b in (c.bounding_box() for c in page.locator("canvas").all()) if b]
    return max(boxes, key=lambda b: b["width"] * b["height"])


def screenshot_array(page, clip: dict) -> np.ndarray:
    import cv2

    png = page.screenshot(clip=clip)
    return cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def project(camera, box: dict, points_world) -> np.ndarray:
    """Page pixels (x, y) of world points seen by a viser client camera (OpenCV convention)."""
    import viser.transforms as vtf

    R = vtf.SO3(np.asarray(camera.wxyz)).as_matrix()
    p = (np.asarray(points_world, float) - np.asarray(camera.position)) @ R  # R^T (P - t), row-wise
    W, H = camera.image_width, camera.image_height
    f = (H / 2) / math.tan(camera.fov / 2)
    u = W / 2 + f * p[:, 0] / p[:, 2]
    v = H / 2 + f * p[:, 1] / p[:, 2]
    return np.c_[box["x"] + u * box["width"] / W, box["y"] + v * box["height"] / H]


def clip_around(camera, box: dict, points_world) -> dict:
    """The page rectangle, inside the canvas, around the projections of world points."""
    px = project(camera, box, points_world)
    clip = {"x": max(px[:, 0].min(), box["x"]), "y": max(px[:, 1].min(), box["y"])}
    clip["width"] = min(px[:, 0].max(), box["x"] + box["width"]) - clip["x"]
    clip["height"] = min(px[:, 1].max(), box["y"] + box["height"]) - clip["y"]
    return clip


def orange_pixels(rgb: np.ndarray) -> int:
    """JVRC-1's orange shell (the floor, target, gizmo and panels have none of it)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return int(np.count_nonzero((r > 150) & (r - g > 50) & (g - b > 30) & (g > 60)))


def camera_panel_image(page) -> np.ndarray:
    """The image the robot camera panel shows: the page's largest blob <img> (viser sends GUI
    images as blobs), read back from the page (faster than a screenshot in software WebGL)."""
    import cv2

    data = page.evaluate("""async () => {
        // viser revokes a frame's blob URL when the next frame arrives: retry with the newest.
        for (let attempt = 0; attempt < 20; attempt++) {
            const imgs = Array.from(document.querySelectorAll('img')).filter(i => i.src.startsWith('blob:'));
            imgs.sort((a, b) => b.width * b.height - a.width * a.height);
            try {
                const bytes = new Uint8Array(await (await fetch(imgs[0].src)).arrayBuffer());
                let s = ''; for (const x of bytes) s += String.fromCharCode(x);
                return btoa(s);
            } catch (e) {
                await new Promise(r => setTimeout(r, 50));
            }
        }
        throw new Error('could not read the camera panel image');
    }""")
    import base64

    jpeg = np.frombuffer(base64.b64decode(data), np.uint8)
    return cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(float)


@pytest.fixture(scope="module")
def browser_ui(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    ui = ServedUI(load_run_config("gaze"), runs_dir=tmp_path_factory.mktemp("ui") / "runs")
    try:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            # A small window: software WebGL's cost is the canvas's pixel count.
            context = browser.new_context(viewport={"width": 1280, "height": 720})
            page = context.new_page()
            page.set_default_timeout(30_000)
            page.goto(ui.url)
            yield ui, context, page
            browser.close()
    finally:
        rc = ui.close()
    assert rc == 0


@needs_chromium
def test_ui_in_a_real_browser(browser_ui):
    ui, context, page = browser_ui
    app = ui.app
    poll(lambda: app.server.get_clients() or None, 30, "the page to connect")
    poll(lambda: (ui.snapshot() is not None and ui.snapshot().status == "running"), 60, "the loop to run")
    sim_time(page)
    log("page connected, loop running")
    close = page.locator(".mantine-Notification-closeButton")  # viser's "software WebGL" notice
    if close.count():
        close.first.click()
    client = next(iter(app.server.get_clients().values()))
    cam = client.camera
    poll(lambda: cam.image_width > 0, 30, "the browser's camera state")

    # --- the 3D view shows the robot: orange pixels where the robot projects, none without it,
    # and its head and both shins where the simulated robot has them (a view that drew every
    # link at its parent's origin still had orange pixels in the whole robot's box).
    box = canvas_box(page)
    q = ui.snapshot().q
    clip = clip_around(cam, box, [q[:3] + np.array([dx, dy, z])
                                  for dx in (-0.25, 0.25) for dy in (-0.3, 0.3) for z in (-0.85, 0.8)])
    seen = poll(lambda: (n := orange_pixels(screenshot_array(page, clip))) > 500 and n, 60,
                "the robot's meshes in the 3D view")
    log(f"robot seen: {seen} orange px")
    robot = load_robot(ui.cfg.robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, ui.snapshot().q)  # the robot has moved since
    for link, below_m in (("NECK_P_S", 0.0), ("R_KNEE_S", 0.3), ("L_KNEE_S", 0.3)):  # head; shins
        origin = data.oMf[robot.model.getFrameId(link)].translation
        part = clip_around(cam, box, [origin + np.array([dx, dy, dz]) for dx in (-0.1, 0.1)
                                      for dy in (-0.1, 0.1) for dz in (-below_m - 0.05, 0.12)])
        n = orange_pixels(screenshot_array(page, part))
        assert n > 30, f"{link}: {n} orange px where the simulated robot has it"
        log(f"{link}: {n} orange px")
    app.robot_root.visible = False
    try:
        hidden = poll(lambda: (n := orange_pixels(screenshot_array(page, clip))) < 50 and n + 1, 30,
                      "the view without the robot") - 1
    finally:
        app.robot_root.visible = True
    assert seen > 10 * max(hidden, 1), (seen, hidden)

    log(f"robot hidden: {hidden} orange px")
    # --- Pause stops sim time, Resume restarts it.
    click_button(page, "Pause")
    poll(lambda: re.search(r"state\s+paused", page_text(page)), 30, "'paused' on the page")
    t_paused = sim_time(page)
    time.sleep(1.5)
    assert sim_time(page) == t_paused
    assert ui.snapshot().t == pytest.approx(t_paused, abs=0.006)
    click_button(page, "Resume")
    poll(lambda: sim_time(page) > t_paused + 0.3, 30, "sim time to run again after Resume")

    log("pause/resume checked")
    # A second tab starts loading now (checked at the end: its closing changes nothing here).
    page2 = context.new_page()
    page2.set_viewport_size({"width": 480, "height": 320})
    page2.goto(ui.url, wait_until="commit")

    # Settle: the gaze is converged before the drag.
    poll(lambda: ui.snapshot().gaze_state == "converged", 60, "the initial gaze to converge")
    image_before = camera_panel_image(page)
    target_before = ui.snapshot().target_m.copy()

    # --- drag the gizmo's z arrow upward with the mouse: the target moves up in PyBullet.
    scale = 0.3  # the gizmo's scale (vsdemo/ui/viser_app.py: add_transform_controls)
    centre, tip = project(cam, box, [target_before, target_before + [0, 0, 0.85 * scale]])
    direction = (tip - centre) / np.linalg.norm(tip - centre)
    # The error's peak is sampled from before the drag: a busy browser may take longer to
    # answer the mouse events than the gaze takes to converge.
    with PeakGazeError(ui) as peak:
        page.mouse.move(*tip)
        page.mouse.down()
        for step_px in (6, 80):  # start the drag, then one jump: the paper's marker step
            page.mouse.move(*(tip + direction * step_px))
        page.mouse.up()
        log("dragged")
        moved = poll(lambda: (s := ui.snapshot()).target_m[2] - target_before[2] > 0.05 and s.target_m,
                     20, "the target to move up in the simulation")
        t_moved = ui.snapshot().t
        assert np.linalg.norm(moved[:2] - target_before[:2]) < 0.02  # along z only
        assert ui.snapshot().script_playing is False

        log(f"target moved to {moved}")
        # The gaze error jumps (the controller sees the target off-centre), then converges.
        poll(lambda: peak.px > 8.0 and (s := ui.snapshot()).gaze_state == "converged" and s.t > t_moved + 0.5,
             60, "the gaze error to jump and converge", detail=lambda: f"peak {peak.px:.1f} px, "
             f"{describe(ui.snapshot())}")
    # "converged" is ‖e‖∞ below converged_below (normalized); the page shows ‖e‖₂ in pixels. Both
    # are read from one page text: the next status update may already say "converging" again.
    cam_model = ui.snapshot().camera
    converged_px = math.sqrt(2) * ui.cfg.gaze.converged_below * max(cam_model.fx, cam_model.fy)

    def converged_on_page():
        text = page_text(page)
        error_px = status_value(text, "gaze", r"converged · ([\d.]+) px")  # (the gaze row: state · ‖e‖)
        return error_px is not None and error_px < converged_px

    poll(converged_on_page, 20, f"'converged' on the page with its error below {converged_px:.1f} px",
         detail=lambda: page_text(page))

    log(f"gaze converged after a {peak.px:.1f} px peak")
    # --- the camera panel shows the new view (the head turned up).
    image_after = poll(lambda: (im := camera_panel_image(page)).shape == image_before.shape
                       and np.abs(im - image_before).mean() > 3.0 and im, 20, "the camera panel to change")
    assert np.abs(image_after - image_before).mean() > 3.0

    log(f"camera panel changed by {np.abs(image_after - image_before).mean():.1f} on average")
    # --- a second tab closing, and garbage from a client, change nothing for this tab.
    poll(lambda: len(app.server.get_clients()) >= 2, 30, "the second tab to connect")
    page2.close()
    poll(lambda: len(app.server.get_clients()) == 1, 30, "the second tab to disconnect")
    _send_garbage(ui)
    t_now = sim_time(page)
    poll(lambda: sim_time(page) > t_now + 0.2, 30, "sim time to keep running for the first tab")
    log("second tab and garbage checked")
    s = ui.snapshot()
    assert s.status == "running" and not s.fell
    from vsdemo.ui.commands import gain_ranges

    for task, gains in s.gains.items():  # every gain in the loop is still finite and in its range
        assert all(lo <= v <= hi for v, (lo, hi) in zip(gains, gain_ranges(task))), s.gains
    poll(lambda: app.gain_task.value in app._gains and math.isfinite(app.k_slider.value)
         and gain_ranges(app.gain_task.value)[1][0] <= app.zeta_slider.value <= gain_ranges(app.gain_task.value)[1][1],
         10, "the UI to show valid values again")

    # --- a constraint checkbox switches the constraint in the loop (live: no rebuild).
    build = ui.snapshot().build
    box = page.get_by_label("Self-collision")
    clicks_seen = []  # (from a client, the server's value) of each update the server saw
    app.toggles["self_collision"].on_update(
        lambda e: clicks_seen.append((e.client is not None, app.toggles["self_collision"].value)))

    def toggle_state():
        return (f"page checked={box.is_checked()} disabled={box.is_disabled()}, server value="
                f"{app.toggles['self_collision'].value}, updates seen {clicks_seen}, loop {ui.snapshot().toggles}")

    box.click()
    poll(lambda: ui.snapshot().toggles.get("self_collision") is False, 20, "self-collision off in the loop",
         detail=toggle_state)
    box.click()
    poll(lambda: ui.snapshot().toggles.get("self_collision") is True, 20, "self-collision on again",
         detail=toggle_state)
    assert ui.snapshot().build == build
    log("constraint toggle checked")

    # --- Record, then Stop recording: a run folder with a headless run's outputs.
    click_button(page, "Record")
    folder = Path(poll(lambda: ui.snapshot().recording or None, 30, "the recording to start"))
    poll(lambda: ui.snapshot().recording_s > 0.5, 30, "half a second recorded")
    click_button(page, "Stop recording")
    poll(lambda: (folder / "summary.json").is_file(), 60, "the recording's summary.json",
         detail=lambda: f"{folder}: {sorted(p.name for p in folder.iterdir()) if folder.is_dir() else 'no folder'}")
    assert folder.parent == ui.runs_dir and (folder / "config.yaml").is_file() and (folder / "log").is_dir()
    log(f"recorded {folder.name}")


@needs_chromium
def test_the_ui_threads_yield_to_the_loop(browser_ui):
    """The UI's threads started after the loop (the scene stream, the snapshot receiver) run at
    UI_NICENESS; the loop's process keeps the priority the UI was started with."""
    from vsdemo.ui.backends import UI_NICENESS

    ui, _, _ = browser_ui
    started_with = os.getpriority(os.PRIO_PROCESS, 0)  # this thread started ServedUI's thread
    threads = {t.name: t for t in threading.enumerate()}  # by name, the last one started
    for name in ("vsdemo-stream", "vsdemo-snapshots"):  # the App's, the backend's receiver
        assert name in threads, f"the UI's thread {name} is not running"
        assert os.getpriority(os.PRIO_PROCESS, threads[name].native_id) == max(UI_NICENESS, started_with)
    assert os.getpriority(os.PRIO_PROCESS, ui.app.backend.pid) == started_with


def _send_garbage(ui) -> None:
    """Bytes that are no viser message, then well-formed updates with NaN / absurd values."""
    import msgspec
    import viser
    from viser import _messages
    from websockets.sync.client import connect

    app = ui.app
    with connect(f"ws://127.0.0.1:{ui.port}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        ws.send(b"\x00\xffnot msgpack at all")
        try:
            ws.recv(timeout=1)  # viser drops this connection (only this one)
        except Exception:
            pass
    with connect(f"ws://127.0.0.1:{ui.port}", subprotocols=[f"viser-v{viser.__version__}"]) as ws:
        for handle, value in ((app.k_slider, float("nan")), (app.zeta_slider, -1e12), (app.gain_task, "nope")):
            message = _messages.GuiUpdateMessage(handle._impl.uuid, {"value": value})
            ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))
        time.sleep(1.0)
