"""One endpoint worker process of ``python -m vehicle_sim --workers K``.

The owner (:class:`vehicle_sim.worker_server.WorkerSimulatorServer`) runs the physics and
the autopilots; each worker owns a slice of the vessels' endpoints (and the last one the
object tracker's): the UDP socket on the port the single process would bind, the MAVLink
encoder and signing state (so sequence numbers run on), the stream schedule
(SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM) and the peers. Each telemetry tick the owner
publishes the fleet's state (:mod:`vehicle_sim.shared_state`) and sends the worker a tick;
the worker encodes and sends what is due from that snapshot, with the single process's
code (:class:`~vehicle_sim.mavlink_telemetry.TelemetryEncoder`,
:class:`~vehicle_sim.mavlink_endpoint.Endpoint`, the server's dispatch).

Inbound: what only reads the autopilot (HEARTBEAT's peer bookkeeping, SETUP_SIGNING,
stream requests, REQUEST_MESSAGE and its kin) is answered here; what acts on an autopilot
(commands, setpoints, MANUAL_CONTROL, RC override, SET_MODE, parameters, a GCS heartbeat
for the failsafe) goes to the owner as a compact tuple (:func:`message_fields`), and the
replies (COMMAND_ACK, PARAM_VALUE, STATUSTEXT) come back to be sent from here.

The pipe to the owner is the lifeline: on its end of file (the owner died, even by
SIGKILL) or when the parent process is no longer the one that started it, the worker
exits. SIGINT is ignored (a terminal's Ctrl-C stops the owner, which stops its workers).
"""

from __future__ import annotations

import functools
import os
import selectors
import signal
import socket
import threading
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.config import MissionConfig
from asv_interface.frames import GeodeticOrigin
from asv_interface.mavlink_vocab import (
    MAV_CMD_GET_HOME_POSITION,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)
from asv_interface.signing import read_key_file
from vehicle_sim.mavlink_endpoint import (
    TRACKER_DEFAULT_INTERVALS,
    TRACKER_REQUESTABLE,
    VESSEL_DEFAULT_INTERVALS,
    VESSEL_REQUESTABLE,
    Endpoint,
    default_streams,
)
from vehicle_sim.mavlink_inbound import PARAM_MESSAGES
from vehicle_sim.mavlink_server import SimulatorServer
from vehicle_sim.mavlink_telemetry import TelemetryEncoder
from vehicle_sim.shared_state import MirrorAutopilot, MirrorWorld, StateBoard, stand_in
from vehicle_sim.telemetry_account import TelemetryAccount

#: commands a worker answers itself (they read, never act on, the autopilot)
LOCAL_COMMANDS = frozenset({MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE,
                            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_GET_HOME_POSITION})
#: message types a vessel's worker forwards to the owner
FORWARDED = frozenset({"SET_MODE", "SET_POSITION_TARGET_LOCAL_NED", "MANUAL_CONTROL",
                       "RC_CHANNELS_OVERRIDE", *PARAM_MESSAGES})
STATS_EVERY_TICKS = 25  # a stats report to the owner every this many telemetry ticks
LIFELINE_CHECK_S = 0.5
MAX_BATCHES_PER_PASS = 64


def _field(v: Any) -> Any:
    # pymavlink keeps a char[] field as text but takes bytes (ASCII here: what was sent)
    return v.encode("ascii", "replace") if isinstance(v, str) else v


def message_fields(msg: Any) -> tuple[int, tuple[Any, ...]]:
    """(message id, field values in constructor order) of a pymavlink message."""
    return int(msg.get_msgId()), tuple(_field(getattr(msg, f)) for f in msg._fieldnames)


def rebuild_message(mid: int, values: tuple[Any, ...], src: int = 0, srccomp: int = 0) -> Any:
    """The pymavlink message :func:`message_fields` described (from ``src``/``srccomp``).

    >>> m = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    >>> r = rebuild_message(*message_fields(m), 255, 190)
    >>> (r.get_type(), r.command, r.param1, r.get_srcSystem(), r.get_srcComponent())
    ('COMMAND_LONG', 400, 1, 255, 190)
    >>> t = mavlink2.MAVLink_statustext_message(6, b"Gripper load grabbed", 0, 0)
    >>> rebuild_message(*message_fields(t)).pack(mavlink2.MAVLink(None)) == t.pack(
    ...     mavlink2.MAVLink(None))
    True
    """
    msg = mavlink2.mavlink_map[mid](*values)
    msg._header.srcSystem = src
    msg._header.srcComponent = srccomp
    return msg


class EndpointWorker(SimulatorServer):
    """The worker's side: endpoints over a mirrored world (reuses the server's receive path
    and dispatch for what is answered here; no fleet, no physics)."""

    def __init__(self, cfg: MissionConfig, conn: Connection, board: StateBoard) -> None:
        # (deliberately not SimulatorServer.__init__: no fleet here)
        self.cfg = cfg
        self.conn = conn
        self.board = board
        self.origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        self.mirror = MirrorWorld(len(cfg.vessels))
        self.world = stand_in(self.mirror)
        self.telemetry = TelemetryEncoder(self.world, self.origin)
        self.telemetry_account = TelemetryAccount()
        self.lock = threading.RLock()
        self.errors: list[str] = []
        self.faults = stand_in(None)
        self._last_setpoint_sim_s: float | None = None
        self._endpoints: list[Endpoint] = []
        self._tracker: Endpoint | None = None
        self._by_index: dict[int, Endpoint] = {}
        self._forward: list[tuple[Any, ...]] = []
        self._ticks = 0
        self._tick_due = False

    def bind(self, indices: Sequence[int], with_tracker: bool, host: str, base_port: int) -> None:
        """Bind the slice's sockets (``base_port + i``; 0: ephemeral), raising OSError."""
        n = len(self.cfg.vessels)
        wanted = list(indices) + ([n] if with_tracker else [])
        socks: dict[int, socket.socket] = {}
        try:
            for k in wanted:
                s = socks[k] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setblocking(False)
                s.bind((host, 0 if base_port == 0 else base_port + k))
        except OSError:
            for s in socks.values():
                s.close()
            raise
        for i in indices:
            v = self.cfg.vessels[i]
            mirror = MirrorAutopilot(self.mirror, i, self._heartbeat)
            ep = Endpoint(name=v.name, sysid=v.sysid, sock=socks[i],
                          streams=default_streams(VESSEL_DEFAULT_INTERVALS),
                          requestable=VESSEL_REQUESTABLE, autopilot=stand_in(mirror),
                          index=i, errors=self.errors)
            if v.signing_key_file:
                ep.set_signing_key(read_key_file(v.signing_key_file))
            self._endpoints.append(ep)
            self._by_index[i] = ep
        if with_tracker:
            self._tracker = Endpoint(name="tracker", sysid=self.cfg.object.tracker_sysid,
                                     sock=socks[n],
                                     streams=default_streams(TRACKER_DEFAULT_INTERVALS),
                                     requestable=TRACKER_REQUESTABLE, errors=self.errors)
            if self.cfg.object.tracker_signing_key_file:
                self._tracker.set_signing_key(
                    read_key_file(self.cfg.object.tracker_signing_key_file))

    def ports(self) -> dict[str, int]:
        return {ep.name: int(ep.sock.getsockname()[1]) for ep in self._all_endpoints()}

    # --- inbound -------------------------------------------------------------------------------
    def _heartbeat(self, index: int, sender_sysid: int) -> None:
        self._forward.append(("hb", index, sender_sysid))

    def _dispatch(self, ep: Endpoint, msg: Any, mtype: str) -> None:
        command = mtype in ("COMMAND_LONG", "COMMAND_INT")
        forward = ep.autopilot is not None and (
            mtype in FORWARDED or (command and int(msg.command) not in LOCAL_COMMANDS))
        if not forward:
            super()._dispatch(ep, msg, mtype)
            return
        mid, values = message_fields(msg)
        self._forward.append(("m", ep.index, mid, values, int(msg.get_srcSystem()),
                              int(msg.get_srcComponent()), ep.replying_to))

    def _flush_forward(self) -> None:
        if self._forward:
            self.conn.send(("f", self._forward))
            self._forward = []

    # --- from the owner ------------------------------------------------------------------------
    def _owner_items(self, items: list[tuple[Any, ...]]) -> bool:
        """Send the replies of one batch from the owner in order; a tick in it is run by
        :meth:`serve` once for all the batches at hand (the state is the newest anyway).
        False: stop."""
        for item in items:
            kind = item[0]
            if kind == "t":
                self._tick_due = True
            elif kind == "s":
                self._guarded(functools.partial(self._reply, *item[1:]))
            elif kind == "q":
                self.conn.send(("stats", self.stats()))
                return False
        return True

    def _reply(self, index: int, mid: int, values: tuple[Any, ...], addr: Any,
               now: float) -> None:
        ep = self._by_index[index]
        ep.replying_to = addr
        try:
            ep.send(rebuild_message(mid, values), now)
        finally:
            ep.replying_to = None

    def _tick(self) -> None:
        now, obj, rows = self.board.read()
        self.mirror.load(now, obj, rows)
        for ep in self._endpoints:
            ap = ep.autopilot
            if ap is not None and ap.boot_count != ep.boot_count:
                ep.reset_after_reboot(now)
        endpoints = self._all_endpoints()
        self.telemetry.send_due(endpoints, now)
        self.telemetry_account.update(endpoints, now, time.monotonic())
        self._ticks += 1
        if self._ticks % STATS_EVERY_TICKS == 0:
            self.conn.send(("stats", self.stats()))

    def stats(self) -> dict[str, Any]:
        """What the owner sums: the telemetry account, the counters, this process's CPU."""
        acc = self.telemetry_account.snapshot(self._all_endpoints())
        return {"account": {k: acc[k] for k in ("requested_hz", "requested_sim",
                                                 "requested_wall", "delivered")},
                "counters": self.counters, "cpu_s": time.process_time(),
                "errors": list(self.errors)}

    def serve(self, parent_pid: int) -> None:
        """The worker's loop, until the owner says stop or is gone."""
        sel = selectors.DefaultSelector()
        for ep in self._all_endpoints():
            sel.register(ep.sock, selectors.EVENT_READ, ep)
        sel.register(self.conn, selectors.EVENT_READ, None)
        try:
            while True:
                events = sel.select(LIFELINE_CHECK_S)
                if os.getppid() != parent_pid:
                    return
                for key, _mask in events:
                    if key.data is not None:
                        self._guarded(functools.partial(self._drain, key.data))
                        continue
                    for _ in range(MAX_BATCHES_PER_PASS):  # (then the sockets again)
                        if not self.conn.poll():
                            break
                        if not self._owner_items(self.conn.recv()):
                            return
                if self._tick_due:
                    self._tick_due = False
                    self._guarded(self._tick)
                self._flush_forward()
        except (EOFError, OSError, BrokenPipeError):
            return  # the owner is gone
        finally:
            sel.close()
            for ep in self._all_endpoints():
                ep.sock.close()


def worker_main(conn: Connection, cfg: MissionConfig, indices: list[int], with_tracker: bool,
                host: str, base_port: int, board_name: str, parent_pid: int) -> None:
    """The worker process's entry point (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    board = StateBoard(len(cfg.vessels), name=board_name)
    worker = EndpointWorker(cfg, conn, board)
    try:
        try:
            worker.bind(indices, with_tracker, host, base_port)
        except OSError as exc:
            conn.send(("error", exc.errno, str(exc.strerror or exc)))
            return
        conn.send(("ready", worker.ports(), os.getpid()))
        worker.serve(parent_pid)
    except (EOFError, BrokenPipeError):
        pass
    finally:
        board.close()
        conn.close()


__all__ = ["EndpointWorker", "message_fields", "rebuild_message", "worker_main"]
