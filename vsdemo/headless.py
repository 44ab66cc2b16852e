"""Headless recorded runs: a scenario as fast as the machine allows, with progress, a chunked
log, the summary, the figures and (optionally) videos; ``report`` and ``compare`` on results.

Nothing is lost: the log is flushed every second of sim time; Ctrl-C (or a SIGTERM, e.g. from
``timeout`` or ``kill``) finishes the summary and the figures from what was recorded
(``"complete": false``) and exits cleanly.
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from .config import ConfigError, RunConfig, load_run_config
from .loop import ClosedLoop
from .record import Recorder, balance_metrics, write_config, write_json_atomic
from .robot import Robot
from .scenarios import make_scenario, scenario_class, unrecorded_parts, verdict

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # end a headless run cleanly at the next tick

# Summary fields that measure the machine, not the run (excluded from repeatability checks).
TIMING_FIELDS = ("wall_time_s", "realtime_factor", "tick_ms", "tick_split_ms")


class Progress:
    """A one-line progress bar on stderr, every 0.5 s: sim time, the loop's real-time factor
    (as the summary gives it: the recording and the videos left out), and the ETA (from the
    whole rate, everything included). Into a file or a pipe (not a terminal): a line of its own
    every 10 s instead of one line rewritten."""

    def __init__(self, total_s: float, enabled: bool, stream=sys.stderr):
        self.total_s = total_s
        self.enabled = enabled
        self.stream = stream
        terminal = getattr(stream, "isatty", lambda: False)()
        self._period_s, self._start, self._end = (0.5, "\r", "") if terminal else (10.0, "", "\n")
        self._t_start = time.perf_counter()
        self._last = self._t_start  # the first line after a period: the first ticks say little

    def update(self, sim_t: float, loop_wall_s: float, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self._period_s:
            return
        self._last = now
        rtf = sim_t / max(loop_wall_s, 1e-9)
        rate = sim_t / max(now - self._t_start, 1e-9)
        eta = (self.total_s - sim_t) / rate if rate > 0 else math.inf
        frac = min(sim_t / self.total_s, 1.0)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        self.stream.write(f"{self._start}[{bar}] {sim_t:6.2f}/{self.total_s:.2f} s sim  RTF {rtf:4.2f}  "
                          f"ETA {eta:5.1f} s {self._end}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self._start:  # ends the rewritten line
            self.stream.write("\n")
            self.stream.flush()


def summarize(cfg: RunConfig, log: dict, run: dict) -> dict:
    """summary.json (schema in vsdemo/record.py) from the log and the run's own facts
    (``run``: complete, stopped_reason, fall, timings)."""
    summary = {
        "complete": run["complete"],
        "stopped_reason": run["stopped_reason"],
        "scenario": cfg.scenario,
        "robot": cfg.robot,
        "command": cfg.sim.command,
        "solver": cfg.controller.solver,
        "seed": cfg.seed,
        "fell": bool(np.any(log["truth.fell"])) if log else False,
        "fall_reason": run.get("fall_reason", ""),
        "fall_time_s": run.get("fall_time_s"),
        "sim_time_s": float(log["t"][-1] + cfg.sim.dt_control_s) if log else 0.0,
        "duration_s": round(cfg.duration_s / cfg.sim.dt_control_s) * cfg.sim.dt_control_s,  # (in whole ticks)
        **{k: run[k] for k in TIMING_FIELDS if k in run},
    }
    if cfg.push.enabled:  # judged only if it is over before the run's end
        summary["push"] = {"time_s": cfg.push.time_s, "duration_s": cfg.push.duration_s,
                           "force_N": list(cfg.push.force_N)}
    if log:
        summary.update(balance_metrics(log))
        summary.update(camera_metrics(cfg, log))
        summary.update(scenario_class(cfg).metrics(log, cfg))
    unrecorded = unrecorded_parts(cfg)
    if unrecorded:
        summary["not_recorded"] = unrecorded
    summary["final_joint_angles_rad"] = run.get("final_joint_angles_rad", {})
    return summary


def camera_metrics(cfg: RunConfig, log: dict) -> dict:
    """The camera frames processed and their latency (age when processed), if there were any
    (logs recorded before the age column was added give the frames only)."""
    frames = log.get("camera.frame")
    if frames is None or not np.any(frames):
        return {}
    camera = {"pipeline": cfg.camera.pipeline, "frames": int(np.count_nonzero(frames))}
    if "camera.image_age_ms" in log:
        age = log["camera.image_age_ms"][frames]
        camera["image_age_ms"] = {"median": float(np.median(age)), "max": float(np.max(age))}
    return {"camera": camera}


TICK_PARTS = ("model", "assembly", "solve")


def _timing(tick_ms, part_ms: dict | None, wall_s: float | None, sim_s: float) -> dict:
    """The summary's timing fields from per-tick figures [ms] (the tick, its parts by name) and
    the loop's wall time; the fields without figures are left out."""
    out = {"tick_ms": {"median": float(np.median(tick_ms)), "p99": float(np.percentile(tick_ms, 99))}}
    if part_ms is not None:
        out["tick_split_ms"] = {part: float(np.median(part_ms[part])) for part in TICK_PARTS}
    if wall_s is not None:
        out["wall_time_s"] = wall_s
        out["realtime_factor"] = sim_s / wall_s if wall_s > 0 else 0.0
    return out


def _timing_fields(loop: ClosedLoop) -> dict:
    ms = loop.controller.stats.timings.array() * 1e3
    if not len(ms):
        ms = np.zeros((1, 3))
    return _timing(ms.sum(axis=1), dict(zip(TICK_PARTS, ms.T)), loop.wall_time_s, loop.t)


def _logged_timing_fields(log: dict, cfg: RunConfig) -> dict:
    """The timing fields of :func:`_timing_fields` from a log (a run killed before its summary):
    the tick and its logged parts, the wall time where the log has it (logs since session 14)."""
    parts = {part: log[f"qp.{part}_ms"] for part in TICK_PARTS if f"qp.{part}_ms" in log}
    wall = float(log["wall_s"][-1]) if "wall_s" in log else None
    return _timing(log["tick_ms"], parts if len(parts) == len(TICK_PARTS) else None, wall,
                   float(log["t"][-1] + cfg.sim.dt_control_s))


class RecordedRun:
    """The outputs of one run as it goes: the log every tick (and videos), then summary.json,
    the figures and the last camera frame. Used by :func:`run_headless` and by the UI's record
    button (vsdemo/ui/recording.py), so both write the same folder."""

    def __init__(self, loop: ClosedLoop, out_dir: Path | None, video: bool = False):
        self.loop = loop
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.scenario = make_scenario(loop)
        if self.out_dir is not None:
            write_config(self.out_dir, loop.cfg)  # first thing: a killed run still says what it was
        self.recorder = Recorder(loop, self.scenario, self.out_dir)
        self.videos = None
        if video and self.out_dir is not None:
            from .filming import RunVideos

            self.videos = RunVideos(loop, self.out_dir)

    def after_tick(self) -> None:
        self.recorder.after_tick()
        if self.videos is not None:
            self.videos.after_tick()

    def finish(self, complete: bool, reason: str, cfg: RunConfig | None = None) -> dict:
        """Close the log and write the summary and figures; ``cfg``: the config to save and to
        compute the metrics with, when it differs from the loop's (a UI session's script)."""
        loop = self.loop
        cfg = cfg or loop.cfg
        try:
            self.recorder.close()
        except OSError as exc:  # the log's last rows not written (a full disk): said in the summary
            complete, reason = False, reason or not_written(exc)
        if self.videos is not None:
            self.videos.close()
        log = self.recorder.log()
        run = {
            "complete": complete,
            "stopped_reason": reason,
            "fall_reason": loop.monitor.fall.reason,
            "fall_time_s": loop.monitor.fall.t,
            "final_joint_angles_rad": dict(zip(loop.robot.joint_names, map(float, loop.sim.read_state().q[7:]))),
            **_timing_fields(loop),
        }
        summary = summarize(cfg, log, run)
        summary["success"] = verdict(self.scenario.success_failures(summary) if log else ["nothing recorded"])
        out = self.out_dir
        if out is not None:
            if cfg is not loop.cfg:
                write_config(out, cfg)
            write_json_atomic(out / "summary.json", summary)
            if log:
                scenario_class(cfg).plots(log, cfg, out)
            if loop.camera_image is not None:
                _save_camera_frame(loop, out / "camera_frame.png")
        return summary


def run_headless(cfg: RunConfig, out_dir: Path | None = None, show_progress: bool = True,
                 video: bool = False, robot: Robot | None = None) -> dict:
    """Run ``cfg`` for ``cfg.duration_s``; with ``out_dir``, write every output there
    (``robot``: the config's robot, if already loaded).

    Ctrl-C (SIGINT) or SIGTERM ends the run at the next tick boundary, so that the log, the
    recorded rows and the summary all end on the same whole tick (an interrupt in the middle of
    a tick or of a log write would leave them one row apart). Installed here also when the shell
    started the process with SIGINT ignored (a background job of a non-interactive shell)."""
    loop = ClosedLoop(cfg, robot)
    try:
        recording = RecordedRun(loop, out_dir, video)
    except BaseException:  # (a full disk already: config.yaml not written) the loop still closes
        loop.close()
        raise
    interrupted = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in STOP_SIGNALS}
    n_ticks = round(cfg.duration_s / cfg.sim.dt_control_s)
    progress = Progress(cfg.duration_s, show_progress)
    complete, reason = False, ""
    try:
        while loop.tick < n_ticks and not interrupted.is_set():
            loop.step()
            try:
                recording.after_tick()
            except OSError as exc:  # the output folder takes no more (a full disk): stopped there
                reason = not_written(exc)
                break
            progress.update(loop.t, loop.wall_time_s)
            if loop.monitor.fall.fell:
                reason = "fell"
                break
        else:
            complete = not interrupted.is_set()
    except KeyboardInterrupt:  # not the main thread: Python's own handler
        interrupted.set()
    finally:
        if interrupted.is_set():
            reason = "interrupted"
        progress.update(loop.t, loop.wall_time_s, force=True)
        progress.close()
        try:  # (on a full disk the summary cannot be written either: OSError to the caller)
            summary = recording.finish(complete, reason)
        finally:
            loop.close()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    return summary


def os_error_message(exc: OSError) -> str:
    """'FILE: what went wrong', from an OSError (one line)."""
    return f"{exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else str(exc)


def not_written(exc: OSError) -> str:
    """The stopped_reason of a run whose outputs could not be written."""
    return f"the output could not be written: {os_error_message(exc)}"


def _save_camera_frame(loop: ClosedLoop, path: Path) -> None:
    """The last camera frame with its overlays (target, desired point, bounds, occluder points)."""
    from PIL import Image

    from .filming import camera_overlay

    Image.fromarray(camera_overlay(loop, loop.camera_image.rgb)).save(path)


def read_summary(path: Path) -> dict:
    """A recorded run's summary.json; ConfigError naming the file if it is not valid JSON."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a valid summary.json ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a valid summary.json (not a JSON object)")
    return data


def report(run_dir: Path) -> dict:
    """Recompute the summary's metrics, its verdict and the figures of a recorded run from its
    log (the machine's timings and how the run ended are kept from summary.json, if any)."""
    from .logger import read_log

    run_dir = Path(run_dir)
    try:
        cfg = load_run_config(config_file=run_dir / "config.yaml")
    except ConfigError as exc:  # named once: YAML errors name the file already
        path = str(run_dir / "config.yaml")
        raise ConfigError(str(exc) if str(exc).startswith(path) else f"{path}: {exc}") from None
    log = read_log(run_dir / "log")
    old_path = run_dir / "summary.json"
    missing = "no summary.json"
    try:
        old = read_summary(old_path) if old_path.is_file() else {}
    except ValueError:  # unreadable: made afresh from the log, as for a run killed before its summary
        old, missing = {}, "summary.json unreadable"
    run = {k: old[k] for k in (*TIMING_FIELDS, "fall_reason", "fall_time_s", "final_joint_angles_rad") if k in old}
    run["complete"], run["stopped_reason"] = old.get("complete", False), old.get("stopped_reason", "")
    if not old:  # no summary.json (a killed run): how it ended, as far as the log tells
        fell = np.flatnonzero(log["truth.fell"])
        run["complete"] = len(log["t"]) == round(cfg.duration_s / cfg.sim.dt_control_s) and not len(fell)
        run["stopped_reason"] = "fell" if len(fell) else "" if run["complete"] else f"unknown: {missing}"
        if len(fell):
            run["fall_time_s"], run["fall_reason"] = float(log["t"][fell[0]]), f"reason unknown: {missing}"
        run.update(_logged_timing_fields(log, cfg))
    summary = summarize(cfg, log, run)
    summary["success"] = verdict(scenario_class(cfg).success_failures(summary))
    write_json_atomic(old_path, summary)
    scenario_class(cfg).plots(log, cfg, run_dir)
    return summary


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, list) and all(isinstance(x, (int, float)) or x is None for x in v):
            out.update({f"{key}[{i}]": x for i, x in enumerate(v)})
        elif isinstance(v, list) and all(isinstance(x, str) for x in v):
            out[key] = ", ".join(v)
        else:
            out[key] = v
    return out


CELL = 14  # characters of a value's column in compare's table
ABSENT = "-"  # a metric one of the two summaries does not have (e.g. a task the other run had off)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _same(x, y) -> bool:
    """Equal summary values, NaN (a metric with no sample, e.g. the error of a lost feature) included."""
    return x == y or (_is_number(x) and _is_number(y) and math.isnan(x) and math.isnan(y))


def _cell(v) -> str:
    """A summary value as compare's table shows it."""
    if _is_number(v):
        return f"{v:.6g}"
    return "null" if v is None else str(v)


def compare(dir_a: Path, dir_b: Path) -> str:
    """A table of the summaries' metrics that differ: a, b and b − a for numbers; "-" where a
    summary lacks the metric; a text too long for its column is printed whole, below its name.
    The machine's timings (TIMING_FIELDS: they differ between any two runs) come last, apart."""
    a = flatten(read_summary(Path(dir_a) / "summary.json"))
    b = flatten(read_summary(Path(dir_b) / "summary.json"))
    keys = [k for k in sorted(set(a) | set(b)) if not k.startswith("final_joint_angles_rad")
            and not (k in a and k in b and _same(a[k], b[k]))]
    timing = [k for k in keys if k.split(".")[0] in TIMING_FIELDS]
    behaviour = [k for k in keys if k not in timing]
    width = max([52, *map(len, keys)])
    header = f"{'metric':<{width}} {'A':>{CELL}} {'B':>{CELL}} {'B - A':>12}"
    lines = [header, *_compare_rows(a, b, behaviour, width)] if behaviour else [
        "no metric differs (the joint angles are not compared)" + (", but the timings:" if timing else "")]
    if timing:
        lines += ["", "timings (this machine's: they differ from run to run)", *([] if behaviour else [header]),
                  *_compare_rows(a, b, timing, width)]
    return "\n".join(lines)


def _compare_rows(a: dict, b: dict, keys: list[str], width: int) -> list[str]:
    lines = []
    for key in keys:
        cells = [_cell(d[key]) if key in d else ABSENT for d in (a, b)]
        if max(map(len, cells)) > CELL:
            lines += [key, f"  A: {cells[0]}", f"  B: {cells[1]}"]
            continue
        va, vb = a.get(key), b.get(key)
        delta = f"{vb - va:+12.4g}" if _is_number(va) and _is_number(vb) else ""
        lines.append(f"{key:<{width}} {cells[0]:>{CELL}} {cells[1]:>{CELL}} {delta}".rstrip())
    return lines
