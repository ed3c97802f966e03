"""The docking planner's worker process (the child side of :class:`gcs.planner.ProcessPlanner`).

A fresh interpreter (``python -c`` calling :func:`main`: the ground station has threads, so
it is never forked, and unlike ``multiprocessing``'s ``spawn`` the parent's ``__main__`` is
not run again). It reads ``(seq, PlanJob)`` (:func:`pack_job`) from its socket, always
the newest one waiting (an older job still queued has been superseded), and answers
``("done", seq, state)`` (:func:`pack`) or ``("error", seq, exception)``; ``None`` asks
it to exit. Meanwhile it sends ``("alive",)`` every ``heartbeat_s`` (so the ground station
can tell a long plan from a hung worker). It never outlives the ground station: it exits
at once when its lifeline pipe, whose write end only the parent holds, reads end-of-file
(the parent closed it or died, however it died).
Ctrl-C in a terminal reaches the whole process group: the worker ignores SIGINT and is
closed by the ground station instead.

This module imports nothing heavy at the top, so that the lifeline and the heartbeat start
with the interpreter; the engagement code is imported right after (warm for the first job).
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import signal
import threading
from multiprocessing.connection import Connection
from typing import Any

PIECE = 8  # elements of a long tuple field per pickled piece of a plan (see pack)


def main(fd: int, lifeline_fd: int, heartbeat_s: float, nice: int = 0) -> None:
    """The worker: ``fd`` its end of the socket pair, ``lifeline_fd`` the lifeline's read
    end (both passed by the parent); ``nice`` added to its scheduling niceness (the plan
    takes the CPU the control loop and a local simulator leave)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        os.nice(nice)
    _daemon(lambda: _watch_parent(lifeline_fd))
    serve(Connection(fd), heartbeat_s)


def serve(conn: Connection, heartbeat_s: float) -> None:
    """Answer jobs on ``conn`` until it closes or reads None."""
    lock = threading.Lock()

    def send(msg: tuple[Any, ...], raw: tuple[bytes, ...] = ()) -> None:
        with lock:  # a message and its raw pieces together (no heartbeat in between)
            conn.send(msg)
            for b in raw:
                conn.send_bytes(b)

    _daemon(lambda: _beat(send, heartbeat_s))
    import controllers.engagement  # noqa: F401 - warm: the first job does not pay the import

    send(("ready", os.getpid()))
    while True:
        try:
            got = _receive(conn)
            while got is not None and conn.poll():  # only the newest job waiting counts
                got = _receive(conn)
        except (EOFError, OSError):
            return
        if got is None:
            return
        seq, job = got
        try:
            send(*_answer(seq, job))
        except (OSError, ValueError):  # the parent has gone
            return


def pack(state: Any) -> tuple[Any, dict[str, int], tuple[bytes, ...]]:
    """``state`` (a dataclass) as a shell, the number of pieces of each long tuple field
    and those pieces (``PIECE`` elements each, pickled), sent as raw bytes after the shell:
    unpickled piece by piece (:func:`unpack`), the ground station's reader thread holds
    the interpreter lock ~1 ms at a time instead of ~15-400 ms for the 27 MB of a
    240-vessel plan in one ``pickle.loads`` (one C call: no thread switch inside).

    >>> import dataclasses
    >>> @dataclasses.dataclass(frozen=True)
    ... class S:
    ...     a: tuple = ()
    ...     b: int = 0
    >>> s = S(tuple(range(20)), 3)
    >>> shell, counts, raw = pack(s)
    >>> shell, counts, unpack(shell, counts, iter(raw).__next__) == s
    (S(a=(), b=3), {'a': 3}, True)
    """
    long = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)
            if isinstance(getattr(state, f.name), tuple) and len(getattr(state, f.name)) > PIECE}
    counts, raw = {}, []
    for name, v in long.items():
        parts = [pickle.dumps(v[i:i + PIECE], protocol=pickle.HIGHEST_PROTOCOL)
                 for i in range(0, len(v), PIECE)]
        counts[name] = len(parts)
        raw.extend(parts)
    return dataclasses.replace(state, **{name: () for name in long}), counts, tuple(raw)


def unpack(shell: Any, counts: dict[str, int], next_piece: Any) -> Any:
    """The state :func:`pack` packed, its pieces read in order with ``next_piece()``."""
    fields = {}
    for name, n in counts.items():
        fields[name] = tuple(x for _ in range(n) for x in pickle.loads(next_piece()))
    return dataclasses.replace(shell, **fields)


def pack_job(job: Any) -> tuple[Any, dict[str, int], tuple[bytes, ...]]:
    """A :class:`PlanJob` with its state packed (:func:`pack`): a re-plan carries the whole
    planned state (27 MB at 240 vessels), pickled piece by piece on the ground station's
    sender thread, never on the tick, and never holding the interpreter lock for long."""
    shell, counts, raw = pack(job.state)
    return dataclasses.replace(job, state=shell), counts, raw


def _receive(conn: Connection) -> tuple[int, Any] | None:
    """One ``(seq, job)`` (its header, then its pieces), or None (exit)."""
    msg = conn.recv()
    if msg is None:
        return None
    seq, shell, counts = msg
    return seq, dataclasses.replace(shell, state=unpack(shell.state, counts, conn.recv_bytes))


def _answer(seq: int, job: Any) -> tuple[tuple[Any, ...], tuple[bytes, ...]]:
    try:
        shell, counts, raw = pack(job.run())
        return ("done", seq, shell, counts), raw
    except Exception as exc:  # handed to the mission's thread, raised there
        try:
            pickle.dumps(exc)
        except Exception:  # noqa: BLE001 - an exception that does not pickle: its repr
            exc = RuntimeError(repr(exc))
        return ("error", seq, exc), ()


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
