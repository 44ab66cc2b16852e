"""Self-collision velocity dampers (vsdemo/constraints/self_collision.py).

Motions as in test_jacobians.py: q(t) = integrate(q, t v) with v constant, so q̇ = v, q̈ = 0 and
d̈(q(t)) is the drift the constraint must predict. Configurations: joints uniform in the middle
90 % of their range, random base pose, v standard normal; fixed seeds. Pairs are checked where
the distance is a smooth function of q: separated by > 5 mm (the signed distance in penetration
is checked too, apart), and with witness points that move continuously (the same second
difference at two step sizes, i.e. no feature switch of the polytopes within the step).

- ∂d/∂q: central differences, h = 1e-6, absolute tolerance 1e-6 (observed < 1e-8; in penetration,
  where d is EPA's signed distance, 1e-5);
- drift of the body-fixed witness points with n frozen (what the constraint uses): central
  differences of nᵀ(v_pb − v_pa) along q(t), tolerance 1e-6 · max(1, |drift|) (observed ~1e-9);
- the TRUE d̈ (second difference of d, h = 1e-4) equals the drift plus the neglected terms the
  docstring lists, ṅᵀ(v_pb − v_pa) + nᵀ[ω_b × (ṗ_b − v_pb) − ω_a × (ṗ_a − v_pa)] (ṅ, ṗ by central
  differences), tolerance 1e-4 · max(1, |d̈|) (observed ≤ 2e-5): nothing else is neglected.
"""


import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

from vsdemo.config import ConfigError
from vsdemo.constraints.self_collision import SelfCollision
from vsdemo.qp import INF
from vsdemo.robot import load_robot
from vsdemo.state import RobotState

SEED = 11
N_SAMPLES = 4
H1, TOL1 = 1e-6, 1e-6
H2, TOL2_REL = 1e-4, 1e-4
MIN_DISTANCE = 0.005
DT, D_S, D_I, XI = 0.005, 0.02, 0.06, 0.2
D_REACH = D_S + 2 * (D_I - D_S)  # the rows act below it (constraints.base.damper_reach)
HAND_CHEST = ("R_WRIST_Y_S", "WAIST_R_S")
RIGHT_ARM = ["R_SHOULDER_P", "R_SHOULDER_R", "R_SHOULDER_Y", "R_ELBOW_P", "R_ELBOW_Y", "R_WRIST_R", "R_WRIST_Y"]


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def robot():
    return load_robot("jvrc1")


def pairs_of(robot):
    """The pairs the controller uses: the robot config's (configs/robots/jvrc1.yaml)."""
    return [tuple(p) for p in robot.cfg.self_collision_pairs]


@pytest.fixture(scope="module")
def sc(robot):
    return SelfCollision(robot, pairs_of(robot), slice(0, robot.nv), DT, D_S, D_I, XI)


@pytest.fixture(scope="module")
def state(robot):
    return RobotState(robot)


@pytest.fixture(scope="module")
def samples(robot):
    rng = np.random.default_rng(SEED)
    model = robot.model
    out = []
    for _ in range(N_SAMPLES):
        q = pin.neutral(model)
        mid, half = (robot.q_lower + robot.q_upper) / 2, 0.45 * (robot.q_upper - robot.q_lower)
        q[7:] = mid + half * rng.uniform(-1.0, 1.0, robot.n_joints)
        q[:3] = 0.3 * rng.standard_normal(3)
        q[3:7] = pin.Quaternion(*rng.standard_normal(4)).normalized().coeffs()
        out.append((q, rng.standard_normal(model.nv)))
    return out


def terms(sc, state, q, v):
    """Copies of (d, ∂d/∂q, drift, ḋ, p_a, p_b, n) for all pairs at (q, v)."""
    state.update(q, v)
    d, J, drift, rate = sc.distance_terms(state)
    return tuple(x.copy() for x in (d, J, drift, rate)) + (sc.witness_a_m, sc.witness_b_m, sc.normals)


def distances(sc, state, q):
    state.update(q, np.zeros(len(state.v)))
    return sc.compute_distances(state).copy()


def smooth_pairs(sc, state, model, q, v, d):
    """Pairs separated by > MIN_DISTANCE whose d is smooth along q(t) over ±2 H2."""
    dd = {}
    for h in (H2, 2 * H2):
        dp, dm = distances(sc, state, pin.integrate(model, q, h * v)), distances(sc, state, pin.integrate(model, q, -h * v))
        dd[h] = (dp - 2 * d + dm) / h**2
    ok = (d > MIN_DISTANCE) & (np.abs(dd[H2] - dd[2 * H2]) < 1e-3 * np.maximum(1.0, np.abs(dd[H2])))
    return np.flatnonzero(ok), dd[H2]


# ----------------------------------------------------------------------------- set-up


def test_the_robot_configs_pairs_and_geometry(robot, sc, state):
    pairs = pairs_of(robot)
    assert len(pairs) == sc.rows == 15 and sc.name == "self_collision"
    # One convex hull per body; every hull contains its body's collision-mesh vertices.
    geoms = {go.parentJoint: go.geometry for go in sc.geom_model.geometryObjects}
    assert len(geoms) == sc.geom_model.ngeoms == 9
    meshes = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    for go in meshes.geometryObjects:
        if go.parentJoint in geoms and hasattr(go.geometry, "vertices"):
            hull = geoms[go.parentJoint]
            V = go.geometry.vertices() @ go.placement.rotation.T + go.placement.translation
            planes = ConvexHull(np.array(hull.points())).equations  # [normal, offset] per face
            assert np.max(V @ planes[:, :3].T + planes[:, 3]) < 1e-9  # inside every face plane
    # Half-sitting: every pair is free (no row active while standing).
    q = robot.neutral_half_sitting()
    d = distances(sc, state, q)
    assert np.all(d > D_I), d
    print("\nhalf-sitting distances [m]: " + ", ".join(f"{a}/{b} {x:.3f}" for (a, b), x in zip(pairs, d)))


def test_bad_pairs_rejected(robot):
    with pytest.raises(ConfigError, match="not a frame"):
        SelfCollision(robot, [("R_WRIST_Y_S", "NO_SUCH_LINK")], slice(0, robot.nv), DT, D_S, D_I, XI)
    with pytest.raises(ConfigError, match="same rigid body"):
        SelfCollision(robot, [("base_link", "PELVIS_S")], slice(0, robot.nv), DT, D_S, D_I, XI)
    with pytest.raises(ConfigError, match="listed twice"):
        SelfCollision(robot, [HAND_CHEST, HAND_CHEST[::-1]], slice(0, robot.nv), DT, D_S, D_I, XI)
    with pytest.raises(ConfigError, match="safety_distance_m"):
        SelfCollision(robot, [HAND_CHEST], slice(0, robot.nv), DT, D_I, D_S, XI)


def test_hull_distance_is_a_lower_bound_of_the_mesh_distance(robot, sc, state, samples):
    """The hulls are conservative: never farther apart than the meshes themselves."""
    import coal

    meshes = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    by_joint = {}
    for go in meshes.geometryObjects:
        by_joint.setdefault(go.parentJoint, []).append(go)
    request, result = coal.DistanceRequest(), coal.DistanceResult()
    for q, _ in samples:
        d = distances(sc, state, q)
        for k, (ja, jb) in enumerate(sc._joints):
            if d[k] <= MIN_DISTANCE:
                continue
            mesh_d = np.inf
            for ga in by_joint[ja]:
                for gb in by_joint[jb]:
                    Ma = state.data.oMi[ja] * ga.placement
                    Mb = state.data.oMi[jb] * gb.placement
                    result.clear()
                    mesh_d = min(mesh_d, coal.distance(ga.geometry, Ma, gb.geometry, Mb, request, result))
            assert d[k] <= mesh_d + 1e-6, (sc.pairs[k], d[k], mesh_d)


# ----------------------------------------------------------------------------- derivatives


def test_witness_points_and_normal(sc, state, samples):
    for q, v in samples:
        d, _, _, _, pa, pb, n = terms(sc, state, q, v)
        assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
        assert np.allclose(pb - pa, d[:, None] * n, atol=1e-9)   # also in penetration (d < 0)


def test_distance_jacobian_vs_finite_differences(robot, sc, state, samples):
    model = robot.model
    rng = np.random.default_rng(SEED + 1)
    checked, penetrating, worst = 0, 0, 0.0
    for q, _ in samples:
        d, J = terms(sc, state, q, np.zeros(model.nv))[:2]
        for _ in range(3):
            u = rng.standard_normal(model.nv)
            fd = (distances(sc, state, pin.integrate(model, q, H1 * u))
                  - distances(sc, state, pin.integrate(model, q, -H1 * u))) / (2 * H1)
            err = np.abs(J @ u - fd)
            separated = d > MIN_DISTANCE
            assert np.all(err[separated] < TOL1), (err, d)
            # signed distance in penetration (EPA): the same formula holds
            assert np.all(err[~separated & (d < -MIN_DISTANCE)] < 10 * TOL1), (err, d)
            penetrating += int((d < -MIN_DISTANCE).sum())
            checked += int(separated.sum())
            worst = max(worst, float(err[separated].max(initial=0.0)))
            # teeth: the rows with the normal reversed (or a → b swapped) miss by far
            assert np.max(np.abs(-J @ u - fd)[separated]) > 1e3 * TOL1
    assert checked >= 0.7 * N_SAMPLES * 3 * sc.rows
    print(f"\n∂d/∂q vs FD: {checked} checks, worst error {worst:.1e} (+ {penetrating} in penetration)")


def _body_point_velocity(model, data, q, v, jid, p_local):
    """World velocity of a point fixed in body jid, by pinocchio's LOCAL joint twist (a path
    independent of the constraint's world-aligned Jacobians)."""
    pin.forwardKinematics(model, data, q, v)
    twist = data.v[jid]
    return data.oMi[jid].rotation @ (twist.linear + np.cross(twist.angular, p_local))


def test_drift_vs_finite_differences(robot, sc, state, samples):
    model = robot.model
    data = model.createData()
    checked, worst_frozen, worst_full, neglected_max = 0, 0.0, 0.0, 0.0
    for q, v in samples:
        d, J, drift, rate, pa, pb, n = terms(sc, state, q, v)
        assert np.allclose(rate, J @ v, atol=1e-12)
        ks, dd_true = smooth_pairs(sc, state, model, q, v, d)
        # witness points and normal at q(±H1): their rates
        wp = terms(sc, state, pin.integrate(model, q, H1 * v), v)[4:]
        wm = terms(sc, state, pin.integrate(model, q, -H1 * v), v)[4:]
        pa_dot, pb_dot, n_dot = ((p - m) / (2 * H1) for p, m in zip(wp, wm))
        state.update(q, v)
        for k in ks:
            ja, jb = sc._joints[k]
            la, lb = state.data.oMi[ja].actInv(pa[k]), state.data.oMi[jb].actInv(pb[k])

            def rate_frozen(t):
                qt = pin.integrate(model, q, t * v)
                return n[k] @ (_body_point_velocity(model, data, qt, v, jb, lb)
                               - _body_point_velocity(model, data, qt, v, ja, la))

            fd = (rate_frozen(H1) - rate_frozen(-H1)) / (2 * H1)
            err = abs(fd - drift[k])
            assert err < TOL1 * max(1.0, abs(drift[k])), (sc.pairs[k], fd, drift[k])
            assert abs(rate_frozen(0.0) - rate[k]) < 1e-12
            # the true d̈ = drift + the neglected terms listed in the module docstring
            va = _body_point_velocity(model, data, q, v, ja, la)
            vb = _body_point_velocity(model, data, q, v, jb, lb)
            wa = data.oMi[ja].rotation @ data.v[ja].angular
            wb = data.oMi[jb].rotation @ data.v[jb].angular
            neglected = n_dot[k] @ (vb - va) + n[k] @ (np.cross(wb, pb_dot[k] - vb) - np.cross(wa, pa_dot[k] - va))
            resid = abs(dd_true[k] - drift[k] - neglected)
            assert resid < TOL2_REL * max(1.0, abs(dd_true[k])), (sc.pairs[k], dd_true[k], drift[k], neglected)
            # teeth: without the drift (or without the neglected part) the true d̈ is missed
            assert abs(dd_true[k] - neglected) > 10 * TOL2_REL * max(1.0, abs(dd_true[k])) or abs(drift[k]) < 1e-2
            checked += 1
            worst_frozen, worst_full = max(worst_frozen, err), max(worst_full, resid)
            neglected_max = max(neglected_max, abs(neglected))
    assert checked >= 0.7 * N_SAMPLES * sc.rows
    print(f"\ndrift vs FD: {checked} pairs, frozen-n error {worst_frozen:.1e}, true d̈ residual "
          f"{worst_full:.1e}; neglected terms up to {neglected_max:.2f} m/s² (v ~ N(0, 1) on all 38 dofs)")


# ----------------------------------------------------------------------------- activation


def drive_to_distance(robot, sc, state, q0, k, target, iters=60):
    """Newton steps on the right-arm joints until pair k is at signed distance ``target``."""
    iv = np.array([robot.joint_index_v(j) for j in RIGHT_ARM])
    iq = iv + 1  # revolute joints after the free flyer (nq = nv + 1)
    q = q0.copy()
    for _ in range(iters):
        d, J = terms(sc, state, q, np.zeros(robot.nv))[:2]
        err = d[k] - target
        if abs(err) < 1e-6:
            return q
        g = J[k, iv]
        step = -err * g / (g @ g)
        q[iq] += step * min(1.0, 0.1 / np.max(np.abs(step)))
    raise AssertionError(f"could not bring {sc.pairs[k]} to {target} m (at {d[k]})")


@pytest.fixture(scope="module")
def hand_chest_configs(robot, sc, state):
    k = sc.pairs.index(HAND_CHEST)
    q = robot.neutral_half_sitting()
    out = {}
    for target in (0.12, 0.08, 0.04, 0.01, -0.005, -0.03):  # free, before d_i, interactive, past d_s, penetrations
        q = drive_to_distance(robot, sc, state, q, k, target)
        out[target] = q.copy()
    return k, out


def _v_arm(robot, seed):
    v = np.zeros(robot.nv)
    iv = [robot.joint_index_v(j) for j in RIGHT_ARM]
    v[iv] = 0.3 * np.random.default_rng(seed).standard_normal(len(iv))
    return v


def test_activation_free_interactive_past_safety(robot, sc, state, hand_chest_configs):
    k, configs = hand_chest_configs
    for target, q in configs.items():
        for v in (np.zeros(robot.nv), _v_arm(robot, 3)):
            state.update(q, v)
            rows = sc.constraint(state)
            assert rows.A.shape == (sc.rows, robot.nv) and rows.cols == slice(0, robot.nv)
            assert np.all(rows.upper >= INF) and not rows.equality
            d = sc.distances_m[k]
            assert abs(d - target) < 1e-6
            # inactive rows: zero, lower bound −INF; active rows: d < d_s + 2 (d_i − d_s)
            assert np.array_equal(sc.active, sc.distances_m < D_REACH)
            assert np.all(rows.lower[~sc.active] <= -INF) and not np.any(rows.A[~sc.active])
            if target > D_REACH:
                assert not sc.active[k]
                continue
            assert sc.active[k]
            # the bound is the damper on the NEXT velocity: ḋ + Δt (A q̈ + drift) ≥ −ξ ratio
            ratio = max((d - D_S) / (D_I - D_S), -1.0)
            A, lo = rows.A[k], rows.lower[k]
            _, J, drift, rate = (x.copy() for x in sc.distance_terms(state))
            assert np.allclose(A, J[k], atol=1e-12) and abs(sc.distance_rates_m_s[k] - J[k] @ v) < 1e-12
            assert lo == pytest.approx((-XI * ratio - J[k] @ v) / DT - drift[k], rel=1e-12, abs=1e-9)
            qdd = A * lo / (A @ A)  # on the boundary
            assert J[k] @ v + DT * (A @ qdd + drift[k]) == pytest.approx(-XI * ratio, abs=1e-9)
            if not v.any():  # at rest: approach allowed before d_s, separation demanded past it
                assert (lo < 0) if d > D_S else (lo > 0)
                assert np.isfinite(lo)


def test_push_apart_is_capped_at_xi(robot, sc, state, hand_chest_configs):
    k, configs = hand_chest_configs
    state.update(configs[-0.03], np.zeros(robot.nv))
    deep = SelfCollision(robot, [HAND_CHEST], slice(0, robot.nv), DT, 0.10, 0.14, XI)  # d ≪ d_s
    rows = deep.constraint(state)
    assert deep.active[0] and rows.lower[0] == pytest.approx(XI / DT - deep.drift[0])


def test_penetration_does_not_crash(robot, sc, state, hand_chest_configs):
    k, configs = hand_chest_configs
    model = robot.model
    for target in (-0.005, -0.03):
        q = configs[target]
        d, J, drift, rate, pa, pb, n = terms(sc, state, q, _v_arm(robot, 5))
        assert d[k] == pytest.approx(target, abs=1e-6) and sc.valid[k]
        assert np.all(np.isfinite(J[k])) and np.isfinite(drift[k])
        assert np.allclose(pb[k] - pa[k], d[k] * n[k], atol=1e-9)
        # the signed distance keeps its gradient in penetration (so the row pushes apart)
        u = _v_arm(robot, 6)
        fd = (distances(sc, state, pin.integrate(model, q, H1 * u))[k]
              - distances(sc, state, pin.integrate(model, q, -H1 * u))[k]) / (2 * H1)
        assert abs(J[k] @ u - fd) < 1e-5
        state.update(q, np.zeros(robot.nv))
        rows = sc.constraint(state)
        assert sc.active[k] and rows.lower[k] > 0 and np.all(np.isfinite(rows.A))


def test_a_pair_coal_cannot_answer_is_free_for_that_tick_only(robot, sc, state, hand_chest_configs, monkeypatch):
    """A NaN distance (coal could not answer) makes its pair invalid, its row free, that tick;
    the next tick's answer makes it valid again, whether or not the pair is near."""
    k, configs = hand_chest_configs
    state.update(configs[0.01], np.zeros(robot.nv))  # pair k within d_i, its row acting
    far = next(j for j, d in enumerate(sc.compute_distances(state)) if d > sc.d_i)
    compute = pin.computeDistances

    def coal_fails_on(pairs):
        def failing(geom_model, geom_data):
            compute(geom_model, geom_data)
            for j in pairs:
                geom_data.distanceResults[j].min_distance = float("nan")
        return failing

    monkeypatch.setattr(pin, "computeDistances", coal_fails_on([k, far]))
    rows = sc.constraint(state)
    assert not sc.valid[k] and not sc.valid[far] and not sc.active[k] and rows.lower[k] == -INF
    monkeypatch.setattr(pin, "computeDistances", compute)
    sc.constraint(state)
    assert sc.valid[k] and sc.valid[far] and sc.active[k]


# ----------------------------------------------------------------------------- cost
