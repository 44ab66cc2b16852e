"""Outputs of a run: the output folder, ``config.yaml`` and ``summary.json``.

``summary.json`` schema (the one place it is documented; later features add keys, never rename):

    complete            bool   false when the run was cut short (Ctrl-C, a fall, an error, a full disk)
    stopped_reason      str    "" | "fell" | "interrupted" | "error: ..." (a UI recording) |
                               "the output could not be written: ..." | "unknown: no summary.json" |
                               "unknown: summary.json unreadable"
                               (``report`` of a run killed before its summary)
    scenario, robot, command, solver, seed
    fell                bool   base height/tilt left its band, or a non-foot body touched ground
    fall_reason, fall_time_s
    sim_time_s, wall_time_s, realtime_factor   (sim / wall, whole loop incl. physics)
    duration_s          float  the simulated time the run was to reach (the config's duration_s in
                               whole control ticks)
    tick_ms             {median, p99}  controller tick: model update + QP assembly + solve
    tick_split_ms       {model, assembly, solve}: medians of each part
    qp_failures         int    failed solves (each replaced by the fallback command)
    qp_relaxed_ticks    int    ticks whose QP failed with the hard visibility bounds and was solved
                               again with their slacks free (null for older logs)
    max_foot_slip_m     float  largest horizontal displacement of a sole from its start
    min_support_margin_m float smallest distance of the CoM's ground projection inside the
                               support polygon (negative: outside)
    max_com_error_m     float  largest distance of the true CoM from its start
    push                {time_s, duration_s, force_N} (runs with a push)
    camera              {pipeline, frames, image_age_ms {median, max}} (runs that processed camera
                               frames): the latency of the images the controller used (0 serial;
                               lockstep 30 or 35 ms, the 5 ms ticks since the previous frame)
    tasks.<task>.*      per-task metrics (added by the visual tasks)
    constraints.<name>.* per-constraint metrics (added by the visibility constraints)
    not_recorded        [str]  parts on in the config that its scenario does not record (no
                               metrics, columns or figure): scenarios.unrecorded_parts (when any)
    success             {passed: bool, failures: [str], not_shown: [str]}: the scenario's own success
                               criteria; not_shown: those the run cannot show (too short after a
                               move): neither met nor failed, so not passed either
    final_joint_angles_rad {joint: angle} the simulator's joint angles at the end

Other outputs in the folder: ``config.yaml`` (the full resolved config), ``log/`` (the time series,
chunked NPZ: vsdemo/logger.py documents the columns), the figures (``fig2_image_error.png``,
``fig4_pose_error.png``, ``balance.png``, ``visibility.png``, by scenario), ``camera_frame.png`` (the last camera
frame with its overlays) and, with ``--video``, ``camera.mp4``
(the robot's camera with overlays), ``external.mp4`` (a fixed external view) and ``preview.gif``.
Every path is written inside the chosen output folder; ``summary.json`` is written atomically
(temp file + rename) so a reader never sees half of it.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml

from .config import to_plain


class OutputDirError(ValueError):
    """The output folder cannot be used (one-line message)."""


# What a run writes in its folder: --overwrite removes these (and only these) first.
OUTPUT_FILES = ("config.yaml", "summary.json", "balance.png", "fig2_image_error.png", "fig4_pose_error.png",
                "visibility.png", "camera_frame.png", "camera.mp4", "external.mp4", "preview.gif")


def refuse_non_folder(path: Path, option: str) -> None:
    """OutputDirError if ``path`` (from command-line ``option``) exists and is not a folder."""
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"{option} {path}: exists and is not a folder")


def prepare_output_dir(path: Path, overwrite: bool = False, option: str = "--out") -> Path:
    """Create ``path``; refuse an existing non-empty folder unless ``overwrite``, which removes a
    previous run's outputs (OUTPUT_FILES and log/chunk_*.npz), never anything else. ``option``:
    the command-line option the path came from, for the messages."""
    path = Path(path)
    refuse_non_folder(path, option)
    if path.is_dir() and any(path.iterdir()):
        if not overwrite:
            raise OutputDirError(f"{option} {path}: folder is not empty (choose a new one, or pass --overwrite)")
        for name in OUTPUT_FILES:
            (path / name).unlink(missing_ok=True)
        for chunk in (path / "log").glob("chunk_*.npz"):
            chunk.unlink()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"{option} {path}: cannot create ({exc.strerror})") from None
    try:  # an existing folder may still refuse files (a read-only file system)
        tempfile.TemporaryFile(dir=path).close()
    except OSError as exc:
        raise OutputDirError(f"{option} {path}: cannot write there ({exc.strerror})") from None
    return path


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n")
    os.replace(tmp, path)


def write_config(out_dir: Path, cfg) -> None:
    """The full resolved config, so ``--config DIR/config.yaml`` repeats the run exactly."""
    (out_dir / "config.yaml").write_text(yaml.safe_dump(to_plain(cfg), sort_keys=False))


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")


# --------------------------------------------------------------------------- the run's log


class Recorder:
    """Builds the log row of every ``decimation``-th tick: the loop's common columns (see
    vsdemo/logger.py) and the scenario's; keeps the rows in memory (metrics are computed from
    them) and, with an output folder, writes them as chunks as the run goes."""

    def __init__(self, loop, scenario, out_dir: Path | None = None, decimation: int = 1,
                 flush_every_s: float = 1.0):
        from .logger import ChunkedLogWriter

        self.loop = loop
        self.scenario = scenario
        self.decimation = decimation
        self.rows: list[dict] = []
        self.writer = ChunkedLogWriter(Path(out_dir) / "log", flush_every_s) if out_dir is not None else None

    def after_tick(self) -> None:
        loop = self.loop
        if (loop.tick - 1) % self.decimation:
            return
        state, command, balance = loop.last_state, loop.last_command, loop.monitor.truth()
        timing = loop.controller.stats.timings[-1]
        row = {
            "q": state.q,
            "v": state.v,
            "base_pose": state.q[:7],
            "com_m": loop.controller.state.com,
            "com_true_m": balance.com,
            "forces_N": command.forces_N,
            "qp.ok": bool(command.ok),
            "qp.relaxed": bool(command.relaxed),
            "qp.model_ms": timing.model_s * 1e3,
            "qp.assembly_ms": timing.assembly_s * 1e3,
            "qp.solve_ms": timing.solve_s * 1e3,
            "tick_ms": timing.total_s * 1e3,
            "wall_s": loop.wall_time_s,
            "truth.foot_slip_m": balance.foot_slip_m,
            "truth.support_margin_m": balance.support_margin_m,
            "truth.fell": loop.monitor.fall.fell,
            "camera.frame": bool(loop.camera_frame_this_tick),
            "camera.image_age_ms": loop.camera_image_age_s * 1e3,
        }
        row.update(self.scenario.row())
        t = loop.t - loop.dt
        if self.writer is not None:
            self.writer.append(t, row)
        self.rows.append({"t": t, **{k: np.array(v, copy=True) for k, v in row.items()}})

    def log(self) -> dict:
        """The recorded rows as columns (the same shape :func:`vsdemo.logger.read_log` returns)."""
        if not self.rows:
            return {}
        return {k: np.stack([r[k] for r in self.rows]) for k in self.rows[0]}

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def balance_metrics(log: dict) -> dict:
    """The summary's balance fields, from the log's ground-truth columns."""
    com = log["com_true_m"]
    margin = log["truth.support_margin_m"]
    finite = margin[np.isfinite(margin)]
    return {
        "max_foot_slip_m": float(np.max(log["truth.foot_slip_m"])),
        "min_support_margin_m": float(np.min(finite)) if finite.size else None,
        "max_com_error_m": float(np.max(np.linalg.norm(com - com[0], axis=1))),
        "qp_failures": int(np.sum(~log["qp.ok"])),
        # logs of earlier versions have no such column
        "qp_relaxed_ticks": int(np.sum(log["qp.relaxed"])) if "qp.relaxed" in log else None,
    }
