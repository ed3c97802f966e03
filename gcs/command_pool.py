"""A small pool of command workers shared by every vessel of a transport (issue 12).

Each :class:`PoolClient` (a :class:`gcs.vessel_channel.VesselChannel`) keeps its own queue
of jobs; the pool runs them, one client's jobs in order and never two of one client's at
once, on ``size`` threads (``gcs-cmd-<k>``). A client with a queued job goes ahead of the
clients due for their periodic idle pass (:meth:`PoolClient.pool_run` with an empty queue
runs only the idle work: RTT probes, origin requests), which every client gets every
``idle_period_s``. A job waits on its vessel's ACK on a pool thread, so that no vessel's
wait holds up another's, the pool grows by a thread when every thread is busy and a job
is waiting, up to ``max_size``; a grown thread runs only jobs (not idle passes) and ends
after ``GROWN_IDLE_EXIT_S`` without one. The thread count is bounded by ``max_size``,
whatever the fleet's size.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Protocol

log = logging.getLogger("gcs.transport_mavlink")

GROWN_IDLE_EXIT_S = 5.0
_NONE, _JOB_Q, _IDLE_Q, _RUNNING = 0, 1, 2, 3


class PoolClient(Protocol):
    name: str

    def pool_has_jobs(self) -> bool: ...

    def pool_retired(self) -> bool: ...

    def pool_run(self) -> None: ...


class CommandPool:
    """Worker threads over many clients' job queues; see the module docstring."""

    def __init__(self, size: int = 4, max_size: int = 16, idle_period_s: float = 0.5,
                 name: str = "gcs-cmd") -> None:
        if size < 1 or max_size < size:
            raise ValueError("CommandPool: need 1 <= size <= max_size")
        self.size, self.max_size = int(size), int(max_size)
        self.idle_period_s = float(idle_period_s)
        self.name = name
        self._cond = threading.Condition()
        self._clients: list[PoolClient] = []
        self._state: dict[PoolClient, int] = {}
        self._jobs: deque[PoolClient] = deque()
        self._idle: deque[PoolClient] = deque()
        self._threads: list[threading.Thread] = []
        self._busy = 0
        self._stopping = False
        self._next_sweep = 0.0
        self._serial = 0
        self.peak_threads = 0

    def add(self, client: PoolClient) -> None:
        with self._cond:
            self._clients.append(client)
            self._state[client] = _NONE

    def start(self) -> None:
        with self._cond:
            self._next_sweep = time.monotonic() + self.idle_period_s
            while len(self._threads) < self.size:
                self._spawn()

    def threads(self) -> list[threading.Thread]:
        with self._cond:
            return list(self._threads)

    def schedule(self, client: PoolClient) -> None:
        """``client`` has a job queued: run it soon (after its running job, if any)."""
        with self._cond:
            st = self._state.get(client)
            if st is None or st in (_JOB_Q, _RUNNING):
                return  # unknown, or a worker picks the job up when the running one ends
            if st == _IDLE_Q:
                self._idle.remove(client)
            self._state[client] = _JOB_Q
            self._jobs.append(client)
            self._maybe_grow()
            self._cond.notify()

    def shutdown(self, timeout_s: float) -> None:
        """Run what is queued (the clients' stop markers included), then end the threads."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            self._stopping = True
            self._idle.clear()
            for c, st in self._state.items():
                if st == _IDLE_Q:
                    self._state[c] = _NONE
            self._cond.notify_all()
            threads = list(self._threads)
        me = threading.current_thread()
        for th in threads:
            if th is not me:
                th.join(max(0.05, deadline - time.monotonic()))

    # --- worker threads ------------------------------------------------------------------
    def _spawn(self) -> None:  # under the lock
        th = threading.Thread(target=self._work, args=(len(self._threads) >= self.size,),
                              name=f"{self.name}-{self._serial}", daemon=True)
        self._serial += 1
        self._threads.append(th)
        self.peak_threads = max(self.peak_threads, len(self._threads))
        th.start()

    def _maybe_grow(self) -> None:  # under the lock
        if (not self._stopping and self._busy + len(self._jobs) > len(self._threads)
                and len(self._threads) < self.max_size):
            self._spawn()

    def _sweep(self, now: float) -> None:  # under the lock: every idle client's pass is due
        self._next_sweep = now + self.idle_period_s
        for c in self._clients:
            if self._state[c] == _NONE and not c.pool_retired():
                self._state[c] = _IDLE_Q
                self._idle.append(c)

    def _take(self, grown: bool) -> PoolClient | None:
        """The next client to serve (None: this thread ends)."""
        with self._cond:
            idle_since = time.monotonic()
            while True:
                now = time.monotonic()
                if self._jobs:
                    c = self._jobs.popleft()
                    break
                if self._stopping:
                    self._threads.remove(threading.current_thread())
                    return None
                if not grown:  # the idle passes are the base threads' (grown ones end)
                    if now >= self._next_sweep:
                        self._sweep(now)
                    if self._idle:
                        c = self._idle.popleft()
                        break
                if grown and now - idle_since > GROWN_IDLE_EXIT_S:
                    self._threads.remove(threading.current_thread())
                    return None
                wait = GROWN_IDLE_EXIT_S if grown else self._next_sweep - now
                self._cond.wait(max(0.001, wait))
            self._state[c] = _RUNNING
            self._busy += 1
            return c

    def _work(self, grown: bool) -> None:
        while True:
            c = self._take(grown)
            if c is None:
                return
            try:
                c.pool_run()
            except Exception:
                log.exception("%s: command worker failed", c.name)
            with self._cond:
                self._busy -= 1
                if c.pool_has_jobs():
                    self._state[c] = _JOB_Q
                    self._jobs.append(c)
                    self._cond.notify()
                else:
                    self._state[c] = _NONE


__all__ = ["CommandPool", "PoolClient"]
