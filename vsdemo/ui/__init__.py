"""The interactive web UI (``python app.py`` without --headless): viser in the browser.

What it shows: the simulated JVRC-1 with its meshes (ViserUrdf, live from PyBullet's joint
state), the floor, the wall, the red target and a transform gizmo to drag it, the PBVS hand
goal's own gizmo, the head camera's frustum, the CoM with the support polygon, the QP's contact
forces; panels with the robot's own camera image (detections, desired point, image bounds,
occluder points drawn on it), live plots of the gaze and hand errors (paper Fig. 2 and 4) and
the loop's numbers (sim time, real-time factor, deadline misses, tick times, QP failures,
balance margin, active constraints). Controls: scenario, pause/resume, reset, scripted target
motion, record start/stop, task and constraint toggles, gains, a push.

Modules: ``commands`` (UI -> loop, range checks), ``snapshot`` (loop -> UI), ``runner`` (the
real-time loop), ``recording`` (record button), ``backends`` (the loop's child process),
``viser_app`` (scene, panels, streaming), ``panel`` (camera image), ``server`` (run_ui),
``served`` (the UI in a thread plus headless Chromium, for tests and benchmarks).

Threads and processes:

- The simulation + controller (one :class:`vsdemo.loop.ClosedLoop`) run in a CHILD PROCESS
  (multiprocessing, spawn), paced in real time by
  :class:`~vsdemo.ui.runner.RealTimeRunner` (deadline misses, lag and slips: see there).
  PyBullet (stepping, the camera render) and the scene streaming (``ViserUrdf.update_cfg``
  ~11 ms per call for JVRC-1, ~5 ms with :class:`~vsdemo.ui.viser_app._FastViserUrdf`) all hold
  the GIL, so in one process the streaming would take the loop's time (measured: real-time
  factor 0.86 / 0.70 / 0.56 with 0 / 1 / 2 clients in a thread, 0.93 / 0.87 / 0.79 in a child
  process, ``gaze``, loaded machine, when the UI was built; the thread variant is gone since). The
  figures with real browsers: ``python -m vsdemo.bench --sections ui`` and the README.
- UI callbacks never touch the loop: they write a small locked :class:`Commands` object
  (latest value wins for settings, a list for one-shot events); the loop takes it at the start
  of a tick. Across processes the commands travel on a queue into the child's own Commands.
- The loop publishes a latest-only :class:`Snapshot` (~40 Hz wall): in the child a sender
  thread ships the newest one through a pipe whenever the previous one is through, so the loop
  never waits for the UI; the UI process keeps only the newest it received.
- The UI process streams the scene at its own rate (20 Hz robot, 12 Hz camera image, 5 Hz
  plots and status) from one thread, batched in ``server.atomic()``; with no browser
  connected it does not stream at all. All tabs share one scene and one set of controls;
  a tab closing, or a client sending garbage, only ends that client's connection (viser) and
  every value a client sends is range-checked here before it reaches the loop.
"""

from .commands import GAIN_TASKS, TOGGLES, gain_ranges
from .server import run_ui

__all__ = ["GAIN_TASKS", "TOGGLES", "gain_ranges", "run_ui"]
