"""Where the real-time loop runs: a child process (its own core and its own GIL), which takes
commands in and hands the newest snapshot out, never blocking the loop on the UI."""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import signal
import threading
from pathlib import Path

from ..child_process import start_deaf_to_ctrl_c
from ..config import RunConfig
from .commands import Commands, QueueCommands
from .runner import RealTimeRunner
from .snapshot import Snapshot


# Once the loop's process runs, the UI process's threads drop to this nice value (or stay at the
# one they started with, if higher), the loop's process keeps the one it started with: when the
# cores are short, the loop gets the CPU before the UI's threads, and the 3D view updates later
# instead of the robot slowing down (a browser is another session: its share does not change).
# Session 9 (hand_pbvs_model_error, one software-WebGL Chromium page, 15 s windows alternating
# 0 and 10 in one run): real-time factor 0.92-0.97 (4-7 slips) at 0, 0.97-0.99 (1-2 slips) at
# 10 (serial camera; lockstep 0.79-0.89 against 0.83-0.93); the UI process took 0.08-0.10 cores.
UI_NICENESS = 10


def yield_to_the_loop() -> None:
    """Lower the calling thread's priority to UI_NICENESS; the threads it creates afterwards
    inherit it, and it keeps it (raising it back needs a privilege). On Linux a nice value is
    per thread, and a child process spawned before keeps its own. Never raises."""
    if not hasattr(os, "setpriority"):  # Windows
        return
    try:
        if os.getpriority(os.PRIO_PROCESS, 0) < UI_NICENESS:
            os.setpriority(os.PRIO_PROCESS, 0, UI_NICENESS)
    except OSError:
        pass


class LatestSlot:
    """Holds the newest item only; ``wait_newer`` blocks until one newer than a given seq."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._count = 0

    def put(self, item) -> None:
        with self._cond:
            self._item = item
            self._count += 1
            self._cond.notify_all()

    def get(self):
        with self._cond:
            return self._item

    def wait_new(self, count: int, timeout: float):
        """(item, count) once more than ``count`` items were put (or after timeout)."""
        with self._cond:
            self._cond.wait_for(lambda: self._count > count, timeout)
            return self._item, self._count


def _child_main(cfg: RunConfig, runs_dir: Path, queue, conn, stop) -> None:
    """The loop's process: commands from ``queue``, newest snapshot out through ``conn``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the UI, which stops us (also
    # when started from another thread than the main one: see vsdemo.child_process)
    commands = Commands()
    slot = LatestSlot()
    done = threading.Event()
    parent = mp.parent_process()

    def receive() -> None:
        while not done.is_set():
            try:
                commands.put(queue.get(timeout=0.2))
            except Exception:  # queue.Empty, or a closed queue at shutdown
                if parent is not None and not parent.is_alive():
                    stop.set()
                    done.set()

    def send() -> None:
        count, sent = 0, None
        while not done.is_set():
            item, new_count = slot.wait_new(count, timeout=0.2)
            if new_count == count or item is None:
                continue
            count = new_count
            if item.image is not None and (item.build, item.frame) == sent:
                item = dataclasses.replace(item, image=None)  # the UI has this frame already
            elif item.image is not None:
                sent = (item.build, item.frame)
            try:
                conn.send(item)
            except (BrokenPipeError, EOFError, OSError):
                stop.set()
                done.set()

    threads = [threading.Thread(target=f, daemon=True) for f in (receive, send)]
    for th in threads:
        th.start()
    runner = RealTimeRunner(cfg, commands, slot.put, stop, runs_dir)
    try:
        runner.run()
    finally:
        done.set()
        for th in threads:
            th.join(timeout=1.0)
        conn.close()


class ProcessBackend:
    """The loop in a child process (spawn): it keeps its own core and its own GIL."""

    def __init__(self, cfg: RunConfig, runs_dir: Path):
        ctx = mp.get_context("spawn")
        self._queue = ctx.Queue()
        self._recv, send = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        # Not a daemon: a daemonic process may not start children, and the lockstep camera
        # pipeline renders in one. stop() ends it; it ends itself if this process dies.
        self._proc = ctx.Process(target=_child_main, args=(cfg, runs_dir, self._queue, send, self._stop),
                                 name="vsdemo-loop", daemon=False)
        self._send_end = send
        self.commands = QueueCommands(self._queue)
        self.slot = LatestSlot()
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._receive, name="vsdemo-snapshots", daemon=True)

    def start(self) -> None:
        start_deaf_to_ctrl_c(self._proc)
        self._send_end.close()  # the child holds the only writer: EOF when it exits
        # The loop runs at the priority the UI started with; this thread (which goes on to
        # create viser's server and the stream) and the receiver below yield to it.
        yield_to_the_loop()
        self._thread.start()

    def _receive(self) -> None:
        image, frame, build = None, None, None
        while not self._done.is_set():
            try:
                if not self._recv.poll(0.2):
                    continue
                s = self._recv.recv()
            except (EOFError, OSError):
                return
            if s.image is not None:
                image, frame, build = s.image, s.frame, s.build
            elif s.has_camera and s.frame == frame and s.build == build:
                s.image = image  # the child sends each camera frame once
            self.slot.put(s)

    def latest(self) -> Snapshot | None:
        return self.slot.get()

    @property
    def pid(self) -> int | None:
        """The loop's process (None before start)."""
        return self._proc.pid

    def alive(self) -> bool:
        return self._proc.is_alive()

    def stop(self) -> None:
        self._stop.set()
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        self._done.set()
        self._thread.join(timeout=1.0)
        self._queue.close()
        self._queue.cancel_join_thread()
