"""Base of the visual servoing tasks: a measured feature that can be lost.

While the feature is not measured the task fades out (its weight ramps to 0 over ``fade_s``),
so the QP never sees a step in its cost; it fades back in when the feature is seen again. A task
switched off (``enabled`` False, the UI's box) stays faded out while the feature is fed to it, so
that switching it on fades it in too.
"""

from __future__ import annotations

import numpy as np

from ..qp import Objective
from ..state import RobotState
from .base import Task


class VisualTask(Task):
    def __init__(self, name: str, weight: float, cols: slice, n_rows: int, nv: int, fade_s: float, dt: float):
        super().__init__(weight, cols)
        self.name = name
        self.fade_step = dt / fade_s if fade_s > 0 else 1.0
        self.fade = 0.0  # 0: faded out, 1: full weight
        self.visible = False
        self._zero = Objective(name, np.zeros((n_rows, nv)), np.zeros(n_rows), 0.0, cols)
        self._objective = Objective(name, self._zero.J, self._zero.r, 0.0, cols)

    def _set_visible(self, visible: bool) -> None:
        self.visible = visible
        if not self.enabled:  # faded out while off (it had ramped to 1: switched on at full weight)
            self.fade = 0.0
            return
        step = self.fade_step if visible else -self.fade_step
        self.fade = min(max(self.fade + step, 0.0), 1.0)

    def terms(self, state: RobotState) -> tuple[np.ndarray, np.ndarray]:
        """(Je, ë* − drift): the least-squares rows of eq. 14."""
        raise NotImplementedError

    def objective(self, state: RobotState) -> Objective:
        if self.fade <= 0.0 or not self.has_feature():
            return self._zero
        o = self._objective
        o.J, o.r = self.terms(state)
        o.weight = self.weight * self.fade
        return o

    def has_feature(self) -> bool:
        raise NotImplementedError
