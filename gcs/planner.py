"""The docking planner off the control tick (issue 12): a plan of 240 vessels takes ~20 s of
Python, a control tick 50 ms. Over MAVLink (a transport that ``plans_off_tick``) the runner
gives the mission an :class:`OffTickPlanner` (:func:`off_tick_planner`); the in-process
mission keeps :func:`controllers.engagement.plan_now` (ready when asked: deterministic).
While a plan (:class:`controllers.engagement.PlanJob`) is not ready the mission holds the
free vessels (heading holds), nothing latches and the plan clock stands still.

- **A small fleet plans inline** (``len(job.poses) <= INLINE_MAX_VESSELS``, 8), as before
  the worker existed: no held tick at all. Measured (CPU, this 2-core machine): the paper
  mission's one plan of 4 vessels 47 ms; the fleet-scale barge's first plan 13 / 27 / 48 /
  64 / 87 ms at 4 / 6 / 8 / 12 / 16 vessels and a one-vessel re-plan 4 / 12 / 25 / 37 /
  50 ms. At 8 a plan is at most one 20 Hz period; from 12 on it is more, and the fleet
  holds instead of every vessel missing its command for several ticks.
- **A larger fleet plans in a worker process** (:class:`ProcessPlanner`,
  :mod:`gcs.planner_worker`: a fresh interpreter, never a fork of the threaded ground
  station; started when the runner builds the mission, so its ~0.6-1 s start is over before
  the first plan). The plan no longer shares the interpreter lock with the control loop.
  A job is pickled on a sender thread and the plan unpickled on a reader thread, never on
  the tick, both in pieces of 8 vessels (``gcs.planner_worker.pack``): a re-plan carries
  the planned state, 27 MB at 240 vessels, whose one ``pickle.dumps`` held the lock for
  ~200 ms on a loaded machine (a C call: no thread switch inside); a piece takes ~1 ms. A newer
  job supersedes an older one (a worker still computing the older one is killed and a
  fresh one started). The plan's tracking table (``controllers.engagement.with_track_table``,
  ~10-30 ms of numpy at 240 vessels, not pickled) is built on the same reader thread (on
  the planning thread for :class:`WorkerPlanner`): the tick that takes a plan in does no
  fleet-wide work for it. The worker never outlives the ground station: closed in the
  runner's ``finally``, and it exits by itself when its lifeline pipe from the ground
  station closes (however the ground station ended). It sends a heartbeat; if it dies or
  stops answering (``hang_timeout_s``), the planner logs a warning and plans on a thread
  (:class:`WorkerPlanner`) from then on. It runs at niceness +10 (``WORKER_NICE``): the
  plan is background work; the control loop (and, on a 2-core machine, a local simulator
  needing ~1.2 cores at 240 vessels) come first.
- **The budget**: when a job is first asked for, the tick waits up to ``budget_s`` for its
  answer before answering "not ready" (:func:`tick_budget_s`: 10 % of the wall-clock tick,
  at most 5 ms; 0.5 ms at speedup 10). A large plan blocks no tick longer than that; a
  cheap job through the worker needs no held tick (the round trip of a job that plans in
  0.4 ms: median 5.2 ms, min 1.9 ms, at load ~2.7 on the 2 cores). Above 8 vessels nearly
  every plan takes longer than the budget (a one-vessel re-plan at 12 vessels 37 ms).
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from typing import Any, Protocol

from controllers.engagement import EngagementState, PlanJob, plan_now, with_track_table
from gcs.planner_worker import pack_job, unpack

log = logging.getLogger(__name__)

INLINE_MAX_VESSELS = 8  # a fleet this small plans inline (see the module docstring)
BUDGET_FRACTION = 0.1  # of the wall-clock control period, waited for a new job's answer
BUDGET_MAX_S = 0.005
WORKER_NICE = 10  # the worker's niceness above the ground station's (background work)


def tick_budget_s(wall_period_s: float) -> float:
    """The wait for a new job's answer within a tick of ``wall_period_s`` wall seconds.

    >>> tick_budget_s(0.05), tick_budget_s(0.005)
    (0.005, 0.0005)
    """
    return min(BUDGET_MAX_S, BUDGET_FRACTION * max(0.0, wall_period_s))


class Backend(Protocol):
    def __call__(self, job: PlanJob) -> EngagementState | None: ...
    def wait(self, timeout_s: float | None = None) -> bool: ...
    def start(self) -> None: ...
    def close(self) -> None: ...


class WorkerPlanner:
    """Plans one job at a time on a daemon thread (a plan never keeps the ground station
    from exiting). Asked for a job it has not seen, it starts computing it and answers None;
    asked again, it answers the planned state once it is ready (an exception of the
    planning is raised there, on the mission's thread). A newer job replaces an older
    one that is still computing (its result is dropped)."""

    def __init__(self) -> None:
        self._job: PlanJob | None = None
        self._box: dict[str, Any] = {}
        self._done = threading.Event()
        self.started = 0  # jobs started (diagnostics, tests)

    def __call__(self, job: PlanJob) -> EngagementState | None:
        if job is not self._job:
            self._start(job)
            return None
        if not self._done.is_set():
            return None
        box = self._box
        self._job, self._box = None, {}
        if "error" in box:
            raise box["error"]
        return box["state"]

    def _start(self, job: PlanJob) -> None:
        box: dict[str, Any] = {}
        done = threading.Event()
        self._job, self._box, self._done = job, box, done
        self.started += 1

        def work() -> None:
            try:
                box["state"] = with_track_table(job.run())  # (the table: not on the tick)
            except BaseException as exc:  # handed to the mission's thread
                box["error"] = exc
            finally:
                done.set()

        threading.Thread(target=work, name="engagement-planner", daemon=True).start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the current job is planned (tests); True if it is."""
        return self._done.wait(timeout_s)

    def start(self) -> None:
        """Nothing to start ahead (a thread per job)."""

    def close(self) -> None:
        """Nothing to stop (daemon threads)."""

    def __deepcopy__(self, memo: dict) -> WorkerPlanner:
        return WorkerPlanner()  # a copy of a mission plans afresh (no shared thread)


class _Worker:
    """One worker process (:mod:`gcs.planner_worker`), the parent's end of its socket, the
    lifeline's write end and the thread reading the answers (``on_message(worker, msg)``;
    ``msg`` None once the socket is closed: the worker died)."""

    def __init__(self, heartbeat_s: float, on_message: Any, nice: int = 0) -> None:
        ours, theirs = socket.socketpair()
        life_r, life_w = os.pipe()
        code = (f"import sys; sys.path[:] = {sys.path!r}; from gcs.planner_worker import "
                f"main; main({theirs.fileno()}, {life_r}, {heartbeat_s!r}, {int(nice)})")
        try:
            self.process = subprocess.Popen([sys.executable, "-c", code],
                                            pass_fds=(theirs.fileno(), life_r),
                                            stdin=subprocess.DEVNULL)
        except BaseException:
            ours.close()
            os.close(life_w)
            raise
        finally:
            theirs.close()
            os.close(life_r)
        self._lifeline = life_w
        self.conn = Connection(ours.detach())
        self.heard_s = time.monotonic()  # the last message (the start counts as one)
        self.ready = threading.Event()  # its "ready": the engagement code imported
        self.lost = False
        self._on_message = on_message
        self._outbox: queue.SimpleQueue[tuple[int, PlanJob] | None] = queue.SimpleQueue()
        threading.Thread(target=self._read, name="engagement-planner-reader",
                         daemon=True).start()
        threading.Thread(target=self._write, name="engagement-planner-sender",
                         daemon=True).start()

    def _write(self) -> None:
        while (item := self._outbox.get()) is not None:
            seq, job = item
            try:
                shell, counts, raw = pack_job(job)
            except Exception as exc:  # noqa: BLE001 - a job that does not pickle: its error
                self._on_message(self, ("error", seq, exc))
                continue
            try:
                self.conn.send((seq, shell, counts))
                for b in raw:
                    self.conn.send_bytes(b)
            except (OSError, ValueError):  # dead: the reader sees it
                return
        with contextlib.suppress(OSError, ValueError):
            self.conn.send(None)

    def _read(self) -> None:
        while True:
            try:
                msg = self.conn.recv()  # a result is unpickled here, not on the tick
            except (EOFError, OSError):
                break
            self.heard_s = time.monotonic()
            if msg[0] == "ready":
                self.ready.set()
            elif msg[0] == "done":  # the plan, piece by piece (gcs.planner_worker.pack)
                try:  # the plans' tracking table built here too, not on the tick
                    msg = (*msg[:2], with_track_table(unpack(msg[2], msg[3],
                                                             self.conn.recv_bytes)))
                except (EOFError, OSError):
                    break
                except Exception as exc:  # noqa: BLE001 - raised on the mission's thread
                    self._on_message(self, ("error", msg[1], exc))
                    break  # the stream is out of step: this worker is done
            self._on_message(self, msg)
        self.lost = True
        self._on_message(self, None)

    def alive(self) -> bool:
        return not self.lost and self.process.poll() is None

    def send_job(self, seq: int, job: PlanJob) -> None:
        """Hand ``job`` to the sender thread (packed and sent there, not on the tick)."""
        self._outbox.put((seq, job))

    def stop_soon(self) -> None:
        """Ask the worker to exit once the jobs before are sent."""
        self._outbox.put(None)

    def kill(self) -> None:
        """SIGKILL (no wait: :meth:`reap` later)."""
        self._outbox.put(None)
        if self.process.poll() is None:
            self.process.kill()

    def reap(self, timeout_s: float) -> bool:
        """Wait for the process to exit (killing it if it does not within ``timeout_s``) and
        close its pipes; True once it is gone. ``timeout_s`` 0: only if it has exited (no
        wait: called on the tick)."""
        if timeout_s <= 0 and self.process.poll() is None:
            return False
        try:
            self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            try:
                self.process.wait(1.0)
            except subprocess.TimeoutExpired:
                return False
        if self._lifeline >= 0:
            os.close(self._lifeline)
            self._lifeline = -1
        self.conn.close()
        return True


class ProcessPlanner:
    """Plans in one worker process (see the module docstring); the interface of
    :class:`WorkerPlanner`. ``start()`` ahead of need; ``close()`` when done."""

    def __init__(self, *, hang_timeout_s: float = 10.0, heartbeat_s: float = 0.5,
                 nice: int = WORKER_NICE) -> None:
        self.hang_timeout_s = hang_timeout_s
        self.heartbeat_s = heartbeat_s
        self.nice = nice
        self._lock = threading.Lock()
        self._answered = threading.Event()
        self._worker: _Worker | None = None
        self._retired: list[_Worker] = []
        self._job: PlanJob | None = None
        self._seq = 0
        self._answer: tuple[Any, ...] | None = None
        self.fallback: WorkerPlanner | None = None
        self.started = 0  # jobs sent (diagnostics, tests)
        self.workers = 0  # worker processes started
        self.restarts = 0  # workers killed because a newer job superseded their job

    @property
    def pid(self) -> int | None:
        return None if self._worker is None else self._worker.process.pid

    def start(self) -> None:
        """Start the worker process now (idempotent)."""
        if self._worker is not None or self.fallback is not None:
            return
        try:
            self._worker = _Worker(self.heartbeat_s, self._on_message, self.nice)
            self.workers += 1
        except OSError as exc:
            self._fall_back(f"the planner process did not start ({exc!r})")

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Start the worker and wait until it can plan at once (benchmarks, tests)."""
        self.start()
        return self._worker is None or self._worker.ready.wait(timeout_s)

    def __call__(self, job: PlanJob) -> EngagementState | None:
        if self.fallback is not None:
            return self.fallback(job)
        if job is not self._job:
            self._submit(job)
            return None
        with self._lock:
            answer, self._answer = self._answer, None
        if answer is not None:
            self._job = None
            if answer[0] == "error":
                raise answer[2]
            state: EngagementState = answer[2]
            return state
        if (trouble := self._trouble()) is not None:
            self._fall_back(trouble)
            assert self.fallback is not None
            return self.fallback(job)
        return None

    def _submit(self, job: PlanJob) -> None:
        self._reap(0.0)
        self.start()
        if self.fallback is not None:
            self.fallback(job)
            return
        assert self._worker is not None
        if self._job is not None and self._answer is None:  # the worker is on an older job
            self._retire(self._worker)
            self._worker = None
            self.restarts += 1
            self.start()
            if self.fallback is not None:
                self.fallback(job)
                return
        assert self._worker is not None
        with self._lock:
            self._seq += 1
            self._job, self._answer = job, None
            self._answered.clear()
            seq = self._seq
        self.started += 1
        self._worker.send_job(seq, job)

    def _on_message(self, worker: _Worker, msg: tuple[Any, ...] | None) -> None:
        with self._lock:
            if worker is not self._worker:
                return
            if msg is None or (msg[0] in ("done", "error") and msg[1] == self._seq):
                if msg is not None:
                    self._answer = msg
                self._answered.set()

    def _trouble(self) -> str | None:
        w = self._worker
        assert w is not None
        if not w.alive():
            with contextlib.suppress(subprocess.TimeoutExpired):
                w.process.wait(0.05)  # closed its socket: the exit code is a moment behind
            return f"the planner process died (exit code {w.process.returncode})"
        silent_s = time.monotonic() - w.heard_s
        if silent_s > self.hang_timeout_s:
            return f"the planner process has not answered for {silent_s:.1f} s"
        return None

    def _fall_back(self, why: str) -> None:
        log.warning("%s: docking plans go to a thread from now on (sharing the interpreter "
                    "with the control loop)", why)
        self.fallback = WorkerPlanner()
        self._job = None
        if self._worker is not None:
            self._retire(self._worker)
            self._worker = None
        self._answered.set()

    def _retire(self, worker: _Worker) -> None:
        worker.kill()
        self._retired.append(worker)

    def _reap(self, timeout_s: float) -> None:
        self._retired = [w for w in self._retired if not w.reap(timeout_s)]

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the current job is answered or the worker is lost (the next call
        then answers or falls back); True if either happened."""
        if self.fallback is not None:
            return self.fallback.wait(timeout_s)
        return self._answered.wait(timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the worker: killed if it is computing a plan (nobody will take it), else
        asked to exit and killed if it does not within ``timeout_s``."""
        if self._worker is not None:
            worker, self._worker = self._worker, None
            if self._job is not None and self._answer is None:
                worker.kill()
            else:
                worker.stop_soon()
            self._retired.append(worker)
        for w in self._retired:
            w.reap(timeout_s)
        self._retired = []
        self._job = None

    def __deepcopy__(self, memo: dict) -> ProcessPlanner:
        return ProcessPlanner(hang_timeout_s=self.hang_timeout_s,
                              heartbeat_s=self.heartbeat_s, nice=self.nice)  # not started


class OffTickPlanner:
    """What the runner gives a mission over a wall-clock transport: a small fleet plans
    inline; a larger one on ``backend`` (a :class:`ProcessPlanner` by default), a new job
    waited for up to ``budget_s`` within the tick that asks for it."""

    def __init__(self, backend: Backend | None = None, *, budget_s: float = BUDGET_MAX_S,
                 inline_max_vessels: int | None = None) -> None:
        self.backend: Backend = backend if backend is not None else ProcessPlanner()
        self.budget_s = budget_s
        self.inline_max_vessels = (INLINE_MAX_VESSELS if inline_max_vessels is None
                                   else inline_max_vessels)
        self._asked: PlanJob | None = None

    def prepare(self, n_vessels: int) -> None:
        """Start the backend now if a fleet of ``n_vessels`` will use it."""
        if n_vessels > self.inline_max_vessels:
            self.backend.start()

    def __call__(self, job: PlanJob) -> EngagementState | None:
        if len(job.poses) <= self.inline_max_vessels:
            return plan_now(job)
        new, self._asked = job is not self._asked, job
        got = self.backend(job)
        if got is None and new and self.budget_s > 0 and self.backend.wait(self.budget_s):
            got = self.backend(job)
        if got is not None:
            self._asked = None
        return got

    def close(self) -> None:
        self.backend.close()

    def __deepcopy__(self, memo: dict) -> OffTickPlanner:
        import copy

        return OffTickPlanner(copy.deepcopy(self.backend, memo), budget_s=self.budget_s,
                              inline_max_vessels=self.inline_max_vessels)


def off_tick_planner(n_vessels: int, wall_period_s: float) -> OffTickPlanner:
    """The runner's planner for a fleet of ``n_vessels`` ticking every ``wall_period_s``
    wall seconds: a worker process started now if the fleet is too large to plan inline."""
    planner = OffTickPlanner(budget_s=tick_budget_s(wall_period_s))
    planner.prepare(n_vessels)
    return planner
