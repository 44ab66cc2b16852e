"""Model consistency: PyBullet (what simulates) vs pinocchio (what the controller models).

Pinocchio loads the processed URDF (``load_robot("jvrc1").urdf_path``), PyBullet the same
with its fixed links merged (``sim_urdf_path``). The simulator is driven
through its public methods (``Simulation.reset``, ``read_state``, ``link_placement``,
``com_position``) so that these tests exercise the real code; raw pybullet calls are used only
to set what ``Simulation`` has no setter for (velocities) and to write joints behind its back.

Tolerances: masses 1e-6 kg, CoM 1e-4 m, poses 1e-6 (m and rad), q and v read back 1e-9;
observed errors are ~1e-15 (the same double-precision kinematics on both sides).
"""

import dataclasses
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from vsdemo.config import ConfigError, load_run_config
from vsdemo.robot import load_robot, process_urdf_text, source_urdf, urdf_origin
from vsdemo.sim import Simulation

SEED = 7
N_RANDOM_CONFIGS = 6
MASS_TOL = 1e-6     # [kg]
COM_TOL = 1e-4      # [m]
POSE_TOL = 1e-6     # [m] and [rad]
READ_TOL = 1e-9     # q and v read back from PyBullet


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def robot():
    return load_robot("jvrc1")


@pytest.fixture(scope="module")
def sim(robot):
    s = Simulation(robot, load_run_config("stand"), robot.neutral_half_sitting())
    yield s
    s.close()


@pytest.fixture(scope="module")
def urdf(robot):
    return ET.parse(robot.urdf_path).getroot()


def random_configuration(robot, rng):
    """Joints uniform within their limits, a random base position and orientation."""
    q = np.empty(robot.model.nq)
    q[:3] = rng.uniform([-1.0, -1.0, 0.2], [1.0, 1.0, 1.5])
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    q[7:] = rng.uniform(robot.q_lower, robot.q_upper)
    return q


def same_configuration_error(q_a, q_b):
    """max |q_a - q_b|, with the quaternions compared up to sign (q and -q are one rotation)."""
    quat_err = min(np.max(np.abs(q_a[3:7] - q_b[3:7])), np.max(np.abs(q_a[3:7] + q_b[3:7])))
    return max(np.max(np.abs(q_a[:3] - q_b[:3])), quat_err, np.max(np.abs(q_a[7:] - q_b[7:])))


def se3_error(A: pin.SE3, B: pin.SE3) -> tuple[float, float]:
    """(translation error [m], rotation error [rad]) between two poses."""
    return (
        float(np.linalg.norm(A.translation - B.translation)),
        float(np.linalg.norm(pin.log3(A.rotation.T @ B.rotation))),
    )


def common_links(robot, sim):
    """Links known to both: every PyBullet link that is a pinocchio frame (all of them here)."""
    return [name for name in sim.link_index if robot.model.existFrame(name)]


# ----------------------------------------------------------------------------- mass and CoM


def test_total_mass_matches(robot, sim, urdf):
    urdf_mass = sum(float(link.find("inertial/mass").get("value")) for link in urdf.iter("link"))
    assert abs(sim.total_mass() - robot.mass) <= MASS_TOL
    assert abs(robot.mass - urdf_mass) <= MASS_TOL
    # The full (unreduced) model too: locking the fingers must not lose their mass.
    full = pin.buildModelFromUrdf(str(robot.urdf_path), pin.JointModelFreeFlyer())
    assert abs(sum(i.mass for i in full.inertias) - robot.mass) <= MASS_TOL
    assert 60.0 < robot.mass < 65.0  # JVRC-1 is 62.4 kg; 77.4 kg means untreated massless links


def test_com_matches_at_random_configurations(robot, sim):
    rng = np.random.default_rng(SEED)
    data = robot.model.createData()
    spread = []
    for _ in range(N_RANDOM_CONFIGS):
        q = random_configuration(robot, rng)
        sim.reset(q)
        q_read = sim.read_state().q
        assert same_configuration_error(q_read, q) <= READ_TOL
        com_pin = pin.centerOfMass(robot.model, data, q)
        com_sim = sim.com_position()
        assert np.linalg.norm(com_sim - com_pin) <= COM_TOL, (q, com_sim, com_pin)
        # The CoM relative to the base really moves with the joints (the test is not vacuous).
        spread.append(data.oMi[1].actInv(com_pin))
    assert np.ptp(np.array(spread), axis=0).max() > 10 * COM_TOL


def test_base_pose_is_the_base_link_frame(robot, sim):
    """``link_placement(-1)`` and read_state's base are the base *link* frame, as in pinocchio."""
    rng = np.random.default_rng(SEED + 1)
    data = robot.model.createData()
    for _ in range(3):
        q = random_configuration(robot, rng)
        sim.reset(q)
        pin.framesForwardKinematics(robot.model, data, q)
        fid = robot.model.getFrameId(robot.cfg.base_link)
        t_err, r_err = se3_error(sim.link_placement(-1), data.oMf[fid])
        assert t_err <= POSE_TOL and r_err <= POSE_TOL


def test_all_link_poses_match_at_random_configurations(robot, sim, urdf):
    """Every PyBullet link, and every URDF link (the ones merged into their host in the
    simulator included: camera, sensors, fingers, marker dots), is where pinocchio puts it."""
    names = common_links(robot, sim)
    assert len(names) == len(sim.link_index)  # every PyBullet link has a pinocchio frame
    links = {link.get("name") for link in urdf.iter("link")}
    assert set(sim.frame_links) == links
    assert {"rcamera", "right_hand_dot0", "R_UTHUMB_S"} <= links - set(sim.link_index)  # merged
    poses = {**{("link", n): lambda n=n: sim.link_placement(sim.link_index[n]) for n in names},
             **{("frame", n): lambda n=n: sim.frame_placement(n) for n in links}}
    rng = np.random.default_rng(SEED + 2)
    data = robot.model.createData()
    for _ in range(3):
        q = random_configuration(robot, rng)
        sim.reset(q)
        pin.framesForwardKinematics(robot.model, data, q)
        for (kind, name), pose in poses.items():
            t_err, r_err = se3_error(pose(), data.oMf[robot.model.getFrameId(name)])
            assert t_err <= POSE_TOL and r_err <= POSE_TOL, (kind, name)


def test_merged_visuals_keep_their_world_poses(robot, sim, urdf):
    """Every visual of the processed URDF (meshes, the marker dots) is, in the simulator's merged
    URDF, at the world pose pinocchio gives it, with its colour: what the camera sees is unchanged."""
    expected = []  # (mesh file or geometry, rgba, world pose)
    data = robot.model.createData()
    q = random_configuration(robot, np.random.default_rng(SEED + 7))
    sim.reset(q)
    pin.framesForwardKinematics(robot.model, data, q)
    for link in urdf.iter("link"):
        oMl = data.oMf[robot.model.getFrameId(link.get("name"))]
        for visual in link.findall("visual"):
            mesh, color = visual.find("geometry/mesh"), visual.find("material/color")
            key = mesh.get("filename") if mesh is not None else visual.find("geometry")[0].tag
            rgba = tuple(float(c) for c in color.get("rgba").split()) if color is not None else None
            expected.append((key, rgba, oMl * urdf_origin(visual)))
    shapes = pybullet.getVisualShapeData(sim.body, physicsClientId=sim.client)
    assert len(shapes) == len(expected)
    geometry = {pybullet.GEOM_SPHERE: "sphere", pybullet.GEOM_BOX: "box", pybullet.GEOM_CYLINDER: "cylinder"}
    for _, link, geom, _, filename, local_pos, local_orn, rgba in shapes:
        key = filename.decode() if geom == pybullet.GEOM_MESH else geometry[geom]
        pose = sim.link_placement(link) * pin.XYZQUATToSE3(np.r_[local_pos, local_orn])
        errors = [max(se3_error(pose, T)) for k, c, T in expected if k == key and c in (None, tuple(rgba))]
        assert errors and min(errors) <= POSE_TOL, (key, rgba, min(errors, default=None))


def test_simulator_links_carry_the_lumped_inertias(robot, sim):
    """Each PyBullet link has the mass, CoM and inertia tensor of everything pinocchio attaches
    rigidly to its joint, and the joint-space mass matrices agree (the merge keeps the dynamics)."""
    model = robot.model
    for name, link in sim.link_index.items():
        j = 1 if link == -1 else model.getJointId(pybullet.getJointInfo(sim.body, link, physicsClientId=sim.client)[1].decode())
        mass, _, moments, com, orn = pybullet.getDynamicsInfo(sim.body, link, physicsClientId=sim.client)[:5]
        R = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
        expected = model.inertias[j]
        assert abs(mass - expected.mass) <= MASS_TOL, name
        np.testing.assert_allclose(com, expected.lever, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(R @ np.diag(moments) @ R.T, expected.inertia, atol=1e-9, err_msg=name)
    rng = np.random.default_rng(SEED + 6)
    order = np.argsort(sim.joint_ids)  # PyBullet's degrees of freedom: by link index
    for _ in range(3):
        q = random_configuration(robot, rng)
        sim.reset(q)
        M_sim = np.array(pybullet.calculateMassMatrix(sim.body, q[7:][order].tolist(), physicsClientId=sim.client))
        M = pin.crba(model, model.createData(), q)
        dofs = np.array(sim.joint_ids)  # every PyBullet joint moves: link index = degree of freedom
        np.testing.assert_allclose(M_sim[6:, 6:][np.ix_(dofs, dofs)], M[6:, 6:], atol=1e-9)
        assert np.abs(M[6:, 6:]).max() > 1.0


def test_queries_follow_the_physics_state(robot, sim):
    """Simulation answers each PyBullet query once per physics state: after every step (here the
    unpowered robot sagging) and every reset, CoM, link poses and foot forces are those of the new
    state, as raw queries give them."""
    foot, link = next(iter(sim.foot_link_ids.items()))
    sim.reset(robot.neutral_half_sitting())
    coms = []
    for _ in range(4):
        sim.step()
        com, T = sim.com_position(), sim.link_placement(link)
        coms.append(com)
        raw = pybullet.getLinkState(sim.body, link, computeForwardKinematics=1, physicsClientId=sim.client)
        t_err, r_err = se3_error(T, pin.XYZQUATToSE3(np.r_[raw[4], raw[5]]))
        assert t_err <= POSE_TOL and r_err <= POSE_TOL
        expected = np.zeros(3)
        for c in pybullet.getContactPoints(bodyA=sim.body, bodyB=sim.ground, physicsClientId=sim.client):
            if c[3] == link:
                expected += c[9] * np.array(c[7]) + c[10] * np.array(c[11]) + c[12] * np.array(c[13])
        np.testing.assert_allclose(sim.foot_forces()[foot], expected, atol=1e-9)
        assert expected[2] > 10.0  # the foot is loaded: the comparison is not of zeros
    assert np.linalg.norm(coms[-1] - coms[0]) > 1e-5  # the state did change between the steps
    q = robot.neutral_half_sitting()
    sim.reset(q)
    data = robot.model.createData()
    assert np.linalg.norm(sim.com_position() - pin.centerOfMass(robot.model, data, q)) <= COM_TOL


BASE_INERTIAL_OFFSET = np.array([0.05, 0.02, -0.03])  # [m], base link frame


@pytest.fixture(scope="module")
def offset_sim(robot, tmp_path_factory):
    """A Simulation of the same URDF but with the root's inertial moved to another offset.

    The simulator's root carries the pelvis (merged: a CoM 3.5 cm off the link origin); this
    moves it elsewhere, so a mistake in PyBullet's base frame (the inertial frame) cannot hide
    behind one particular offset. Only the PyBullet side uses this file.
    """
    root = ET.parse(robot.sim_urdf_path).getroot()
    base = next(link for link in root.iter("link") if link.get("name") == robot.cfg.base_link)
    base.find("inertial/origin").set("xyz", " ".join(repr(float(x)) for x in BASE_INERTIAL_OFFSET))
    path = tmp_path_factory.mktemp("urdf") / "offset.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    variant = dataclasses.replace(robot, sim_urdf_path=path)
    s = Simulation(variant, load_run_config("stand"), robot.neutral_half_sitting())
    np.testing.assert_allclose(s._T_link_inertial.translation, BASE_INERTIAL_OFFSET, atol=1e-12)
    yield s
    s.close()


def test_read_state_handles_base_inertial_offset(robot, offset_sim):
    """Pose and twist written in PyBullet's terms (inertial frame) read back as the link's."""
    sim = offset_sim
    rng = np.random.default_rng(SEED + 4)
    q = random_configuration(robot, rng)
    sim.reset(q)  # joints (and a base pose, overwritten below)
    T_world_link = pin.XYZQUATToSE3(q[:7])
    T_world_inertial = T_world_link * sim._T_link_inertial
    pybullet.resetBasePositionAndOrientation(
        sim.body, T_world_inertial.translation.tolist(), pin.SE3ToXYZQUAT(T_world_inertial)[3:].tolist(),
        physicsClientId=sim.client,
    )
    v_origin, omega = rng.normal(size=3), rng.normal(size=3)
    v_inertial = v_origin + np.cross(omega, T_world_inertial.translation - T_world_link.translation)
    pybullet.resetBaseVelocity(sim.body, v_inertial.tolist(), omega.tolist(), physicsClientId=sim.client)
    s = sim.read_state()
    assert same_configuration_error(s.q, q) <= READ_TOL
    R = T_world_link.rotation
    assert np.max(np.abs(s.v[:3] - R.T @ v_origin)) <= READ_TOL
    assert np.max(np.abs(s.v[3:6] - R.T @ omega)) <= READ_TOL
    t_err, r_err = se3_error(sim.link_placement(-1), T_world_link)
    assert t_err <= POSE_TOL and r_err <= POSE_TOL


def test_reset_round_trip_with_base_inertial_offset(robot, offset_sim):
    sim = offset_sim
    q = robot.neutral_half_sitting()
    sim.reset(q)
    assert same_configuration_error(sim.read_state().q, q) <= READ_TOL
    t_err, r_err = se3_error(sim.link_placement(-1), pin.XYZQUATToSE3(q[:7]))
    assert t_err <= POSE_TOL and r_err <= POSE_TOL


# ----------------------------------------------------------------------------- joint ordering


def test_joint_ordering_pinocchio_to_pybullet(robot, sim):
    """Each joint alone +0.1 rad in pinocchio's q: read back exactly, and the links agree."""
    model = robot.model
    data = model.createData()
    q_hs = robot.neutral_half_sitting()
    pin.framesForwardKinematics(model, data, q_hs)
    oMf_hs = [data.oMf[i].copy() for i in range(model.nframes)]
    names = common_links(robot, sim)
    for joint in robot.joint_names:
        q = q_hs.copy()
        q[model.joints[model.getJointId(joint)].idx_q] += 0.1
        sim.reset(q)
        assert np.max(np.abs(sim.read_state().q - q)) <= READ_TOL, joint
        pin.framesForwardKinematics(model, data, q)
        # The link the joint carries (same name + "_S" in the URDF) has turned by 0.1 rad...
        child = model.getFrameId(joint + "_S")
        turned = np.linalg.norm(pin.log3(oMf_hs[child].rotation.T @ data.oMf[child].rotation))
        assert abs(turned - 0.1) <= 1e-9, joint
        # ... and every link, that one included, is where pinocchio says.
        for name in names:
            t_err, r_err = se3_error(sim.link_placement(sim.link_index[name]), data.oMf[model.getFrameId(name)])
            assert t_err <= POSE_TOL and r_err <= POSE_TOL, (joint, name, t_err, r_err)


def test_joint_ordering_pybullet_to_pinocchio(robot, sim):
    """Each joint alone +0.1 rad written to PyBullet by name: read_state puts it at its idx_q."""
    model = robot.model
    q_hs = robot.neutral_half_sitting()
    for joint in robot.joint_names:
        sim.reset(q_hs)
        jid = sim.joint_index[joint]
        angle = pybullet.getJointState(sim.body, jid, physicsClientId=sim.client)[0]
        pybullet.resetJointState(sim.body, jid, angle + 0.1, 0.0, physicsClientId=sim.client)
        expected = q_hs.copy()
        expected[model.joints[model.getJointId(joint)].idx_q] += 0.1
        assert np.max(np.abs(sim.read_state().q - expected)) <= READ_TOL, joint


def test_locked_joints_are_fixed_and_the_model_is_the_reduced_one(robot, sim):
    """The processed URDF fixes the locked joints (fingers, at 0) for both tools: PyBullet has
    no such joints (merged away with every fixed link: one link per movable joint), and
    pinocchio's model is the one buildReducedModel gives from the URDF with those joints movable
    (same joints, frames, masses, M(q), h(q, v))."""
    locked = robot.cfg.locked_joints
    fixed = {j.get("name") for j in ET.parse(robot.urdf_path).getroot().iter("joint") if j.get("type") == "fixed"}
    assert set(locked) <= fixed
    assert not set(locked) & set(robot.joint_names) and not set(locked) & set(sim.joint_index)
    assert sorted(sim.joint_index) == sorted(robot.joint_names)

    source, package_root = source_urdf(robot.cfg)
    movable = process_urdf_text(source.read_text(), dataclasses.replace(robot.cfg, locked_joints=[]), package_root)
    full = pin.buildModelFromXML(movable, pin.JointModelFreeFlyer())
    assert all(full.existJointName(j) for j in locked)
    reduced = pin.buildReducedModel(full, [full.getJointId(j) for j in locked], pin.neutral(full))
    model = robot.model
    assert list(model.names) == list(reduced.names)
    assert sorted(f.name for f in model.frames) == sorted(f.name for f in reduced.frames)
    d, d_ref = model.createData(), reduced.createData()
    rng = np.random.default_rng(SEED)
    for _ in range(3):
        q, v = pin.randomConfiguration(model), rng.normal(size=model.nv)
        pin.computeAllTerms(model, d, q, v)
        pin.computeAllTerms(reduced, d_ref, q, v)
        np.testing.assert_allclose(d.M, d_ref.M, atol=1e-12)
        np.testing.assert_allclose(d.nle, d_ref.nle, atol=1e-12)
        pin.updateFramePlacements(model, d)
        pin.updateFramePlacements(reduced, d_ref)
        for frame in reduced.frames:
            np.testing.assert_allclose(d.oMf[model.getFrameId(frame.name)].homogeneous,
                                       d_ref.oMf[reduced.getFrameId(frame.name)].homogeneous, atol=1e-12)


def test_locking_an_unknown_joint_or_a_mimicked_one_is_a_config_error(robot):
    source, package_root = source_urdf(robot.cfg)
    text = source.read_text()
    with pytest.raises(ConfigError, match="unknown joint 'NO_SUCH_JOINT'"):
        process_urdf_text(text, dataclasses.replace(robot.cfg, locked_joints=["NO_SUCH_JOINT"]), package_root)
    with pytest.raises(ConfigError, match="mimics the locked 'R_UTHUMB'"):
        process_urdf_text(text, dataclasses.replace(robot.cfg, locked_joints=["R_UTHUMB"]), package_root)


# ----------------------------------------------------------------------------- velocities


def test_read_state_velocity_convention(robot, sim):
    """v[:3] = Rᵀ (world velocity of the base origin), v[3:6] = Rᵀ ω_world, joints in order."""
    rng = np.random.default_rng(SEED + 3)
    model = robot.model
    data = model.createData()
    names = common_links(robot, sim)
    for _ in range(3):
        q = random_configuration(robot, rng)
        sim.reset(q)
        lin_world, ang_world = rng.normal(size=3), rng.normal(size=3)
        qd = rng.normal(size=robot.n_joints)
        pybullet.resetBaseVelocity(sim.body, lin_world.tolist(), ang_world.tolist(), physicsClientId=sim.client)
        for jid, angle, rate in zip(sim.joint_ids, q[7:], qd):
            pybullet.resetJointState(sim.body, jid, float(angle), float(rate), physicsClientId=sim.client)
        s = sim.read_state()
        R = pin.Quaternion(q[3:7]).toRotationMatrix()  # q[3:7] is (x, y, z, w), as pinocchio's
        # PyBullet's base velocity is its inertial frame's (the merged pelvis: off the origin)
        inertial_m = np.asarray(pybullet.getBasePositionAndOrientation(sim.body, physicsClientId=sim.client)[0])
        offset_m = sim.link_placement(-1).translation - inertial_m
        assert np.linalg.norm(offset_m) > 0.01
        v_origin_world = lin_world + np.cross(ang_world, offset_m)
        assert np.max(np.abs(s.v[:3] - R.T @ v_origin_world)) <= READ_TOL
        assert np.max(np.abs(s.v[3:6] - R.T @ ang_world)) <= READ_TOL
        assert np.max(np.abs(s.v[6:] - qd)) <= READ_TOL
        # Teeth: world axes are not the base axes (the base is rotated).
        assert np.max(np.abs(R.T @ lin_world - lin_world)) > 1e3 * READ_TOL
        # Every link's CoM velocity from PyBullet equals pinocchio's from the v read back.
        pin.forwardKinematics(model, data, s.q, s.v)
        pin.updateFramePlacements(model, data)
        for name in names:
            if sim.link_index[name] < 0:
                continue  # the base: checked above
            st = pybullet.getLinkState(
                sim.body, sim.link_index[name], computeLinkVelocity=1, computeForwardKinematics=1,
                physicsClientId=sim.client,
            )
            fid = model.getFrameId(name)
            tw = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            r = np.asarray(st[0]) - np.asarray(st[4])  # link frame origin -> link CoM, world
            v_com = tw.linear + np.cross(tw.angular, r)
            assert np.max(np.abs(np.asarray(st[6]) - v_com)) <= POSE_TOL, name
            assert np.max(np.abs(np.asarray(st[7]) - tw.angular)) <= POSE_TOL, name


# ----------------------------------------------------------------------------- processed URDF


def test_every_link_has_a_positive_inertial(urdf):
    links = list(urdf.iter("link"))
    assert len(links) > 30
    for link in links:
        inertial = link.find("inertial")
        assert inertial is not None, link.get("name")
        assert float(inertial.find("mass").get("value")) > 0.0, link.get("name")
        inertia = inertial.find("inertia")
        assert all(float(inertia.get(k)) > 0.0 for k in ("ixx", "iyy", "izz")), link.get("name")


def test_mesh_paths_are_absolute_and_exist(robot, urdf):
    text = Path(robot.urdf_path).read_text()
    assert "package://" not in text
    meshes = [m.get("filename") for m in urdf.iter("mesh")]
    assert len(meshes) > 20
    for filename in meshes:
        assert os.path.isabs(filename), filename
        assert Path(filename).is_file(), filename


def test_feet_have_a_box_sole(robot, sim, urdf):
    s = robot.cfg.sole
    cx, cy, cz = s.center_in_ankle_m
    links = {link.get("name"): link for link in urdf.iter("link")}
    for foot, name in robot.cfg.feet.items():
        collisions = links[name].findall("collision")
        assert len(collisions) == 1, foot
        box = collisions[0].find("geometry/box")
        assert box is not None, foot
        size = np.array([float(x) for x in box.get("size").split()])
        np.testing.assert_allclose(size, [2 * s.half_length_m, 2 * s.half_width_m, s.thickness_m], atol=1e-12)
        xyz = np.array([float(x) for x in collisions[0].find("origin").get("xyz").split()])
        # Box centre half a thickness above the configured bottom-face centre.
        np.testing.assert_allclose(xyz, [cx, cy, cz + s.thickness_m / 2], atol=1e-12)
        # PyBullet sees it as a box of that size too.
        shapes = pybullet.getCollisionShapeData(sim.body, sim.link_index[name], physicsClientId=sim.client)
        assert len(shapes) == 1 and shapes[0][2] == pybullet.GEOM_BOX, foot
        np.testing.assert_allclose(shapes[0][3], size, atol=1e-9)


# ----------------------------------------------------------------------------- half-sitting


def test_neutral_half_sitting_soles_flat_on_ground(robot):
    model = robot.model
    data = model.createData()
    q = robot.neutral_half_sitting()
    pin.framesForwardKinematics(model, data, q)
    corners_z = []
    for foot, c in robot.contacts.items():
        R = data.oMf[c.frame_id].rotation
        tilt = np.arctan2(np.linalg.norm(R[:2, 2]), R[2, 2])  # angle of the sole's z from vertical
        assert tilt <= 1e-9, (foot, tilt)
        corners_z.extend(data.oMf[c.frame_id].act(p)[2] for p in c.corners_in_frame)
    assert abs(min(corners_z)) <= 1e-12
    # Both soles flat, the lower on the ground; mc_rtc's stance is slightly asymmetric in hip
    # roll (-0.01 vs 0.02 rad), which leaves the other sole 0.1 mm above it.
    assert max(corners_z) <= 2e-4
    assert np.all(q[:2] == 0.0) and np.allclose(q[3:7], [0, 0, 0, 1])
    assert np.all(q[7:] >= robot.q_lower) and np.all(q[7:] <= robot.q_upper)
    # The posture is the configured one except for the ankle corrections (~1 deg).
    ankle = {j for pair in robot.cfg.flatten_feet_joints.values() for j in pair}
    for joint, angle in robot.cfg.half_sitting.items():
        value = q[model.joints[model.getJointId(joint)].idx_q]
        assert abs(value - angle) <= (0.05 if joint in ankle else 0.0), joint


def test_the_processed_urdf_file_is_checked_not_trusted(tmp_path, monkeypatch):
    """The processed URDF goes to this user's folder of the temporary directory, named by its
    content's hash: a file of that name with other content is rewritten, and a folder that
    cannot be used (here a file in its place) gives way to a private one."""
    import os
    import tempfile

    from vsdemo.robot import _write_once

    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    path = _write_once("robot", "<robot/>")
    assert path.parent == tmp_path / f"vsdemo-urdf-{os.getuid()}" and path.read_text() == "<robot/>"
    path.write_text("<robot name='planted'/>")
    assert _write_once("robot", "<robot/>") == path and path.read_text() == "<robot/>"
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(blocked))
    (blocked / f"vsdemo-urdf-{os.getuid()}").write_text("not a folder")
    private = _write_once("robot", "<robot/>")
    assert private.read_text() == "<robot/>" and private.parent.parent == blocked


def test_other_versions_of_the_processed_urdf_are_removed_once_stale(tmp_path, monkeypatch):
    """Each change of the code or a robot config makes a new version: writing one removes the
    versions not used for a day, and temporary files a crashed writer left."""
    import os
    import tempfile
    import time

    from vsdemo.robot import STALE_URDF_S, _write_once

    monkeypatch.setattr(tempfile, "gettempdir", lambda: str(tmp_path))
    old, used = _write_once("robot", "<robot name='old'/>"), _write_once("robot", "<robot name='used'/>")
    crashed = old.with_name("robot-0123.4567.tmp")  # a writer killed before its rename
    crashed.write_text("<rob")
    ancient = time.time() - STALE_URDF_S - 60
    for path in (old, used, crashed):
        os.utime(path, (ancient, ancient))
    assert _write_once("robot", "<robot name='used'/>") == used and old.exists()  # reused: nothing written...
    new = _write_once("robot", "<robot name='new'/>")
    assert not old.exists() and not crashed.exists() and new.exists()
    assert used.exists()  # ...but it was used: not stale
    assert sorted(p.name for p in new.parent.iterdir()) == sorted([used.name, new.name])


def test_a_marker_on_another_link_than_its_hand_is_refused(tmp_path, monkeypatch):
    """The PBVS task takes its pose from the marker's link and its Jacobian from the hand's: a
    robot config putting them on two links would servo one with the other's terms."""
    from vsdemo import config

    (tmp_path / "robots").mkdir()
    text = (config.CONFIG_DIR / "robots" / "jvrc1.yaml").read_text()
    assert "    parent_link: R_WRIST_Y_S\n" in text
    (tmp_path / "robots" / "jvrc1.yaml").write_text(text.replace("    parent_link: R_WRIST_Y_S\n",
                                                                 "    parent_link: R_ELBOW_P_S\n"))
    monkeypatch.setattr(config, "CONFIG_DIR", tmp_path)
    with pytest.raises(ConfigError, match=r"^robots/jvrc1\.markers\.right_hand\.parent_link: must be the hand's "
                                          r"link 'R_WRIST_Y_S' \(hands\.right_hand\), got 'R_ELBOW_P_S'$"):
        config.load_robot_config("jvrc1")
