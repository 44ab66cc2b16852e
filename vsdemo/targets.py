"""Scripted target motion, deterministic in sim time (Fig. 2 and 4 style target moves).

A script is a start position and a list of moves ``{t_s, position_m, duration_s}``: at t_s the
target starts moving to position_m, reaching it duration_s later along a minimum-jerk profile
(duration_s = 0: a step, the paper's marker jump). Moves are taken in order of t_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Move:
    t_s: float
    position_m: tuple[float, float, float]
    duration_s: float = 0.0


def min_jerk(s: float) -> float:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ of s ∈ [0, 1] (zero velocity and acceleration at ends)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


class TargetScript:
    def __init__(self, start_m, moves: list[Move]):
        self.start_m = np.asarray(start_m, dtype=float)
        self.moves = sorted(moves, key=lambda m: m.t_s)

    def position(self, t: float) -> np.ndarray:
        p = self.start_m.copy()
        for move in self.moves:
            if t < move.t_s:
                break
            goal = np.asarray(move.position_m, dtype=float)
            s = 1.0 if move.duration_s <= 0 else (t - move.t_s) / move.duration_s
            p = goal if s >= 1.0 else p + min_jerk(s) * (goal - p)  # exactly the goal once reached
        return p

    def move_times(self) -> list[float]:
        return [m.t_s for m in self.moves]
