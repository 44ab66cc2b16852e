"""Benchmark: figures, not pass/fail.
``python -m vsdemo.bench [--quick] [--sections S,...] [--json FILE]``

Sections (all in one process and one run, so ratios compare like with like):
- tick:     controller tick (model update, QP assembly, solve) median and p99 on ``stand``, ``gaze``
            (IBVS gaze, camera in the loop) and ``gaze_occlusion`` (every visual task and
            constraint of it on: IBVS gaze, occlusion, self-collision; camera in the loop), and
            the headless real-time factor of each loop;
- solvers:  DAQP vs OSQP on the same problems (the recorded states of a ``push`` run, and the
            problems a ``gaze_occlusion`` loop solves, visibility rows and slacks included): solve
            time median/p99, distance of q̈ to the exact (DAQP) optimum, constraint violation,
            failures, and the KKT residuals that certify the exact reference;
- balance:  both command interfaces: CoM error and foot slip standing, and the largest push
            (sideways and forward, 0.2 s on the torso) survived;
- tsid:     our tick and TSID 1.10's on the same states and task set (needs
            benchmarks/build_tsid.sh; skipped with a one-line reason otherwise);
- ui:       the interactive app's real-time-paced loop with 0, 1 and 2 headless Chromium
            clients, serial and lockstep camera (vsdemo/bench_ui.py; not in the default sections:
            it needs the test requirements and Debian's chromium).

``--json FILE`` keys: ``tick`` {``tick_ms``, ``model_ms``, ``assembly_ms``, ``solve_ms`` (each
{``median``, ``p99``}, ``stand``), ``gaze`` and ``gaze_occlusion`` {the same four},
``realtime_factor``}; ``solvers`` {``push``, ``gaze_occlusion``: {``reference``, ``candidates`` {solver: figures}}},
``balance``, ``tsid``, ``ui`` (per section); and at the top
level ``tick_ms`` (``gaze_occlusion``'s, the tick of the p99 goal), ``ratio_vs_tsid``,
``realtime_factor`` {scenario: value}, ``peak_memory_mb`` (this process's peak resident
memory over the run) and ``goals`` (the performance issue's goals the sections measured:
[{``goal``, ``target``, ``measured``, ``met``}], also printed last).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import time

import numpy as np

from .config import load_run_config
from .controller import WholeBodyController
from .headless import run_headless
from .loop import ClosedLoop
from .qp import DaqpSolver, NoSolution, make_solver

SUBSTEPS = {"torque": 1, "position": 5}
SECTIONS = ("tick", "solvers", "balance", "tsid", "ui")
DEFAULT_SECTIONS = SECTIONS[:4]  # ui needs the test requirements and Debian's chromium
VISUAL_SCENARIOS = ("gaze", "gaze_occlusion")  # tick section, camera in the loop (320x240, 30 Hz, serial)


def _stats_ms(seconds) -> dict:
    """Median and p99 [ms] of durations in seconds (None for both without a sample)."""
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": None, "p99": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99))}


def tick_split(scenario: str, duration_s: float) -> tuple[dict, float]:
    """One headless run: the controller tick's median/p99 and split, and the real-time factor."""
    cfg = load_run_config(scenario, assignments=[f"duration_s={duration_s}"])
    loop = ClosedLoop(cfg)
    n = round(duration_s / cfg.sim.dt_control_s)
    t0 = time.perf_counter()
    for _ in range(n):
        loop.step()
        loop.monitor.truth()  # as a recorded run's log does (and the monitor did, before session 10)
    wall = time.perf_counter() - t0
    T = loop.controller.stats.timings.array()  # model, assembly, solve [s]
    split = {
        "tick_ms": _stats_ms(T.sum(axis=1)),
        "model_ms": _stats_ms(T[:, 0]),
        "assembly_ms": _stats_ms(T[:, 1]),
        "solve_ms": _stats_ms(T[:, 2]),
    }
    loop.close()
    return split, loop.t / wall


def bench_tick(duration_s: float, visual_duration_s: float) -> dict:
    out, rtf_stand = tick_split("stand", duration_s)
    out["realtime_factor"] = {"stand": rtf_stand}
    for scenario in VISUAL_SCENARIOS:
        out[scenario], out["realtime_factor"][scenario] = tick_split(scenario, visual_duration_s)
    return out


def peak_memory_mb() -> float:
    """Peak resident memory of this process so far [MB] (the default sections run every loop
    in this process: serial camera, no render process)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def _compare_solvers(problems, layout, cfg, force_cols: slice, qdd_cols: slice) -> dict:
    """Each problem through every candidate (configured as the controller configures them) and
    an exact reference: DAQP with the multipliers of the whole problem, whose KKT residuals
    certify its answer as the optimum. ``problems`` yields them one at a time."""
    exact = DaqpSolver(layout, full_duals=True)
    scale = np.ones(layout.n)
    scale[force_cols] = cfg.osqp_force_scale_N
    candidates = {
        "daqp": make_solver("daqp", layout),
        "osqp": make_solver("osqp", layout, scale=scale, eps=cfg.osqp_eps),
        "osqp_unscaled": make_solver("osqp", layout, scale=None, eps=cfg.osqp_eps),
    }
    results = {name: {"times": [], "err": [], "viol": [], "failures": 0} for name in candidates}
    certificates = []
    count = unsolved = 0
    for problem in problems:
        try:
            reference = exact.solve(problem)
        except NoSolution:  # no optimum to compare with (the loop fell back on its last command)
            unsolved += 1
            continue
        count += 1
        x_exact = reference.x
        certificates.append(problem.kkt_residuals(x_exact, reference.duals))
        for name, solver in candidates.items():
            r = results[name]
            t0 = time.perf_counter()
            try:
                solution = solver.solve(problem)
            except NoSolution:
                r["failures"] += 1
                continue
            r["times"].append(time.perf_counter() - t0)
            x = solution.x
            r["err"].append(np.max(np.abs(x[qdd_cols] - x_exact[qdd_cols])))
            r["viol"].append(problem.violation(x))
    return {
        "reference": {  # QPProblem.kkt_residuals of the exact answers, the worst over the problems
            "max_kkt_residuals": (dict(zip(("stationarity", "complementarity"), np.max(certificates, axis=0).tolist()))
                                  if certificates else None),
            "problems": count,
            "unsolved": unsolved,  # left out: the reference found no solution
        },
        "candidates": {
            name: {
                "solve_ms": _stats_ms(r["times"]) if r["times"] else None,
                "max_qdd_error_vs_exact": float(np.max(r["err"])) if r["err"] else None,
                "max_constraint_violation": float(np.max(r["viol"])) if r["viol"] else None,
                "failures": r["failures"],
                "problems": count,
            }
            for name, r in results.items()
        },
    }


def bench_solvers(duration_s: float) -> dict:
    """The same problems through each solver: ``push``, the recorded states of one push run
    replayed through a fresh controller; ``gaze_occlusion``, the problems the app's default
    scenario solves, tick by tick in its own loop (visibility rows and their hard slack columns,
    the camera in the loop, the target moving)."""
    cfg = load_run_config("push", assignments=[f"duration_s={duration_s}"])
    loop = ClosedLoop(cfg)
    states = []
    for _ in range(round(duration_s / cfg.sim.dt_control_s)):
        loop.step()
        states.append((loop.last_state.q.copy(), loop.last_state.v.copy()))
    loop.close()
    ctrl = WholeBodyController(loop.robot, cfg.controller, cfg.sim.dt_control_s, loop.q0)
    ctrl.finalize()

    def replayed():
        for q, v in states:
            ctrl.update_model(q, v)
            yield ctrl.build_problem()

    report = {"push": _compare_solvers(replayed(), ctrl.layout, cfg.controller, ctrl.force_cols, ctrl.qdd_cols)}
    cfg = load_run_config("gaze_occlusion", assignments=[f"duration_s={duration_s}"])
    loop = ClosedLoop(cfg)
    loop.step()  # the controller fixes its QP layout at its first solve
    live = loop.controller

    def solved_by_the_loop():
        for _ in range(round(duration_s / cfg.sim.dt_control_s) - 1):
            loop.step()
            yield live.last_problem  # as solved (hard slacks released if the tick needed it)

    try:
        report["gaze_occlusion"] = _compare_solvers(solved_by_the_loop(), live.layout, cfg.controller,
                                                    live.force_cols, live.qdd_cols)
    finally:
        loop.close()
    return report


def _run_to_the_end(cfg) -> dict:
    """A headless run's summary; Ctrl-C or SIGTERM, which end the run cleanly, end the bench too
    (a push run stopped before its push would count as survived)."""
    summary = run_headless(cfg, show_progress=False)
    if summary["stopped_reason"] == "interrupted":
        raise KeyboardInterrupt
    return summary


def bench_balance(forces_N: list[float]) -> dict:
    out = {}
    for command in ("torque", "position"):
        base = [f"sim.command={command}", f"sim.physics_substeps={SUBSTEPS[command]}"]
        stand = _run_to_the_end(load_run_config("stand", assignments=base + ["duration_s=10"]))
        entry = {
            "stand_max_com_error_m": stand["max_com_error_m"],
            "stand_max_foot_slip_m": stand["max_foot_slip_m"],
            "stand_min_support_margin_m": stand["min_support_margin_m"],
            "realtime_factor": stand["realtime_factor"],
        }
        for direction, axis in (("sideways", 1), ("forward", 0)):
            survived, com_peak = 0.0, None
            for f in forces_N:
                force = [0.0, 0.0, 0.0]
                force[axis] = f
                s = _run_to_the_end(load_run_config("push", assignments=base + ["duration_s=4", f"push.force_N={force}"]))
                if s["fell"] or s["qp_failures"]:
                    break
                survived = f
                if f == forces_N[0]:
                    com_peak = s["max_com_error_m"]
            entry[f"largest_push_survived_{direction}_N"] = survived
            entry[f"com_peak_at_{forces_N[0]:.0f}N_{direction}_m"] = com_peak
        out[command] = entry
    return out


# The performance issue's goals: (goal, target, where the report holds the measured value, met if)
GOALS = (
    ("controller tick median vs TSID's, same problem", "<= 0.8 x",
     ("ratio_vs_tsid",), lambda v: v <= 0.8),
    ("controller tick p99, gaze_occlusion [ms]", "<= 1",
     ("tick", "gaze_occlusion", "tick_ms", "p99"), lambda v: v <= 1.0),
    ("headless real-time factor, gaze_occlusion, camera in the loop", ">= 2",
     ("tick", "realtime_factor", "gaze_occlusion"), lambda v: v >= 2.0),
    ("real-time factor with 1 browser client, serial camera", ">= 1",
     ("ui", "serial", "1_client", "realtime_factor"), lambda v: v >= 1.0),
    ("real-time factor with 1 browser client, lockstep camera", ">= 1",
     ("ui", "lockstep", "1_client", "realtime_factor"), lambda v: v >= 1.0),
)


def goals(report: dict) -> list[dict]:
    """The goals the sections that ran measured: {goal, target, measured, met} (the memory goal is
    the soak's, benchmarks/soak.py)."""
    out = []
    for name, target, where, met in GOALS:
        value = report
        for key in where:
            value = value.get(key) if isinstance(value, dict) else None
        if isinstance(value, (int, float)):
            out.append({"goal": name, "target": target, "measured": float(value), "met": bool(met(value))})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vsdemo.bench", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="shorter runs (a smoke check of the bench itself)")
    p.add_argument("--sections", default=",".join(DEFAULT_SECTIONS),
                   help=f"comma-separated sections to run, of: {', '.join(SECTIONS)} (default: %(default)s)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    args = p.parse_args(argv)
    sections = args.sections.split(",")
    unknown = [name for name in sections if name not in SECTIONS]
    if unknown:
        p.error(f"unknown section(s) {', '.join(unknown)}; the sections are: {', '.join(SECTIONS)}")
    quick = args.quick
    report: dict = {}
    if "tick" in sections:
        report["tick"] = bench_tick(2.0 if quick else 10.0, 2.0 if quick else 12.0)
        t = report["tick"]
        for label, split in (("stand", t), *((name, t[name]) for name in VISUAL_SCENARIOS)):
            print(f"controller tick     {label}: median {split['tick_ms']['median']:.3f} ms   "
                  f"p99 {split['tick_ms']['p99']:.3f} ms")
            for part in ("model", "assembly", "solve"):
                print(f"  {part:<17} median {split[part + '_ms']['median']:.3f} ms   "
                      f"p99 {split[part + '_ms']['p99']:.3f} ms")
        rtf = t["realtime_factor"]
        print(f"real-time factor    stand (headless, torque, no camera): {rtf['stand']:.2f}; camera in the loop: "
              + ", ".join(f"{name} {rtf[name]:.2f}" for name in VISUAL_SCENARIOS))
    if "solvers" in sections:
        report["solvers"] = bench_solvers(1.0 if quick else 6.0)
        for scenario, figures in report["solvers"].items():
            ref = figures["reference"]
            kkt = ref["max_kkt_residuals"] or {"stationarity": math.nan, "complementarity": math.nan}
            print(f"solvers, {scenario} problems (the exact reference's KKT residuals at most "
                  f"{kkt['stationarity']:.1e} stationarity, {kkt['complementarity']:.1e} complementarity"
                  + (f"; {ref['unsolved']} without a solution, left out" if ref["unsolved"] else "") + "):")
            print("  solver          solve median   p99      max |q̈ − exact|   max violation   failures")
            for name, r in figures["candidates"].items():
                if r["solve_ms"] is None:
                    print(f"  {name:<15} all {r['failures']} failed")
                    continue
                print(f"  {name:<15} {r['solve_ms']['median']:8.3f} ms {r['solve_ms']['p99']:7.3f} ms   "
                      f"{r['max_qdd_error_vs_exact']:12.2e}   {r['max_constraint_violation']:12.2e}   "
                      f"{r['failures']}/{r['problems']}")
    if "balance" in sections:
        forces = [60.0, 150.0] if quick else [60.0, 100.0, 150.0, 200.0, 250.0, 300.0]  # (config.PUSH_MAX_N)
        report["balance"] = bench_balance(forces)
        for command, e in report["balance"].items():
            print(f"{command:<9} stand: CoM error {e['stand_max_com_error_m'] * 1e3:.2f} mm, slip "
                  f"{e['stand_max_foot_slip_m'] * 1e3:.2f} mm, RTF {e['realtime_factor']:.2f}; "
                  f"largest push survived: sideways {e['largest_push_survived_sideways_N']:.0f} N, "
                  f"forward {e['largest_push_survived_forward_N']:.0f} N")
    if "tsid" in sections:
        from .bench_tsid import compare_with_tsid

        try:
            report["tsid"] = compare_with_tsid(300 if quick else 2000)
        except ImportError as exc:  # TSID is a benchmark-only dependency
            report["tsid"] = {"skipped": str(exc)}
            print(f"ours vs TSID        skipped: {exc}")
        else:
            r = report["tsid"]
            print(f"ours vs TSID        {r['ticks']} ticks, same states and tasks: "
                  f"ratio ours/TSID (medians) {r['ratio_vs_tsid']:.2f}")
            rows = (("ours (DAQP)", "ours_ms"), ("TSID (eiquadprog)", "tsid_ms"),
                    ("TSID, no limits", "tsid_no_limits_ms"), ("TSID (DAQP)", "tsid_daqp_ms"))
            for label, key in rows:
                if r.get(key):
                    print(f"  {label:<17} median {r[key]['median']:.3f} ms   p99 {r[key]['p99']:.3f} ms")
            if not r.get("tsid_daqp_ms"):
                print(f"  TSID (DAQP)       {r['tsid_daqp']}")
            f = r["floor_split_ms"]
            print(f"  floor of a Python tick (vsdemo/bench_floor.py) median {r['floor_ms']['median']:.3f} ms, "
                  f"{r['floor_ratio_vs_tsid']:.2f} x TSID: pinocchio's calls {f['pinocchio']['median']:.3f} + "
                  f"DAQP on the reduced QP {f['daqp_reduced_qp']['median']:.3f} ms")
    if "ui" in sections:
        from .bench_ui import bench_ui, print_ui

        report["ui"] = bench_ui(window_s=8.0 if quick else 20.0)
        print_ui(report["ui"])
    report["peak_memory_mb"] = peak_memory_mb()
    print(f"peak memory (RSS)   {report['peak_memory_mb']:.0f} MB")
    report["ratio_vs_tsid"] = report.get("tsid", {}).get("ratio_vs_tsid")
    report["tick_ms"] = report.get("tick", {}).get("gaze_occlusion", {}).get("tick_ms")  # the p99 goal's
    report["realtime_factor"] = report.get("tick", {}).get("realtime_factor")
    report["goals"] = goals(report)
    if report["goals"]:
        print("goals of the performance issue (the memory goal: benchmarks/soak.py):")
        for g in report["goals"]:
            print(f"  {g['goal']:<62} {g['target']:<9} measured {g['measured']:.3g}: "
                  f"{'met' if g['met'] else 'NOT met'}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # Ctrl-C, or a SIGTERM that ended one of its headless runs
        print("bench: interrupted", file=sys.stderr)
        sys.exit(130)
