"""The web UI's robot: the link frames it sends equal those of the URDF's own kinematics, and
the robot the browser composes from them stands where the simulated one does."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
import viser
import yourdfpy
from scipy.spatial.transform import Rotation

from vsdemo.config import load_run_config
from vsdemo.robot import load_robot, process_urdf_text, source_urdf
from vsdemo.ui.commands import Commands
from vsdemo.ui.served import free_port
from vsdemo.ui.snapshot import Snapshot
from vsdemo.ui.viser_app import App, _FastViserUrdf, _rot_to_wxyz


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    """JVRC-1's URDF with its fingers movable (their mimic joints exercise that path; the app
    locks them) and every joint origin also turned at random: its own origins are nearly all
    unrotated, which would leave the order of the quaternion product untested."""
    cfg = load_robot("jvrc1").cfg
    source, package_root = source_urdf(cfg)
    path = tmp_path_factory.mktemp("urdf") / "movable_fingers.urdf"
    path.write_text(process_urdf_text(source.read_text(), dataclasses.replace(cfg, locked_joints=[]), package_root))
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    rng = np.random.default_rng(1)
    for joint in urdf.robot.joints:
        turn = np.eye(4)
        turn[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        joint.origin = joint.origin @ turn
    yield _FastViserUrdf(server, urdf, "/robot"), urdf
    server.stop()


def test_frames_match_yourdfpy_kinematics(view):
    """At random joint angles (mimic joints included: the fingers), each movable joint's frame in
    its parent is yourdfpy's, and only frames that moved are sent again."""
    fast, urdf = view
    moving = [j for j in fast.viser_urdf._joint_map_values if j.type != "fixed"]
    assert any(j.mimic for j in moving)  # the mimic path is exercised
    rng = np.random.default_rng(0)
    lo = np.array([urdf.joint_map[n].limit.lower for n in urdf.actuated_joint_names])
    hi = np.array([urdf.joint_map[n].limit.upper for n in urdf.actuated_joint_names])
    for _ in range(5):
        cfg = rng.uniform(lo, hi)
        urdf.update_cfg(cfg)
        expected = np.array([_rot_to_wxyz(urdf.get_transform(j.child, j.parent)[:3, :3]) for j in moving])
        got = fast.frame_quaternions(cfg)
        np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got, expected)), 1.0, atol=1e-12)
        assert fast.update_cfg(cfg) > 0
    assert fast.update_cfg(cfg) == 0  # nothing moved
    cfg2 = cfg.copy()
    cfg2[0] += 0.1
    assert fast.update_cfg(cfg2) == 1 + sum(j.mimic is not None and j.mimic.joint == urdf.actuated_joint_names[0]
                                            for j in moving)


class _NoLoop:
    commands = Commands()

    def latest(self):
        return None


@pytest.fixture(scope="module")
def app():
    """The app's robot view as ``python app.py`` builds it (the processed URDF, meshes loaded)."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield App(server, _NoLoop(), load_run_config("gaze"))
    server.stop()


def _link_poses_in_the_browser(app) -> dict[str, pin.SE3]:
    """Each link frame's world pose as the browser composes it: the product of the scene-tree
    nodes' (position, wxyz) from the root down (a node the server never set is the identity)."""
    nodes = {h.name: h for h in app.urdf.viser_urdf._joint_frames}
    nodes.update({h.name: h for h in (app.robot_root, app.urdf.viser_urdf._visual_root_frame)})
    poses = {}
    for name in app.urdf.viser_urdf._joint_frames:
        parts = name.name.strip("/").split("/")
        T = pin.SE3.Identity()
        for i in range(1, len(parts) + 1):
            node = nodes.get("/" + "/".join(parts[:i]))
            if node is not None:
                w, x, y, z = node.wxyz
                T = T * pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(node.position, float))
        poses[parts[-1]] = T
    return poses


def test_the_browsers_robot_stands_where_the_simulated_one_does(app):
    """At random joint angles and base pose, every link frame the browser composes (the fixed
    ones too: the locked fingers, the marker dots, the camera) is where pinocchio puts it."""
    robot = load_robot(app.cfg.robot)
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = pin.neutral(model)
        q[:3] = rng.uniform(-1.0, 1.0, 3)
        q[3:7] = pin.Quaternion(*rng.normal(size=4)).normalized().coeffs()  # xyzw, as the snapshot's
        q[7:] = rng.uniform(robot.q_lower, robot.q_upper)
        app._update_scene(Snapshot(q=q))
        pin.framesForwardKinematics(model, data, q)
        poses = _link_poses_in_the_browser(app)
        checked = 0
        for link, T in poses.items():
            if not model.existFrame(link):
                continue
            expected = data.oMf[model.getFrameId(link)]
            np.testing.assert_allclose(T.translation, expected.translation, atol=1e-6, err_msg=link)
            np.testing.assert_allclose(T.rotation, expected.rotation, atol=1e-6, err_msg=link)
            checked += 1
        assert checked == len(poses) > 50  # every link of JVRC-1's tree
