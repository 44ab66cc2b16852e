"""The robot description: one processed URDF for pinocchio, the same merged for PyBullet.

Processing (done once, cached by content hash):
- ``package://`` mesh paths become absolute, so both tools find the meshes;
- every link without an ``<inertial>`` (or with zero mass) gets a tiny one (1e-4 kg, 1e-8 kg m^2)
  at its origin: PyBullet would give such links 1 kg (JVRC-1: 77.4 kg instead of 62.4 kg), and a
  zero-mass root would become a fixed base; the tiny inertial keeps both tools on the same masses;
- the feet's collision meshes become box soles (``sole`` in the robot config);
- the locked joints (fingers, at angle 0) become fixed joints, for both tools: pinocchio's model
  is then the one ``buildReducedModel`` would give, and PyBullet has no finger servos to solve
  (stiff servos held them before: the same rigid fingers, at ~1.6-2x the cost of a physics step).

The simulator's URDF (:func:`simulator_urdf_text`) is that URDF with every fixed joint's child
folded into the link of the movable joint above it: one PyBullet link per movable joint.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .config import ConfigError, RobotConfig, load_robot_config
from .vision import MARKER_RGB

TINY_MASS_KG = 1e-4
TINY_INERTIA = 1e-8


def source_urdf(cfg: RobotConfig) -> tuple[Path, Path]:
    """(URDF file, directory that ``package://<pkg>/`` stands for)."""
    try:
        module = importlib.import_module(cfg.urdf_package)
    except ImportError:
        raise ConfigError(
            f"robot {cfg.name}: Python package {cfg.urdf_package!r} is not installed "
            "(pip install -r requirements.txt)"
        ) from None
    urdf = Path(getattr(module, cfg.urdf_attribute))
    if cfg.mesh_package_dirs_from != "package_parent":
        raise ConfigError(f"robots/{cfg.name}.mesh_package_dirs_from: must be package_parent")
    return urdf, Path(module.__file__).resolve().parent.parent


def process_urdf_text(text: str, cfg: RobotConfig, package_root: Path) -> str:
    """The processed URDF (see module docstring) as a string."""
    text = text.replace("package://", str(package_root) + os.sep)
    root = ET.fromstring(text)
    joints = {joint.get("name"): joint for joint in root.iter("joint")}
    for name in cfg.locked_joints:
        if name not in joints:
            raise ConfigError(f"robots/{cfg.name}.locked_joints: unknown joint {name!r}")
        _lock(joints[name])
    for name, joint in joints.items():
        mimic = joint.find("mimic")
        if mimic is not None and mimic.get("joint") in cfg.locked_joints:
            raise ConfigError(f"robots/{cfg.name}.locked_joints: {name!r} mimics the locked "
                              f"{mimic.get('joint')!r}: lock it too")
    for link in root.iter("link"):
        inertial = link.find("inertial")
        mass = inertial.find("mass") if inertial is not None else None
        if mass is None or float(mass.get("value", "0")) <= 0.0:
            if inertial is not None:
                link.remove(inertial)
            link.insert(0, _tiny_inertial())
    feet = set(cfg.feet.values())
    for link in root.iter("link"):
        if link.get("name") in feet:
            for collision in link.findall("collision"):
                link.remove(collision)
            link.append(_sole_collision(cfg))
    for name, marker in cfg.markers.items():
        for i, dot in enumerate(marker.dots):
            root.append(_dot_link(f"{name}_dot{i}", dot.color, marker.dot_radius_m))
            joint = ET.SubElement(root, "joint", name=f"{name}_dot{i}_joint", type="fixed")
            ET.SubElement(joint, "origin", xyz=" ".join(map(repr, dot.position_m)), rpy="0 0 0")
            ET.SubElement(joint, "parent", link=marker.parent_link)
            ET.SubElement(joint, "child", link=f"{name}_dot{i}")
    # <sensor> elements are not URDF; both parsers ignore them, drop them to keep the file lean.
    for sensor in root.findall("sensor"):
        root.remove(sensor)
    return ET.tostring(root, encoding="unicode")


def simulator_urdf_text(text: str, model: pin.Model) -> str:
    """The processed URDF ``text`` with its fixed links merged, for PyBullet.

    Every link on a fixed joint (sensor and camera frames, locked fingers, marker dots) is folded
    into its host, the link of the first movable joint above it (or the root): its visuals and
    collisions move there with their origins composed, joints hanging from it are re-parented,
    and each host's inertial becomes the lumped one pinocchio computed from ``text`` (``model``:
    built from it; ``model.inertias[j]`` holds every body rigidly attached to joint j). PyBullet
    then solves a multibody of 32 links besides the base instead of 63 for JVRC-1: a physics step
    costs ~20 % less. (PyBullet's own URDF_MERGE_FIXED_LINKS drops the inertial origins it
    merges, bullet3 PR #4683: the base's CoM moved by 3.5 cm, the robot's by 4-8 mm.)

    Frames keep their poses: a host keeps its frame, which is its joint's frame, the one
    pinocchio places the merged link's frame in (:func:`link_hosts`, which Simulation.frame_links
    uses to find the merged links in the simulator).
    """
    root = ET.fromstring(text)
    links = {link.get("name"): link for link in root.findall("link")}
    child_of = {joint.find("child").get("link"): joint for joint in root.findall("joint")}
    link_of_joint = {joint.get("name"): link for link, joint in child_of.items()}
    root_link = next(name for name in links if name not in child_of)
    host = {name: (root_link if joint is None else link_of_joint[joint], T)  # (host link, pose in it)
            for name, (joint, T) in link_hosts(model).items()}
    for name, link in links.items():
        host_name, T_host_link = host[name]
        if host_name == name:
            continue
        for element in link.findall("visual") + link.findall("collision"):
            _set_origin(element, T_host_link * urdf_origin(element))
            links[host_name].append(element)
        root.remove(link)
    for joint in root.findall("joint"):
        if joint.get("type") == "fixed":
            root.remove(joint)
            continue
        parent = joint.find("parent")
        host_name, T_host_parent = host[parent.get("link")]
        if host_name != parent.get("link"):
            parent.set("link", host_name)
            _set_origin(joint, T_host_parent * urdf_origin(joint))
    for name, link in links.items():
        if host[name][0] == name:
            j = 1 if name == root_link else model.getJointId(child_of[name].get("name"))
            for inertial in link.findall("inertial"):
                link.remove(inertial)
            link.insert(0, _inertial(model.inertias[j]))
    return ET.tostring(root, encoding="unicode")


def link_hosts(model: pin.Model) -> dict[str, tuple[str | None, pin.SE3]]:
    """Every URDF link -> (the movable joint carrying it, None for the free flyer; the link's
    pose in that joint's frame). A link on a movable joint is at identity in it; a link on fixed
    joints at their composed origins (pinocchio's frame placement)."""
    return {frame.name: (None if frame.parentJoint == 1 else model.names[frame.parentJoint], frame.placement.copy())
            for frame in model.frames if frame.type == pin.FrameType.BODY}


def urdf_origin(element: ET.Element) -> pin.SE3:
    """The pose an element's <origin> gives (identity without one; URDF rpy: R = Rz Ry Rx)."""
    origin = element.find("origin")
    if origin is None:
        return pin.SE3.Identity()
    xyz = np.array([float(x) for x in origin.get("xyz", "0 0 0").split()])
    rpy = np.array([float(x) for x in origin.get("rpy", "0 0 0").split()])
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


def _set_origin(element: ET.Element, T: pin.SE3) -> None:
    origin = element.find("origin")
    if origin is None:
        origin = ET.Element("origin")
        element.insert(0, origin)
    origin.set("xyz", " ".join(map(repr, T.translation.tolist())))
    origin.set("rpy", " ".join(map(repr, pin.rpy.matrixToRpy(T.rotation).tolist())))


def _inertial(inertia: pin.Inertia) -> ET.Element:
    """A URDF <inertial>: mass, CoM in the link frame, inertia about the CoM on its principal
    axes (the origin's rpy): PyBullet ignores a tensor's products of inertia (ixy, ixz, iyz)."""
    moments, axes = np.linalg.eigh(inertia.inertia)  # inertia = axes · diag(moments) · axesᵀ
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1.0  # a rotation, not a reflection
    element = ET.Element("inertial")
    ET.SubElement(element, "origin", xyz=" ".join(map(repr, inertia.lever.tolist())),
                  rpy=" ".join(map(repr, pin.rpy.matrixToRpy(axes).tolist())))
    ET.SubElement(element, "mass", value=repr(float(inertia.mass)))
    ixx, iyy, izz = map(repr, moments.tolist())
    ET.SubElement(element, "inertia", ixx=ixx, iyy=iyy, izz=izz, ixy="0", ixz="0", iyz="0")
    return element


def _lock(joint: ET.Element) -> None:
    """Make a movable joint fixed at angle 0: its origin is then the child's placement."""
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller"):
        for element in joint.findall(tag):
            joint.remove(element)


def _tiny_inertial() -> ET.Element:
    inertial = ET.Element("inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(TINY_MASS_KG))
    i = repr(TINY_INERTIA)
    ET.SubElement(inertial, "inertia", ixx=i, iyy=i, izz=i, ixy="0", ixz="0", iyz="0")
    return inertial


def _dot_link(name: str, color: str, radius_m: float) -> ET.Element:
    """A visual-only sphere link (a marker dot) with the tiny inertial."""
    link = ET.Element("link", name=name)
    link.append(_tiny_inertial())
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(ET.SubElement(visual, "geometry"), "sphere", radius=repr(radius_m))
    material = ET.SubElement(visual, "material", name=f"marker_{color}")
    ET.SubElement(material, "color", rgba=" ".join(map(str, (*MARKER_RGB[color], 1.0))))
    return link


def _sole_collision(cfg: RobotConfig) -> ET.Element:
    s = cfg.sole
    cx, cy, cz = s.center_in_ankle_m
    collision = ET.Element("collision", name="sole")
    ET.SubElement(collision, "origin", xyz=f"{cx} {cy} {cz + s.thickness_m / 2}", rpy="0 0 0")
    geometry = ET.SubElement(collision, "geometry")
    size = f"{2 * s.half_length_m} {2 * s.half_width_m} {s.thickness_m}"
    ET.SubElement(geometry, "box", size=size)
    return collision


def processed_urdf_path(cfg: RobotConfig) -> Path:
    """Write (once) and return the processed URDF, named by the hash of its content."""
    urdf, package_root = source_urdf(cfg)
    return _write_once(cfg.name, process_urdf_text(urdf.read_text(), cfg, package_root))


def _write_once(name: str, text: str) -> Path:
    """A file holding ``text`` (PyBullet loads URDFs from files), named by its hash, in this user's
    folder of the system's temporary directory: reused when it holds ``text`` (read and compared,
    not trusted by its name), else written. If that folder cannot be used (another user's, a
    read-only one), a private temporary folder instead."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    shared = Path(tempfile.gettempdir()) / f"vsdemo-urdf-{os.getuid()}"
    try:
        return _write_if_different(shared, f"{name}-{digest}.urdf", text)
    except OSError:
        return _write_if_different(Path(tempfile.mkdtemp(prefix="vsdemo-urdf-")), f"{name}-{digest}.urdf", text)


# Each change of the code or of a robot config writes a new version of its processed URDF; the
# versions not used for this long are removed (a use touches its file; one removed all the same
# is written again at its next load: the files are read only while a model loads).
STALE_URDF_S = 86400.0


def _write_if_different(folder: Path, name: str, text: str) -> Path:
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = folder / name
    if path.is_file() and path.read_text() == text:
        os.utime(path)  # in use: not stale
    else:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: concurrent processes never read a half-written file
        _remove_stale_versions(folder, path)
    return path


def _remove_stale_versions(folder: Path, keep: Path) -> None:
    """The URDF files of ``folder`` (and temporary files a crashed writer left) not used for
    STALE_URDF_S, but ``keep``."""
    now = time.time()
    for old in (*folder.glob("*.urdf"), *folder.glob("*.tmp")):
        try:
            if old != keep and now - old.stat().st_mtime > STALE_URDF_S:
                old.unlink()
        except OSError:  # removed by another process meanwhile, or not ours to remove
            pass


@dataclass
class ContactPoints:
    """The four sole corners of one foot, in the ankle link frame (rows), and that link."""

    frame: str
    frame_id: int
    corners_in_frame: np.ndarray  # (4, 3)


@dataclass
class Robot:
    """The controller's reduced pinocchio model and the robot's facts from its config."""

    cfg: RobotConfig
    urdf_path: Path                 # the processed URDF (pinocchio, the UI)
    sim_urdf_path: Path             # the same with its fixed links merged (PyBullet)
    model: pin.Model
    joint_names: list[str]          # actuated joints of the reduced model, in v order (after base)
    q_lower: np.ndarray             # (n_joints,) [rad]
    q_upper: np.ndarray
    v_max: np.ndarray               # [rad/s]
    tau_max: np.ndarray             # [N m]
    contacts: dict[str, ContactPoints]
    camera_frame_id: int
    hand_frame_ids: dict[str, int]
    torso_frame_id: int

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def n_joints(self) -> int:
        return self.model.nv - 6

    @property
    def mass(self) -> float:
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise ConfigError(f"robot {self.cfg.name}: no frame named {name!r}")
        return self.model.getFrameId(name)

    def joint_index_v(self, name: str) -> int:
        """Index of joint ``name`` in the velocity vector v (base included)."""
        return self.model.joints[self.model.getJointId(name)].idx_v

    def neutral_half_sitting(self, overrides: dict[str, float] | None = None) -> np.ndarray:
        """Half-sitting (with ``overrides``: joint -> angle) with both soles flat on the ground
        plane z = 0, base at x = y = 0."""
        q = pin.neutral(self.model)
        for name, angle in {**self.cfg.half_sitting, **(overrides or {})}.items():
            if not self.model.existJointName(name):
                raise ConfigError(f"unknown joint {name!r} in the posture of robot {self.cfg.name}")
            q[self.model.joints[self.model.getJointId(name)].idx_q] = angle
        q = self._flatten_feet(q)
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        lowest = min(
            (data.oMf[c.frame_id].act(corner)[2] for c in self.contacts.values() for corner in c.corners_in_frame)
        )
        q[2] -= lowest
        return q

    def _flatten_feet(self, q: np.ndarray) -> np.ndarray:
        """Newton steps on [ankle roll, ankle pitch] of each foot so that its sole is level."""
        data = self.model.createData()
        for foot, (roll_joint, pitch_joint) in self.cfg.flatten_feet_joints.items():
            fid = self.contacts[foot].frame_id
            idx = [self.model.joints[self.model.getJointId(j)].idx_q for j in (roll_joint, pitch_joint)]
            for _ in range(5):
                pin.framesForwardKinematics(self.model, data, q)
                R = data.oMf[fid].rotation
                tilt = np.array([R[2, 1], -R[2, 0]])  # ~ (roll, pitch) of the sole for small angles
                if np.max(np.abs(tilt)) < 1e-12:
                    break
                # d(tilt)/d(angles) by finite differences: two joints, cheap, done once at load.
                jac = np.zeros((2, 2))
                for k, i in enumerate(idx):
                    dq = q.copy()
                    dq[i] += 1e-7
                    pin.framesForwardKinematics(self.model, data, dq)
                    Rd = data.oMf[fid].rotation
                    jac[:, k] = (np.array([Rd[2, 1], -Rd[2, 0]]) - tilt) / 1e-7
                q[idx] -= np.linalg.solve(jac, tilt)
        return q


def build_model(urdf_path: Path) -> pin.Model:
    return pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())


def load_robot(name: str) -> Robot:
    cfg = load_robot_config(name)
    urdf_path = processed_urdf_path(cfg)
    model = build_model(urdf_path)  # the locked joints are fixed in the processed URDF

    joint_names = [model.names[j] for j in range(2, model.njoints)]  # 0 universe, 1 root
    q_lower = model.lowerPositionLimit[7:].copy()
    q_upper = model.upperPositionLimit[7:].copy()
    v_max = model.velocityLimit[6:].copy() * cfg.velocity_limit_scale
    tau_max = model.effortLimit[6:].copy() * cfg.torque_limit_scale
    for joint, limit in cfg.torque_limits_Nm.items():
        if joint not in joint_names:
            raise ConfigError(f"robots/{name}.torque_limits_Nm: unknown joint {joint!r}")
        tau_max[joint_names.index(joint)] = limit

    def frame_id(link: str, field: str) -> int:
        if not model.existFrame(link):
            raise ConfigError(f"robots/{name}.{field}: no frame named {link!r}")
        return model.getFrameId(link)

    s = cfg.sole
    cx, cy, cz = s.center_in_ankle_m
    corners = np.array(
        [[cx + sx * s.half_length_m, cy + sy * s.half_width_m, cz] for sx in (1, -1) for sy in (1, -1)]
    )
    contacts = {
        foot: ContactPoints(link, frame_id(link, "feet"), corners.copy()) for foot, link in cfg.feet.items()
    }
    sim_urdf_path = _write_once(f"{cfg.name}-sim", simulator_urdf_text(urdf_path.read_text(), model))
    robot = Robot(
        cfg=cfg,
        urdf_path=urdf_path,
        sim_urdf_path=sim_urdf_path,
        model=model,
        joint_names=joint_names,
        q_lower=q_lower,
        q_upper=q_upper,
        v_max=v_max,
        tau_max=tau_max,
        contacts=contacts,
        camera_frame_id=frame_id(cfg.camera_frame, "camera_frame"),
        hand_frame_ids={hand: frame_id(link, "hands") for hand, link in cfg.hands.items()},
        torso_frame_id=frame_id(cfg.torso_link, "torso_link"),
    )
    return robot
