"""Outputs of a run: the output folder, ``config.yaml`` and ``summary.json``.

``summary.json`` schema (the one place it is documented; later features add keys, never rename):

    complete            bool   false when the run was cut short (Ctrl-C, a fall, an error)
    stopped_reason      str    "" | "fell" | "interrupted" | "error: ..."
    scenario, robot, command, solver, seed
    fell                bool   base height/tilt left its band, or a non-foot body touched ground
    fall_reason, fall_time_s
    sim_time_s, wall_time_s, realtime_factor   (sim / wall, whole loop incl. physics)
    tick_ms             {median, p99}  controller tick: model update + QP assembly + solve
    tick_split_ms       {model, assembly, solve}: medians of each part
    qp_failures         int    failed solves (each replaced by the fallback command)
    max_foot_slip_m     float  largest horizontal displacement of a sole from its start
    min_support_margin_m float smallest distance of the CoM's ground projection inside the
                               support polygon (negative: outside)
    max_com_error_m     float  largest distance of the true CoM from its start
    tasks.<task>.*      per-task metrics (added by the visual tasks)
    constraints.<name>.* per-constraint metrics (added by the visibility constraints)
    success             {passed: bool, failures: [str]}: the scenario's own success criteria

Every path is written inside the chosen output folder; ``summary.json`` is written atomically
(temp file + rename) so a reader never sees half of it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from .config import to_plain


class OutputDirError(ValueError):
    """The output folder cannot be used (one-line message)."""


def prepare_output_dir(path: Path, overwrite: bool = False) -> Path:
    """Create ``path``; refuse an existing non-empty folder unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"--out {path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not overwrite:
        raise OutputDirError(f"--out {path}: folder is not empty (choose a new one, or pass --overwrite)")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputDirError(f"--out {path}: cannot create ({exc.strerror})") from None
    return path


def write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n")
    os.replace(tmp, path)


def write_config(out_dir: Path, cfg) -> None:
    """The full resolved config, so ``--config DIR/config.yaml`` repeats the run exactly."""
    (out_dir / "config.yaml").write_text(yaml.safe_dump(to_plain(cfg), sort_keys=False))


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
