#!/usr/bin/env python3
"""Soak: a long headless gaze_occlusion run with the target moving back and forth (right, then
left beyond the wall's edge, every 5 s): no QP failure, no fall, tick p99 and memory flat.

    python benchmarks/soak.py [--minutes 30] [--pipeline lockstep|serial] [--json FILE]

Prints, per simulated minute: tick median/p99, that minute's real-time factor, resident memory
of the loop process and of the render process (lockstep); then the first minute against the
last, and the run's overall real-time factor. Exits 1 if the robot fell or a QP failed. Not a
pytest test (it takes the time it says); the numbers go in the README.
"""

import argparse
import json
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from vsdemo.config import RunConfig, build, resolve_run_data  # noqa: E402
from vsdemo.loop import ClosedLoop  # noqa: E402

RIGHT, LEFT = [1.14, -0.40, 0.88], [1.30, 1.00, 0.90]


def rss_mb(pid: int | str = "self") -> float:
    """Resident memory of a process [MB] (0 when there is none)."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize() / 2**20
    except FileNotFoundError:
        return 0.0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--json")
    p.add_argument("--pipeline", choices=("serial", "lockstep"), default="lockstep",
                   help="camera pipeline (lockstep: rendered by a second process)")
    args = p.parse_args()
    duration = 60.0 * args.minutes
    data = resolve_run_data("gaze_occlusion")
    data["duration_s"] = duration
    data["camera"]["pipeline"] = args.pipeline
    data["target"]["moves"] = [
        {"t_s": 1.0 + 5.0 * k, "position_m": RIGHT if k % 2 == 0 else LEFT, "duration_s": 2.0}
        for k in range(int(duration / 5.0))
    ]
    cfg = build(RunConfig, data)
    loop = ClosedLoop(cfg)
    rows = []
    ticks_per_minute = round(min(60.0, duration / 2) / cfg.sim.dt_control_s)  # a row per minute
    render_pid = loop.renderer.pid if loop.renderer is not None else None
    wall0 = time.perf_counter()
    wall_row, t_row = wall0, 0.0
    while loop.tick < round(duration / cfg.sim.dt_control_s):
        loop.step()
        if loop.monitor.fall.fell:
            print(f"FELL at {loop.t:.1f} s: {loop.monitor.fall.reason}")
            break
        if loop.tick % ticks_per_minute == 0:
            ms = loop.controller.stats.timings.last(ticks_per_minute).sum(axis=1) * 1e3
            now = time.perf_counter()
            row = {"minute": loop.t / 60.0, "tick_median_ms": float(np.median(ms)),
                   "tick_p99_ms": float(np.percentile(ms, 99)), "rss_mb": rss_mb(),
                   "render_rss_mb": rss_mb(render_pid) if render_pid else None,
                   "rtf": (loop.t - t_row) / (now - wall_row),  # this minute's
                   "qp_failures": loop.controller.stats.qp_failures}
            wall_row, t_row = now, loop.t
            rows.append(row)
            print(json.dumps(row), flush=True)
    wall = time.perf_counter() - wall0
    loop.close()
    first, last = (rows[0], rows[-1]) if rows else ({}, {})  # memory from the end of minute 1: after the warm-up

    def growth(key):
        return 100.0 * (last[key] / first[key] - 1.0) if first.get(key) else None

    summary = {"minutes": loop.t / 60.0, "fell": loop.monitor.fall.fell,
               "qp_failures": loop.controller.stats.qp_failures, "realtime_factor": loop.t / wall,
               "start": first, "end": last, "rss_growth_percent": growth("rss_mb"),
               "render_rss_growth_percent": growth("render_rss_mb")}
    print(json.dumps(summary, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps({"summary": summary, "minutes": rows}, indent=2))
    return 1 if summary["fell"] or summary["qp_failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
