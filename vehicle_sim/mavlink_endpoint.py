"""One UDP socket of the MAVLink simulator and the MAVLink system behind it.

An :class:`Endpoint` is a vessel's autopilot (or the object tracker) as its radio sees
the world: the socket, MAVLink encoder / decoder (signing), its telemetry streams and
their intervals, the ground stations it streams to, and counters. Telemetry streams go to
every peer that has sent the socket a HEARTBEAT in the last :data:`PEER_TIMEOUT_S`
(simulation) seconds, at most :data:`MAX_PEERS` of them (before any heartbeat: to the last
sender); replies (ACKs, parameter values, requested messages) go to whoever asked. A
packet from a new address never diverts another peer's stream. While the autopilot's
radio is down (a ``kill:`` fault, a reboot) nothing goes out.

What goes into messages is :mod:`vehicle_sim.mavlink_telemetry`; what comes in is routed
by :class:`vehicle_sim.mavlink_server.SimulatorServer`.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.frames import LocalNedFrame
from asv_interface.mavlink_fast import FrameDecoder
from asv_interface.mavlink_vocab import (  # from pymavlink, not retyped
    MAV_DATA_STREAM_ALL,
)
from asv_interface.signing import SecureMAVLink, SigningState
from vehicle_sim.autopilot import MAV_RESULT_ACCEPTED, MAV_RESULT_FAILED, RoverAutopilot

M = mavlink2
COMPONENT_ID = 1
MAX_DATAGRAMS_PER_PASS = 512

#: what a ground station sends every tick (one unsigned frame per datagram is decoded by
#: struct; anything else - signed, several frames, a bad CRC - by pymavlink, as before)
COMMAND_DECODER = FrameDecoder([
    mavlink2.MAVLink_manual_control_message, mavlink2.MAVLink_heartbeat_message,
    mavlink2.MAVLink_set_position_target_local_ned_message,
])
PEER_TIMEOUT_S = 10.0  # a GCS silent this long (sim time) stops getting telemetry
MAX_PEERS = 8
MAX_ERRORS_KEPT = 100

# MAV_DATA_STREAM ids -> message ids (REQUEST_DATA_STREAM, ArduPilot's stream groups)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    2: (M.MAVLINK_MSG_ID_SYS_STATUS,),  # EXTENDED_STATUS
    3: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),  # RC_CHANNELS
    6: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),  # POSITION
    10: (M.MAVLINK_MSG_ID_ATTITUDE,),  # EXTRA1
    11: (M.MAVLINK_MSG_ID_VFR_HUD,),  # EXTRA2
}

# default stream intervals (s; None = off): low rates, as a fresh ArduPilot link
VESSEL_DEFAULT_INTERVALS: dict[int, float | None] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 10.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 10.0,
}
TRACKER_DEFAULT_INTERVALS: dict[int, float | None] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.1,
}
VESSEL_REQUESTABLE = set(VESSEL_DEFAULT_INTERVALS) | {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
TRACKER_REQUESTABLE = set(TRACKER_DEFAULT_INTERVALS)

#: counters every endpoint has from the start (more appear as events happen, e.g. tx.<MSG>)
BASE_COUNTERS = (
    "rx", "rx_msgs", "rx_bad", "rx_wrong_target", "rx_unknown", "rx_ignored", "rx_errors",
    "rx_heartbeats", "commands", "commands_unsupported", "setpoints", "setpoints_accepted",
    "setpoints_ignored", "manual_controls", "manual_controls_ignored", "rc_overrides",
    "rc_overrides_ignored", "param_unknown", "tx", "tx_errors",
)

Address = tuple[str, int]
_TX_KEYS: dict[str, str] = {}  # message type -> its "tx.<TYPE>" counter name


@dataclass
class Stream:
    """One telemetry message's schedule (simulation seconds; None: off)."""

    default_interval_s: float | None
    interval_s: float | None
    next_due_s: float = 0.0
    requested: bool = False  # set by a ground station's request (counted as delivered)


def default_streams(intervals: dict[int, float | None]) -> dict[int, Stream]:
    """A fresh link's streams (message id -> :class:`Stream`) at the default intervals."""
    return {m: Stream(d, d) for m, d in intervals.items()}


@dataclass
class Endpoint:
    """One UDP socket and the MAVLink system behind it."""

    name: str
    sysid: int
    sock: socket.socket
    streams: dict[int, Stream]
    requestable: set[int]
    autopilot: RoverAutopilot | None = None
    index: int = -1
    compid: int = COMPONENT_ID
    peer: Address | None = None
    counters: dict[str, int] = field(default_factory=dict)
    ekf_frame: LocalNedFrame | None = None
    text_id: int = 0
    peers: dict[Address, float] = field(default_factory=dict)  # addr -> last HB
    replying_to: Address | None = None  # set while handling a request
    boot_count: int = 0  # the autopilot's boot_count this endpoint's state belongs to
    errors: list[str] = field(default_factory=list)  # shared with the server
    #: messages/s of the streams a ground station asked for (SET_MESSAGE_INTERVAL,
    #: REQUEST_DATA_STREAM) and how many of those went out (``telemetry_delivered``)
    requested_hz: float = 0.0
    telemetry_delivered: int = 0
    #: the earliest ``next_due_s`` of the running streams after the last scheduler pass
    #: (-inf: not known; reset whenever a schedule changes), so a tick with nothing due
    #: costs one comparison
    next_due_s: float = field(default=-math.inf, repr=False)

    def __post_init__(self) -> None:
        for key in BASE_COUNTERS:
            self.counters.setdefault(key, 0)
        self.encoder = SecureMAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.decoder = SecureMAVLink(None)
        self.decoder.robust_parsing = True

    # --- signing -----------------------------------------------------------------------------
    def set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Require (and sign with) ``key`` from now on; None turns signing off."""
        if key is None:
            self.decoder.disable_signing()
            self.encoder.signing = self.decoder.signing
            return
        self.decoder.enable_signing(key, link_id=self.index + 1 if self.index >= 0 else 0,
                                    state=SigningState(None))
        sig = self.decoder.signing
        sig.timestamp = max(int(sig.timestamp), int(initial_timestamp))
        self.encoder.signing = sig  # one timestamp for both directions, as ArduPilot

    @property
    def signed(self) -> bool:
        return self.decoder.signing_enabled

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def error(self, text: str) -> None:
        """Keep an unexpected failure for the server's ``errors`` (bounded)."""
        if len(self.errors) < MAX_ERRORS_KEPT:
            self.errors.append(text)

    def radio_up(self, now_s: float) -> bool:
        return self.autopilot is None or self.autopilot.radio_up(now_s)

    # --- receive -----------------------------------------------------------------------------
    def datagrams(self) -> Iterator[tuple[bytes, Address]]:
        """What the socket holds now (at most :data:`MAX_DATAGRAMS_PER_PASS`), never blocking."""
        for _ in range(MAX_DATAGRAMS_PER_PASS):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.count("rx_socket_errors")
                return
            self.count("rx")
            yield data, addr

    def parse(self, data: bytes) -> list[Any]:
        """The messages of one datagram ([] and counted if it holds none)."""
        d = self.decoder
        d.buf = bytearray()  # one datagram = whole messages; never glue datagrams together
        d.buf_index = 0
        d.expected_length = M.HEADER_LEN_V1 + 2
        d.have_prefix_error = False
        fast = COMMAND_DECODER.decode(d, data)
        if fast is not None:
            return [fast]
        try:
            msgs = d.parse_buffer(data) or []
        except Exception:
            self.count("rx_bad")
            return []
        if not msgs:
            self.count("rx_bad")  # an incomplete or empty datagram
        return list(msgs)

    def addressed(self, target_system: int, target_component: int = 0) -> bool:
        """Whether a message's target is this system (0: broadcast); counted if not."""
        if (target_system != 0 and target_system != self.sysid) or (
            target_component != 0 and target_component != self.compid
        ):
            self.count("rx_wrong_target")
            return False
        return True

    def note_peer(self, now_s: float) -> None:
        """The sender of the HEARTBEAT being handled gets telemetry (up to MAX_PEERS)."""
        addr = self.replying_to
        if addr is None:
            return
        for a, t in list(self.peers.items()):
            if now_s - t > PEER_TIMEOUT_S:
                del self.peers[a]
        if addr in self.peers or len(self.peers) < MAX_PEERS:
            self.peers[addr] = now_s
        else:
            self.count("peers_refused")

    # --- send --------------------------------------------------------------------------------
    def destinations(self, now_s: float) -> list[Address]:
        if self.replying_to is not None:
            return [self.replying_to]
        peers = [a for a, t in self.peers.items() if now_s - t <= PEER_TIMEOUT_S]
        if peers:
            return peers
        return [self.peer] if self.peer is not None else []

    def send(self, msg: Any, now_s: float) -> None:
        if not self.radio_up(now_s):
            self.count("tx_radio_down")
            return
        dests = self.destinations(now_s)
        if not dests:
            self.count("tx_no_peer")
            return
        self._send_to(msg, dests)

    def _send_to(self, msg: Any, dests: list[Address]) -> bool:
        """Pack ``msg`` (next sequence number) and send it to ``dests`` (not empty); whether
        it went out."""
        try:
            buf = msg.pack(self.encoder)
        except Exception as exc:
            self.count("tx_pack_errors")
            self.error(f"pack {msg.get_type()}: {exc}")
            return False
        self.encoder.seq = (self.encoder.seq + 1) % 256
        sent = False
        sock = self.sock
        for addr in dests:
            try:
                sock.sendto(buf, addr)
                sent = True
            except OSError:
                self.count("tx_errors")
        if not sent:
            return False
        c = self.counters
        c["tx"] += 1
        key = _TX_KEYS.get(msg._type)
        if key is None:
            key = _TX_KEYS.setdefault(msg._type, "tx." + msg._type)
        c[key] = c.get(key, 0) + 1
        return True

    def send_text(self, severity: int, text: str, now_s: float) -> None:
        raw = text.encode("ascii", "replace")
        if len(raw) <= 50:
            self.send(self.encoder.statustext_encode(severity, raw, 0, 0), now_s)
            return
        self.text_id = self.text_id % 65535 + 1  # MAVLink 2 chunked STATUSTEXT
        chunks = [raw[k:k + 50] for k in range(0, len(raw), 50)]
        for seq, chunk in enumerate(chunks):
            self.send(self.encoder.statustext_encode(severity, chunk, self.text_id, seq), now_s)

    def flush_texts(self, now_s: float) -> None:
        """The autopilot's pending STATUSTEXTs, sent (or dropped if nobody could hear)."""
        ap = self.autopilot
        if ap is None or not ap.has_status_texts:
            return  # (every step: nothing said, nothing to pop)
        texts = ap.pop_status_texts()
        if not ap.radio_up(now_s):
            return  # said while nobody could hear it
        for severity, text in texts:
            self.send_text(severity, text, now_s)

    # --- streams -----------------------------------------------------------------------------
    def send_due_telemetry(self, now_s: float,
                           message: Callable[[Endpoint, int, float], Any | None]) -> None:
        """Every stream due at ``now_s``: ``message(self, id, now)`` sent (None: not available
        yet, e.g. no GPS fix: retried on the next tick)."""
        if self.peer is None and not self.peers:
            return
        if now_s + 1e-9 < self.next_due_s:
            return  # no stream due (the loop below would skip every one)
        if not self.radio_up(now_s):
            return
        dests: list[Address] | None = None
        earliest = math.inf
        late = now_s + 1e-9
        for mid, st in self.streams.items():
            interval = st.interval_s
            if interval is None:
                continue
            due = st.next_due_s
            if late < due:
                if due < earliest:  # (min(): the same, without the call)
                    earliest = due
                continue
            msg = message(self, mid, now_s)
            if msg is None:
                self.count("tx_unavailable")
                earliest = -math.inf  # retried on the next tick
                continue
            if dests is None:
                dests = self.destinations(now_s)  # the same for every stream of this tick
            if dests:
                if self._send_to(msg, dests) and st.requested:
                    self.telemetry_delivered += 1
            else:
                self.count("tx_no_peer")
            due += interval
            if due <= now_s:
                due = now_s + interval
            st.next_due_s = due
            if due < earliest:
                earliest = due
        self.next_due_s = earliest

    def set_interval(self, mid: int, interval_us: float, now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: < 0 off, 0 the default, else that many us."""
        st = self.streams.get(mid)
        if st is None:  # not a stream here (e.g. AUTOPILOT_VERSION, or unknown)
            return MAV_RESULT_FAILED
        if not math.isfinite(interval_us):
            return MAV_RESULT_FAILED
        if interval_us < 0:
            st.interval_s = None
        elif interval_us == 0:
            st.interval_s = st.default_interval_s
        else:
            st.interval_s = interval_us * 1e-6
        st.next_due_s = now_s
        st.requested = st.interval_s is not None
        self._update_requested_hz()
        return MAV_RESULT_ACCEPTED

    def _update_requested_hz(self) -> None:
        self.next_due_s = -math.inf  # a schedule changed (every caller changes one)
        self.requested_hz = sum(1.0 / st.interval_s for st in self.streams.values()
                                if st.requested and st.interval_s)

    def request_data_stream(self, msg: Any, now_s: float) -> None:
        """REQUEST_DATA_STREAM (the old way): a group of streams at a rate, or off."""
        self.count("data_stream_requests")
        sid = int(msg.req_stream_id)
        rate = float(msg.req_message_rate)
        ids: tuple[int, ...]
        if sid == MAV_DATA_STREAM_ALL:
            ids = tuple(m for g in DATA_STREAM_GROUPS.values() for m in g)
        else:
            ids = DATA_STREAM_GROUPS.get(sid, ())
        for mid in ids:
            st = self.streams.get(mid)
            if st is None:
                continue
            st.interval_s = None if (msg.start_stop == 0 or rate <= 0) else 1.0 / rate
            st.next_due_s = now_s
            st.requested = st.interval_s is not None
        self._update_requested_hz()

    def reset_after_reboot(self, now_s: float) -> None:
        """The autopilot rebooted: what a fresh ArduPilot link starts with. Sequence
        numbers from 0, default stream rates (unrequested messages off), a new EKF origin
        (sent again once the new GPS fix sets it); the peers stay (the radio link's far end
        has not moved) and the signing key stays (ArduPilot stores it)."""
        ap = self.autopilot
        assert ap is not None
        self.boot_count = ap.boot_count
        self.encoder.seq = 0
        self.ekf_frame = None
        self.text_id = 0
        back = ap.radio_down_until_s
        due = now_s if back is None or not math.isfinite(back) else back
        for st in self.streams.values():
            st.interval_s = st.default_interval_s
            st.next_due_s = due
            st.requested = False
        self._update_requested_hz()
        self.count("reboots")


__all__ = ["Endpoint", "Stream", "default_streams"]
