"""UI -> loop: the locked :class:`Commands` object UI callbacks write, and the range checks every
value from a client passes before it gets there (a client may send anything)."""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import pinocchio as pin

from ..config import PUSH_MAX_N

TARGET_BOX_M = ((-3.0, 3.0), (-3.0, 3.0), (0.0, 2.5))  # targets and hand goals are clamped into this box
PUSH_DURATION_S = 0.2
# The gains the UI may set: (k, damping ratio, weight) ranges, per task where TASK_GAIN_RANGES
# says so (gain_ranges). A random user of the UI
# (benchmarks/ui_monkey.py) felled the robot with gains in wider ranges (4-7 s runs from a
# (re)start, 160x120 camera; joint speeds at worst; the undamped and the stiff hand measured
# while the hand's error, not its pull, was capped):
# - damping ratio below 0.5: the hand undamped (k 20-200, ζ 0) drove a leg joint to 39-100 rad/s
#   through the first contact's jolt, the QP went infeasible, the robot fell at k 50 and 200; at
#   ζ 0.5, no QP failure (and in gaze_occlusion: CoM and base orientation k up to 200, weight 3000,
#   the gaze the same);
# - the posture's weight above 10: at 200 a leg joint went to 37-44 rad/s and the QP infeasible
#   (stand, self_collision), 600 felled the standing robot, 100 did with no damping (k or ζ 0);
#   at 10 nothing moved faster than the jolt itself (2.8 rad/s), whatever its k and ζ. It stays
#   far below the CoM's 1000 (the pseudo-hierarchy of eq. 33 the balance relies on);
# - the visual tasks' weight above 300 (the base orientation's): the hand at weight 3000 (k 50,
#   ζ 0.5) reaching for a goal behind the robot swung the other arm to 9 rad/s and fell it; at
#   1000, 9.4 rad/s; at 300, 1.8-5.9 rad/s for goals behind, above and at the floor;
# - the hand's stiffness above 50: at 154 (ζ 1, weight 3000) a QP failure, 18.5 rad/s;
# - the balance tasks weakened: base orientation and posture weights 0 (no push), the posture's
#   weight 0 or the CoM's stiffness 0 (k 0 is no damping either) with a 90-100 N push. The UI
#   keeps them where standing survived 0.2 s pushes of 100 N forward, backward and sideways (the
#   defaults do): CoM k ≥ 10 and weight ≥ 300, base orientation k ≥ 20 and weight ≥ 300 (k 10,
#   or k 5 and weight 100, fell forward and backward), posture k ≥ 1 and weight ≥ 0.1; all at
#   ζ 0.5 and together. Weaker balance is for a config (--set), not a slider;
# - the CoM's stiffness above 50: at 200 (ζ 3, weight 1308) the hand scenario (position mode)
#   fell reaching for four goals in turn; at 100 and 50 it did not (50 also at ζ 1, weight 3000);
# - the CoM's damping ratio above 2: at k 50 and ζ 2.5 or 3, the hand scenario reaching down to
#   (0.35, −0.2, 0.35) m and pushed 60 N to its right fell in 3 of 4 runs (push at 5 or 6 s); at ζ 2
#   none of 14 runs fell (that goal and two others near the feet, pushes in 4 directions), nor at
#   k 20 or 35 up to ζ 3.
GAIN_RANGES = {"k": (0.0, 200.0), "zeta": (0.5, 3.0), "w": (0.0, 3000.0)}
GAIN_TASKS = ("gaze", "hand", "com", "base_orientation", "posture")
TASK_GAIN_RANGES = {  # where a task's range differs from GAIN_RANGES
    "gaze": {"w": (0.0, 300.0)},
    "hand": {"k": (0.0, 50.0), "w": (0.0, 300.0)},
    "com": {"k": (10.0, 50.0), "zeta": (0.5, 2.0), "w": (300.0, 3000.0)},
    "base_orientation": {"k": (20.0, 200.0), "w": (300.0, 3000.0)},
    "posture": {"k": (1.0, 200.0), "w": (0.1, 10.0)},
}

# What the UI switches on and off. Tasks and constraints switch live; the modelling error
# (a joint offset in the controller's model, paper IV-B) rebuilds the scenario.
TOGGLES = ("gaze", "hand", "fov", "occlusion", "self_collision", "use_Le_dot", "model_error")
TOGGLE_LABELS = {  # the checkboxes' labels (and the rebuild notices')
    "gaze": "Gaze task (IBVS, eq. 14)", "hand": "Hand task (PBVS, eq. 14)",
    "fov": "Field of view (eq. 23)", "occlusion": "Occlusion avoidance (eq. 24)",
    "self_collision": "Self-collision", "use_Le_dot": "L̇e term (eq. 14)",
    "model_error": "Modelling error (IV-B, rebuilds)",
}


def gain_ranges(task: str) -> tuple[tuple[float, float], ...]:
    """(k, damping ratio, weight) ranges of ``task``'s gains in the UI."""
    own = TASK_GAIN_RANGES.get(task, {})
    return tuple(own.get(name, default) for name, default in GAIN_RANGES.items())


class Commands:
    """The only thing UI callbacks write: settings (latest value wins) and one-shot events.

    Thread-safe; :meth:`take` hands both to the loop at the start of a tick and clears the
    events. Keys: see :meth:`vsdemo.ui.runner.RealTimeRunner._apply_setting` and ``_apply_event``.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._settings: dict[Any, Any] = {}
        self._events: list[tuple[str, Any]] = []

    def set(self, key, value) -> None:
        with self._lock:
            self._settings[key] = value

    def event(self, name: str, value: Any = None) -> None:
        with self._lock:
            self._events.append((name, value))

    def put(self, message: tuple) -> None:
        """Apply one ("set", key, value) or ("event", name, value) message (from a queue)."""
        kind, key, value = message
        if kind == "set":
            self.set(key, value)
        elif kind == "event":
            self.event(key, value)

    def take(self) -> tuple[dict, list]:
        with self._lock:
            settings, events = dict(self._settings), self._events
            self._settings, self._events = {}, []
            return settings, events


class QueueCommands:
    """The UI side of :class:`Commands` when the loop runs in a child process."""

    def __init__(self, queue):
        self._queue = queue

    def set(self, key, value) -> None:
        self._queue.put(("set", key, value))

    def event(self, name: str, value: Any = None) -> None:
        self._queue.put(("event", name, value))


# ------------------------------------------------------------------------------ range checks


def finite_vector(value, n: int) -> np.ndarray | None:
    """``value`` as n finite floats, or None (wrong shape, NaN, not numbers)."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        return None
    return a


def clamp_target(p) -> np.ndarray | None:
    """A position from a client, clamped into TARGET_BOX_M; None if not 3 finite numbers."""
    a = finite_vector(p, 3)
    if a is None:
        return None
    return np.array([min(max(a[i], lo), hi) for i, (lo, hi) in enumerate(TARGET_BOX_M)])


def clamp_gains(value, task: str) -> tuple[float, float, float] | None:
    a = finite_vector(value, 3)
    if a is None:
        return None
    return tuple(float(min(max(x, lo), hi)) for x, (lo, hi) in zip(a, gain_ranges(task)))


def clamp_push(value) -> np.ndarray | None:
    """A push force [N] from a client, its norm capped at PUSH_MAX_N."""
    f = finite_vector(value, 3)
    if f is None:
        return None
    n = float(np.linalg.norm(f))
    return f * (PUSH_MAX_N / n) if n > PUSH_MAX_N else f


def hand_goal_from_client(value) -> tuple[tuple, tuple] | None:
    """A PBVS goal (position, wxyz quaternion) from the gizmo -> (position_m, rpy_rad) as the
    config stores goals (hand.goals), or None if it is not 3 + 4 finite numbers.

    The orientation goes through roll-pitch-yaw here so that the goal the loop uses is exactly
    the one a recorded config rebuilds (``rpyToMatrix(rpy)``): a recorded session replays
    bit for bit."""
    a = finite_vector(value, 7)
    if a is None:
        return None
    p = clamp_target(a[:3])
    w, x, y, z = a[3:]
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < 1e-9:
        return None
    R = pin.Quaternion(w / norm, x / norm, y / norm, z / norm).toRotationMatrix()
    rpy = pin.rpy.matrixToRpy(R)
    return tuple(float(c) for c in p), tuple(float(c) for c in rpy)
