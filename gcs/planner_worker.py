"""The docking planner's worker process (the child side of :class:`gcs.planner.ProcessPlanner`).

A fresh interpreter (``python -c`` calling :func:`main`: the ground station has threads, so
it is never forked, and unlike ``multiprocessing``'s ``spawn`` the parent's ``__main__`` is
not run again). It reads ``(seq, PlanJob)`` from its socket, always the newest one waiting
(an older job still queued has been superseded), and answers ``("done", seq, state)`` or
``("error", seq, exception)``; ``None`` asks it to exit. Meanwhile it sends ``("alive",)``
every ``heartbeat_s`` (so the ground station can tell a long plan from a hung worker). It
never outlives the ground station: it exits at once when its lifeline pipe, whose write end
only the parent holds, reads end-of-file (the parent closed it or died, however it died).
Ctrl-C in a terminal reaches the whole process group: the worker ignores SIGINT and is
closed by the ground station instead.

This module imports nothing heavy at the top, so that the lifeline and the heartbeat start
with the interpreter; the engagement code is imported right after (warm for the first job).
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
from multiprocessing.connection import Connection
from typing import Any


def main(fd: int, lifeline_fd: int, heartbeat_s: float) -> None:
    """The worker: ``fd`` its end of the socket pair, ``lifeline_fd`` the lifeline's read
    end (both passed by the parent)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _daemon(lambda: _watch_parent(lifeline_fd))
    serve(Connection(fd), heartbeat_s)


def serve(conn: Connection, heartbeat_s: float) -> None:
    """Answer jobs on ``conn`` until it closes or reads None."""
    lock = threading.Lock()

    def send(msg: tuple[Any, ...]) -> None:
        with lock:
            conn.send(msg)

    _daemon(lambda: _beat(send, heartbeat_s))
    import controllers.engagement  # noqa: F401 - warm: the first job does not pay the import

    send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
            while msg is not None and conn.poll():  # only the newest job waiting counts
                msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        seq, job = msg
        try:
            send(_answer(seq, job))
        except (OSError, ValueError):  # the parent has gone
            return


def _answer(seq: int, job: Any) -> tuple[Any, ...]:
    try:
        return ("done", seq, job.run())
    except Exception as exc:  # handed to the mission's thread, raised there
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its repr
            exc = RuntimeError(repr(exc))
        return ("error", seq, exc)


def _daemon(target: Any) -> None:
    threading.Thread(target=target, daemon=True).start()


def _watch_parent(lifeline_fd: int) -> None:
    while os.read(lifeline_fd, 1):  # b"" (end of file) once the parent is gone
        pass
    os._exit(0)


def _beat(send: Any, period_s: float) -> None:
    stop = threading.Event()
    while not stop.wait(period_s):
        try:
            send(("alive",))
        except (OSError, ValueError):  # the pipe is closed: the parent is going
            os._exit(0)
