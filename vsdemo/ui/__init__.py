"""The interactive web UI (``python app.py`` without --headless): viser in the browser.

What it shows: the simulated JVRC-1 with its meshes (ViserUrdf, live from PyBullet's joint
state), the floor, the red target and a transform gizmo to drag it, the head camera's frustum,
the CoM with the support polygon, the QP's contact forces; panels with the robot's own camera
image (detected target and desired point drawn on it), a live plot of the gaze error and the
loop's numbers (sim time, real-time factor, deadline misses, tick times, QP failures, balance
margin). Controls: scenario, pause/resume, reset, scripted target motion, task toggles and
gains, a push.

Threads and processes:

- The simulation + controller (one :class:`vsdemo.loop.ClosedLoop`) run in a CHILD PROCESS
  (multiprocessing, spawn) by default, paced in real time by :class:`RealTimeRunner`: it
  sleeps to each 5 ms deadline, counts the ticks that end after theirs ("deadline misses";
  while the loop catches up after a long tick, e.g. a camera frame, the following ticks
  count too) and drops a backlog over MAX_LAG_S ("slips"). PyBullet (stepping, the camera
  render) and the scene streaming (ViserUrdf.update_cfg ~11 ms per call for JVRC-1, ~5 ms
  with :class:`_FastViserUrdf`) all hold the GIL, so in one process the streaming takes the
  loop's time. Measured on the project's 2-core machine (other jobs running; ``gaze``; 12 s
  windows in one run; clients that receive the whole stream without rendering it):
  loop in a thread: real-time factor 0.86 / 0.70 / 0.56 with 0 / 1 / 2 clients, tick p99
  33 / 41 / 66 ms, the loop getting 0.97 / 0.79 / 0.69 of a core; loop in a child process:
  0.93 / 0.87 / 0.79, p99 29 / 36 / 35 ms, 0.93-1.0 core. (``gaze`` alone needs ~1.1 CPU
  seconds per simulated second here, most of it the 30 Hz camera render, so it runs a little
  below real time even headless; ``stand`` holds 1.00 in the child process with 0-2 clients.)
  A headless Chromium on the same 2 cores (software WebGL) takes ~0.9 core itself, which
  slows either design. ``backend="thread"`` keeps one process (comparison, debugging).
- UI callbacks never touch the loop: they write a small locked :class:`Commands` object
  (latest value wins for settings, a list for one-shot events); the loop takes it at the start
  of a tick. Across processes the commands travel on a queue into the child's own Commands.
- The loop publishes a latest-only :class:`Snapshot` (~40 Hz wall): in the child a sender
  thread ships the newest one through a pipe whenever the previous one is through, so the loop
  never waits for the UI; the UI process keeps only the newest it received.
- The UI process streams the scene at its own rate (30 Hz robot, 12 Hz camera image, 5 Hz
  plots and status) from one thread, batched in ``server.atomic()``; with no browser
  connected it does not stream at all. All tabs share one scene and one set of controls;
  a tab closing, or a client sending garbage, only ends that client's connection (viser) and
  every value a client sends is range-checked here before it reaches the loop.
"""

from .commands import GAIN_RANGES, GAIN_TASKS, TOGGLES
from .server import main, port_available, run_ui

__all__ = ["GAIN_RANGES", "GAIN_TASKS", "TOGGLES", "main", "port_available", "run_ui"]
