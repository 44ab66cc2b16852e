"""Self-collision avoidance: a velocity damper on the distance between chosen pairs of bodies.

Geometry. One convex hull per rigid body of the REDUCED model (the locked fingers belong to the
wrist, so the hand's hull wraps palm and fingers), built from the processed URDF's collision
meshes (``pin.buildGeomFromUrdf`` on ``robot.model``; every mesh of the body in its joint frame,
merged and hulled with scipy's Qhull, as the PyPI coal is built without Qhull), held in a
``pin.GeometryModel`` whose collision pairs are the configured pairs. Measured on the 15 default
pairs (CPU time, the project's shared 2-core machine):

- raw collision meshes (BVH, 111 mesh-mesh pairs): 10.6 ms through ``pin.computeDistances``
  (1.1 ms calling coal pair by pair), i.e. over the whole tick, and no signed distance once the
  meshes overlap;
- convex hulls (54-189 vertices per body): 7.4 µs for all 15 pairs in C++
  (``updateGeometryPlacements`` + ``computeDistances``, GJK, EPA for a signed distance in
  penetration; the tight GJK tolerance below costs nothing measurable). A hull is what PyBullet
  collides for a mesh on a moving link, and it only fills the mesh's concavities (conservative);
- capsules fitted to the same vertices: 0.7 µs, but 3-6 cm fatter than the hulls where the arms
  work (forearm-chest 0.104 m instead of 0.165 m at half-sitting): they would eat most of a
  d_i of a few cm.

Hulls, then: the C++ part is negligible and the cost is Python: ``constraint()`` takes ~12 µs when
no pair is near (standing), ~60 µs with 4 pairs active and ~100 µs with all 15 active
(one ``computeJointJacobiansTimeVariation`` pass on this object's own pinocchio data, ~3 µs, then
plain-float arithmetic per pair and two matrix products).

Constraint. For pair (a, b), d the signed distance, p_a, p_b the witness points and
n = (p_b − p_a)/d the unit normal (coal's, also defined in penetration, where d < 0 and
p_b − p_a = d n still holds), the rate of the distance is that of the witness points seen as
points fixed in their bodies:

    ḋ = nᵀ (v_pb − v_pa) = nᵀ (J_b − J_a) q̇            (J: world-aligned point Jacobians)

which is exact where the witness points are unique (their sliding and the turning of n do not
change d to first order). The acceleration used is

    d̈ ≈ nᵀ (J_b − J_a) q̈ + nᵀ (J̇_b q̇ − J̇_a q̇)        (J̇ q̇: classical acceleration of the
                                                        body-fixed points at q̈ = 0)

and what it neglects (tests/test_self_collision.py checks that this is all of it) is

    ṅᵀ (v_pb − v_pa) + nᵀ [ω_b × (ṗ_b − v_pb) − ω_a × (ṗ_a − v_pa)]

(ṅ: the normal turning; ṗ − v_p: a witness point sliding over its body). These are quadratic in
the velocity and NOT always small: for closest features that are vertices or edges, ṅᵀΔv =
|Δv_⊥|²/d, which grows as bodies pass close by. Measured, the hand sliding past the chest at
d = 4 cm with the arm joints at 0.3 rad/s: true d̈ (q̈ = 0) +3.2 m/s², estimate −0.44 m/s², an
error of 0.018 m/s on the next velocity (9 % of ξ = 0.2 m/s); at 1 rad/s, 0.2 m/s. For a
relative translation, or a rotation common to both bodies (then it is d|ω × n|²), the neglected
part is ≥ 0 (distance between convex sets is convex in a translation): the estimate errs toward
approach, so the damper brakes tangential motion near a body more than needed, never less. With
different body rotations no sign is guaranteed. (mc_rtc/Tasks adds ṅ by a backward difference of
n across ticks; not done here, the constraint is memoryless.)

Velocity damper on the next velocity (the form of joint_limits.py), while d < d_s + 2 (d_i − d_s)
(``constraints.base.damper_reach``; the paper starts it at d_i):

    ḋ + Δt d̈ ≥ −ξ (d − d_s)/(d_i − d_s)
    ⇔   nᵀ(J_b − J_a) q̈ ≥ (−ξ ratio − ḋ)/Δt − nᵀ(J̇_b q̇ − J̇_a q̇),   ratio = (d − d_s)/(d_i − d_s)

The approach speed allowed falls from 2ξ where the row starts, through ξ at d_i, to 0 at d_s;
past d_s the ratio is negative and
the row stays active and pushes the bodies apart (ratio clipped at −1: at most ξ of separation
speed is asked, also in a deep penetration, so the row never demands a violent motion). Rows of
pairs farther (or that coal answered with a non-finite result) keep their place with a zero
row and a −INF lower bound (fixed row count). Upper bounds are +INF. The row is hard: a pair
arriving faster than 2ξ asks the rest of the braking in one tick, (|ḋ| − 2ξ)/Δt, which the QP may
find infeasible together with the torque limits (the controller then falls back); started at
d_i, the damper asked it of any pair faster than ξ (self_collision's shoulders: 63 and 81 rad/s²).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from ..config import ConfigError
from ..qp import INF, Constraint
from ..robot import Robot
from ..state import RobotState
from .base import RowConstraint, damper_ratio, damper_reach

# coal's default 1e-6 stops GJK early: the distance is then off by up to ~1e-6 m, and its finite
# differences (h = 1e-6) by up to 0.65 against nᵀ(J_b − J_a); with 1e-10 they agree to 1e-8.
GJK_TOLERANCE = 1e-10
EPA_TOLERANCE = 1e-10


def body_joint(robot: Robot, link: str) -> int:
    """The joint (rigid body of the reduced model) a link belongs to."""
    model = robot.model
    if not model.existFrame(link):
        raise ConfigError(f"robot {robot.cfg.name}: self-collision link {link!r} is not a frame of the model")
    return model.frames[model.getFrameId(link)].parentJoint


def _collision_vertices(robot: Robot) -> dict[int, np.ndarray]:
    """Collision-mesh vertices of every body of the reduced model, in its joint frame."""
    geom = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.COLLISION)
    out: dict[int, list[np.ndarray]] = {}
    for go in geom.geometryObjects:
        g = go.geometry
        if hasattr(g, "vertices"):
            V = np.asarray(g.vertices(), dtype=float)
        elif hasattr(g, "halfSide"):  # box (the soles)
            V = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * g.halfSide
        else:
            continue
        M = go.placement
        out.setdefault(go.parentJoint, []).append(V @ M.rotation.T + M.translation)
    return {j: np.vstack(v) for j, v in out.items()}


def _convex_hull(points: np.ndarray):
    import coal

    hull = ConvexHull(points)
    index = {v: k for k, v in enumerate(hull.vertices)}
    vertices = coal.StdVec_Vec3s()
    vertices.extend([np.array(points[v]) for v in hull.vertices])
    triangles = coal.StdVec_Triangle()
    triangles.extend([coal.Triangle(index[a], index[b], index[c]) for a, b, c in hull.simplices])
    return coal.Convex(vertices, triangles), len(hull.vertices)


def build_collision_model(robot: Robot, links: list[str]) -> tuple[pin.GeometryModel, dict[int, int]]:
    """A GeometryModel of the reduced model: one convex hull per body that ``links`` name.

    Returns the model and joint id -> geometry index. Hull vertices are in the joint frame
    (placement identity)."""
    vertices = _collision_vertices(robot)
    gm = pin.GeometryModel()
    geom_of_joint: dict[int, int] = {}
    for link in links:
        jid = body_joint(robot, link)
        if jid in geom_of_joint:
            continue
        if jid not in vertices:
            raise ConfigError(f"self-collision link {link!r}: its body has no collision geometry")
        hull, _ = _convex_hull(vertices[jid])
        name = f"{robot.model.names[jid]}_hull"
        go = pin.GeometryObject(name, jid, robot.model.getFrameId(link), pin.SE3.Identity(), hull)
        geom_of_joint[jid] = gm.addGeometryObject(go)
    return gm, geom_of_joint


class SelfCollision(RowConstraint):
    """Velocity dampers on the distances of ``pairs`` (link names; see the module docstring).

    A row constraint on the q̈ columns ``qdd_cols``: ``rows = len(pairs)`` rows, always. Per tick,
    after :meth:`constraint` (which needs ``state.update`` done for this tick): ``distances_m``
    (signed, every pair), ``active`` (d below ``damper_reach`` and a valid answer), and for those
    pairs ``normals`` (a → b), ``witness_a_m``, ``witness_b_m`` (world; NaN for the others),
    ``distance_rates_m_s`` (ḋ), ``jacobian`` rows nᵀ(J_b − J_a) and ``drift`` nᵀ(J̇_b q̇ − J̇_a q̇)
    (zero for the others). :meth:`distance_terms` computes them for every pair,
    :meth:`compute_distances` only the distances.
    """

    name = "self_collision"

    def __init__(self, robot: Robot, pairs: list[tuple[str, str]], qdd_cols: slice, dt: float,
                 safety_distance_m: float, interactive_distance_m: float, damper_gain_m_s: float):
        if not 0.0 <= safety_distance_m < interactive_distance_m:
            raise ConfigError(
                "self-collision: need 0 <= safety_distance_m < interactive_distance_m, got "
                f"{safety_distance_m}, {interactive_distance_m}"
            )
        if damper_gain_m_s <= 0.0 or dt <= 0.0:
            raise ConfigError("self-collision: damper_gain_m_s and dt must be > 0")
        self.model = robot.model
        self.pairs = [tuple(p) for p in pairs]
        self.cols = qdd_cols
        self.dt = dt
        self.d_s = safety_distance_m
        self.d_i = interactive_distance_m
        self._reach = damper_reach(safety_distance_m, interactive_distance_m)  # rows act below it
        self.xi = damper_gain_m_s
        self.rows = len(self.pairs)

        joints = [(body_joint(robot, a), body_joint(robot, b)) for a, b in self.pairs]
        seen = set()
        for (a, b), (ja, jb) in zip(self.pairs, joints):
            if ja == jb:
                raise ConfigError(f"self-collision pair ({a}, {b}): both links are the same rigid body")
            key = frozenset((ja, jb))
            if key in seen:
                raise ConfigError(f"self-collision pair ({a}, {b}): listed twice")
            seen.add(key)
        links = [link for pair in self.pairs for link in pair]
        self.geom_model, geom_of_joint = build_collision_model(robot, links)
        for ja, jb in joints:
            self.geom_model.addCollisionPair(pin.CollisionPair(geom_of_joint[ja], geom_of_joint[jb]))
        self.geom_data = pin.GeometryData(self.geom_model)
        # Body (joint) of coal's object 1 and 2 of each pair, read back from the model.
        self._joints = []
        for cp in self.geom_model.collisionPairs:
            objects = self.geom_model.geometryObjects
            self._joints.append((objects[cp.first].parentJoint, objects[cp.second].parentJoint))
        if [frozenset(j) for j in self._joints] != [frozenset(j) for j in joints]:
            raise RuntimeError("self-collision: the geometry model reordered the pairs")
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = GJK_TOLERANCE
            req.epa_tolerance = EPA_TOLERANCE
        self._results = list(self.geom_data.distanceResults)

        n, nv = self.rows, qdd_cols.stop - qdd_cols.start
        self.nv = nv
        self.distances_m = np.full(n, np.inf)
        self.active = np.zeros(n, dtype=bool)
        self.valid = np.ones(n, dtype=bool)  # False: coal gave a non-finite answer this tick
        self.distance_rates_m_s = np.zeros(n)
        self.jacobian = np.zeros((n, nv))
        self.drift = np.zeros(n)
        self._lo = np.full(n, -INF)
        self._hi = np.full(n, INF)
        # Bodies of the pairs and their support masks: in pinocchio's WORLD frame, data.J holds every
        # joint's motion axis (one column per dof), so body j's Jacobian is data.J on the columns of
        # its support (root to j) and the point Jacobians of all pairs come out of one product.
        self._bodies = sorted({j for pair in self._joints for j in pair})
        index = {j: i for i, j in enumerate(self._bodies)}
        self._mask = np.zeros((len(self._bodies), nv))
        for i, j in enumerate(self._bodies):
            for s in self.model.supports[j]:
                if s > 0:
                    joint = self.model.joints[s]
                    self._mask[i, joint.idx_v:joint.idx_v + joint.nv] = 1.0
        self._mask_T = self._mask.T.copy()
        self._body_index = [(index[ja], index[jb]) for ja, jb in self._joints]
        self._data = self.model.createData()  # own data: state.data stays read-only
        self._witness: list[tuple | None] = [None] * n  # (p_a, p_b, n) as read from coal
        self._all = list(range(n))
        self._rows_set = False
        self._constraint = Constraint(self.name, self.jacobian, self._lo, self._hi, self.cols)

    @property
    def witness_a_m(self) -> np.ndarray:
        """(rows, 3) witness points on body a, world [m] (NaN where not evaluated this tick)."""
        return self._witness_array(0)

    @property
    def witness_b_m(self) -> np.ndarray:
        return self._witness_array(1)

    @property
    def normals(self) -> np.ndarray:
        """(rows, 3) unit normals a → b (NaN where not evaluated this tick)."""
        return self._witness_array(2)

    def _witness_array(self, i: int) -> np.ndarray:
        return np.array([w[i] if w is not None else [np.nan] * 3 for w in self._witness])

    # ------------------------------------------------------------------ per tick
    #
    # Small-vector numpy calls cost ~0.5-1 µs each here (np.cross ~20 µs), so the per-pair work is
    # plain Python arithmetic on lists and the rows of all pairs come out of two matrix products.
    # Everything is in pinocchio's WORLD frame: a body's spatial velocity (v₀, ω) is that of its
    # point at the world origin, so a point p of it moves at v₀ + ω × p and the weights of a point
    # Jacobian along n are [n; p × n] (nᵀ(v₀ + ω × p) = nᵀv₀ + (p × n)ᵀω).

    def _distances(self, state: RobotState) -> list[float]:
        """Signed distances of all pairs at ``state`` (one C++ batch over the pairs)."""
        pin.updateGeometryPlacements(self.model, state.data, self.geom_model, self.geom_data)
        pin.computeDistances(self.geom_model, self.geom_data)
        d = [res.min_distance for res in self._results]
        self.distances_m[:] = d
        self._witness = [None] * self.rows
        finite = [x == x for x in d]
        self.valid[:] = finite  # this tick's answers (_evaluate also checks the witness points)
        if not all(finite):  # a NaN distance: that pair is treated as invalid (row free)
            d = [x if x == x else np.inf for x in d]
        return d

    def _evaluate(self, state: RobotState, indices: list[int]) -> tuple[list[int], list[float], list[float]]:
        """Rows, drifts and rates of the pairs ``indices`` (the others get zeros); ``valid``
        False for a pair coal answered with a non-finite or non-unit result. Returns the pairs
        evaluated and their drifts and rates (lists)."""
        data, v = self._data, state.v
        # world-frame J, J̇ (q̈ = 0) of every joint: one C++ pass (~3 µs), on the controller's own data
        pin.computeJointJacobiansTimeVariation(self.model, data, state.q, v)
        J = data.J
        vm = v[:, None] * self._mask_T
        twists = (J @ vm).T.tolist()          # per body: spatial velocity (v₀, ω), world frame
        accels = (data.dJ @ vm).T.tolist()    # per body: spatial acceleration at q̈ = 0 (a₀, α)
        good, weights_a, weights_b, drifts, rates = [], [], [], [], []
        for k in indices:
            res = self._results[k]
            pa, pb, n = res.getNearestPoint1().tolist(), res.getNearestPoint2().tolist(), res.normal.tolist()
            n0, n1, n2 = n
            check = pa[0] + pa[1] + pa[2] + pb[0] + pb[1] + pb[2]
            if not (abs(n0 * n0 + n1 * n1 + n2 * n2 - 1.0) < 1e-6 and check - check == 0.0):
                self.valid[k] = False  # NaN fails every comparison; inf - inf is NaN
                continue
            self.valid[k] = True
            self._witness[k] = (pa, pb, n)
            drift = rate = 0.0
            for sign, i, (p0, p1, p2), out in ((-1.0, self._body_index[k][0], pa, weights_a),
                                               (1.0, self._body_index[k][1], pb, weights_b)):
                x0, x1, x2, w0, w1, w2 = twists[i]
                a0, a1, a2, al0, al1, al2 = accels[i]
                c0, c1, c2 = p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, p0 * n1 - p1 * n0      # p × n
                out.append([n0, n1, n2, c0, c1, c2])
                u0, u1, u2 = x0 + w1 * p2 - w2 * p1, x1 + w2 * p0 - w0 * p2, x2 + w0 * p1 - w1 * p0  # v_p
                rate += sign * (n0 * u0 + n1 * u1 + n2 * u2)
                # nᵀ of the point's classical acceleration a₀ + α × p + ω × v_p
                drift += sign * (n0 * a0 + n1 * a1 + n2 * a2 + c0 * al0 + c1 * al1 + c2 * al2
                                 + n0 * (w1 * u2 - w2 * u1) + n1 * (w2 * u0 - w0 * u2) + n2 * (w0 * u1 - w1 * u0))
            drifts.append(drift)
            rates.append(rate)
            good.append(k)
        if self._rows_set:
            self.jacobian.fill(0.0)
            self.drift.fill(0.0)
            self.distance_rates_m_s.fill(0.0)
        if good:
            m = len(good)
            bodies = [self._body_index[k][1] for k in good] + [self._body_index[k][0] for k in good]
            weighted = (np.array(weights_b + weights_a) @ J) * self._mask[bodies]
            self.jacobian[good] = weighted[:m] - weighted[m:]
            self.drift[good] = drifts
            self.distance_rates_m_s[good] = rates
        self._rows_set = bool(good)
        return good, drifts, rates

    def compute_distances(self, state: RobotState) -> np.ndarray:
        """Signed distances of all pairs only (no rows). Array owned by this object."""
        self._distances(state)
        return self.distances_m

    def distance_terms(self, state: RobotState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(d, ∂d/∂q (rows, nv), drift nᵀ(J̇_b − J̇_a)q̇, ḋ) of EVERY pair at ``state`` (rows of
        pairs coal could not answer are zero, ``valid`` False). Arrays owned by this object."""
        self._distances(state)
        self._evaluate(state, self._all)
        return self.distances_m, self.jacobian, self.drift, self.distance_rates_m_s

    def constraint(self, state: RobotState) -> Constraint:
        d = self._distances(state)
        near = [k for k in self._all if d[k] < self._reach]
        lo, active = self._lo, self.active
        lo.fill(-INF)
        active.fill(False)
        if not near:
            if self._rows_set:  # last tick had rows: clear them (no C++ pass needed)
                self.jacobian.fill(0.0)
                self.drift.fill(0.0)
                self.distance_rates_m_s.fill(0.0)
                self._rows_set = False
        else:
            good, drifts, rates = self._evaluate(state, near)
            d_s, d_i, xi, dt = self.d_s, self.d_i, self.xi, self.dt
            for k, drift, rate in zip(good, drifts, rates):
                lo[k] = (-xi * damper_ratio(d[k], d_s, d_i) - rate) / dt - drift
                active[k] = True
        return self._constraint
