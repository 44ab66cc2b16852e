"""Record start/stop in the UI: the session written as a headless run would be, and replayable.

A recording starts from a freshly built scenario (the runner rebuilds it), so its first tick is
the first tick of a headless run of the same config. What the user then does to the run goes
into the saved ``config.yaml`` as the config's own script: every marker drag and "bring the
marker back" is a zero-duration target move at the tick it was applied, "play script" adds the
scenario's moves shifted to that tick, every hand-goal drag is a hand goal, and the first push
is the config's push (the config holds one: later pushes are refused while recording). Gains and
toggles are locked while recording (they are already in the config, folded in at the build).
So ``python app.py --headless --config DIR/config.yaml --out NEW`` replays the session tick for
tick; the test compares the two logs.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..config import RunConfig, config_from_data, to_plain
from ..headless import RecordedRun
from ..record import prepare_output_dir


def new_run_dir(runs_dir: Path, stem: str) -> Path:
    """A new, empty folder ``runs_dir/stem-YYYYmmdd-HHMMSS[-n]`` (never an existing one)."""
    runs_dir = Path(runs_dir)
    base = f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    for n in range(1000):
        path = runs_dir / (base if n == 0 else f"{base}-{n}")
        if not path.exists():
            return prepare_output_dir(path, option="--runs")
    raise FileExistsError(f"{runs_dir}: no free folder name for {base}")


class SessionRecording:
    """The outputs of a UI session (vsdemo.headless.RecordedRun) plus the script of what the
    user did. ``loop`` must be freshly built (tick 0)."""

    def __init__(self, loop, runs_dir: Path):
        if loop.tick != 0:
            raise ValueError("a recording starts from a freshly built scenario")
        self.loop = loop
        self.out_dir = new_run_dir(runs_dir, f"ui-{loop.cfg.scenario}")
        self.run = RecordedRun(loop, self.out_dir)
        self.moves: list[dict] = []   # target.moves of the saved config
        self.goals: list[dict] = [to_plain(g) for g in loop.cfg.hand.goals]
        self.push: dict | None = None

    @property
    def can_push(self) -> bool:
        """The config holds one push: the scenario's own, or the user's first."""
        return self.push is None and not self.loop.cfg.push.enabled

    def _cut(self, t: float) -> None:
        """The user took the target over at t: scripted moves not yet started are void."""
        self.moves = [m for m in self.moves if m["t_s"] <= t]

    def target_moved(self, t: float, position_m) -> None:
        self._cut(t)
        self.moves.append({"t_s": t, "position_m": [float(c) for c in position_m], "duration_s": 0.0})

    def script_played(self, t: float, start_m, moves) -> None:
        """"Play script" at t: a step to the script's start, then its moves shifted by t."""
        self.target_moved(t, start_m)
        self.moves += [{"t_s": m.t_s + t, "position_m": list(m.position_m), "duration_s": m.duration_s}
                       for m in moves]

    def hand_goal_moved(self, t: float, position_m, rpy_rad) -> None:
        self.goals = [g for g in self.goals if g["t_s"] <= t]
        self.goals.append({"t_s": t, "position_m": list(position_m), "rpy_rad": list(rpy_rad)})

    def pushed(self, t: float, force_N, duration_s: float) -> None:
        if not self.can_push:
            raise ValueError("a recording holds one push (the config's push section)")
        self.push = {"enabled": True, "time_s": t, "duration_s": duration_s,
                     "force_N": [float(f) for f in force_N]}

    def after_tick(self) -> None:
        self.run.after_tick()

    def config(self) -> RunConfig:
        """The loop's config with the session's script: what a headless replay runs."""
        data = to_plain(self.loop.cfg)
        data["duration_s"] = max(self.loop.t, self.loop.dt)
        data["target"]["moves"] = self.moves
        data["target"]["hidden_intervals_s"] = []  # the UI never hides the target
        data["hand"]["goals"] = self.goals
        if self.push is not None:
            data["push"] = self.push
        return config_from_data(data)

    def finish(self, reason: str = "") -> dict:
        """Write config.yaml (with the script), the summary and the figures; returns the summary."""
        return self.run.finish(reason == "", reason, self.config())


def replay_command(out_dir: Path) -> str:
    return f"python app.py --headless --config {out_dir}/config.yaml --out {out_dir}-replay"
