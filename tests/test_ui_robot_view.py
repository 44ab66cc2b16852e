"""The web UI's robot: the link frames it sends equal those of the URDF's own kinematics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import viser
import yourdfpy
from scipy.spatial.transform import Rotation

from vsdemo.robot import load_robot, process_urdf_text, source_urdf
from vsdemo.ui.served import free_port
from vsdemo.ui.viser_app import _FastViserUrdf, _rot_to_wxyz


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
