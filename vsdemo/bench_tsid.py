"""Benchmark only: our controller tick against TSID's, same robot, same states, same task set.

``compare_with_tsid(n_ticks)`` records ONE state trajectory (the states the controller saw in a
``push`` run of :class:`vsdemo.loop.ClosedLoop`: standing, a 60 N push at t = 2 s, recovery) and
replays it, state by state and interleaved in one process, through

- OURS: :class:`vsdemo.controller.WholeBodyController` with the ``stand`` controller config plus a
  right-wrist SE3 task (:class:`BenchmarkSE3Task`, defined here, benchmark-only): model update
  (pinocchio + contact Jacobians) + QP assembly + DAQP solve (+ the torques), i.e. one
  ``update_model`` + ``solve``. Self-collision avoidance is switched off there (TSID has no such
  constraint); ``ours_with_self_collision_ms`` is the same controller with it on (stand default);
- TSID: ``InverseDynamicsFormulationAccForce`` with the same tasks: ``computeProblemData`` +
  ``SolverHQuadProgFast.solve`` (eiquadprog-fast, TSID's default) + accelerations and torques;
- TSID with DAQP, when the tsid build has a DAQP solver (tsid 1.10.0 has none; see
  ``benchmarks/build_tsid.sh``);
- the FLOOR of a Python tick (:mod:`vsdemo.bench_floor`): the pinocchio calls the task set needs
  and DAQP on ours' QP of the same tick with its equalities eliminated, nothing else.

Task set on both sides (weights as in configs/default.yaml; kd = 2 ζ √kp, ζ = 1):
CoM (kp 20, w 1000), base orientation (kp 20, w 300; TSID: an SE3 task on base_link masked to
the rotation, world-aligned like ours), posture (kp 10, w 0.1), right-wrist SE3 R_WRIST_Y_S
(kp 10, w 100, LOCAL frame, goal 4 cm in front of and 3 cm above its half-sitting pose, rotated
0.1 rad), both feet in rigid contact (6 acceleration rows each, J q̈ + J̇q̇ = −20 J q̇: TSID's
Contact6d with Kp 0, Kd 20), friction μ 0.5, joint velocity bounds and torque limits as hard
constraints. ``tsid_no_limits_ms`` is TSID without the two limit tasks (the bare task set).

Timing: ``time.perf_counter`` around each call, single-threaded (:func:`single_threaded`: OpenMP
and numpy's OpenBLAS at 1 thread; with 2 OpenMP threads TSID's Eigen products stall for ms on a
loaded 2-core machine), 50 warm-up states not counted.

Why the comparison is fair, and what differs:
- Same robot model object (the reduced pinocchio model, fingers locked), same states, same tasks,
  same gains and weights, the same solver class (a dense exact active-set QP on the same 62
  variables: TSID's Contact6d also has 12 force variables per foot, the 3D forces of the 4 sole
  corners, like ours), one Python call per tick on both sides, timed the same way.
- TSID's contact constrains the foot's 6D acceleration exactly like ours; its forces are in the
  foot frame (ours: world axes) and its friction pyramids (4 rows per corner) bound the SUM of
  the normal forces (fMin = 4 N = our 4 × 1 N per corner; the pyramids make each corner
  unilateral); its force regularization is on the foot wrench (6 rows, w 1e-5 toward half the
  weight) where ours is on the 24 corner forces (w 1e-7 toward an even share).
- TSID is C++: its problem data costs what pinocchio costs (``computeAllTerms``: M, h, all
  Jacobians, CoM, centroidal terms) plus Eigen; ours is Python/numpy around pinocchio calls.
- Limits: ours bounds q̈ with velocity limits AND position dampers and passes them to DAQP as
  simple bounds; TSID's TaskJointBounds has velocity limits only, and eiquadprog has no simple
  bounds, so TSID turns every bound and every two-sided row into two one-sided inequalities.
- Drift of frame tasks: ours uses pinocchio's spatial acceleration (the derivative of the LOCAL
  twist), TSID the classical one; TSID has no q̈ regularizer (ours: 1e-4), its solver adds 1e-8
  to the Hessian's diagonal. So the solutions are close, not equal: ``qdd_diff_vs_tsid`` is the
  largest |q̈_ours − q̈_tsid| per tick (median about 5e-4 rad/s² on accelerations of ~1 rad/s²
  when this was written), i.e. both sides solve the same problem.
"""

from __future__ import annotations

import contextlib
import ctypes
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

from .bench import _stats_ms
from .bench_floor import FloorTick
from .config import damping_from_ratio, load_run_config
from .controller import WholeBodyController
from .loop import ClosedLoop
from .qp import Objective
from .state import LOCAL, RobotState
from .tasks.base import Task

BUILD_HINT = "tsid is not importable: build it with `bash benchmarks/build_tsid.sh` (benchmark-only dependency)"

WRIST_FRAME = "R_WRIST_Y_S"
WRIST_KP, WRIST_WEIGHT = 10.0, 100.0
WRIST_KD = damping_from_ratio(WRIST_KP, 1.0)  # critically damped, as the other tasks
WRIST_GOAL_OFFSET_M = np.array([0.04, 0.0, 0.03])  # world axes, from the half-sitting wrist pose
WRIST_GOAL_ROTATION_RAD = np.array([0.0, 0.1, 0.0])  # local rotation vector
TSID_FORCE_REGULARIZATION = 1e-5
WARMUP_TICKS = 50


def import_tsid():
    """``import tsid``, also from this repo's ``build/tsid-prefix`` (see benchmarks/build_tsid.sh)."""
    with warnings.catch_warnings():
        # TSID's bindings register one converter twice: a harmless RuntimeWarning at import.
        warnings.filterwarnings("ignore", message="to-Python converter", category=RuntimeWarning)
        try:
            import tsid
            return tsid
        except ImportError:
            pass
        site = (Path(__file__).resolve().parents[1] / "build" / "tsid-prefix" / "lib"
                / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages")
        if not (site / "tsid" / "__init__.py").is_file():
            raise ImportError(BUILD_HINT)
        sys.path.insert(0, str(site))
        try:
            import tsid
        except ImportError as exc:
            raise ImportError(f"{BUILD_HINT} ({exc})") from None
        return tsid


class BenchmarkSE3Task(Task):
    """BENCHMARK-ONLY SE3 task of a frame (the package has no plain frame SE3 task yet).

    Error in the frame's LOCAL frame, as TSID's errorInSE3: with E = oMf⁻¹ · oM_goal,
    e = [translation(E); log3(rotation(E))] (decoupled, not log6); the LOCAL twist ν = J q̇
    (pinocchio LOCAL Jacobian); eq. 12 with a static goal asks ν̇* = kp e − kd ν,
    and ν̇ = J q̈ + (J̇q̇) with J̇q̇ pinocchio's spatial acceleration at q̈ = 0 (the derivative of
    the LOCAL twist). Objective ``w/2 ‖J q̈ − (ν̇* − J̇q̇)‖²``.
    """

    def __init__(self, name: str, frame_id: int, kp: float, kd: float, weight: float, cols: slice, goal: pin.SE3):
        super().__init__(weight, cols)
        self.name = name
        self.frame_id = frame_id
        self.kp, self.kd = kp, kd
        self.goal = goal

    def error(self, state: RobotState) -> np.ndarray:
        E = state.placement(self.frame_id).actInv(self.goal)
        return np.concatenate([E.translation, pin.log3(E.rotation)])

    def objective(self, state: RobotState) -> Objective:
        J = state.jacobian(self.frame_id, LOCAL)
        nu = state.twist(self.frame_id, LOCAL)
        acc = self.kp * self.error(state) - self.kd * nu
        return Objective(self.name, J, acc - state.spatial_drift(self.frame_id, LOCAL), self.weight, self.cols)


def record_push_states(n_ticks: int):
    """(robot, q0, dt, states): the (q, v) the controller saw in each tick of one push run."""
    cfg = load_run_config("push")
    dt = cfg.sim.dt_control_s
    cfg = load_run_config("push", assignments=[f"duration_s={n_ticks * dt}"])
    loop = ClosedLoop(cfg)
    states = []
    try:
        for _ in range(n_ticks):
            loop.step()
            states.append((loop.last_state.q.copy(), loop.last_state.v.copy()))
        if loop.monitor.fall.fell:
            raise RuntimeError(f"the recorded push run fell: {loop.monitor.fall.reason}")
    finally:
        loop.close()
    return loop.robot, loop.q0, dt, states


def wrist_goal(robot, q0: np.ndarray) -> pin.SE3:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    M = data.oMf[robot.frame_id(WRIST_FRAME)]
    return pin.SE3(M.rotation @ pin.exp3(WRIST_GOAL_ROTATION_RAD), M.translation + WRIST_GOAL_OFFSET_M)


def build_ours(robot, q0: np.ndarray, dt: float, goal: pin.SE3, self_collision: bool = False) -> WholeBodyController:
    """The ``stand`` controller plus the wrist SE3 task; self-collision avoidance off unless asked
    (TSID has no such constraint: it is not part of the compared task set)."""
    assignments = [] if self_collision else ["controller.self_collision.enabled=false"]
    ctrl = WholeBodyController(robot, load_run_config("stand", assignments=assignments).controller, dt, q0)
    ctrl.add_task(
        BenchmarkSE3Task("right_wrist_se3", robot.frame_id(WRIST_FRAME), WRIST_KP, WRIST_KD, WRIST_WEIGHT, ctrl.qdd_cols, goal)
    )
    return ctrl


class TsidController:
    """TSID's InverseDynamicsFormulationAccForce with the task set of the module docstring."""

    def __init__(self, tsid, ctrl: WholeBodyController, q0: np.ndarray, dt: float, goal: pin.SE3,
                 limits: bool = True):
        robot, cfg = ctrl.robot, ctrl.cfg
        nv = robot.nv
        self.wrapper = tsid.RobotWrapper(robot.model, False)  # free-flyer root: floating base
        self.form = form = tsid.InverseDynamicsFormulationAccForce("tsid", self.wrapper, False)
        form.computeProblemData(0.0, q0, np.zeros(nv))
        data = form.data()
        self.tasks = []  # keep the Python objects alive as long as the formulation

        c = cfg.contacts
        for foot, points in robot.contacts.items():
            contact = tsid.Contact6d(
                f"contact_{foot}", self.wrapper, points.frame, points.corners_in_frame.T.copy(),
                np.array([0.0, 0.0, 1.0]), c.friction_coefficient, 4 * c.min_normal_force_N, 1e4,
            )
            contact.setKp(np.zeros(6))
            contact.setKd(c.foot_acceleration_damping * np.ones(6))
            contact.setReference(self.wrapper.framePosition(data, points.frame_id))
            contact.setForceReference(np.array([0.0, 0.0, ctrl.weight_N / len(robot.contacts), 0.0, 0.0, 0.0]))
            form.addRigidContact(contact, TSID_FORCE_REGULARIZATION)
            self.tasks.append(contact)

        com = tsid.TaskComEquality("com", self.wrapper)
        com.setKp(ctrl.com_task.kp * np.ones(3))
        com.setKd(ctrl.com_task.kd * np.ones(3))
        self._reference(tsid, com, "com_ref", ctrl.com_task.target_m)
        form.addMotionTask(com, ctrl.com_task.weight, 1, 0.0)

        base = tsid.TaskSE3Equality("base_orientation", self.wrapper, robot.cfg.base_link)
        base.setKp(ctrl.base_task.kp * np.ones(6))
        base.setKd(ctrl.base_task.kd * np.ones(6))
        base.setMask(np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0]))
        base.useLocalFrame(False)  # ours is world-aligned
        base_pose = self.wrapper.framePosition(data, robot.frame_id(robot.cfg.base_link))
        self._reference(tsid, base, "base_ref", pin.SE3(ctrl.base_task.R_world_goal, base_pose.translation))
        form.addMotionTask(base, ctrl.base_task.weight, 1, 0.0)

        posture = tsid.TaskJointPosture("posture", self.wrapper)
        posture.setKp(ctrl.posture_task.kp * np.ones(robot.n_joints))
        posture.setKd(ctrl.posture_task.kd * np.ones(robot.n_joints))
        self._reference(tsid, posture, "posture_ref", ctrl.posture_task.q_ref)
        form.addMotionTask(posture, ctrl.posture_task.weight, 1, 0.0)

        wrist = tsid.TaskSE3Equality("right_wrist_se3", self.wrapper, WRIST_FRAME)
        wrist.setKp(WRIST_KP * np.ones(6))
        wrist.setKd(WRIST_KD * np.ones(6))
        self._reference(tsid, wrist, "wrist_ref", goal)
        form.addMotionTask(wrist, WRIST_WEIGHT, 1, 0.0)
        self.tasks += [com, base, posture, wrist]

        if limits:
            joint_bounds = tsid.TaskJointBounds("joint_velocity_bounds", self.wrapper, dt)
            joint_bounds.setVelocityBounds(-robot.v_max, robot.v_max)
            form.addMotionTask(joint_bounds, 1.0, 0, 0.0)
            torque_bounds = tsid.TaskActuationBounds("torque_limits", self.wrapper)
            torque_bounds.setBounds(-robot.tau_max, robot.tau_max)
            form.addActuationTask(torque_bounds, 1.0, 0, 0.0)
            self.tasks += [joint_bounds, torque_bounds]

        self.solvers = {"eiquadprog_fast": tsid.SolverHQuadProgFast("eiquadprog-fast")}
        self.daqp_note = "tsid build has no DAQP solver (none in tsid 1.10.0: upstream PR #326, after 1.10.0)"
        daqp_names = [n for n in dir(tsid) if n.startswith("Solver") and "daqp" in n.lower()]
        if daqp_names:
            try:
                self.solvers["daqp"] = getattr(tsid, daqp_names[0])("daqp")
                self.daqp_note = f"tsid.{daqp_names[0]}"
            except Exception as exc:  # an unknown future API: report, do not fail the benchmark
                self.daqp_note = f"tsid.{daqp_names[0]} could not be constructed: {exc}"
        for solver in self.solvers.values():
            solver.resize(form.nVar, form.nEq, form.nIn)
        self.sizes = {"variables": form.nVar, "equalities": form.nEq, "inequality_rows_two_sided": form.nIn}

    @staticmethod
    def _reference(tsid, task, name: str, value) -> None:
        if isinstance(value, pin.SE3):
            task.setReference(tsid.TrajectorySE3Constant(name, value).computeNext())
        else:
            task.setReference(tsid.TrajectoryEuclidianConstant(name, np.asarray(value, float)).computeNext())

    def tick(self, solver_name: str, t: float, q: np.ndarray, v: np.ndarray):
        """(problem-data seconds, solve seconds, q̈ or None on failure)."""
        t0 = time.perf_counter()
        hqp = self.form.computeProblemData(t, q, v)
        t1 = time.perf_counter()
        sol = self.solvers[solver_name].solve(hqp)
        ok = sol.status == 0
        qdd = self.form.getAccelerations(sol)
        self.form.getActuatorForces(sol)
        t2 = time.perf_counter()
        return t1 - t0, t2 - t1, (qdd if ok and np.all(np.isfinite(qdd)) else None)


@contextlib.contextmanager
def single_threaded():
    """One thread for OpenMP and for numpy's OpenBLAS while timing; yields what was changed.

    A control tick runs on one core. TSID is compiled with -fopenmp (pinocchio's CMake package
    requires OpenMP), so Eigen parallelizes its products inside TSID's solve over 2 OpenMP threads:
    on this shared, loaded 2-core machine that made the TSID solve 40x slower in bursts (median
    6.2 ms instead of 0.13 ms over 2000 ticks). numpy's OpenBLAS also threads our 62x62 products.
    """
    changed, restore = {}, []
    try:
        gomp = ctypes.CDLL("libgomp.so.1")  # the instance pinocchio already loaded
        n = gomp.omp_get_max_threads()
        gomp.omp_set_num_threads(1)
        restore.append(lambda: gomp.omp_set_num_threads(n))
        changed["openmp_threads"] = f"{n} -> 1"
    except (OSError, AttributeError):
        changed["openmp_threads"] = "libgomp not loaded"
    libs = sorted((Path(np.__file__).resolve().parent.parent / "numpy.libs").glob("*openblas*.so*"))
    changed["numpy_openblas_threads"] = "numpy's OpenBLAS not found"
    for path in libs:
        lib = ctypes.CDLL(str(path))
        for get, put in (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                         ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
                         ("openblas_get_num_threads", "openblas_set_num_threads")):
            if hasattr(lib, get) and hasattr(lib, put):
                n = getattr(lib, get)()
                getattr(lib, put)(1)
                restore.append(lambda f=getattr(lib, put), n=n: f(n))
                changed["numpy_openblas_threads"] = f"{n} -> 1"
                break
    try:
        yield changed
    finally:
        for undo in reversed(restore):
            undo()


def _tsid_version(tsid) -> str:
    """tsid has no __version__: read the stamp benchmarks/build_tsid.sh leaves in its prefix."""
    stamp = Path(tsid.__file__).resolve().parents[4] / ".built"  # <prefix>/lib/pythonX.Y/site-packages/tsid
    if stamp.is_file():
        return stamp.read_text().split(" pinocchio")[0].replace("tsid ", "")
    return getattr(tsid, "__version__", "unknown")


def _replay(states, dt, ours_runs, floor, tsid_runs, times, failures, qdd_diff) -> None:
    """Each state through each of ours, the floor (on the first of ours' QP), then each TSID
    variant (interleaved: same machine noise)."""
    for i, (q, v) in enumerate(states):
        record = i >= WARMUP_TICKS
        t = i * dt
        reference = None
        for key, ctrl in ours_runs:
            t0 = time.perf_counter()
            ctrl.update_model(q, v, t)
            command = ctrl.solve()
            elapsed = time.perf_counter() - t0
            reference = command if reference is None else reference
            if record:
                timing = ctrl.stats.timings[-1]
                times[key].append(elapsed)
                times[key + "_model"].append(timing.model_s)
                times[key + "_assembly"].append(timing.assembly_s)
                times[key + "_solve"].append(timing.solve_s)
                failures[key] += not command.ok
        pinocchio_s = floor.pinocchio_calls(q, v)
        solved = floor.solve_reduced(ours_runs[0][1].last_problem) if reference.ok else None
        if record and solved is None:
            failures["floor"] += 1
        elif record:
            daqp_s, x = solved
            times["floor"].append(pinocchio_s + daqp_s)
            times["floor_pinocchio"].append(pinocchio_s)
            times["floor_daqp"].append(daqp_s)
            qdd_diff["floor"].append(float(np.max(np.abs(reference.qdd - x[:len(reference.qdd)]))))
        for key, formulation, solver in tsid_runs:
            data_s, solve_s, qdd = formulation.tick(solver, t, q, v)
            if not record:
                continue
            if qdd is None:
                failures[key] += 1
                continue
            times[key].append(data_s + solve_s)
            times[key + "_data"].append(data_s)
            times[key + "_solve"].append(solve_s)
            if key == "tsid" and reference.ok:
                qdd_diff["tsid"].append(float(np.max(np.abs(reference.qdd - qdd))))


def compare_with_tsid(n_ticks: int = 2000) -> dict:
    """Ours vs TSID per tick on the same recorded states (see the module docstring).

    Returns {"ours_ms": {median, p99}, "tsid_ms": {...}, "ratio_vs_tsid": ours median / TSID
    median, the splits, TSID without limits, TSID+DAQP when the build has it, ours with the
    default stand config (self-collision on), the floor of a Python tick and its ratio to TSID,
    problem sizes, failures, and |q̈_ours − q̈_tsid|}.
    Raises ImportError (one line) when tsid is not importable.
    """
    tsid = import_tsid()
    t_record = time.perf_counter()
    robot, q0, dt, states = record_push_states(n_ticks + WARMUP_TICKS)
    t_record = time.perf_counter() - t_record
    goal = wrist_goal(robot, q0)
    ours = build_ours(robot, q0, dt, goal)
    ours_runs = [("ours", ours), ("ours_with_self_collision", build_ours(robot, q0, dt, goal, self_collision=True))]
    theirs = TsidController(tsid, ours, q0, dt, goal, limits=True)
    bare = TsidController(tsid, ours, q0, dt, goal, limits=False)
    tsid_runs = [("tsid", theirs, "eiquadprog_fast")]
    if "daqp" in theirs.solvers:
        tsid_runs.append(("tsid_daqp", theirs, "daqp"))
    tsid_runs.append(("tsid_no_limits", bare, "eiquadprog_fast"))
    times: dict[str, list[float]] = {}
    for key, _ in ours_runs:
        for part in ("", "_model", "_assembly", "_solve"):
            times[key + part] = []
    for key, _, _ in tsid_runs:
        for part in ("", "_data", "_solve"):
            times[key + part] = []
    floor = FloorTick(robot, robot.frame_id(WRIST_FRAME), goal)
    for part in ("", "_pinocchio", "_daqp"):
        times["floor" + part] = []
    failures = {key: 0 for key, *_ in ours_runs + tsid_runs} | {"floor": 0}
    qdd_diff: dict[str, list[float]] = {"tsid": [], "floor": []}
    with single_threaded() as threads:
        _replay(states, dt, ours_runs, floor, tsid_runs, times, failures, qdd_diff)

    def largest(diffs):
        return {"median": float(np.median(diffs)) if diffs else None, "max": float(np.max(diffs)) if diffs else None}

    def split(key, parts):
        return {name: _stats_ms(times[f"{key}_{part}"]) for name, part in parts}

    ours_parts = (("model", "model"), ("assembly", "assembly"), ("solve", "solve"))
    tsid_parts = (("computeProblemData", "data"), ("solve", "solve"))
    p = ours.layout.problem
    result = {
        "ticks": n_ticks,
        "states": "push run (60 N on the torso at t = 2 s), recorded once, replayed to all",
        "ours_ms": _stats_ms(times["ours"]),
        "ours_split_ms": split("ours", ours_parts),
        "tsid_ms": _stats_ms(times["tsid"]),
        "tsid_split_ms": split("tsid", tsid_parts),
        "tsid_daqp_ms": _stats_ms(times["tsid_daqp"]) if "tsid_daqp" in times else None,
        "tsid_daqp": theirs.daqp_note,
        "tsid_no_limits_ms": _stats_ms(times["tsid_no_limits"]),
        "ours_with_self_collision_ms": _stats_ms(times["ours_with_self_collision"]),
        "ours_with_self_collision_split_ms": split("ours_with_self_collision", ours_parts),
        "threads": threads,
        "failures": failures,
        "qdd_diff_vs_tsid": largest(qdd_diff["tsid"]),
        # the floor of a Python tick (vsdemo/bench_floor.py): pinocchio's calls + DAQP, reduced QP
        "floor_ms": _stats_ms(times["floor"]),
        "floor_split_ms": {"pinocchio": _stats_ms(times["floor_pinocchio"]), "daqp_reduced_qp": _stats_ms(times["floor_daqp"])},
        "floor_qdd_diff_vs_ours": largest(qdd_diff["floor"]),  # the reduced QP is the same problem
        "problem_sizes": {
            "ours": {"variables": p.n, "equalities": int(p.is_equality.sum()),
                     "inequality_rows_two_sided": int((~p.is_equality).sum()), "simple_bounds": p.n},
            "tsid": theirs.sizes,
            "tsid_no_limits": bare.sizes,
        },
        "versions": {"tsid": _tsid_version(tsid), "pinocchio": pin.__version__},
        "record_s": t_record,
    }
    tsid_median = result["tsid_ms"]["median"]
    result["ratio_vs_tsid"] = result["ours_ms"]["median"] / tsid_median if tsid_median else None
    result["floor_ratio_vs_tsid"] = result["floor_ms"]["median"] / tsid_median if tsid_median else None
    return result


def main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m vsdemo.bench_tsid", description=__doc__.splitlines()[0])
    p.add_argument("--ticks", type=int, default=2000)
    p.add_argument("--json", help="write the figures to this file (stdout also carries PyBullet's banner)")
    args = p.parse_args(argv)
    try:
        text = json.dumps(compare_with_tsid(args.ticks), indent=2)
    except ImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
