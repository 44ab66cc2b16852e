#!/usr/bin/env python3
"""Make docs/ui.png: a screenshot of the web UI (robot, camera panel, controls) for the README.

    python scripts/ui_screenshot.py [--out docs/ui.png] [--scenario gaze_occlusion] [--at 6]

Serves the UI (vsdemo.ui.run_ui, its loop in a child process as in ``python app.py``) on a
free local port, opens it in Debian's headless Chromium (/usr/bin/chromium driven by Python
Playwright; no browser is downloaded), presses "Play script" so the scenario's scripted target
moves and the gaze has something to do, and saves the page ``--at`` simulated seconds later.
Needs ``apt-get install chromium`` and ``pip install playwright``.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


def wait_until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "ui.png")
    p.add_argument("--scenario", default="gaze_occlusion", help="the UI's default (python app.py)")
    p.add_argument("--at", type=float, default=9.0,
                   help="simulated seconds after Play script (gaze_occlusion: the target is past the wall edge)")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    args = p.parse_args()
    if not os.path.exists(CHROMIUM):
        print(f"error: {CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    from vsdemo.config import load_run_config
    from vsdemo.ui import run_ui

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = load_run_config(args.scenario)
    holder, ready, stop = {}, threading.Event(), threading.Event()
    server = threading.Thread(target=run_ui, args=(cfg, "127.0.0.1", port), daemon=True,
                              kwargs=dict(ready=lambda app: (holder.update(app=app), ready.set()), stop=stop))
    server.start()
    if not ready.wait(90):
        print("error: the UI did not start within 90 s", file=sys.stderr)
        return 1
    app = holder["app"]

    def snapshot():
        return app.backend.latest()

    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(f"http://127.0.0.1:{port}/")
            wait_until(lambda: re.search(r"sim time\s+[\d.]+ s", page.evaluate("() => document.body.innerText")),
                       60, "the page to show the loop")
            close = page.locator(".mantine-Notification-closeButton")  # viser's "software WebGL" notice
            if close.count():
                close.first.click()
            time.sleep(3.0)  # the meshes are on screen
            page.get_by_role("button", name=re.compile(r"^Play script$")).click()
            wait_until(lambda: snapshot().script_playing, 30, "the script to play")
            t0 = snapshot().t
            wait_until(lambda: snapshot().t >= t0 + args.at, 120, f"{args.at} simulated seconds")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        stop.set()
        server.join(timeout=30)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
