#!/usr/bin/env python3
"""Make docs/ui.png: a screenshot of the web UI (robot, camera panel, controls) for the README.

    python scripts/ui_screenshot.py [--out docs/ui.png] [--port N] [--scenario gaze]

Starts the UI (``python -m vsdemo.ui``) on a local port, opens it in Debian's headless Chromium
(/usr/bin/chromium, driven by Python Playwright; no browser is downloaded), moves the target
once with the scripted motion so the gaze has something to do, waits for the scene and the
camera panel, and saves the page. Needs ``apt-get install chromium`` and ``pip install playwright``.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


def start_ui(port: int, scenario: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "vsdemo.ui", "--scenario", scenario, "--port", str(port)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            raise RuntimeError(f"the UI exited with code {proc.returncode}")
        if line.startswith("vsdemo UI: http://"):
            return proc
    raise RuntimeError("the UI did not start within 60 s")


def status_text(page) -> str:
    return page.evaluate("() => document.body.innerText")


def wait_for(page, pattern: str, timeout_s: float) -> re.Match:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        m = re.search(pattern, status_text(page))
        if m:
            return m
        time.sleep(0.25)
    raise TimeoutError(f"{pattern!r} not on the page after {timeout_s} s")


def sim_time(page) -> float:
    return float(wait_for(page, r"sim time\s+([\d.]+) s", 30).group(1))


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "ui.png")
    p.add_argument("--port", type=int, default=0, help="0: a free port")
    p.add_argument("--scenario", default="gaze")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    args = p.parse_args()
    if not os.path.exists(CHROMIUM):
        print(f"error: {CHROMIUM} is missing (apt-get install chromium)", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    if args.port == 0:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            args.port = s.getsockname()[1]
    proc = start_ui(args.port, args.scenario)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(f"http://127.0.0.1:{args.port}/")
            t0 = sim_time(page)
            close = page.locator(".mantine-Notification-closeButton")  # viser's "software WebGL" notice
            if close.count():
                close.first.click()
            # The scripted target steps (scenario YAML), replayed from now: the gaze follows.
            page.get_by_role("button", name=re.compile(r"^Play script$")).click()
            while sim_time(page) < t0 + 2.4:  # just after the first step: the gaze is moving
                time.sleep(0.2)
            wait_for(page, r"gaze error\s+[\d.]+ px", 20)
            time.sleep(1.0)  # a few more camera frames and scene updates
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
