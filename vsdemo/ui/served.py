"""The UI served from a thread of this process, and Debian's headless Chromium to look at it:
shared by the real-browser test, the screenshot script and the UI benchmark.

The browser is /usr/bin/chromium (``apt-get install chromium``) driven by Playwright with
``executable_path``: nothing is downloaded. Software WebGL needs ``--enable-unsafe-swiftshader``.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import threading
import time
from pathlib import Path

import numpy as np

from ..config import RunConfig

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]


# A page's init script: counts the animation frames in which the page drew with WebGL, i.e. how
# often the user sees the 3D view change (viser draws on demand: idle frames draw nothing).
DRAWN_FRAMES_SCRIPT = """
(() => {
  let drew = false;
  window.__vsdemoDrawnFrames = 0;
  for (const C of [globalThis.WebGLRenderingContext, globalThis.WebGL2RenderingContext]) {
    if (!C) continue;
    for (const name of ["drawElements", "drawArrays", "drawElementsInstanced", "drawArraysInstanced"]) {
      const draw = C.prototype[name];
      if (draw) C.prototype[name] = function (...args) { drew = true; return draw.apply(this, args); };
    }
  }
  const frame = () => { if (drew) { window.__vsdemoDrawnFrames++; drew = false; } requestAnimationFrame(frame); };
  requestAnimationFrame(frame);
})();
"""


def drawn_frames(page) -> int:
    """Frames the page has drawn since it loaded (its context needs DRAWN_FRAMES_SCRIPT)."""
    return int(page.evaluate("window.__vsdemoDrawnFrames"))


def chromium_missing() -> str | None:
    """Why the browser cannot run here, or None."""
    if not os.path.exists(CHROMIUM):
        return f"{CHROMIUM} is missing (scripts/test.sh installs it: apt-get install chromium)"
    if importlib.util.find_spec("playwright") is None:
        return "playwright is not installed (pip install -r requirements-test.txt)"
    return None


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout_s: float, what: str, interval_s: float = 0.1, detail=None):
    """The first value of predicate() that is not None/False; TimeoutError after timeout_s.
    Anything else is a value, 0, "" and {} too: a predicate says "not yet" with None or False
    (numpy's False too: ``a[2] > b and a`` is numpy's False while the comparison is false)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value is not None and not (isinstance(value, (bool, np.bool_)) and not value):
            return value
        if time.monotonic() > deadline:
            extra = f": {detail()}" if detail is not None else ""
            raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}{extra}")
        time.sleep(interval_s)


class ServedUI:
    """``run_ui`` (its loop in a child process, as ``python app.py`` runs it) in a thread, so that
    the caller can read the loop's snapshots and the server's clients while browsers connect."""

    def __init__(self, cfg: RunConfig, runs_dir: Path = Path("runs"), start_timeout_s: float = 90.0):
        from . import run_ui

        self.cfg = cfg
        self.port = free_port()
        self.runs_dir = runs_dir
        self.stop = threading.Event()
        self.rc: int | None = None
        self.app = None
        ready = threading.Event()

        def on_ready(app):
            self.app = app
            ready.set()

        def serve():
            self.rc = run_ui(cfg, "127.0.0.1", self.port, runs_dir=runs_dir, ready=on_ready, stop=self.stop)
            ready.set()

        self.thread = threading.Thread(target=serve, daemon=True)
        self.thread.start()
        if not ready.wait(start_timeout_s) or self.app is None:
            self.close()
            raise RuntimeError(f"the UI did not start within {start_timeout_s} s (run_ui returned {self.rc})")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def snapshot(self):
        return self.app.backend.latest()

    def close(self) -> int | None:
        self.stop.set()
        self.thread.join(timeout=30)
        return self.rc
