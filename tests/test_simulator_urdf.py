"""robot.simulator_urdf_text on a small URDF with what JVRC-1 does not exercise: fixed joints
that rotate and translate, a chain of two fixed joints, a movable joint hanging from a merged
link, offset and rotated visuals and collisions, inertia tensors with products of inertia.

PyBullet loads the URDF as written and as merged, at the same joint angles: every visual and
collision shape, the tip link and the joint-space mass matrix must be the same."""

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from vsdemo.robot import simulator_urdf_text

TOL = 1e-6
BOX = '<geometry><box size="0.1 0.2 0.3"/></geometry>'


def _link(name: str, shapes: bool = True) -> str:
    geometry = (f'<visual><origin xyz="0.01 0.02 0.03" rpy="0.2 -0.3 0.4"/>{BOX}</visual>'
                f'<collision><origin xyz="-0.02 0.01 0.04" rpy="-0.1 0.5 0.2"/>{BOX}</collision>') if shapes else ""
    return (f'<link name="{name}"><inertial><origin xyz="0.01 -0.02 0.03" rpy="0.1 0.2 0.3"/><mass value="1"/>'
            f'<inertia ixx="0.02" iyy="0.025" izz="0.03" ixy="0.001" ixz="0" iyz="0.002"/></inertial>{geometry}</link>')


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, rpy: str) -> str:
    motion = '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="10"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><origin xyz="{xyz}" rpy="{rpy}"/>'
            f'<parent link="{parent}"/><child link="{child}"/>{motion}</joint>')


URDF = ('<robot name="chain">' + _link("base") + _link("A") + _link("B") + _link("C", shapes=False) + _link("D")
        + _joint("j1", "revolute", "base", "A", "0 0 0.1", "0 0 0")
        + _joint("f1", "fixed", "A", "B", "0.1 0.2 0.3", "0.3 -0.4 0.5")
        + _joint("f2", "fixed", "B", "C", "0.05 0 -0.1", "-0.6 0.2 0.1")
        + _joint("j2", "revolute", "C", "D", "0.02 0.03 0.04", "0.1 0.7 -0.2") + "</robot>")
ANGLES = {"j1": 0.7, "j2": -0.4}


def _pose(position, quaternion) -> pin.SE3:
    return pin.XYZQUATToSE3(np.r_[position, quaternion])


def _load(path):
    """(world poses of every visual and collision shape, sorted; D's frame; the joint-space mass
    matrix; the number of links besides the base), at ANGLES."""
    c = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(path), flags=pybullet.URDF_USE_INERTIA_FROM_FILE, useFixedBase=True,
                                 physicsClientId=c)
        index = {pybullet.getJointInfo(body, j, physicsClientId=c)[1].decode(): j
                 for j in range(pybullet.getNumJoints(body, physicsClientId=c))}
        for name, angle in ANGLES.items():
            pybullet.resetJointState(body, index[name], angle, physicsClientId=c)

        def frame(link: int, inertial: bool) -> pin.SE3:
            if link == -1:
                T = _pose(*pybullet.getBasePositionAndOrientation(body, physicsClientId=c))
                return T if inertial else T * _pose(*pybullet.getDynamicsInfo(body, -1, physicsClientId=c)[3:5]).inverse()
            state = pybullet.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=c)
            return _pose(state[0], state[1]) if inertial else _pose(state[4], state[5])

        # visual frames are given in the link frame, collision frames in the inertial frame
        poses = [frame(s[1], False) * _pose(s[5], s[6]) for s in pybullet.getVisualShapeData(body, physicsClientId=c)]
        poses += [frame(link, True) * _pose(s[5], s[6]) for link in [-1, *index.values()]
                  for s in pybullet.getCollisionShapeData(body, link, physicsClientId=c)]
        movable = [index[name] for name in ANGLES]
        assert movable == sorted(movable)  # ANGLES lists the degrees of freedom in PyBullet's order
        M = np.array(pybullet.calculateMassMatrix(body, list(ANGLES.values()), physicsClientId=c))
        shapes = sorted(np.round(T.homogeneous[:3].ravel(), 9).tolist() for T in poses)
        return np.array(shapes), frame(index["j2"], False), M, len(index)
    finally:
        pybullet.disconnect(c)


@pytest.fixture(scope="module")
def loaded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("urdf")
    written, merged = folder / "written.urdf", folder / "merged.urdf"
    written.write_text(URDF)
    merged.write_text(simulator_urdf_text(URDF, pin.buildModelFromXML(URDF, pin.JointModelFreeFlyer())))
    return _load(written), _load(merged)


def test_the_merge_keeps_every_shape_the_tip_and_the_mass_matrix(loaded):
    (shapes, tip, M, n_links), (shapes_m, tip_m, M_m, n_links_m) = loaded
    assert (n_links, n_links_m) == (4, 2)  # the two fixed links and their joints are gone
    assert len(shapes_m) == len(shapes) == 8  # 4 visuals + 4 collisions
    np.testing.assert_allclose(shapes_m, shapes, atol=TOL)
    np.testing.assert_allclose(tip_m.homogeneous, tip.homogeneous, atol=TOL)
    np.testing.assert_allclose(M_m, M, atol=TOL)
    assert np.abs(M).max() > 0.01
