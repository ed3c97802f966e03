"""One MAVLink link to one vehicle (MAVSDK-style: one object per vehicle).

A :class:`VesselLink` owns its own pymavlink connection (MAVProxy-style strings:
``udpout:host:port``, ``udpin:host:port``, ``tcp:host:port``, serial ``device,baud``),
always speaks MAVLink 2 as ``gcs_sysid``/``gcs_compid`` (255/190), and is served by a
:class:`gcs.link_hub.LinkHub` (one thread for every link of the process; the default hub
unless one is given), which

- receives: every message from ``target_sysid`` goes, in this order, to the registered
  :class:`MessageWaiter` s (command ACKs, parameter values), the :class:`TelemetryCache`,
  then the listeners. Messages from other systems are counted and dropped. A UDP link
  reads its datagrams with ``recvfrom_into`` into its own buffer and feeds its own parser
  (:func:`gcs.link_rx.drain_udp`: a datagram that is one unsigned frame of a hot telemetry
  type from the target is checked, decoded into the same message and dispatched in one
  pass; commands that go out every tick are packed by its pre-built encoders:
  :meth:`VesselLink.send_fields`).
- sends HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID) at ``heartbeat_hz``. With
  ``udpout:`` the peer only learns our address from what we send: the first heartbeat
  goes out at once on :meth:`start`.

Security (see README "Security"):

- signing: with ``signing_key`` every frame we send is MAVLink 2 signed and every frame
  received must carry a valid signature with a newer timestamp (:mod:`gcs.signing`);
  unsigned, wrong-key and replayed frames are dropped and counted (``signing`` in
  :meth:`VesselLink.stats`). The timestamps are saved next to the key file.
- source address: a ``udpout:`` link takes datagrams only from the address it sends to
  (the socket is connected, and bound to loopback when the peer is on loopback); a
  ``udpin:`` link locks onto the first address that delivered a valid message from the
  target system and ignores (and counts) every other address from then on.
  ``udp_peer="host:port"`` allows only that address, ``"any"`` turns the lock off.
- telemetry: out-of-range values are dropped by the :class:`TelemetryCache` and counted.

Link health: seconds since the last message, packet loss from the peer's sequence numbers
(per source component, this link only), and reconnect detection: the first message, and
the first after more than ``reconnect_silence_s`` of silence, call the connect listeners
with ``reconnected=False`` / ``True`` (the transport re-requests telemetry rates there).
Listeners run on the hub's thread and must not block (no ACK waits in them): a slow
listener delays every link of the hub.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.frames import GeodeticOrigin
from asv_interface.mavlink_fast import FramePacker
from asv_interface.signing import SecureMAVLink, SigningState
from gcs.link_hub import ReceiveHub, default_hub
from gcs.link_io import MAVLinkMessage, MessageWaiter, UdpPeerLock, open_mavlink2
from gcs.link_rx import DRAIN_MAX, drain_udp
from gcs.telemetry import TelemetryCache

log = logging.getLogger(__name__)

UDP_BUFFER_BYTES = 65535

@dataclass(frozen=True)
class LinkStats:
    name: str
    connected: bool  # heard from the vehicle at least once
    messages_rx: int
    messages_lost: int
    loss_percent: float
    seconds_since_last: float  # inf until heard
    reconnects: int
    messages_tx: int
    other_systems_rx: int  # messages from sysids other than the target (dropped)
    foreign_address_rx: int = 0  # UDP datagrams from an address other than the peer (dropped)
    telemetry_rejected: int = 0  # messages with out-of-range fields (dropped)
    signed: bool = False
    rejected_unsigned: int = 0
    rejected_bad_signature: int = 0
    rejected_replayed: int = 0
    peer: str = ""  # the UDP address locked onto ("" until then / not UDP)


class VesselLink:
    """A MAVLink 2 link to one vehicle; see the module docstring."""

    def __init__(
        self,
        connection: str,
        *,
        target_sysid: int,
        target_compid: int = 1,
        gcs_sysid: int = 255,
        gcs_compid: int = 190,
        heartbeat_hz: float = 1.0,
        name: str = "",
        world_origin: GeodeticOrigin | None = None,
        reconnect_silence_s: float = 3.0,
        heartbeat_compid_filter: bool = True,
        start: bool = True,
        signing_key: bytes | None = None,
        signing_state: SigningState | None = None,
        link_id: int = 0,
        udp_peer: str = "",
        hub: ReceiveHub | None = None,
    ) -> None:
        if heartbeat_hz <= 0:
            raise ValueError("heartbeat_hz must be > 0")
        self.connection = connection
        self.name = name or f"sys{target_sysid}"
        self.target_sysid = int(target_sysid)
        self.target_compid = int(target_compid)
        self.gcs_sysid = int(gcs_sysid)
        self.gcs_compid = int(gcs_compid)
        self.heartbeat_hz = float(heartbeat_hz)
        self.reconnect_silence_s = float(reconnect_silence_s)
        self.telemetry = TelemetryCache(
            world_origin, autopilot_compid=self.target_compid if heartbeat_compid_filter else None
        )
        self._conn = open_mavlink2(connection, self.gcs_sysid, self.gcs_compid)
        self.signing_state = signing_state
        if signing_key is not None:
            self._conn.mav.enable_signing(signing_key, link_id=link_id, state=signing_state)
        self._udp = UdpPeerLock(self._conn, self.name, udp_peer)
        # the vehicle's time_boot_ms of the newest telemetry heard (gcs.vessel_channel; 0:
        # none yet): what this link's setpoints are stamped with (setpoint_time_boot_ms)
        self.vehicle_time_boot_ms = 0
        self._last_ts_save = time.monotonic()
        self._send_lock = threading.RLock()  # RLock: close() may run in a signal handler
        self._state_lock = threading.Lock()
        self._stop = threading.Event()
        self._closed = False
        # copy-on-write tuples: the receive path reads them without a lock or a copy
        self._waiters: tuple[MessageWaiter, ...] = ()
        self._listeners: tuple[Callable[[MAVLinkMessage], None], ...] = ()
        self._connect_listeners: tuple[Callable[[bool], None], ...] = ()
        self._heard = threading.Event()
        self._last_rx: float | None = None
        self._rx = 0
        self._lost = 0
        self._other_rx = 0
        self._tx = 0
        self._reconnects = 0
        self._last_seq: dict[int, int] = {}
        self._hub = hub
        self._hb_period_s = 1.0 / self.heartbeat_hz
        self._rxbuf = bytearray(UDP_BUFFER_BYTES)
        self._rxview = memoryview(self._rxbuf)
        self._udp_fast = self._udp.fast_path
        # udpout: the resolved peer, sent to directly (None: through pymavlink's write)
        self._udp_dest = self._udp.send_address if self._conn.mav.send_callback is None else None
        self._started = False
        if start:
            self.start()

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        self._started = True
        if self._hub is None:
            self._hub = default_hub()
        self._hub.add(self)

    @property
    def receiving(self) -> bool:
        """Whether the loop serving this link is running (started, not closed)."""
        hub = self._hub
        return self._started and not self._closed and hub is not None and hub.serving(self)

    def close(self) -> None:
        """Leave the hub and close the connection; idempotent."""
        with self._state_lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        for w in self.waiters_snapshot():
            w.interrupt()
        if self._started and self._hub is not None:
            self._hub.remove(self)
        self.save_signing_state()
        with self._send_lock, contextlib.suppress(Exception):
            self._conn.close()

    def save_signing_state(self) -> None:
        if self.signing_state is not None:
            with self._send_lock:
                self.signing_state.save(self._conn.mav)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> VesselLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- sending -----------------------------------------------------------------------------
    @property
    def mav(self) -> Any:
        """The MAVLink 2 codec: use its ``*_encode`` methods, then :meth:`send`."""
        return self._conn.mav

    def send(self, msg: MAVLinkMessage) -> bool:
        """Send one message (thread-safe). False if the link is closed or the write failed."""
        if self._closed:
            return False
        with self._send_lock:
            try:
                dest = self._udp_dest
                if dest is None:
                    self._conn.mav.send(msg)
                else:
                    mav = self._conn.mav
                    self._write_udp(mav, msg.pack(mav), dest)
            except (OSError, ValueError) as exc:
                log.debug("%s: send failed: %s", self.name, exc)
                return False
            self._tx += 1
        return True

    def send_fields(self, encoder: FramePacker, ordered_values: tuple[Any, ...],
                    build: Callable[[], MAVLinkMessage]) -> bool:
        """Send one message given as its field values in wire order: on an unsigned
        ``udpout:`` link packed by ``encoder`` (the bytes pymavlink would send, with this
        link's sequence number), else ``build()`` (the pymavlink message) through
        :meth:`send`; also when ``send`` has been wrapped on this link (the run's MAVLink
        recording, gcs/cli_runs.py, and tests record what it sends): it sees everything."""
        mav = self._conn.mav
        dest = self._udp_dest
        if dest is None or mav.signing.sign_outgoing or "send" in self.__dict__:
            return self.send(build())
        if self._closed:
            return False
        with self._send_lock:
            self._write_udp(mav, encoder.frame(mav.seq, mav.srcSystem, mav.srcComponent,
                                               ordered_values), dest)
            self._tx += 1
        return True

    def _write_udp(self, mav: Any, buf: bytes, dest: Any) -> None:
        """What ``mav.send`` + ``mavudp.write`` do with one packed frame, without the two
        calls (under ``_send_lock``): the datagram, then the codec's sequence and counters."""
        # as mavudp.write: a lost datagram; try/except, not contextlib.suppress (0.7 us of
        # a ~10 us frame: 240 frames a tick)
        try:  # noqa: SIM105
            self._conn.port.sendto(buf, dest)
        except OSError:
            pass
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)

    def setpoint_time_boot_ms(self) -> int:
        """The ``time_boot_ms`` a setpoint to this vehicle carries: the vehicle's own clock of
        the newest telemetry this ground station had when it sent it (0: none yet). ArduPilot
        and PX4 do not read the field; the bundled simulator does, to tell a ground station
        that streams on time but on a stale view (its receive side fell behind) from one that
        keeps up, and run no faster than real time while it is behind
        (``vehicle_sim.pacing``)."""
        return self.vehicle_time_boot_ms

    def send_heartbeat(self) -> bool:
        return self.send(self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE))

    # --- receiving ---------------------------------------------------------------------------
    def add_listener(self, callback: Callable[[MAVLinkMessage], None]) -> Callable[[], None]:
        """Call ``callback(msg)`` for each message from the vehicle; returns a remover."""
        with self._state_lock:
            self._listeners = (*self._listeners, callback)

        def remove() -> None:
            with self._state_lock:
                if callback in self._listeners:
                    ls = list(self._listeners)
                    ls.remove(callback)
                    self._listeners = tuple(ls)
        return remove

    def add_connect_listener(self, callback: Callable[[bool], None]) -> None:
        """``callback(reconnected)`` on first contact and after each silence > N s."""
        with self._state_lock:
            self._connect_listeners = (*self._connect_listeners, callback)

    @contextlib.contextmanager
    def waiter(self, predicate: Callable[[MAVLinkMessage], bool]) -> Iterator[MessageWaiter]:
        """Register a :class:`MessageWaiter` for the duration of a ``with`` block."""
        w = MessageWaiter(predicate)
        with self._state_lock:
            self._waiters = (*self._waiters, w)
        if self._closed:
            w.interrupt()
        try:
            yield w
        finally:
            with self._state_lock:
                self._waiters = tuple(x for x in self._waiters if x is not w)

    def waiters_snapshot(self) -> list[MessageWaiter]:
        return list(self._waiters)

    def wait_heard(self, timeout_s: float) -> bool:
        """Block until the first message from the vehicle (or timeout)."""
        return self._heard.wait(timeout_s)

    # --- health ------------------------------------------------------------------------------
    @property
    def heard(self) -> bool:
        return self._heard.is_set()

    def seconds_since_last_message(self, now: float | None = None) -> float:
        last = self._last_rx
        if last is None:
            return float("inf")
        return (time.monotonic() if now is None else now) - last

    def healthy(self, max_silence_s: float = 2.0) -> bool:
        return self.seconds_since_last_message() <= max_silence_s

    def loss_percent(self) -> float:
        rx, lost = self._rx, self._lost
        return 100.0 * lost / (rx + lost) if rx + lost > 0 else 0.0

    def stats(self) -> LinkStats:
        mav = self._conn.mav
        sc = mav.signing_counters() if isinstance(mav, SecureMAVLink) else {}
        return LinkStats(
            name=self.name, connected=self.heard, messages_rx=self._rx,
            messages_lost=self._lost, loss_percent=self.loss_percent(),
            seconds_since_last=self.seconds_since_last_message(), reconnects=self._reconnects,
            messages_tx=self._tx, other_systems_rx=self._other_rx,
            foreign_address_rx=self._udp.foreign_rx,
            telemetry_rejected=self.telemetry.rejected_total,
            signed=bool(getattr(mav, "signing_enabled", False)),
            rejected_unsigned=sc.get("rejected_unsigned", 0),
            rejected_bad_signature=sc.get("rejected_bad_signature", 0),
            rejected_replayed=sc.get("rejected_replayed", 0),
            peer=self._udp.peer_text,
        )

    # --- served by the hub (gcs.link_hub) -------------------------------------------------
    def hub_heartbeat_period_s(self) -> float:
        return self._hb_period_s

    def hub_heartbeat(self) -> None:
        """One heartbeat (the hub calls this at ``heartbeat_hz``; the first at once)."""
        if self._stop.is_set():
            return
        mav = self._conn.mav
        if isinstance(mav, SecureMAVLink) and mav.signing_enabled:
            with self._send_lock:
                mav.advance_timestamp()
            if self.signing_state is not None and time.monotonic() - self._last_ts_save > 2.0:
                self._last_ts_save = time.monotonic()
                self.save_signing_state()
        self.send_heartbeat()

    def hub_fileno(self) -> int:
        """The descriptor to select on (-1: none, the hub polls the link)."""
        port = getattr(self._conn, "port", None)
        try:
            return int(port.fileno()) if port is not None else -1
        except (OSError, AttributeError, ValueError, TypeError):
            return -1

    def hub_fd_may_change(self) -> bool:
        """A TCP or serial link may reopen its port (pymavlink's autoreconnect)."""
        return not self._udp_fast

    def hub_readable(self) -> None:
        """Drain what is buffered (at most DRAIN_MAX datagrams / messages) and dispatch it."""
        if self._stop.is_set():
            return
        if self._udp_fast:
            drain_udp(self)
            return
        for _ in range(DRAIN_MAX):
            try:
                msg = self._conn.recv_msg()
            except OSError as exc:
                log.debug("%s: receive error: %s", self.name, exc)
                return
            if msg is None:
                return
            self._dispatch_one(msg, time.monotonic())

    def _dispatch_one(self, msg: MAVLinkMessage, now: float) -> None:
        try:
            self._dispatch(msg, now)
        except Exception:
            log.exception("%s: dispatching %s failed", self.name, msg.get_type())

    def _dispatch(self, msg: MAVLinkMessage, now: float | None = None) -> None:
        if msg.get_msgId() < 0:  # BAD_DATA
            return
        if msg.get_srcSystem() != self.target_sysid:
            self._other_rx += 1
            return
        if not self._udp.locked:
            self._udp.lock_onto_last_sender()
        if now is None:
            now = time.monotonic()
        reconnected: bool | None = None
        if self._last_rx is None:
            reconnected = False
        elif now - self._last_rx > self.reconnect_silence_s:
            reconnected = True
            self._reconnects += 1
            self._last_seq.clear()  # the peer may have restarted its sequence
        self._last_rx = now
        self._count_seq(msg)
        self._rx += 1
        for w in self._waiters:  # first: an ACK must reach its waiter even if a reader is slow
            w.offer(msg)
        if not self.telemetry.update(msg, now):
            return  # out-of-range fields: counted by the cache, seen by nobody
        if reconnected is not None:
            self._heard.set()
            for cb in self._connect_listeners:
                try:
                    cb(reconnected)
                except Exception:
                    log.exception("%s: connect listener failed", self.name)
        for cb in self._listeners:
            try:
                cb(msg)
            except Exception:
                log.exception("%s: listener failed", self.name)

    def _count_seq(self, msg: MAVLinkMessage) -> None:
        comp = msg.get_srcComponent()
        seq = msg.get_seq()
        last = self._last_seq.get(comp)
        if last is not None:
            gap = (seq - (last + 1)) % 256
            if gap < 128:  # larger: duplicate/reordered packet, not 200+ losses
                self._lost += gap
        self._last_seq[comp] = seq


def send_packed(links: list[VesselLink], frames: list[bytes], seqs: list[int]) -> list[Any]:
    """:meth:`VesselLink.send_fields`' own path for frames packed ahead (gcs/command_batch.py):
    ``frames[k]`` with seq ``seqs[k]`` on ``links[k]`` if it packs its frames itself and is
    still at ``seqs[k]``. True sent, False closed, None not sent (go the per-frame way)."""
    out: list[bool | None] = []  # per link
    for link, frame, seq in zip(links, frames, seqs, strict=True):
        conn = link._conn
        mav, dest = conn.mav, link._udp_dest
        if dest is None or mav.signing.sign_outgoing or "send" in link.__dict__:
            out.append(None)
        elif link._closed:
            out.append(False)
        else:
            with link._send_lock:
                if mav.seq != seq:
                    out.append(None)
                    continue
                link._write_udp(mav, frame, dest)
                link._tx += 1
            out.append(True)
    return out
