"""Headless runs: a scenario as fast as the machine allows, with progress and a summary."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from .config import RunConfig
from .loop import ClosedLoop
from .record import write_config, write_json_atomic
from .scenarios import make_scenario


class Progress:
    """A one-line progress bar on stderr: sim time, real-time factor, ETA."""

    def __init__(self, total_s: float, enabled: bool, stream=sys.stderr):
        self.total_s = total_s
        self.enabled = enabled
        self.stream = stream
        self._t_start = time.perf_counter()
        self._last = -1.0

    def update(self, sim_t: float, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.5:
            return
        self._last = now
        wall = max(now - self._t_start, 1e-9)
        rtf = sim_t / wall
        eta = (self.total_s - sim_t) / rtf if rtf > 0 else math.inf
        frac = min(sim_t / self.total_s, 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        self.stream.write(f"\r[{bar}] {sim_t:6.2f}/{self.total_s:.2f} s sim  RTF {rtf:4.2f}  ETA {eta:5.1f} s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def summarize(loop: ClosedLoop, scenario, complete: bool, stopped_reason: str) -> dict:
    ctrl = loop.controller
    timings = ctrl.stats.timings
    total_ms = np.array([t.total_s for t in timings]) * 1e3 if timings else np.zeros(1)
    mon = loop.monitor
    summary = {
        "complete": complete,
        "stopped_reason": stopped_reason,
        "scenario": loop.cfg.scenario,
        "robot": loop.cfg.robot,
        "command": loop.cfg.sim.command,
        "solver": loop.cfg.controller.solver,
        "seed": loop.cfg.seed,
        "fell": mon.fall.fell,
        "fall_reason": mon.fall.reason,
        "fall_time_s": mon.fall.t,
        "sim_time_s": loop.t,
        "wall_time_s": loop.wall_time_s,
        "realtime_factor": loop.t / loop.wall_time_s if loop.wall_time_s > 0 else 0.0,
        "tick_ms": {"median": float(np.median(total_ms)), "p99": float(np.percentile(total_ms, 99))},
        "tick_split_ms": {
            part: float(np.median([getattr(t, part + "_s") for t in timings]) * 1e3) if timings else 0.0
            for part in ("model", "assembly", "solve")
        },
        "qp_failures": ctrl.stats.qp_failures,
        "max_foot_slip_m": mon.max_foot_slip_m,
        "min_support_margin_m": _finite_or_none(mon.min_support_margin_m),
        "max_com_error_m": mon.max_com_error_m,
    }
    summary.update(scenario.metrics())
    failures = scenario.success_failures(summary)
    summary["success"] = {"passed": not failures, "failures": failures}
    return summary


def _finite_or_none(x: float):
    return float(x) if np.isfinite(x) else None


def run_headless(cfg: RunConfig, out_dir: Path | None = None, show_progress: bool = True) -> dict:
    """Run ``cfg`` for ``cfg.duration_s``; write config.yaml and summary.json into ``out_dir``."""
    loop = ClosedLoop(cfg)
    scenario = make_scenario(loop)
    if out_dir is not None:
        write_config(out_dir, cfg)
    n_ticks = round(cfg.duration_s / cfg.sim.dt_control_s)
    progress = Progress(cfg.duration_s, show_progress)
    complete, reason = False, ""
    try:
        while loop.tick < n_ticks:
            scenario.before_tick()
            loop.step()
            scenario.after_tick()
            progress.update(loop.t)
            if loop.monitor.fall.fell:
                reason = "fell"
                break
        else:
            complete = True
    except KeyboardInterrupt:
        reason = "interrupted"
    finally:
        progress.update(loop.t, force=True)
        progress.close()
        summary = summarize(loop, scenario, complete, reason)
        if out_dir is not None:
            write_json_atomic(Path(out_dir) / "summary.json", summary)
        loop.close()
    return summary
