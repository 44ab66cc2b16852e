"""Typed, validated configuration.

The values live in YAML only: ``configs/default.yaml`` holds every field (commented, or by its section),
``configs/scenarios/<name>.yaml`` overrides some of them, ``--set a.b=value`` overrides any.
The dataclasses below hold the *types and allowed ranges*; they have no defaults, so a value
can never silently come from code instead of the YAML a user reads. The robot's own facts
(frames, limits, posture) are in ``configs/robots/<name>.yaml`` and validated the same way.

Every error is a :class:`ConfigError` whose message is one line naming the field, e.g.
``controller.com.kp: must be in [0.0, 100000.0], got -1.0``; the CLI prints it and exits with code 2.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Literal

import yaml

from .camera import image_edges_px

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


class ConfigError(ValueError):
    """A bad config value or file; the message is one line naming the field."""


def bounded(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False):
    """A dataclass field whose numeric value must lie in [lo, hi] (or (lo, hi] with lo_open)."""
    return dataclasses.field(metadata={"lo": lo, "hi": hi, "lo_open": lo_open})


def positive():
    return bounded(0.0, lo_open=True)


def nonneg():
    return bounded(0.0)


# --------------------------------------------------------------------------- schema: robot


@dataclasses.dataclass(frozen=True)
class SoleConfig:
    half_length_m: float = positive()     # along the foot's x
    half_width_m: float = positive()      # along the foot's y
    thickness_m: float = positive()
    center_in_ankle_m: tuple[float, float, float]  # sole bottom centre in the ankle link frame


@dataclasses.dataclass(frozen=True)
class MarkerDotConfig:
    position_m: tuple[float, float, float]   # dot centre in the marker's parent link frame
    color: Literal["green", "blue", "yellow", "magenta", "cyan"]


@dataclasses.dataclass(frozen=True)
class MarkerConfig:
    parent_link: str
    dot_radius_m: float = bounded(0.002, 0.1)
    dots: list[MarkerDotConfig]


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    name: str
    urdf_package: str                     # Python package that ships the URDF
    urdf_attribute: str                   # attribute of that package holding the URDF path
    mesh_package_dirs_from: str           # how package:// is resolved: "package_parent"
    locked_joints: list[str]
    feet: dict[str, str]                  # contact name -> link name
    hands: dict[str, str]
    camera_frame: str
    camera_horizontal_fov_rad: float = positive()
    camera_near_m: float = positive()
    camera_far_m: float = positive()
    torso_link: str
    base_link: str
    sole: SoleConfig
    half_sitting: dict[str, float]        # joint name -> angle [rad]; others 0
    flatten_feet_joints: dict[str, list[str]]  # foot -> [ankle roll joint, ankle pitch joint]
    torque_limit_scale: float = bounded(0.0, 1.0, lo_open=True)
    torque_limits_Nm: dict[str, float]    # overrides of the URDF's effort limits
    velocity_limit_scale: float = bounded(0.0, 1.0, lo_open=True)
    markers: dict[str, MarkerConfig]      # coloured dots added to the URDF (hand pose by vision)
    self_collision_pairs: list[tuple[str, str]]  # link pairs kept apart (convex hulls)
    position_gain: float = positive()     # PyBullet POSITION_CONTROL positionGain (position mode)
    velocity_gain: float = positive()     # PyBullet POSITION_CONTROL velocityGain (position mode)


# --------------------------------------------------------------------------- schema: run


@dataclasses.dataclass(frozen=True)
class SimConfig:
    dt_control_s: float = bounded(0.0005, 0.05)
    physics_substeps: int = bounded(1, 50)
    command: Literal["torque", "position"]
    ground_friction: float = positive()
    solver_iterations: int = bounded(1, 500)
    fall_base_height_band_m: tuple[float, float]  # base z must stay inside [lo, hi]
    fall_max_tilt_rad: float = bounded(0.0, 3.2, lo_open=True)


def damping_from_ratio(kp: float, damping_ratio: float) -> float:
    """b of eq. 12 from the stiffness k and the damping ratio ζ: b = 2 ζ √k (ζ = 1: critical)."""
    return 2.0 * damping_ratio * kp ** 0.5


def ratio_from_damping(kp: float, kd: float) -> float:
    """ζ = b / (2 √k), the inverse of :func:`damping_from_ratio` (0 without stiffness)."""
    return kd / (2.0 * kp ** 0.5) if kp > 0 else 0.0


# Upper ends of a task's gains: far above any scenario's (and the UI's ranges), so that only a
# value no task could use is refused, not one a user might try.
KP_MAX = 1e5                # [1/s²]: ω = 316 rad/s, more than a 5 ms loop can follow
DAMPING_RATIO_MAX = 100.0
WEIGHT_MAX = 1e6            # the CoM has 1000; weights near 1e5 already slow DAQP (conditioning)


@dataclasses.dataclass(frozen=True)
class GainsConfig:
    """A task's gains (eq. 12, 32); also the base of the visual tasks' configs."""

    kp: float = bounded(0.0, KP_MAX)                      # stiffness k of eq. 12 [1/s^2]
    damping_ratio: float = bounded(0.0, DAMPING_RATIO_MAX)  # b = 2 * damping_ratio * sqrt(k); 1 = critical
    weight: float = bounded(0.0, WEIGHT_MAX)              # w_i of eq. 32

    @property
    def kd(self) -> float:
        return damping_from_ratio(self.kp, self.damping_ratio)


@dataclasses.dataclass(frozen=True)
class ContactConfig:
    friction_coefficient: float = positive()   # mu of the linearized cone (below the sim's)
    min_normal_force_N: float = nonneg()       # per contact point
    foot_acceleration_damping: float = nonneg()  # J qdd + Jdot qd = -k J qd on contacting feet
    force_regularization_weight: float = nonneg()


@dataclasses.dataclass(frozen=True)
class JointLimitsConfig:
    interactive_fraction: float = bounded(0.0, 0.5, lo_open=True)  # d_i as a fraction of the range
    safety_fraction: float = bounded(0.0, 0.5)                      # d_s as a fraction of the range
    damper_gain_rad_s: float = positive()                           # xi of the velocity damper
    enabled_torque_limits: bool


@dataclasses.dataclass(frozen=True)
class SelfCollisionConfig:
    enabled: bool
    safety_distance_m: float = positive()       # d_s: approach speed reaches 0; closer: pushed apart
    interactive_distance_m: float = positive()  # d_i > d_s: the damper row activates below this
    damper_gain_m_s: float = positive()         # ξ: approach speed allowed at d_i


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    solver: Literal["daqp", "osqp"]
    osqp_eps: float = positive()
    osqp_force_scale_N: float = positive()
    com: GainsConfig
    base_orientation: GainsConfig
    posture: GainsConfig
    contacts: ContactConfig
    joint_limits: JointLimitsConfig
    self_collision: SelfCollisionConfig
    acceleration_regularization: float = nonneg()
    fallback_damping: float = nonneg()     # on a failed solve: qdd = -fallback_damping * qd


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    enabled: bool
    width_px: int = bounded(16, 4096)
    height_px: int = bounded(16, 4096)
    rate_hz: float = bounded(0.0, 1000.0, lo_open=True)
    shadows: bool
    pipeline: Literal["serial", "lockstep"]   # lockstep: rendered by a second process, one frame late


@dataclasses.dataclass(frozen=True)
class VisionConfig:
    pixel_noise_std_px: float = bounded(0.0, 20.0)
    hold: Literal["predict", "zoh"]


@dataclasses.dataclass(frozen=True)
class MoveConfig:
    t_s: float = nonneg()
    position_m: tuple[float, float, float]
    duration_s: float = nonneg()


@dataclasses.dataclass(frozen=True)
class TargetConfig:
    enabled: bool
    radius_m: float = bounded(0.005, 1.0)
    start_m: tuple[float, float, float]
    moves: list[MoveConfig]
    hidden_intervals_s: list[tuple[float, float]]


@dataclasses.dataclass(frozen=True)
class GazeConfig(GainsConfig):
    enabled: bool
    desired_px: tuple[float, float] | None
    use_Le_dot: bool
    fade_s: float = nonneg()
    converged_below: float = positive()   # ‖e‖∞ (normalized) counted as converged


@dataclasses.dataclass(frozen=True)
class PoseMoveConfig:
    t_s: float = nonneg()
    position_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]     # roll, pitch, yaw (world axes, R = Rz Ry Rx)


@dataclasses.dataclass(frozen=True)
class HandConfig(GainsConfig):
    enabled: bool
    hand: str                               # robot config hands.<name> (also its marker name)
    max_pull_m_s2: float = positive()       # the spring's pull k·e saturates at these sizes
    max_pull_rad_s2: float = positive()
    use_Le_dot: bool
    fade_s: float = nonneg()
    pose_source: Literal["vision", "model"]  # vision: marker + solvePnP | model: open loop (FK)
    goals: list[PoseMoveConfig]             # the goal frame d, moved at each t_s
    converged_below_m: float = positive()
    converged_below_rad: float = positive()
    gaze_on_hand: bool                      # the gaze task (if enabled) centres the wrist (eye-to-hand)


@dataclasses.dataclass(frozen=True)
class JointAngleConfig:
    joint: str
    angle_rad: float


@dataclasses.dataclass(frozen=True)
class ModelErrorConfig:
    enabled: bool
    joint: str
    offset_rad: float                       # added to the joint angle in the controller's model only


@dataclasses.dataclass(frozen=True)
class ImageBoundConfig:
    enabled: bool
    safety_px: float = bounded(0.0, 1000.0)        # δ_s (eq. 30), converted with the intrinsics
    interactive_px: float = bounded(0.0, 1000.0)   # δ_i > δ_s
    xi: float = positive()                          # ξ: displacement per control step (normalized)
    xi_off: float = nonneg()                        # ξ_off (normalized, per step)
    hard: bool                                      # slacks only when the QP is infeasible without them
    slack_weight: float = positive()                # eq. 15: w of the slack
    use_Le_dot: bool


@dataclasses.dataclass(frozen=True)
class LandmarkConfig:
    enabled: bool
    position_m: tuple[float, float, float]
    radius_m: float = bounded(0.005, 1.0)
    color: Literal["green", "blue", "yellow", "magenta", "cyan"]


@dataclasses.dataclass(frozen=True)
class WallConfig:
    enabled: bool
    center_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]
    edge_start_m: tuple[float, float, float]   # the edge closest to the robot (known a priori)
    edge_end_m: tuple[float, float, float]
    edge_points: int = bounded(2, 200)          # N point features sampled along the edge


PUSH_MAX_N = 300.0  # the largest push a config (or the UI's slider) may ask; JVRC-1 survives ~100 N


@dataclasses.dataclass(frozen=True)
class PushConfig:
    enabled: bool
    time_s: float = nonneg()
    duration_s: float = nonneg()
    force_N: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class RunConfig:
    scenario: str
    robot: str
    duration_s: float = bounded(0.0, 86400.0, lo_open=True)  # a day at most: a typo must not fill the disk
    seed: int = nonneg()
    sim: SimConfig
    controller: ControllerConfig
    push: PushConfig
    camera: CameraConfig
    vision: VisionConfig
    target: TargetConfig
    gaze: GazeConfig
    hand: HandConfig
    model_error: ModelErrorConfig
    initial_posture: list[JointAngleConfig]  # joint angles replacing half-sitting's (start + posture task)
    fov: ImageBoundConfig
    occlusion: ImageBoundConfig
    landmark: LandmarkConfig
    wall: WallConfig


# --------------------------------------------------------------------------- loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (it keeps the last one)."""

    def construct_mapping(self, node, deep=False):
        own = [k for k, _ in node.value if k.tag != "tag:yaml.org,2002:merge"]  # (`<<:` may override)
        keys = [self.construct_object(k, deep=deep) for k in own]
        for i, key in enumerate(keys):
            if key in keys[:i]:
                mark = own[i].start_mark
                raise ConfigError(f"{mark.name} (line {mark.line + 1}): {key} given twice")
        return super().construct_mapping(node, deep=deep)


def read_yaml(path: Path) -> dict:
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, not a config file")
    if not path.is_file():
        raise ConfigError(f"{path}: no such config file")
    try:
        with path.open(encoding="utf-8") as f:
            data = yaml.load(f, Loader=_UniqueKeyLoader) or {}
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read it as a text file ({type(exc).__name__})") from None
    except yaml.YAMLError as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise ConfigError(f"{path}{where}: not valid YAML") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    return data


def merge(base: dict, override: dict, path: str = "") -> dict:
    """Deep-merge ``override`` into a copy of ``base``; unknown keys are rejected."""
    out = dict(base)
    for key, value in override.items():
        name = f"{path}{key}"
        if key not in base:
            raise ConfigError(f"{name}: unknown config field{_did_you_mean(key, base, path)}")
        if isinstance(base[key], dict) and isinstance(value, dict):
            out[key] = merge(base[key], value, name + ".")
        else:
            out[key] = value
    return out


def _did_you_mean(key, known, path: str) -> str:
    """"; did you mean camera.width_px?" for a near miss among the ``known`` names, else ""."""
    close = difflib.get_close_matches(str(key), [str(k) for k in known], n=1, cutoff=0.6)
    return f"; did you mean {path}{close[0]}?" if close else ""


def apply_overrides(data: dict, assignments: list[str]) -> dict:
    """Apply ``a.b.c=value`` strings; the value is parsed as YAML (so 1e-3, true, [1, 2] work)."""
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE, FIELD like controller.com.kp")
        key, raw = item.split("=", 1)
        if not all(part.strip() for part in key.split(".")):
            raise ConfigError(f"--set {item!r}: expected FIELD=VALUE, FIELD like controller.com.kp")
        if key.strip() == "scenario":  # the name alone would not load the scenario's file
            raise ConfigError("--set scenario: choose a scenario with --scenario NAME")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}: cannot parse value {raw!r}") from None
        nested: Any = value
        for part in reversed(key.strip().split(".")):
            nested = {part: nested}
        data = merge(data, nested)
    return data


def build(cls: type, data: Any, path: str = ""):
    """Validate ``data`` against dataclass ``cls`` (types, ranges, no unknown/missing keys)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path.rstrip('.') or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ConfigError(f"{path}{key}: unknown config field{_did_you_mean(key, fields, path)}")
    values = {}
    for name, field in fields.items():
        full = f"{path}{name}"
        if name not in data:
            raise ConfigError(f"{full}: missing config field")
        value = _convert(hints[name], data[name], full)
        _check_range(field, value, full)
        values[name] = value
    return cls(**values)


def _convert(tp: Any, value: Any, path: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path + ".")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-5 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: must be a number, got {value!r}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{path}: must be a finite number, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{path}: must be a list of {len(args)} values, got {value!r}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{path}: must be a list, got {value!r}")
        return [_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: must be a mapping, got {value!r}")
        return {_convert(args[0], k, path): _convert(args[1], v, f"{path}.{k}") for k, v in value.items()}
    raise TypeError(f"unsupported config type {tp!r} at {path}")


def _check_range(field: dataclasses.Field, value: Any, path: str) -> None:
    meta = field.metadata
    if not meta or not isinstance(value, (int, float)):
        return
    lo, hi, lo_open = meta["lo"], meta["hi"], meta["lo_open"]
    if isinstance(value, int):  # an integer field: its bounds said as integers (">= 0", not ">= 0.0")
        lo, hi = (b if b is None or b != int(b) else int(b) for b in (lo, hi))
    below = lo is not None and (value <= lo if lo_open else value < lo)
    above = hi is not None and value > hi
    if not (below or above):
        return
    if lo is not None and hi is not None:
        allowed = f"in {'(' if lo_open else '['}{lo}, {hi}]"
    elif lo is not None:
        allowed = f"{'>' if lo_open else '>='} {lo}"
    else:
        allowed = f"<= {hi}"
    raise ConfigError(f"{path}: must be {allowed}, got {value!r}")


def _check_relations(cfg: RunConfig) -> None:
    """Cross-field rules that a single field's range cannot express."""
    jl = cfg.controller.joint_limits
    if jl.safety_fraction >= jl.interactive_fraction:
        raise ConfigError(
            "controller.joint_limits.safety_fraction: must be < interactive_fraction "
            f"({jl.interactive_fraction}), got {jl.safety_fraction}"
        )
    if cfg.duration_s < cfg.sim.dt_control_s - 1e-12:
        raise ConfigError(f"duration_s: must be at least one control period ({cfg.sim.dt_control_s:g} s), "
                          f"got {cfg.duration_s:g}")
    if cfg.camera.enabled and cfg.camera.rate_hz * cfg.sim.dt_control_s > 1.0 + 1e-9:  # frames at control ticks
        raise ConfigError(f"camera.rate_hz: at most one frame per control period ({1.0 / cfg.sim.dt_control_s:g} Hz), "
                          f"got {cfg.camera.rate_hz:g}")
    physics_dt_s = cfg.sim.dt_control_s / cfg.sim.physics_substeps
    if cfg.sim.command == "position" and physics_dt_s > 0.001 + 1e-12:
        raise ConfigError(  # PyBullet's stiff joint servos: with 5 ms steps the robot fell (README)
            f"sim.command: position needs physics steps of at most 1 ms, got {physics_dt_s * 1e3:g} ms; "
            f"set sim.physics_substeps >= {math.ceil(cfg.sim.dt_control_s / 0.001 - 1e-9)}"
        )
    for i, (t0, t1) in enumerate(cfg.target.hidden_intervals_s):
        if not 0 <= t0 < t1:
            raise ConfigError(f"target.hidden_intervals_s[{i}]: need 0 <= start < end, got [{t0}, {t1}]")
    if cfg.gaze.enabled and not cfg.camera.enabled:
        raise ConfigError("gaze.enabled: needs camera.enabled")
    if cfg.gaze.enabled and not (cfg.target.enabled or (cfg.hand.enabled and cfg.hand.gaze_on_hand)):
        raise ConfigError("gaze.enabled: needs target.enabled, or hand.enabled with hand.gaze_on_hand")
    if cfg.hand.enabled and cfg.hand.pose_source == "vision" and not cfg.camera.enabled:
        raise ConfigError("hand.pose_source: vision needs camera.enabled")
    if cfg.hand.enabled and not cfg.hand.goals:
        raise ConfigError("hand.goals: needs at least one goal when hand.enabled")
    for i in range(1, len(cfg.hand.goals)):  # the goal in force is the last one whose t_s has passed
        if cfg.hand.goals[i].t_s < cfg.hand.goals[i - 1].t_s:
            raise ConfigError(f"hand.goals[{i}].t_s: goals must be in time order, got {cfg.hand.goals[i].t_s} "
                              f"after {cfg.hand.goals[i - 1].t_s}")
    width, height = cfg.camera.width_px, cfg.camera.height_px
    if cfg.gaze.desired_px is not None:
        u, v = cfg.gaze.desired_px
        u_lo, v_lo, u_hi, v_hi = image_edges_px(width, height)
        if not (u_lo <= u <= u_hi and v_lo <= v <= v_hi):
            raise ConfigError(f"gaze.desired_px: must be inside the {width}x{height} image "
                              f"([{u_lo:g}, {u_hi:g}] x [{v_lo:g}, {v_hi:g}] px), got [{u}, {v}]")
    for name in ("fov", "occlusion"):
        b = getattr(cfg, name)
        if b.interactive_px <= b.safety_px:
            raise ConfigError(f"{name}.interactive_px: must be > safety_px ({b.safety_px}), got {b.interactive_px}")
        # The field of view's zones lie inside the image: wider than half of it, two opposite
        # edges' zones would overlap (the occlusion's lie outside: no such limit)
        if name == "fov" and b.enabled and b.interactive_px >= min(width, height) / 2:
            raise ConfigError(f"{name}.interactive_px: must be < half the {width}x{height} image's smaller side "
                              f"({min(width, height) / 2:g}), got {b.interactive_px}")
        if b.enabled and not cfg.camera.enabled:
            raise ConfigError(f"{name}.enabled: needs camera.enabled")
    if cfg.occlusion.enabled and not cfg.wall.enabled:
        raise ConfigError("occlusion.enabled: needs wall.enabled (the occluder)")
    if cfg.wall.enabled and min(cfg.wall.half_extents_m) <= 0:
        raise ConfigError(f"wall.half_extents_m: must all be > 0, got {list(cfg.wall.half_extents_m)}")
    sc = cfg.controller.self_collision
    if sc.safety_distance_m >= sc.interactive_distance_m:
        raise ConfigError(
            "controller.self_collision.safety_distance_m: must be < interactive_distance_m "
            f"({sc.interactive_distance_m}), got {sc.safety_distance_m}"
        )
    push_N = math.hypot(*cfg.push.force_N)
    if push_N > PUSH_MAX_N:
        raise ConfigError(f"push.force_N: its norm must be at most {PUSH_MAX_N:g} N, got {push_N:g}")
    lo, hi = cfg.sim.fall_base_height_band_m
    if lo >= hi:
        raise ConfigError(f"sim.fall_base_height_band_m: lower must be < upper, got [{lo}, {hi}]")


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / "scenarios").glob("*.yaml"))


def scenario_description(name: str) -> str:
    """The first sentence of the scenario file's header comment, its leading name left out."""
    lines = []
    for line in (CONFIG_DIR / "scenarios" / f"{name}.yaml").read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    text = re.sub(rf"^{re.escape(name)}\b[\s:]*", "", " ".join(lines).strip())
    for stop in re.finditer(r"\.\s", text):
        if not re.search(r"\b(sec|secs|fig|figs|eq|eqs|al|cf|vs|e\.g|i\.e)$", text[:stop.start()], re.I):
            return text[:stop.start() + 1]  # not at "Sec. III", "Fig. 2", "e.g. this"
    return text


def resolve_run_data(
    scenario: str | None = None,
    config_file: Path | None = None,
    assignments: list[str] | None = None,
) -> dict:
    """default.yaml <- a config file (``config_file``, e.g. a recorded run's config.yaml) <- the
    scenario's file <- --set, each if given, later ones overriding earlier ones; returns the raw
    merged dict. Without ``scenario``, a config file that names one (``scenario: gaze``) starts
    from that scenario's file instead: default.yaml <- its file <- the config file <- --set (a
    partial file had run with none of its scenario's settings; a recorded run's full config,
    written by this version, sets every field, so it replays as it is; one of an older version
    takes the fields it lacks from its scenario's file)."""
    data = read_yaml(CONFIG_DIR / "default.yaml")
    if config_file is not None:
        user = read_yaml(config_file)
        named = user.get("scenario")
        if scenario is None and isinstance(named, str) and named in available_scenarios():
            data = merge(data, _scenario_file(named))
        data = merge(data, user)
    if scenario is not None:
        data = merge(data, _scenario_file(scenario))
    return apply_overrides(data, assignments or [])


def _scenario_file(scenario: str) -> dict:
    if scenario not in available_scenarios():
        raise ConfigError(f"unknown scenario {scenario!r}; choose one of: {', '.join(available_scenarios())}")
    return read_yaml(CONFIG_DIR / "scenarios" / f"{scenario}.yaml")


def load_run_config(
    scenario: str | None = None,
    config_file: Path | None = None,
    assignments: list[str] | None = None,
) -> RunConfig:
    return config_from_data(resolve_run_data(scenario, config_file, assignments))


def config_from_data(data: dict) -> RunConfig:
    """A checked RunConfig from complete raw data (e.g. ``to_plain`` of a config, modified)."""
    cfg = build(RunConfig, data)
    if cfg.scenario not in available_scenarios():  # (e.g. a config file's own scenario: field)
        raise ConfigError(f"scenario: unknown scenario {cfg.scenario!r}; "
                          f"choose one of: {', '.join(available_scenarios())}")
    _check_relations(cfg)
    return cfg


def load_robot_config(name: str) -> RobotConfig:
    known = sorted(p.stem for p in (CONFIG_DIR / "robots").glob("*.yaml"))
    if name not in known:  # a name, not a path
        raise ConfigError(f"unknown robot {name!r}; choose one of: {', '.join(known)}")
    path = CONFIG_DIR / "robots" / f"{name}.yaml"
    cfg = build(RobotConfig, read_yaml(path), f"robots/{name}.")
    for hand, marker in cfg.markers.items():  # the PBVS task measures the marker's link, servoes the hand's
        if hand in cfg.hands and marker.parent_link != cfg.hands[hand]:
            raise ConfigError(f"robots/{name}.markers.{hand}.parent_link: must be the hand's link "
                              f"{cfg.hands[hand]!r} (hands.{hand}), got {marker.parent_link!r}")
    return cfg


def to_plain(obj: Any) -> Any:
    """A config dataclass as plain YAML-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items()}
    return obj
