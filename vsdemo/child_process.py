"""Starting the spawned child processes (the UI's loop, the render process) deaf to Ctrl-C.

A terminal's Ctrl-C goes to every process of its group, children included. Each child ignores
SIGINT as its first statement, but a spawned child imports its modules before that (~1 s of
numpy, scipy, matplotlib, pinocchio): a Ctrl-C then printed the child's KeyboardInterrupt
traceback, and the UI said its loop "stopped unexpectedly". Python keeps a SIGINT that is
ignored when it starts ignored (it installs its KeyboardInterrupt handler only over the default
action), and an ignored signal stays ignored across exec: so the parent ignores SIGINT for the
moment it starts the child (a few ms: a Ctrl-C just then is lost). The parent handles Ctrl-C
otherwise, and stops its children.
"""

from __future__ import annotations

import signal
import threading


def start_deaf_to_ctrl_c(process) -> None:
    """``process.start()`` with SIGINT ignored in the child from its first instruction. From
    another thread than the main one (tests) signals cannot be changed: a plain start."""
    if threading.current_thread() is not threading.main_thread():
        process.start()
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        process.start()
    finally:
        if previous is not None:  # (None: a handler not installed from Python, not restorable)
            signal.signal(signal.SIGINT, previous)
