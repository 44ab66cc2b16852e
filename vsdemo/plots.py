"""PNG plots of a run's log (:func:`vsdemo.logger.read_log`) in the style of the paper's figures.

* :func:`plot_image_error`: Fig. 2, the IBVS error e = (x - x*, y - y*) in normalized image
  units vs time, target moves marked.
* :func:`plot_pose_error`: Fig. 4, the PBVS error (translation [m], theta-u [rad]) vs time,
  goal moves marked.
* :func:`plot_balance`: the true CoM's displacement and the total vertical contact force.
* :func:`plot_visibility`: Sec. III's bounds on the true projection: how close the tracked
  features come to leaving the image, and the wall's edge points to entering it.

Matplotlib's object API on an Agg canvas: no pyplot, no global state, no display. Every figure
is 8 x 4.5 in at 150 dpi (1200 x 675 px), written atomically (temp file + rename). NaN samples
(a target not seen) are drawn as gaps.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGSIZE_IN = (8.0, 4.5)
DPI = 150
XYZ_COLORS = ("tab:red", "tab:green", "tab:blue")  # x, y, z as in RViz / the paper's plots
MOVE_STYLE = dict(color="0.35", linestyle="--", linewidth=1.0)


def _column(log: dict, name: str, width: int | None = None) -> np.ndarray:
    if name not in log:
        raise ValueError(f"log has no column {name!r} (columns: {', '.join(sorted(log))})")
    arr = np.asarray(log[name], dtype=float)
    if width is not None and (arr.ndim != 2 or arr.shape[1] != width):
        raise ValueError(f"log column {name!r}: expected shape (N, {width}), got {arr.shape}")
    return arr


def _time(log: dict) -> np.ndarray:
    t = _column(log, "t")
    if t.ndim != 1 or len(t) == 0:
        raise ValueError(f"log column 't': expected a non-empty 1-D array, got shape {t.shape}")
    return t


def _new_figure(nrows: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _mark_times(ax, times_s, label: str | None, t_log: np.ndarray) -> None:
    """Dashed lines at the moves the log covers (a run cut short by its duration does not show
    the later ones, nor an axis stretched to reach them)."""
    shown = [t for t in times_s if t_log[0] <= t <= t_log[-1]]
    for i, t in enumerate(shown):
        ax.axvline(t, label=label if i == 0 else None, **MOVE_STYLE)


def _finish(fig: Figure, axes, path: Path) -> None:
    for ax in axes:
        ax.grid(True, alpha=0.4)
        ax.legend(loc="best", fontsize=8, framealpha=0.85)
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def plot_image_error(log: dict, move_times_s: list[float], path: Path,
                     title: str = "IBVS image error (Fig. 2)", threshold: float | None = 0.01) -> None:
    """Fig. 2: e_x, e_y of 'tasks.gaze.error' (normalized image units) vs time; dashed lines at
    the target moves; a shaded ±threshold band unless threshold is None."""
    t, e = _time(log), _column(log, "tasks.gaze.error", 2)
    fig, (ax,) = _new_figure()
    if threshold is not None:
        ax.axhspan(-threshold, threshold, color="tab:green", alpha=0.12, label=f"±{threshold:g}")
    ax.plot(t, e[:, 0], color=XYZ_COLORS[0], label="$e_x$")
    ax.plot(t, e[:, 1], color=XYZ_COLORS[1], label="$e_y$")
    _mark_times(ax, move_times_s, "target moved", t)
    ax.set_ylabel("image error [normalized]")
    ax.set_title(title)
    _finish(fig, [ax], path)


def plot_pose_error(log: dict, goal_times_s: list[float], path: Path,
                    title: str = "PBVS pose error (Fig. 4)") -> None:
    """Fig. 4: 'tasks.hand.error' (translation x y z [m], then theta-u x y z [rad]) on two
    stacked axes; dashed lines at the goal moves."""
    t, e = _time(log), _column(log, "tasks.hand.error", 6)
    fig, (ax_t, ax_r) = _new_figure(2)
    for i, axis in enumerate("xyz"):
        ax_t.plot(t, e[:, i], color=XYZ_COLORS[i], label=f"$t_{axis}$")
        ax_r.plot(t, e[:, 3 + i], color=XYZ_COLORS[i], label=rf"$\theta u_{axis}$")
    _mark_times(ax_t, goal_times_s, "goal moved", t)
    _mark_times(ax_r, goal_times_s, "goal moved", t)
    ax_t.set_ylabel("translation [m]")
    ax_r.set_ylabel(r"$\theta u$ [rad]")
    ax_t.set_title(title)
    _finish(fig, [ax_t, ax_r], path)


def plot_balance(log: dict, path: Path, title: str = "Balance", push_times_s: list[float] = ()) -> None:
    """True CoM displacement from its first sample ('com_true_m', x y z [mm]) and the total
    vertical contact force (sum of 'forces_N'[:, 2::3], [N]) on two stacked axes; a push's start
    marked on both, and a fall ('truth.fell', its first tick) in black."""
    t, com = _time(log), _column(log, "com_true_m", 3)
    forces = _column(log, "forces_N")
    if forces.ndim != 2 or forces.shape[1] % 3:
        raise ValueError(f"log column 'forces_N': expected shape (N, 3*n_points), got {forces.shape}")
    fig, (ax_c, ax_f) = _new_figure(2)
    d_mm = (com - com[0]) * 1e3
    for i, axis in enumerate("xyz"):
        ax_c.plot(t, d_mm[:, i], color=XYZ_COLORS[i], label=f"CoM {axis}")
    ax_f.plot(t, forces[:, 2::3].sum(axis=1), color="tab:purple", label="total $f_z$")
    ax_c.set_ylabel("CoM - start [mm]")
    ax_f.set_ylabel("vertical force [N]")
    fell = np.flatnonzero(np.asarray(log.get("truth.fell", ()), dtype=bool))
    for ax in (ax_c, ax_f):
        _mark_times(ax, push_times_s, "push", t)
        if fell.size:
            ax.axvline(t[fell[0]], color="black", linewidth=1.5, label=f"fell at {t[fell[0]]:.2f} s")
    ax_c.set_title(title)
    _finish(fig, [ax_c, ax_f], path)


BEHIND_CAMERA_PX = -1e6  # below this, the log's inside_px of a point behind the camera (never in view)


def plot_visibility(log: dict, move_times_s: list[float], path: Path, safety_px: dict[str, float],
                    bounds=("fov", "occlusion"), title: str = "Visibility (Sec. III)") -> None:
    """The bounds of eq. 23-24 as the true projection meets them, one axis per bound in
    ``bounds``: 'fov' from 'truth.fov.inside_px' (each tracked feature's signed distance inside
    the image [px]; the smallest is drawn: the feature closest to leaving), 'occlusion' from
    'truth.occlusion.inside_px' (each sampled wall-edge point's; the largest is drawn: the point
    closest to entering). Dashed: the image border and the safety margin ``safety_px[name]`` the
    constraint keeps (fov: inside by it, occlusion: outside by it); the side that breaks the
    bound is shaded."""
    t = _time(log)
    curves = []
    if "fov" in bounds:
        inside = _column(log, "truth.fov.inside_px").reshape(len(t), -1)
        curves.append(("fov", inside.min(axis=1), "tracked features: closest to leaving", +1))
    if "occlusion" in bounds:
        inside = _column(log, "truth.occlusion.inside_px").reshape(len(t), -1)
        closest = np.where(inside < BEHIND_CAMERA_PX, -np.inf, inside).max(axis=1)
        closest[np.isinf(closest)] = np.nan  # every point behind the camera: a gap
        curves.append(("occlusion", closest, "wall edge points: closest to entering", -1))
    if not curves:
        raise ValueError(f"no visibility bound to plot in {bounds!r} (of 'fov', 'occlusion')")
    fig, axes = _new_figure(len(curves))
    for ax, (name, y, label, side) in zip(axes, curves):
        margin = side * safety_px[name]
        ax.plot(t, y, color="tab:blue", label=label)
        ax.axhline(0.0, color="k", linewidth=1.0, label="image border")
        ax.axhline(margin, color="tab:orange", linestyle="--", linewidth=1.0, label=f"safety margin ({safety_px[name]:g} px)")
        low, high = ax.get_ylim()  # the forbidden side shown at least 3 margins deep
        low, high = (min(low, -3.0 * safety_px[name]), high) if side > 0 else (low, max(high, 3.0 * safety_px[name]))
        ax.axhspan(low if side > 0 else 0.0, 0.0 if side > 0 else high, color="tab:red", alpha=0.08,
                   label="out of the image" if side > 0 else "in the image")
        ax.set_ylim(low, high)
        _mark_times(ax, move_times_s, "target moved", t)
        ax.set_ylabel(f"{name}: inside the image [px]")
    axes[0].set_title(title)
    _finish(fig, axes, path)
