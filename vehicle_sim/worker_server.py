"""``--workers K``: the simulated fleet with its endpoints spread over K worker processes.

:class:`WorkerSimulatorServer` is a :class:`~vehicle_sim.mavlink_server.SimulatorServer`
whose process keeps the physics and the autopilots (the world step is the single
process's, latched vessels share the object) and hands the UDP endpoints to K worker
processes (:mod:`vehicle_sim.sim_worker`, started with the ``spawn`` context), each owning
a contiguous slice of the vessels (the last one the tracker too) on the ports the single
process would bind. Every telemetry tick this process publishes the fleet's state in
shared memory (:mod:`vehicle_sim.shared_state`) and sends each worker a tick over its
pipe; workers forward what acts on an autopilot, which runs here through the single
process's dispatch against a :class:`RelayEndpoint` (the vessel's counters and reply
queue), and the replies and status texts go back to the worker to send.

Faults, ``speedup``, the setpoint-driven pacing and the delivered / requested account
work as in one process (the account is summed from the workers' reports). A worker that
dies stops the run (:attr:`running` turns False); the workers die with this process (a
pipe end of file, a parent check; ``daemon`` processes on a normal exit).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import selectors
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

from asv_interface.config import MissionConfig
from vehicle_sim.faults import FaultSpec
from vehicle_sim.mavlink_endpoint import (
    VESSEL_DEFAULT_INTERVALS,
    VESSEL_REQUESTABLE,
    Endpoint,
    default_streams,
)
from vehicle_sim.mavlink_server import SimulatorServer
from vehicle_sim.shared_state import StateBoard, stand_in
from vehicle_sim.sim_worker import message_fields, rebuild_message, worker_main

READY_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 5.0


def workers_problem(workers: object, n_vessels: int) -> str:
    """Why ``workers`` is not a usable worker count for ``n_vessels`` ("" if it is).

    >>> workers_problem(2, 6), workers_problem(0, 6)
    ('', 'must be an integer in 1..6 (got 0)')
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or not (
            1 <= workers <= n_vessels):
        return f"must be an integer in 1..{n_vessels} (got {workers!r})"
    return ""


def slices(n: int, k: int) -> list[list[int]]:
    """``range(n)`` in ``k`` contiguous slices, the first ``n % k`` one longer.

    >>> slices(7, 3)
    [[0, 1, 2], [3, 4], [5, 6]]
    """
    base, extra = divmod(n, k)
    out, start = [], 0
    for j in range(k):
        size = base + (1 if j < extra else 0)
        out.append(list(range(start, start + size)))
        start += size
    return out


class RelayEndpoint(Endpoint):
    """A vessel's endpoint as the owner sees it: the counters and the dispatch's replies,
    queued (``outbox``) for the worker that owns the socket instead of sent."""

    outbox: list[tuple[Any, ...]]

    def send(self, msg: Any, now_s: float) -> None:
        mid, values = message_fields(msg)
        self.outbox.append(("s", self.index, mid, values, self.replying_to, now_s))


@dataclass
class _Worker:
    k: int
    proc: BaseProcess
    conn: Connection
    indices: list[int]
    outbox: list[tuple[Any, ...]] = field(default_factory=list)
    ports: dict[str, int] = field(default_factory=dict)
    pid: int = 0
    alive: bool = True
    stats: dict[str, Any] = field(default_factory=dict)


class WorkerSimulatorServer(SimulatorServer):
    """:class:`SimulatorServer` with its endpoints in ``workers`` processes (see the module
    docstring); ``workers`` must be in 1..number of vessels."""

    def __init__(self, cfg: MissionConfig, *, workers: int, speedup: float = 1.0,
                 base_port: int | None = None, host: str | None = None,
                 startup_delay_s: float | None = None, faults: Sequence[str | FaultSpec] = (),
                 reboot_silence_s: float | None = None) -> None:
        problem = workers_problem(workers, len(cfg.vessels))
        if problem:
            raise ValueError(f"workers: {problem}")
        super().__init__(cfg, speedup=speedup, base_port=base_port, host=host,
                         startup_delay_s=startup_delay_s, faults=faults,
                         reboot_silence_s=reboot_silence_s)
        self.workers = workers
        self._workers: list[_Worker] = []
        self._board: StateBoard | None = None

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> WorkerSimulatorServer:
        """Start the workers (each binds its sockets; OSError if a port is taken), then the
        simulation thread."""
        if self._started:
            return self
        board = self._board = StateBoard(len(self.cfg.vessels))
        board.publish(self.world, self.autopilots, self.world.time_s)
        try:
            self._spawn(board)
        except BaseException:
            self._shutdown_workers()
            raise
        for i, v in enumerate(self.cfg.vessels):
            w = next(w for w in self._workers if i in w.indices)
            relay = RelayEndpoint(name=v.name, sysid=v.sysid, sock=stand_in(None),
                                  streams=default_streams(VESSEL_DEFAULT_INTERVALS),
                                  requestable=VESSEL_REQUESTABLE, autopilot=self.autopilots[i],
                                  index=i, errors=self.errors)
            relay.outbox = w.outbox
            self._endpoints.append(relay)
        self._selector = selectors.DefaultSelector()
        for w in self._workers:
            self._selector.register(w.conn, selectors.EVENT_READ, w)
        self._started = True
        self._thread = threading.Thread(target=self._run, name="vehicle-sim", daemon=True)
        self._thread.start()
        return self

    def _spawn(self, board: StateBoard) -> None:
        ctx = multiprocessing.get_context("spawn")
        n = len(self.cfg.vessels)
        for k, indices in enumerate(slices(n, self.workers)):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=worker_main, name=f"vehicle-sim-worker-{k}", daemon=True,
                               args=(child, self.cfg, indices, k == self.workers - 1,
                                     self.host, self.base_port, board.name, os.getpid()))
            proc.start()
            child.close()  # the worker holds the only other end: its end of file is our death
            self._workers.append(_Worker(k, proc, parent, indices))
        deadline = time.monotonic() + READY_TIMEOUT_S
        for w in self._workers:
            if not w.conn.poll(max(0.0, deadline - time.monotonic())):
                raise OSError(f"endpoint worker {w.k} did not start")
            try:
                reply = w.conn.recv()
            except EOFError:
                raise OSError(f"endpoint worker {w.k} exited while starting") from None
            if reply[0] == "error":
                raise OSError(reply[1], reply[2])
            _, w.ports, w.pid = reply

    def _release_endpoints(self) -> None:
        """The end of :meth:`stop` (after the simulation thread): the workers own the
        sockets; stop them, their last reports kept."""
        self._shutdown_workers()

    def _shutdown_workers(self) -> None:
        for w in self._workers:
            try:
                w.conn.send([("q",)])
            except OSError:
                w.alive = False
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for w in self._workers:
            try:
                while w.alive and w.conn.poll(max(0.0, deadline - time.monotonic())):
                    self._receive(w, w.conn.recv())
            except (EOFError, OSError):
                pass
            w.alive = False
        for w in self._workers:
            w.proc.join(max(0.0, deadline - time.monotonic()))
            if w.proc.is_alive():
                w.proc.kill()
                w.proc.join(1.0)
            w.conn.close()
        if self._board is not None:
            self._board.close()
            self._board = None

    @property
    def running(self) -> bool:
        return super().running and all(w.alive for w in self._workers)

    def worker_pids(self) -> list[int]:
        """The worker processes' ids (after :meth:`start`)."""
        return [w.pid for w in self._workers]

    def ports(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for w in self._workers:
            out.update(w.ports)
        return {**{v.name: out[v.name] for v in self.cfg.vessels}, "tracker": out["tracker"]}

    # --- accounts --------------------------------------------------------------------------------
    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """The owner's counters per vessel (what the dispatch counted) plus the workers'."""
        out = super().counters
        with self.lock:
            for w in self._workers:
                for name, c in w.stats.get("counters", {}).items():
                    mine = out.setdefault(name, {})
                    for key, v in c.items():
                        mine[key] = mine.get(key, 0) + v
        return out

    def telemetry_stats(self) -> dict[str, float]:
        """As :meth:`SimulatorServer.telemetry_stats`, summed over the workers' last
        reports (every few ticks, and at stop), with their CPU seconds (``workers_cpu_s``)."""
        with self.lock:
            tot = {"requested_hz": 0.0, "requested_sim": 0.0, "requested_wall": 0.0,
                   "delivered": 0.0}
            for w in self._workers:
                for key, v in w.stats.get("account", {}).items():
                    tot[key] += v
            nan = float("nan")
            out: dict[str, Any] = dict(tot)
            out["delivered"] = int(tot["delivered"])
            out["delivered_of_requested_sim"] = (tot["delivered"] / tot["requested_sim"]
                                                 if tot["requested_sim"] > 0 else nan)
            out["delivered_of_requested_wall"] = (tot["delivered"] / tot["requested_wall"]
                                                  if tot["requested_wall"] > 0 else nan)
            out["sim_s"] = float(self.world.time_s)
            out["wall_s"] = (0.0 if self._wall_started_s is None
                             else time.monotonic() - self._wall_started_s)
            out["steps"] = self._steps
            out["workers"] = self.workers
            out["workers_cpu_s"] = [float(w.stats.get("cpu_s", nan)) for w in self._workers]
            return out

    # --- the loop (under the lock, on the simulation thread) ------------------------------------
    def _step(self) -> None:
        super()._step()  # the world, the autopilots' texts into the relays' outboxes
        if self._steps % self._tel_every == 0 and self._board is not None:
            self._board.publish(self.world, self.autopilots, self.world.time_s)
            for w in self._workers:
                w.outbox.append(("t",))
        self._flush()

    def _flush(self) -> None:
        for w in self._workers:
            if w.outbox and w.alive:
                try:
                    w.conn.send(list(w.outbox))
                except OSError:
                    self._lost(w)
            w.outbox.clear()

    def _lost(self, w: _Worker) -> None:
        if w.alive:
            w.alive = False
            self.errors.append(f"endpoint worker {w.k} exited")
            if self._selector is not None:
                with contextlib.suppress(KeyError, ValueError):
                    self._selector.unregister(w.conn)

    def _drain(self, w: _Worker) -> None:  # type: ignore[override]
        try:
            while w.alive and w.conn.poll():
                self._receive(w, w.conn.recv())
        except (EOFError, OSError):
            self._lost(w)
        self._flush()

    def _receive(self, w: _Worker, item: tuple[Any, ...]) -> None:
        if item[0] == "stats":
            w.stats = item[1]
            return
        if item[0] != "f":
            return
        now = self.world.time_s
        for f in item[1]:
            relay = self._endpoints[f[1]]
            ap = relay.autopilot
            assert ap is not None
            if not relay.radio_up(now):
                relay.count("rx_radio_down")  # the radio died since the worker's snapshot
                continue
            if f[0] == "hb":
                ap.gcs_heartbeat(f[2], now)
                continue
            _, _, mid, values, src, srccomp, addr = f
            msg = rebuild_message(mid, values, src, srccomp)
            relay.replying_to = addr
            try:
                self._dispatch(relay, msg, msg.get_type())
            except Exception as exc:
                relay.count("rx_errors")
                relay.error(f"{msg.get_type()}: {type(exc).__name__}: {exc}")
            finally:
                relay.replying_to = None


__all__ = ["RelayEndpoint", "WorkerSimulatorServer", "slices", "workers_problem"]
