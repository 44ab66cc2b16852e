"""Camera rendering off the control loop's critical path: figures, not pass/fail.

    python benchmarks/render_pipeline.py [--quick] [--duration S] [--json FILE]

All in one run, on the ``gaze_occlusion`` scene seen from the robot's head camera
(ClosedLoop(load_run_config("gaze_occlusion")): ground, robot, target, wall):

1. render:    the in-process render (Simulation.render, and TinyRenderer drawing everything) at
              320x240 and 160x120, and the
              OpenCV target detection on those images;
2. overhead:  the render process (vsdemo.render_process.RenderProcess): start-up, what the
              PARENT pays per frame (read the state, submit, collect a finished frame) for the
              "shm" and "pipe" transports, and the child's own split (mirror, render, copy);
3. pipeline:  a synthetic control loop: 5 ms ticks, ~1.5 ms of other work per tick (a fixed
              amount of numpy + Python work calibrated to 1.5 ms on an undisturbed core; it holds
              the GIL, as the controller does), one camera frame at the first tick at or after
              each k/30 s (every 6.67 ticks, Perception.frame_due). Modes:
              serial      render (and detect) in the tick, as ClosedLoop._see does today;
              lockstep    frame k submitted at tick n_k, collected at tick n_{k+1} (fixed latency
                          of one camera frame; the parent waits if it is late: deterministic);
              with detection in the parent (on the collected image) or in the child.
              Free-running (as fast as possible, like headless runs): wall and CPU time per tick
              (median/p99), time spent in result() (collection + waiting), how many frames were
              not rendered yet at the tick that needs them, the real-time factor; and
              real-time-paced runs counting ticks that end after their 5 ms deadline. Each run is
              repeated (--repeat, interleaved) and the median-RTF run is shown;
4. closed loop: the real gaze_occlusion loop, camera.pipeline serial vs lockstep (ClosedLoop's
              own pipeline), checking that repeated runs of each end bitwise equal.

In 3. the robot stands still (no physics: the parent's work is the synthetic 1.5 ms); the target
follows its script, so the images change as in the run. The machine's load is printed: other
jobs on a 2-core machine change every figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: vsdemo
# Heavy imports live in the functions: a "spawn" child re-runs this file's top level.

DT_S = 0.005
CAMERA_HZ = 30.0
WORK_S = 1.5e-3


def _stats_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


class Work:
    """A FIXED amount of controller-like CPU work (62x62 numpy products and Python loops, GIL
    held), calibrated to take ``seconds`` on an undisturbed core: contention then shows as a
    longer tick (a busy-wait of fixed wall time would hide it)."""

    def __init__(self, seconds: float):
        rng = np.random.default_rng(0)
        self._A = rng.standard_normal((62, 62))
        self._x = rng.standard_normal(62)
        unit = min(self._timed(20) for _ in range(15)) / 20
        self.units = max(1, round(seconds / unit))
        self.seconds = seconds

    def _unit(self) -> float:
        y = self._x
        for _ in range(4):
            y = np.tanh(self._A @ y)
        acc = 0.0
        for i in range(150):
            acc += i * 1e-3
        return acc + float(y[0])

    def _timed(self, units: int) -> float:
        t0 = time.thread_time()
        for _ in range(units):
            self._unit()
        return time.thread_time() - t0

    def __call__(self) -> None:
        for _ in range(self.units):
            self._unit()


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} CPUs"


class Scene:
    """The gaze_occlusion world, its cameras, and what a frame request needs."""

    def __init__(self):
        from vsdemo.camera import PinholeCamera
        from vsdemo.config import load_run_config
        from vsdemo.loop import ClosedLoop
        from vsdemo.render_process import joint_ids_by_name, render_joint_names

        self.loop = ClosedLoop(load_run_config("gaze_occlusion"))
        self.sim = self.loop.sim
        rc = self.loop.robot.cfg
        self.cameras = {
            f"{w}x{h}": PinholeCamera.from_horizontal_fov(w, h, rc.camera_horizontal_fov_rad, rc.camera_near_m,
                                                          rc.camera_far_m)
            for w, h in ((320, 240), (160, 120))
        }
        self.joint_names = render_joint_names(self.sim.client, self.sim.body)
        self.joint_ids = joint_ids_by_name(self.sim.client, self.sim.body, self.joint_names)
        self.script = self.loop.target_script
        self.T_world_camera = self.loop.true_camera_placement().homogeneous

    def set_time(self, t: float) -> None:
        self.sim.move_target(self.script.position(t))

    def request(self):
        from vsdemo.render_process import read_render_state

        q, base = read_render_state(self.sim.client, self.sim.body, self.joint_ids)
        return q, base, {"target": self.sim.target_position()}, self.loop.true_camera_placement().homogeneous

    def scene_description(self, resolution: str):
        from dataclasses import replace

        from vsdemo.render_process import scene_from_closed_loop

        return replace(scene_from_closed_loop(self.loop), camera=self.cameras[resolution])

    def detector(self, resolution: str):
        from vsdemo.vision import ColorBlobDetector

        return ColorBlobDetector(self.cameras[resolution], self.loop.cfg.target.radius_m)


def bench_render(scene: Scene, n: int) -> dict:
    """render_ms: as the loop renders (Simulation.render: SceneRenderer); tinyrenderer_ms: the
    same frame with TinyRenderer drawing everything (render_camera), interleaved."""
    import pinocchio as pin

    from vsdemo.render import render_camera

    out = {}
    for res, camera in scene.cameras.items():
        detector = scene.detector(res)
        render_s, render_cpu_s, detect_s, detect_cpu_s, detected, plain_s = [], [], [], [], 0, []
        for i in range(n):
            scene.set_time(12.0 * i / n)
            t0 = time.perf_counter()
            render_camera(scene.sim.client, camera, scene.T_world_camera)
            plain_s.append(time.perf_counter() - t0)
            t0, c0 = time.perf_counter(), time.thread_time()
            image = scene.sim.render(camera, pin.SE3(scene.T_world_camera))
            t1, c1 = time.perf_counter(), time.thread_time()
            m = detector.detect(image.rgb, image.depth_m)
            t2, c2 = time.perf_counter(), time.thread_time()
            render_s.append(t1 - t0)
            render_cpu_s.append(c1 - c0)
            detect_s.append(t2 - t1)
            detect_cpu_s.append(c2 - c1)
            detected += m.detected
        out[res] = {"render_ms": _stats_ms(render_s), "tinyrenderer_ms": _stats_ms(plain_s),
                    "render_cpu_ms": _stats_ms(render_cpu_s),
                    "detect_ms": _stats_ms(detect_s), "detect_cpu_ms": _stats_ms(detect_cpu_s),
                    "target_detected_frames": f"{detected}/{n}"}
    return out


def bench_overhead(scene: Scene, n: int) -> dict:
    from vsdemo.render_process import RenderProcess

    out = {}
    for res in scene.cameras:
        for transport in ("shm", "pipe"):
            t0 = time.perf_counter()
            rp = RenderProcess(scene.scene_description(res), scene.joint_names, max_in_flight=2, transport=transport)
            startup = time.perf_counter() - t0
            read_s, submit_s, collect_s = [], [], []
            child = {"mirror_s": [], "render_s": [], "render_cpu_s": [], "copy_s": []}
            with rp:
                for k in range(n):
                    scene.set_time(12.0 * k / n)
                    t0 = time.perf_counter()
                    request = scene.request()
                    t1 = time.perf_counter()
                    rp.submit(k, *request)
                    t2 = time.perf_counter()
                    time.sleep(0.1)  # let it finish: what follows is the pure collection cost
                    t3 = time.perf_counter()
                    frame = rp.result_frame(k)
                    t4 = time.perf_counter()
                    read_s.append(t1 - t0)
                    submit_s.append(t2 - t1)
                    collect_s.append(t4 - t3)
                    for key in child:
                        if key in frame.timings:
                            child[key].append(frame.timings[key])
            out[f"{res} {transport}"] = {
                "startup_s": startup,
                "parent_read_state_ms": _stats_ms(read_s),
                "parent_submit_ms": _stats_ms(submit_s),
                "parent_result_ms": _stats_ms(collect_s),
                "parent_total_ms": _stats_ms(np.add(np.add(read_s, submit_s), collect_s)),
                **{f"child_{k[:-2]}_ms": _stats_ms(v) for k, v in child.items() if v},
            }
    return out


def run_pipeline(scene: Scene, work: Work, res: str, mode: str, detect_in: str, duration_s: float,
                 transport: str = "shm", paced: bool = False) -> dict:
    """One synthetic run; mode "serial" or "lockstep"; detect_in "parent" or "child"."""
    import pinocchio as pin

    from vsdemo.render_process import DetectorSpec, RenderProcess

    camera = scene.cameras[res]
    detector = scene.detector(res)
    n_ticks = round(duration_s / DT_S)
    rp = None
    if mode == "lockstep":
        detectors = [DetectorSpec("target", detector)] if detect_in == "child" else []
        rp = RenderProcess(scene.scene_description(res), scene.joint_names, max_in_flight=2, transport=transport,
                           detectors=detectors)
    frames = 0
    tick_s, tick_cpu_s, wait_s, frame_tick_s, latency_s, lag_s, late_ticks, not_ready = [], [], [], [], [], [], 0, 0
    submitted_at = {}
    detections = 0
    t_start = time.perf_counter()
    for tick in range(n_ticks):
        t0, c0 = time.perf_counter(), time.thread_time()
        t = tick * DT_S
        scene.set_time(t)
        work()
        due = t >= frames / CAMERA_HZ - 1e-9
        if due:
            if mode == "serial":
                image = scene.sim.render(camera, pin.SE3(scene.T_world_camera))
                detections += detector.detect(image.rgb, image.depth_m).detected
            else:
                rp.submit(frames, *scene.request())
                submitted_at[frames] = time.perf_counter()
                if frames > 0:
                    not_ready += not rp.poll()
                    tw = time.perf_counter()
                    frame = rp.result_frame(frames - 1)
                    wait_s.append(time.perf_counter() - tw)
                    latency_s.append(frame.timings["done_perf_counter"] - submitted_at.pop(frames - 1))
                    if detect_in == "child":
                        detections += frame.measurements["target"].detected
                    else:
                        detections += detector.detect(frame.image.rgb, frame.image.depth_m).detected
            frames += 1
        t1 = time.perf_counter()
        tick_s.append(t1 - t0)
        tick_cpu_s.append(time.thread_time() - c0)
        if due:
            frame_tick_s.append(t1 - t0)
        if paced:
            deadline = t_start + (tick + 1) * DT_S
            lag_s.append(max(0.0, t1 - deadline))
            if t1 > deadline:
                late_ticks += 1
            else:
                remaining = deadline - time.perf_counter()
                if remaining > 0:
                    time.sleep(remaining)  # no spinning: the other core is the child's
    wall = time.perf_counter() - t_start
    if rp is not None:
        rp.close()
    sim_t = n_ticks * DT_S
    out = {
        "ticks": n_ticks,
        "frames": frames,
        "detections": detections,
        "wall_s": wall,
        "realtime_factor": sim_t / wall,
        "tick_ms": _stats_ms(tick_s),
        "tick_cpu_ms": _stats_ms(tick_cpu_s),
        "frame_tick_ms": _stats_ms(frame_tick_s),
    }
    if mode == "lockstep":
        out["result_ms_incl_wait"] = _stats_ms(wait_s)
        out["frames_not_ready_when_needed"] = not_ready
        out["submit_to_done_ms"] = _stats_ms(latency_s)
    if paced:
        out["ticks_ending_past_their_deadline"] = late_ticks
        out["lag_behind_real_time_ms"] = _stats_ms(lag_s)
    return out


def bench_closed_loop(duration_s: float, repeat: int) -> dict:
    """gaze_occlusion with the real controller: camera.pipeline serial vs lockstep (``repeat``
    interleaved runs of each); every lockstep run must end in the bitwise same state."""
    from vsdemo.config import load_run_config
    from vsdemo.loop import ClosedLoop

    cfgs = {name: load_run_config("gaze_occlusion", assignments=[f"duration_s={duration_s}",
                                                                 f"camera.pipeline={pipeline}"])
            for name, pipeline in (("serial", "serial"), ("lockstep", "lockstep"))}
    n = round(duration_s / cfgs["serial"].sim.dt_control_s)
    runs = {name: [] for name in cfgs}
    for name in [name for _ in range(repeat) for name in cfgs]:
        loop = ClosedLoop(cfgs[name])
        tick_s, tick_cpu_s, frame_tick_s = [], [], []
        t_start = time.perf_counter()
        for _ in range(n):
            t0, c0 = time.perf_counter(), time.thread_time()
            loop.step()
            dt = time.perf_counter() - t0
            tick_s.append(dt)
            tick_cpu_s.append(time.thread_time() - c0)
            if loop.camera_frame_this_tick:
                frame_tick_s.append(dt)
        wall = time.perf_counter() - t_start
        state = loop.sim.read_state()
        timings = loop.controller.stats.timings
        runs[name].append({
            "final": (state.q.copy(), state.v.copy(), loop.perception.target.x, loop.perception.frames),
            "realtime_factor": loop.t / wall, "tick_ms": _stats_ms(tick_s), "tick_cpu_ms": _stats_ms(tick_cpu_s),
            "frame_tick_ms": _stats_ms(frame_tick_s),
            "controller_ms": _stats_ms([t.total_s for t in timings]), "frames_used": loop.perception.frames,
            "fell": loop.monitor.fall.fell,
        })
        loop.close()

    def same(a, b):
        return (np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[3] == b[3]
                and (a[2] == b[2] or (np.isnan(a[2]) and np.isnan(b[2]))))

    ref = runs["lockstep"][0]["final"]
    out = {}
    for name, rs in runs.items():
        rs = sorted(rs, key=lambda r: r["realtime_factor"])
        row = {k: v for k, v in rs[len(rs) // 2].items() if k != "final"}
        row["rtf_of_each_run"] = "/".join(f"{r['realtime_factor']:.2f}" for r in rs)
        row["all_runs_bitwise_same_final_state"] = all(same(r["final"], rs[0]["final"]) for r in rs)
        out[name] = row
    q_serial = runs["serial"][0]["final"][0]
    out["lockstep"]["max_joint_diff_vs_serial_rad"] = float(np.max(np.abs(ref[0][7:] - q_serial[7:])))
    return out


def _projection(period_ms, work_ms, parent, child, render, detect) -> dict:
    """Real-time factors per pipeline from the per-frame work [ms] of each side."""
    return {
        "serial": period_ms / (work_ms + render + detect),
        "lockstep_detect_parent": period_ms / max(parent + detect, child),
        "lockstep_detect_child": period_ms / max(parent, child + detect),
        "parent_ms_per_frame": parent,
        "child_ms_per_frame": child,
    }


def project(results: dict) -> dict:
    """RTF = camera period / the busier side's work per frame, from the measured medians:
    serial: the loop does 6.67 ticks of work + render + detect; lockstep: max(parent's
    6.67 ticks of work + read/submit/result (+ detect), child's mirror + render + copy (+ detect))."""
    period_ms = 1e3 / CAMERA_HZ
    ticks = period_ms / (DT_S * 1e3)
    work_ms = ticks * WORK_S * 1e3
    out = {}
    for res, r in results["render"].items():
        render, detect = r["render_ms"]["median"], r["detect_ms"]["median"]
        o = results["overhead"][f"{res} shm"]
        parent = work_ms + o["parent_total_ms"]["median"]
        child = o["child_mirror_ms"]["median"] + o["child_render_ms"]["median"] + o["child_copy_ms"]["median"]
        out[f"{res} wall"] = _projection(period_ms, work_ms, parent, child, render, detect)
        # CPU times: what an otherwise idle 2-core machine would give (contention removed).
        render_c, detect_c = r["render_cpu_ms"]["median"], r["detect_cpu_ms"]["median"]
        child_c = o["child_mirror_ms"]["median"] + o["child_render_cpu_ms"]["median"] + o["child_copy_ms"]["median"]
        out[f"{res} cpu"] = _projection(period_ms, work_ms, parent, child_c, render_c, detect_c)
    return out


def _print_table(title: str, rows: dict) -> None:
    print(f"\n== {title}")
    for name, row in rows.items():
        parts = []
        for k, v in row.items():
            if isinstance(v, dict):
                parts.append(f"{k} {v['median']:.2f}/{v['p99']:.2f}")
            elif isinstance(v, float):
                parts.append(f"{k} {v:.3g}")
            else:
                parts.append(f"{k} {v}")
        print(f"  {name:<34s} " + ", ".join(parts))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer samples, 2 s runs")
    parser.add_argument("--duration", type=float, default=6.0, help="sim seconds per pipeline run (default 6)")
    parser.add_argument("--closed-loop", type=float, default=None,
                        help="sim seconds of the real gaze_occlusion loop per variant (default 4, --quick 1; 0: skip)")
    parser.add_argument("--repeat", type=int, default=3, help="interleaved repeats of each pipeline run (default 3)")
    parser.add_argument("--json", type=str, default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    duration = 2.0 if args.quick else args.duration
    if args.quick:
        args.repeat = 1
    if args.closed_loop is None:
        args.closed_loop = 1.0 if args.quick else 4.0
    n_render, n_overhead = (15, 10) if args.quick else (60, 30)

    print(f"before: {_load()}; nice {os.nice(0)}; python {sys.version.split()[0]}")
    scene = Scene()
    results = {"load_before": os.getloadavg(), "nice": os.nice(0)}
    results["render"] = bench_render(scene, n_render)
    _print_table("in-process render + detection (median/p99 ms)", results["render"])
    results["overhead"] = bench_overhead(scene, n_overhead)
    _print_table("render process: parent cost per frame, child split (median/p99 ms)", results["overhead"])

    work = Work(WORK_S)
    results["work_units_per_tick"] = work.units
    variants = {}
    for res in scene.cameras:
        variants[f"{res} serial"] = dict(res=res, mode="serial", detect_in="parent")
        variants[f"{res} lockstep shm, detect parent"] = dict(res=res, mode="lockstep", detect_in="parent")
        variants[f"{res} lockstep shm, detect child"] = dict(res=res, mode="lockstep", detect_in="child")
        variants[f"{res} lockstep pipe, detect parent"] = dict(res=res, mode="lockstep", detect_in="parent",
                                                               transport="pipe")
    variants["320x240 serial, PACED"] = dict(res="320x240", mode="serial", detect_in="parent", paced=True)
    variants["320x240 lockstep shm, detect parent, PACED"] = dict(res="320x240", mode="lockstep",
                                                                  detect_in="parent", paced=True)
    # Interleaved repeats: other jobs come and go; each variant reports its median-RTF run.
    runs = {name: [] for name in variants}
    for _ in range(args.repeat):
        for name, kw in variants.items():
            runs[name].append(run_pipeline(scene, work, duration_s=duration, **kw))
    pipeline = {}
    for name, rs in runs.items():
        rs = sorted(rs, key=lambda r: r["realtime_factor"])
        pipeline[name] = {**rs[len(rs) // 2], "rtf_of_each_repeat": "/".join(f"{r['realtime_factor']:.2f}" for r in rs)}
    results["pipeline"] = pipeline
    _print_table(f"synthetic loop: 5 ms ticks, {WORK_S * 1e3:.1f} ms work/tick, {CAMERA_HZ:g} Hz camera "
                 f"({duration:g} s sim each, median-RTF run of {args.repeat}; median/p99 ms)", pipeline)
    if args.closed_loop > 0:
        results["closed_loop"] = bench_closed_loop(args.closed_loop, args.repeat)
        _print_table(f"gaze_occlusion closed loop, real controller, {args.closed_loop:g} s sim (median/p99 ms)",
                     results["closed_loop"])
    results["projection"] = project(results)
    _print_table("projected real-time factor from the medians above (camera period / busiest process per frame)",
                 results["projection"])
    results["load_after"] = os.getloadavg()
    print(f"\nafter: {_load()}")
    scene.loop.close()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
