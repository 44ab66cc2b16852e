"""Ground truth of balance, for metrics and fall detection only (the controller never reads it):
the fall check every tick, the true CoM, the support polygon, the CoM's margin in it and the
foot slip when asked."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .config import RunConfig
from .sim import Simulation, SimState


@dataclass
class FallStatus:
    fell: bool = False
    reason: str = ""
    t: float | None = None


@dataclass(frozen=True)
class BalanceTruth:
    """The balance of one physics state, from the simulator's ground truth."""
    com: np.ndarray                      # the true CoM, world [m]
    support_hull_xy: np.ndarray | None   # hull of the sole corners touching the ground (< 3: None)
    support_margin_m: float              # signed distance of the CoM's ground projection in it
    foot_slip_m: float                   # largest horizontal displacement of a sole centre since the start


class BalanceMonitor:
    """Ground truth of balance: fall detection each tick; the true CoM, the support polygon, the
    CoM's margin in it and the foot slip (:meth:`truth`) when asked, once per physics state. A
    log asks every tick, the UI a few times a second: measured every tick, they took 0.24 ms of
    the hand scenario's 5 ms period in the UI (session 10)."""

    def __init__(self, sim: Simulation, cfg: RunConfig):
        self.sim = sim
        self.cfg = cfg
        self.fall = FallStatus()
        self._sole_start = sim.sole_centers()

    def update(self, state: SimState) -> None:
        if self.fall.fell:
            return
        z = state.q[2]
        lo, hi = self.cfg.sim.fall_base_height_band_m
        tilt = tilt_rad(state.q[3:7])
        if not lo <= z <= hi:
            self.fall = FallStatus(True, f"base height {z:.3f} m outside [{lo}, {hi}]", state.t)
        elif tilt > self.cfg.sim.fall_max_tilt_rad:
            self.fall = FallStatus(True, f"base tilt {tilt:.2f} rad", state.t)
        elif self.sim.non_foot_ground_contact():
            self.fall = FallStatus(True, "a body other than the feet touched the ground", state.t)

    def truth(self) -> BalanceTruth:
        """The balance of the simulator's current physics state (shared by all who ask: read-only)."""
        return self.sim.query(("balance", self), self._measure)

    def _measure(self) -> BalanceTruth:
        sim = self.sim
        com = sim.com_position()
        hull = support_polygon(sim.sole_corner_positions_in_contact()[:, :2])
        margin = -np.inf if hull is None else signed_distance_in_polygon(com[:2], hull)
        slip = max(float(np.linalg.norm((p - self._sole_start[foot])[:2])) for foot, p in sim.sole_centers().items())
        for array in (com, hull):
            if array is not None:
                array.setflags(write=False)
        return BalanceTruth(com, hull, margin, slip)


def support_polygon(points_xy: np.ndarray) -> np.ndarray | None:
    """(k, 2) convex hull of 2D points, counter-clockwise (in a y-up frame); None below 3 points."""
    if len(points_xy) < 3:
        return None
    return cv2.convexHull(points_xy.astype(np.float32), clockwise=False)[:, 0, :].astype(float)


def signed_distance_in_polygon(p: np.ndarray, polygon: np.ndarray) -> float:
    """Distance of 2D point p to the boundary of a convex counter-clockwise polygon (the largest
    of its edge-line distances); negative outside. Plain floats: a polygon has a few edges."""
    px, py = float(p[0]), float(p[1])
    corners = polygon.tolist()
    outside = -math.inf
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]):
        ex, ey = x1 - x0, y1 - y0  # the inside is on the left of every edge; (ey, -ex) points out
        outside = max(outside, (ey * (px - x0) - ex * (py - y0)) / math.hypot(ex, ey))
    return -outside


def tilt_rad(quat_xyzw) -> float:
    """Angle [rad] between a body's z axis, rotated by the quaternion, and the world's z axis."""
    x, y = float(quat_xyzw[0]), float(quat_xyzw[1])
    return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))  # the rotated z axis's z
