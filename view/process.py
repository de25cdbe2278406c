"""The live view in a process of its own, fed through a pipe by a thread of the flight's process.

Why a process: viser's websocket server and the drawing are Python, and in the flight's interpreter they
hold the GIL against the control loop. Measured on the 2-core machine with one headless Chromium attached
(synthetic frames at 10 Hz, a 1 ms sleep loop standing in for the event loop): in-process, the loop's
p99 lateness was 113 ms (max 242 ms); the page's work belongs elsewhere. What stays in the flight's
process is :meth:`ViewProcess.offer` (a reference store and an event, never blocking) and a sender thread
that pickles the newest frame into the pipe at most ``rate_hz`` times a second (a full pipe blocks that
thread only; frames in between are dropped, never queued).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from typing import Any

from view.frame import Frame
from view.scene import Scene

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0  # importing viser and binding in a fresh interpreter: ~2 s; a loaded CI machine: more


def _serve(conn: Any, scene: Scene, host: str, port: int, title: str, rate_hz: float,
           cpus: set[int] | None = None) -> None:
    """The child: serve the page, draw what arrives, end when the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the flight's to handle; the pipe's EOF ends us
    if cpus is not None:  # a child inherits its parent's CPU pinning; the benchmark pins the ground station
        os.sched_setaffinity(0, cpus)
    # a connection that closes before its HTTP request (a port probe, a scanner) is logged by websockets as
    # an ERROR with a traceback: noise in the flight's log, not a fault of the view
    logging.getLogger("websockets").setLevel(logging.CRITICAL)
    from view.server import ViewError, ViewServer

    server = ViewServer(scene, host, port, rate_hz=rate_hz, title=title)
    try:
        server.start()
    except (ViewError, OSError) as exc:
        conn.send(("error", str(exc)))
        return
    conn.send(("ready", server.port))
    try:
        while True:
            frame = conn.recv()
            if frame is None:
                break
            server.offer(frame)
    except (EOFError, OSError):  # the flight's process ended
        pass
    finally:
        server.close()


class ViewProcess:
    """``v = ViewProcess(scene, host, port); v.start(); v.offer(frame) ...; v.close()``."""

    def __init__(self, scene: Scene, host: str, port: int, *, title: str = "formation", rate_hz: float = 10.0,
                 cpus: set[int] | None = None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.scene, self.host, self.requested_port, self.title, self.rate_hz = scene, host, port, title, rate_hz
        self.port = port
        self.cpus = cpus  # the view process's CPUs (None: its parent's)
        self._latest: Frame | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._proc: Any = None
        self._conn: Any = None
        self._thread: threading.Thread | None = None
        self.sent = 0

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def start(self, timeout_s: float = START_TIMEOUT_S) -> None:
        from view.server import ViewError

        ctx = mp.get_context("spawn")  # a fresh interpreter: no copy of the flight's sockets or threads
        mine, theirs = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_serve, name="formation-view",
                                 args=(theirs, self.scene, self.host, self.requested_port, self.title, self.rate_hz,
                                       self.cpus),
                                 daemon=True)
        self._proc.start()
        theirs.close()
        if not mine.poll(timeout_s):
            self._proc.kill()
            raise ViewError(f"the view process did not start within {timeout_s:.0f} s")
        try:
            what, detail = mine.recv()
        except EOFError as exc:
            raise ViewError(f"the view process exited while starting (code {self._proc.exitcode})") from exc
        if what != "ready":
            self._proc.join(5)
            raise ViewError(str(detail))
        self.port = int(detail)
        self._conn = mine
        self._thread = threading.Thread(target=self._send_loop, name="formation-view-sender", daemon=True)
        self._thread.start()

    def offer(self, frame: Frame) -> None:
        """Hand the newest frame over; returns at once."""
        self._latest = frame
        self._wake.set()

    def _send_loop(self) -> None:
        period = 1.0 / self.rate_hz
        sent: Frame | None = None
        while not self._stop.is_set():
            self._wake.wait(1.0)
            self._wake.clear()
            frame = self._latest
            if frame is None or frame is sent or self._stop.is_set():
                continue
            t0 = time.monotonic()
            try:
                self._conn.send(frame)
            except (OSError, ValueError):  # the view process died: the flight goes on without a page
                log.warning("view: the view process is gone; the page no longer updates")
                return
            sent = frame
            self.sent += 1
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        stuck = False
        if self._thread is not None:
            self._thread.join(5.0)
            stuck = self._thread.is_alive()  # blocked in a send to a view that stopped reading
        if self._conn is not None and not stuck:
            try:
                self._conn.send(None)
            except (OSError, ValueError):
                pass
            self._conn.close()
        if stuck and self._proc is not None:
            self._proc.kill()
        if self._proc is not None:
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(5.0)
