#!/usr/bin/env python3
"""Make docs/ui.png: a screenshot of the web UI (robot, camera panel, controls) for the README.

    python scripts/ui_screenshot.py [--out docs/ui.png] [--scenario gaze_occlusion] [--at 9]

Serves the UI (vsdemo.ui.run_ui, its loop in a child process as in ``python app.py``) on a
free local port, opens it in Debian's headless Chromium (/usr/bin/chromium driven by Python
Playwright; no browser is downloaded), presses "Play script" (if the scenario has a target) so
that the gaze has something to do, and saves the page ``--at`` simulated seconds later.
Needs ``apt-get install chromium`` and the test requirements (``pip install -r requirements-test.txt``:
the pinned playwright; never ``playwright install``).
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "ui.png",
                   help="the PNG to write (the default is the README's picture, tracked in git)")
    p.add_argument("--scenario", default="gaze_occlusion", help="the UI's default (python app.py)")
    p.add_argument("--at", type=float, default=9.0,
                   help="simulated seconds after Play script (gaze_occlusion: the target is past the wall edge)")
    p.add_argument("--width", type=int, default=1600, help="browser page width [px]")
    p.add_argument("--height", type=int, default=1000, help="browser page height [px]")
    args = p.parse_args()
    from vsdemo.config import load_run_config
    from vsdemo.ui.served import ServedUI, chromium_missing, launch_chromium, wait_for

    missing = chromium_missing()
    if missing:
        print(f"error: {missing}", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    ui = ServedUI(load_run_config(args.scenario))
    snapshot = ui.snapshot
    try:
        with sync_playwright() as pw:
            browser = launch_chromium(pw)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})
            page.goto(ui.url)
            wait_for(lambda: re.search(r"sim time\s+[\d.]+ s", page.evaluate("() => document.body.innerText")),
                       60, "the page to show the loop")
            close = page.locator(".mantine-Notification-closeButton")  # viser's "software WebGL" notice
            if close.count():
                close.first.click()
            time.sleep(3.0)  # the meshes are on screen
            if snapshot().target_m is not None:  # scenarios without a target have no script to play
                page.get_by_role("button", name=re.compile(r"^Play script$")).click()
                wait_for(lambda: snapshot().script_playing, 30, "the script to play")
            t0 = snapshot().t
            wait_for(lambda: snapshot().t >= t0 + args.at, 120, f"{args.at} simulated seconds")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        ui.close()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
