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
        self._goals = [np.asarray(m.position_m, dtype=float) for m in self.moves]
        # A move that has ended puts the target exactly on its goal, whatever came before: the
        # next query at a later time folds from there (the loop asks every tick, and the soak's
        # 360 moves made a query at t = 30 min cost 166 µs when every move was folded).
        self._ended = -1        # index of the last move known to have ended at time _ended_t
        self._ended_t = -np.inf

    @property
    def end_s(self) -> float:
        """When the target stops: the end of the last move to start (it ends on that move's goal,
        whatever an earlier, longer move would still do: :meth:`position`); −inf without moves."""
        if not self.moves:
            return -np.inf
        last = self.moves[-1]
        return last.t_s + max(last.duration_s, 0.0)

    def position(self, t: float) -> np.ndarray:
        if t < self._ended_t:  # an earlier time than the last query: fold from the start
            self._ended, self._ended_t = -1, -np.inf
        first = self._ended
        p = self.start_m if first < 0 else self._goals[first]
        for i in range(first + 1, len(self.moves)):
            move = self.moves[i]
            if t < move.t_s:
                break
            s = 1.0 if move.duration_s <= 0 else (t - move.t_s) / move.duration_s
            if s >= 1.0:  # exactly the goal once reached
                p, self._ended = self._goals[i], i
            else:
                p = p + min_jerk(s) * (self._goals[i] - p)
        self._ended_t = max(self._ended_t, t)
        return p.copy()
