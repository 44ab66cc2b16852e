"""Serving the UI (``python app.py``): check the port, start the loop's process and the viser
server, run until Ctrl-C (exit 0)."""

from __future__ import annotations

import errno
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from ..config import RunConfig

if TYPE_CHECKING:
    from .viser_app import App


PORT_IN_USE = "the port is in use; choose another with --port"
NOT_THIS_MACHINE = "the address is not one of this machine's (--host, e.g. 127.0.0.1)"
UNKNOWN_HOST = "no such address or host name (--host, e.g. 127.0.0.1)"


def why_not_bindable(host: str, port: int) -> str | None:
    """Why (host, port) cannot be bound now, or None if it can (viser would silently take the
    next port): the port in use, or an address that is not this machine's (--host)."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror:
        return UNKNOWN_HOST
    for family, socktype, proto, _, addr in infos:
        with socket.socket(family, socktype, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    return PORT_IN_USE
                if exc.errno == errno.EADDRNOTAVAIL:
                    return NOT_THIS_MACHINE
                return f"{exc.strerror or exc}"
    return None


def browser_url(host: str, port: int) -> str:
    """The URL to open for a UI bound to host: the address bound (localhost may resolve to
    another); bound to all of this machine's addresses (0.0.0.0, ::), its loopback one, named so."""
    if host in ("0.0.0.0", "::"):
        loopback = "127.0.0.1" if host == "0.0.0.0" else "[::1]"
        return f"http://{loopback}:{port} (bound to all addresses, {host}: this machine's address from others)"
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def run_ui(cfg: RunConfig, host: str, port: int, *, runs_dir: Path,
           ready: Callable[[App], None] | None = None,
           stop: threading.Event | None = None) -> int:
    """Serve the interactive UI until Ctrl-C (exit 0). A port in use: one line, exit 2.

    runs_dir: where the record button creates its folders.
    ready(app) is called once the server is up; setting ``stop`` ends the UI like Ctrl-C
    (both for tests and measurements that run the UI in a thread).
    """
    if not 0 < port < 65536:
        print(f"error: --port must be in 1..65535, got {port}", file=sys.stderr)
        return 2
    problem = why_not_bindable(host, port)
    if problem is not None:
        print(f"error: cannot serve the UI on {host}:{port}: {problem}", file=sys.stderr)
        return 2
    # Imported only now: a port in use must give its one line before PyBullet prints its banner.
    import viser

    from .backends import ProcessBackend
    from .viser_app import App

    sim = server = app = None
    previous = {}
    interrupted = threading.Event()

    def interrupt(signum, frame):
        if interrupted.is_set():  # a second Ctrl-C while shutting down: the shutdown goes on (raised
            return  # inside it, it left the loop's process running and the exit waiting on it)
        interrupted.set()  # also heard where a library swallows the exception (trimesh's
        raise KeyboardInterrupt  # `except BaseException` while the robot's meshes load)

    if threading.current_thread() is threading.main_thread():
        # Ctrl-C and SIGTERM end the UI cleanly (KeyboardInterrupt below), also when the shell
        # started it with SIGINT ignored (a background job of a non-interactive shell).
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, interrupt)
    try:
        sim = ProcessBackend(cfg, runs_dir)
        sim.start()  # the process backend lowers this thread's priority: see ProcessBackend.start
        server = viser.ViserServer(host=host, port=port, verbose=False)
        if server.get_port() != port:  # lost a race for the port
            print(f"error: cannot serve the UI on {host}:{port}: {PORT_IN_USE}", file=sys.stderr)
            return 2
        app = App(server, sim, cfg, runs_dir)
        if interrupted.is_set():
            return 0
        app.start()
        print(f"vsdemo UI: {browser_url(host, port)}  (scenario {cfg.scenario}, loop in a child process; "
              "Ctrl-C to quit)", flush=True)
        if ready is not None:
            ready(app)
        while sim.alive() and not interrupted.is_set():
            if stop is not None and stop.wait(0.2):
                return 0
            if stop is None:
                time.sleep(0.2)
        if interrupted.is_set():
            return 0
        print("error: the simulation process stopped unexpectedly", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    finally:
        if app is not None:
            app.stop()
        if sim is not None:
            sim.stop()
        if server is not None:
            server.stop()
        for sig, handler in previous.items():
            if handler is not None:  # (None: a handler not installed from Python, not restorable)
                signal.signal(sig, handler)

