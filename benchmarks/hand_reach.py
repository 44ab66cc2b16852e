#!/usr/bin/env python3
"""Hand goals out of reach: does the PBVS hand settle, or fade out and in (a limit cycle)?

    python benchmarks/hand_reach.py [--offset-m 0.9] [--seconds 8] [--behind]

``hand_pbvs_model_error`` (pose from the marker, 0.5 rad model error, the gaze on the wrist) with
its first goal, then from 2 s a goal OFFSET away from it in each of six directions (up, forward,
right, left, down, forward-right-up), one run each. Per goal it prints how often the hand task
faded out after 2 s (the marker lost longer than the hold), the frames without a marker pose,
the pose rejections, and the hand's position error over the last 4 s (min, max, end; from the
controller's view). ``--behind``: also a goal behind the robot (x −0.8 m). Not a pytest test
(about a minute); the README quotes it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from vsdemo.config import RunConfig, build, resolve_run_data  # noqa: E402
from vsdemo.loop import ClosedLoop  # noqa: E402

DIRECTIONS = {"up": (0, 0, 1), "forward": (1, 0, 0), "right": (0, -1, 0), "left": (0, 1, 0),
              "down": (0, 0, -1), "forward-right-up": (2 / 3, -2 / 3, 1 / 3)}
GOAL_MOVE_S = 2.0


def reach(position_m, seconds: float) -> dict:
    """One run with the scenario's first goal, then ``position_m`` from GOAL_MOVE_S."""
    data = resolve_run_data("hand_pbvs_model_error")
    data["duration_s"] = seconds
    first = data["hand"]["goals"][0]
    data["hand"]["goals"] = [first, {**first, "t_s": GOAL_MOVE_S, "position_m": [float(c) for c in position_m]}]
    loop = ClosedLoop(build(RunConfig, data))
    visible, error = [], []
    try:
        while loop.t < seconds - 1e-9 and not loop.monitor.fall.fell:
            loop.step()
            visible.append(loop.hand.visible)
            error.append(float(np.linalg.norm(loop.hand.error()[:3])))
    finally:
        loop.close()
    visible, error = np.array(visible), np.array(error)
    after = round(GOAL_MOVE_S / loop.dt)
    late = error[-round(4.0 / loop.dt):]
    return {
        "fell": loop.monitor.fall.fell,
        "fade_outs": int(np.sum(visible[after:-1] & ~visible[after + 1:])),
        "lost_frames": loop.perception.marker_lost_frames,
        "rejected": loop.perception.link_pose.rejected,
        "error_m": (float(np.nanmin(late)), float(np.nanmax(late)), float(error[-1])),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--offset-m", type=float, default=0.9)
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--behind", action="store_true", help="also a goal behind the robot")
    args = p.parse_args()
    first = np.array(resolve_run_data("hand_pbvs_model_error")["hand"]["goals"][0]["position_m"])
    goals = {name: first + args.offset_m * np.array(d) for name, d in DIRECTIONS.items()}
    if args.behind:
        goals["behind"] = np.array([-0.8, first[1], first[2]])
    total = 0
    for name, goal in goals.items():
        r = reach(goal, args.seconds)
        total += r["fade_outs"]
        lo, hi, end = r["error_m"]
        print(f"{name:17s} goal {np.round(goal, 2)}: fade-outs {r['fade_outs']:2d}  frames without a pose "
              f"{r['lost_frames']:3d}  rejected {r['rejected']:2d}  error {lo:.3f}-{hi:.3f} m (end {end:.3f})"
              f"{'  FELL' if r['fell'] else ''}", flush=True)
    print(f"fade-outs in all: {total}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
