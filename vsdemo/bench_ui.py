"""Benchmark section "ui": the interactive app's real-time-paced loop with 0, 1 and 2 browser
clients connected, in one run, for each camera pipeline.

The UI is served as ``python app.py`` serves it (the loop in a child process); the clients are
pages of Debian's headless Chromium (software WebGL, on the same 2 cores as everything else:
on a real desk the browser has its own GPU). Per window: the loop's real-time factor, deadline
misses (ticks that ended after their 5 ms deadline) per simulated second and as a share of the
ticks, slips (backlogs over 0.2 s dropped), the tick p99 (loop tick: physics, camera,
controller), the lag p99 (how late a tick ends) and how many frames a second each page drew
(what the user sees of the 3D view); the one-client window is measured a second time with the UI's
Shadows box ticked. Needs Playwright and /usr/bin/chromium (the test requirements); skipped
otherwise.

    python -m vsdemo.bench_ui [WINDOW_S [SCENARIO [FIELD=VALUE ...]]]

runs it alone, for any scenario and config overrides (``camera.pipeline=...`` among them: that
pipeline only).
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from .config import load_run_config


def _cpu_seconds(loop_pid: int) -> dict | None:
    """CPU time [s] used so far by this process ("ui"), by the loop's process and its children
    ("loop") and by every other process this one started ("browser"), from /proc; None without
    a /proc (not Linux). A process that has ended no longer counts (a window in which one ends
    comes out short)."""
    try:
        tick = os.sysconf("SC_CLK_TCK")
        names = [d for d in os.listdir("/proc") if d.isdigit()]
    except (AttributeError, OSError, ValueError):  # no sysconf (Windows) or no /proc
        return None
    parent, cpu = {}, {}
    for name in names:
        try:
            with open(f"/proc/{name}/stat") as f:
                stat = f.read()
        except OSError:  # ended meanwhile
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state ppid ... utime stime
        parent[int(name)], cpu[int(name)] = int(fields[1]), (int(fields[11]) + int(fields[12])) / tick

    def tree(root: int) -> set[int]:
        found, grew = {root}, True
        while grew:
            new = {pid for pid, pp in parent.items() if pp in found} - found
            found |= new
            grew = bool(new)
        return found

    me = os.getpid()
    loop = tree(loop_pid)
    return {"ui": cpu.get(me, 0.0), "loop": sum(cpu.get(p, 0.0) for p in loop),
            "browser": sum(cpu.get(p, 0.0) for p in tree(me) - loop - {me})}


def _window(app, seconds: float, pages=()) -> dict:
    """The loop's figures over ``seconds`` of wall time (from its snapshots), the frames a second
    the browser pages drew (the median over the pages; None without a page) and the cores each
    part used (:func:`_cpu_seconds`; None without /proc)."""
    from .ui.served import drawn_frames

    first = app.backend.latest()
    drawn = [drawn_frames(page) for page in pages]
    cpu0 = _cpu_seconds(app.backend.pid)
    w0 = time.perf_counter()
    p99, lag = [], []
    while time.perf_counter() - w0 < seconds:
        time.sleep(1.0)
        p99.append(app.backend.latest().tick_ms_p99)
        lag.append(app.backend.latest().lag_ms_p99)
    last = app.backend.latest()
    wall = time.perf_counter() - w0
    cpu1 = _cpu_seconds(app.backend.pid)
    cores = {part: (cpu1[part] - cpu0[part]) / wall for part in cpu0} if cpu0 and cpu1 else None
    fps = [(drawn_frames(page) - n) / wall for page, n in zip(pages, drawn)]
    sim = last.t - first.t
    ticks = max(round(sim / app.cfg.sim.dt_control_s), 1)
    misses = last.deadline_misses - first.deadline_misses
    return {"realtime_factor": sim / wall, "deadline_misses_per_s": misses / max(sim, 1e-9),
            "deadline_miss_percent": 100.0 * misses / ticks, "slips": last.slips - first.slips,
            "tick_ms_p99": float(np.nanmedian(p99)), "lag_ms_p99": float(np.nanmedian(lag)),
            "clients": len(app.server.get_clients()), "browser_fps": float(np.median(fps)) if fps else None,
            "cores": cores}


def bench_ui(scenario: str = "gaze_occlusion", window_s: float = 20.0,
             pipelines: tuple[str, ...] = ("serial", "lockstep"), assignments: tuple[str, ...] = ()) -> dict:
    """``assignments``: config overrides as ``--set`` takes them (e.g. ``sim.physics_substeps=3``)."""
    from .ui.served import DRAWN_FRAMES_SCRIPT, ServedUI, chromium_missing, launch_chromium, wait_for

    missing = chromium_missing()
    if missing:
        return {"skipped": missing}
    from playwright.sync_api import sync_playwright

    out = {"scenario": scenario, "window_s": window_s, "assignments": list(assignments)}
    for pipeline in pipelines:
        ui = ServedUI(load_run_config(scenario, assignments=[*assignments, f"camera.pipeline={pipeline}"]))
        try:
            wait_for(lambda: (s := ui.snapshot()) is not None and s.status == "running" and s.t > 3.0,
                     120, "the loop to run")
            ui.app.show_shadows.value = False  # the plain windows are without shadows, whatever the default
            row = {"0_clients": _window(ui.app, window_s)}
            with sync_playwright() as pw:
                browser = launch_chromium(pw)
                pages = []
                for n, key in ((1, "1_client"), (2, "2_clients")):  # one page more each window
                    context = browser.new_context(viewport={"width": 1280, "height": 720})
                    context.add_init_script(DRAWN_FRAMES_SCRIPT)
                    pages.append(context.new_page())
                    pages[-1].goto(ui.url)
                    wait_for(lambda n=n: len(ui.app.server.get_clients()) == n, 60, f"{n} client(s)")
                    time.sleep(5.0)  # the page loads the meshes first
                    row[key] = _window(ui.app, window_s, pages)
                    if n == 1:  # the same client with the Shadows box ticked (the stream applies it)
                        ui.app.show_shadows.value = True
                        time.sleep(5.0)  # software GL compiles the shadow shaders first
                        row["1_client_shadows"] = _window(ui.app, window_s, pages)
                        ui.app.show_shadows.value = False
                browser.close()
            out[pipeline] = row
        finally:
            ui.close()
    return out


def print_ui(r: dict) -> None:
    if "skipped" in r:
        print(f"ui: skipped: {r['skipped']}")
        return
    extra = "".join(f", {a}" for a in r.get("assignments", ()))
    print(f"ui ({r['scenario']}{extra}, {r['window_s']:.0f} s windows, Chromium clients on the same cores):")
    for pipeline in ("serial", "lockstep"):
        for clients, w in r.get(pipeline, {}).items():
            print(f"  {pipeline:8s} {clients:16s}: RTF {w['realtime_factor']:.2f}  misses "
                  f"{w['deadline_misses_per_s']:5.1f}/s ({w['deadline_miss_percent']:4.1f} % of ticks)  "
                  f"slips {w['slips']}  loop tick p99 {w['tick_ms_p99']:.1f} ms  lag p99 {w['lag_ms_p99']:.1f} ms"
                  + (f"  browser {w['browser_fps']:.1f} frames/s" if w.get("browser_fps") is not None else "")
                  + ("  cores " + " ".join(f"{k} {v:.2f}" for k, v in w["cores"].items()) if w.get("cores") else ""))


def main(argv: list[str]) -> int:
    """python -m vsdemo.bench_ui [WINDOW_S [SCENARIO [FIELD=VALUE ...]]]
    (camera.pipeline=serial or =lockstep among the assignments: that pipeline only)"""
    import json

    from .config import ConfigError

    if argv[:1] in (["-h"], ["--help"]):
        print(f"usage: {main.__doc__}")
        return 0
    scenario = argv[1] if len(argv) > 1 else "gaze_occlusion"
    assignments = tuple(argv[2:])
    try:
        window_s = float(argv[0]) if argv else 20.0
    except ValueError:
        window_s = math.nan
    if not window_s > 0:
        print(f"error: WINDOW_S must be a positive number of seconds, got {argv[0]!r}", file=sys.stderr)
        return 2
    try:
        load_run_config(scenario, assignments=list(assignments))  # bad input: one line, before any browser
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    chosen = [a.split("=", 1)[1] for a in assignments if a.startswith("camera.pipeline=")]
    result = bench_ui(scenario, window_s, pipelines=tuple(chosen[-1:]) or ("serial", "lockstep"),
                      assignments=tuple(a for a in assignments if not a.startswith("camera.pipeline=")))
    print_ui(result)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
