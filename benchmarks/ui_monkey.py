"""A random user of the web UI, without a browser: does anything the UI lets a user do make the
robot fall, the QP fail or the loop raise? (A script, not a pytest test: a search, minutes long.)

    python benchmarks/ui_monkey.py [--scenarios stand,gaze_occlusion,...] [--seeds 1,2]
                                   [--sim-seconds 90] [--max-push-N 100] [--harsh]

The UI's loop side (vsdemo.ui.runner.RealTimeRunner) is stepped by hand, tick by tick as its
real-time loop does without the sleeping, with the light camera of the tests (160x120). Every
0.3-2 s of sim time one random action of the kinds the browser sends, within the UI's own ranges
(vsdemo.ui.commands): the target dragged anywhere in its box, the hand goal gizmo anywhere with
any orientation, a task's gains, a checkbox, a push (at most --max-push-N: the robot survives
about 100 N, a bigger push felling it is no finding), Play script, Bring the marker back, Reset.
After a fall it presses Reset, as a user would. Per run it prints the falls (with the actions
before them), the ticks whose QP failed, and any exception; the exit code is 1 if a run had a
fall or an exception. Runs are deterministic: a seed reproduces its actions and its outcome.
``--harsh``: an action every 0.1-0.6 s (stacked pushes, drags in quick steps), and also the
Record button and the scenario menu.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from vsdemo.config import available_scenarios, load_run_config  # noqa: E402
from vsdemo.ui.commands import GAIN_TASKS, TARGET_BOX_M, Commands, gain_ranges  # noqa: E402
from vsdemo.ui.runner import RealTimeRunner  # noqa: E402

LIGHT = ["camera.width_px=160", "camera.height_px=120"]
PUSH_DIRECTIONS = ((0, 1, 0), (0, -1, 0), (1, 0, 0), (-1, 0, 0))  # the UI's left, right, forward, backward


def random_action(rng: np.random.Generator, runner: RealTimeRunner, max_push_N: float,
                  harsh: bool = False) -> tuple[str, str, object]:
    """One (kind, key, value) the browser could send now: "set" a setting or send an "event"."""
    box = np.array(TARGET_BOX_M)
    available = runner.toggles()
    toggles = [name for name, state in available.items() if state is not None]
    choices = ["target", "gains", "toggle", "push", "play_script", "target_home", "reset"]
    if available["hand"] is not None:
        choices += ["hand_goal", "hand_goal"]  # the gizmo is what a user of those scenarios drags
    if harsh:
        choices += ["push", "target", "record", "scenario"]
    choice = choices[rng.integers(len(choices))]
    if choice == "record":
        return "event", "record", runner.recording is None  # the button: start, or stop
    if choice == "scenario":
        names = available_scenarios()
        return "event", "scenario", names[rng.integers(len(names))]
    if choice == "target":
        return "set", "target", tuple(rng.uniform(box[:, 0], box[:, 1]))
    if choice == "hand_goal":
        q = pin.Quaternion(*rng.normal(size=4)).normalized()  # (w, x, y, z) order in this constructor
        return "set", "hand_goal", (*rng.uniform(box[:, 0], box[:, 1]), q.w, q.x, q.y, q.z)
    if choice == "gains":
        task = GAIN_TASKS[rng.integers(len(GAIN_TASKS))]
        return "set", ("gains", task), tuple(float(rng.uniform(lo, hi)) for lo, hi in gain_ranges(task))
    if choice == "toggle":
        return "set", toggles[rng.integers(len(toggles))], bool(rng.integers(2))
    if choice == "push":
        direction = np.array(PUSH_DIRECTIONS[rng.integers(len(PUSH_DIRECTIONS))], dtype=float)
        return "event", "push", tuple(direction * rng.uniform(0.0, max_push_N))
    return "event", choice, None


def monkey_run(scenario: str, seed: int, sim_seconds: float, max_push_N: float, runs_dir: Path,
               harsh: bool = False) -> dict:
    """One run; returns its findings."""
    rng = np.random.default_rng(seed)
    cfg = load_run_config(scenario, assignments=[*LIGHT, f"seed={seed}"])
    runner = RealTimeRunner(cfg, Commands(), lambda s: None, threading.Event(), runs_dir=runs_dir)
    if not runner.build():
        return {"falls": [], "qp_failures": 0, "exceptions": [f"could not build: {runner.notice}"]}
    actions: list[str] = []
    found = {"falls": [], "qp_failures": 0, "exceptions": []}
    failures_before = 0  # the current loop's QP failure count already added (a rebuild starts at 0)
    t_sim, next_action = 0.0, rng.uniform(0.3, 2.0)
    n_ticks = int(round(sim_seconds / cfg.sim.dt_control_s))
    for _ in range(n_ticks):
        if t_sim >= next_action:
            kind, key, value = random_action(rng, runner, max_push_N, harsh)
            (runner.commands.set if kind == "set" else runner.commands.event)(key, value)
            actions.append(f"t={t_sim:.2f} {key}={_short(value)}")
            next_action = t_sim + (rng.uniform(0.1, 0.6) if harsh else rng.uniform(0.3, 2.0))
        loop_before = runner.loop
        try:
            runner._apply()
            if runner.loop is not loop_before:
                failures_before = 0
            runner.tick()
        except Exception:
            found["exceptions"].append(f"t={t_sim:.2f} after {actions[-3:]}:\n{traceback.format_exc()}")
            if runner.build():  # (if it fails, the old loop and its count go on)
                failures_before = 0
        stats = runner.loop.controller.stats
        found["qp_failures"] += stats.qp_failures - failures_before
        failures_before = stats.qp_failures
        if runner.loop.monitor.fall.fell:
            found["falls"].append(f"t={t_sim:.2f} ({runner.loop.monitor.fall.reason}) after {actions[-5:]}, "
                                  f"the UI's settings {runner.settings}")
            runner.commands.event("reset")
            actions.append(f"t={t_sim:.2f} reset (after the fall)")
        t_sim += cfg.sim.dt_control_s
    runner.loop.close()
    return found


def _short(value) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{v:.3g}" if isinstance(v, float) else str(v) for v in value) + ")"
    return str(value)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/ui_monkey.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", default="gaze_occlusion,hand_pbvs_model_error,self_collision")
    p.add_argument("--seeds", default="1,2", help="comma-separated seeds, one run each per scenario")
    p.add_argument("--sim-seconds", type=float, default=90.0)
    p.add_argument("--max-push-N", type=float, default=100.0)
    p.add_argument("--harsh", action="store_true", help="an action every 0.1-0.6 s, and Record and scenario switches")
    args = p.parse_args(argv)
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in args.scenarios.split(","):
            for seed in (int(s) for s in args.seeds.split(",")):
                found = monkey_run(scenario, seed, args.sim_seconds, args.max_push_N, Path(tmp) / "runs", args.harsh)
                print(f"{scenario} seed {seed}: {len(found['falls'])} falls, {found['qp_failures']} QP failure "
                      f"ticks, {len(found['exceptions'])} exceptions in {args.sim_seconds:g} s", flush=True)
                for line in found["falls"] + found["exceptions"]:
                    print("  " + line.replace("\n", "\n    "), flush=True)
                bad += bool(found["falls"] or found["exceptions"])
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
