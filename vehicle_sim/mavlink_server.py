"""MAVLink 2 over UDP for the simulated fleet: one ArduPilot-Rover-like system per boat.

:class:`SimulatorServer` owns one :class:`~vehicle_sim.world.World` and one
:class:`~vehicle_sim.autopilot.RoverAutopilot` per vessel. Every vessel is its own MAVLink
system (sysid from the config, component 1) on its own UDP socket, bound at
``host:base_port + i`` (``base_port`` 0: ephemeral ports, see :meth:`SimulatorServer.ports`);
the object tracker is system ``cfg.object.tracker_sysid`` (component 1, HEARTBEAT type
MAV_TYPE_GENERIC, autopilot MAV_AUTOPILOT_INVALID) on ``base_port + n``. Telemetry streams
go to every peer that has sent the socket a HEARTBEAT in the last
:data:`PEER_TIMEOUT_S` (simulation) seconds, at most :data:`MAX_PEERS` of them (before any
heartbeat: to the last sender); replies (ACKs, parameter values, requested messages) go to
whoever asked. A packet from a new address never diverts another peer's stream.

Signing, as ArduPilot does it: a vessel (or the tracker) whose config names a signing key
file signs everything it sends and ignores every frame not signed with that key (except
RADIO_STATUS / RADIO); SETUP_SIGNING installs a key at run time (refused while armed; an
all-zero key and timestamp turn signing off). Once a key is set, SETUP_SIGNING itself must
be signed with it. PARAM_SET values outside ArduPilot's documented range
(:mod:`vehicle_sim.param_limits`) are refused.

One thread does everything: it waits on the sockets (selectors) until the next step's
wall deadline, handles what arrived, then steps the world at ``cfg.mission.dt_s`` of sim
time per step, paced to wall time / ``speedup``. Telemetry is scheduled in simulation time
on a 50 Hz tick (like ArduPilot's 50 Hz GCS loop: 20 Hz requested -> 40/60 ms gaps); all
timestamps in messages are simulation time since start. If the host cannot keep up, sim
time slips behind wall time instead of being skipped, and it never bursts more than
``MAX_LAG_SIM_S`` of sim time to catch up (services the sockets every ``MAX_CATCHUP_SIM_S``).

Anything odd (bad bytes, unknown messages, wrong target, unsupported frames/masks) is
ignored and counted in :attr:`SimulatorServer.counters`; handling never raises.
See docs/simulator.md for the full message list and differences from a real boat.
"""

from __future__ import annotations

import math
import selectors
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.config import MissionConfig
from gcs.frames import (
    GeodeticOrigin,
    LocalNedFrame,
    degrees_to_e7,
    heading_cdeg_from_theta_enu,
    ned_from_enu,
    yaw_ned_from_theta_enu,
)
from gcs.signing import SecureMAVLink, SigningState, key_id, read_key_file
from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    MODE_GUIDED,
    MODE_HOLD,
    MODE_MANUAL,
    RoverAutopilot,
)
from vehicle_sim.faults import FaultSpec
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.param_limits import param_value_problem
from vehicle_sim.vehicle_commands import (
    AUTOPILOT_COMMANDS,
    CMD_GET_HOME_POSITION,
    CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    CMD_REQUEST_MESSAGE,
    CMD_SET_MESSAGE_INTERVAL,
    autopilot_command,
    setpoint_local_ned,
)
from vehicle_sim.vehicle_commands import as_int as _as_int

M = mavlink2
COMPONENT_ID = 1
TELEMETRY_TICK_S = 0.02  # 50 Hz stream scheduler (sim time)
MAX_CATCHUP_SIM_S = 0.05  # sim time stepped per loop pass before I/O is serviced again
# Behind wall time x speedup by more than this much sim time, the simulation slips (drops the
# deficit) instead of bursting to catch up: a burst would run the boats on seconds of sim time
# while the ground station had only a few milliseconds to answer, which no real boat does.
MAX_LAG_SIM_S = 0.1
MAX_DATAGRAMS_PER_PASS = 512
PEER_TIMEOUT_S = 10.0  # a GCS silent this long (sim time) stops getting telemetry
MAX_PEERS = 8

MAV_TYPE_SURFACE_BOAT = 11
MAV_TYPE_GENERIC = 0
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_PARAM_TYPE_REAL32 = 9
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_ACTIVE = 4

# MAV_DATA_STREAM ids -> message ids (REQUEST_DATA_STREAM, ArduPilot's stream groups)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    2: (M.MAVLINK_MSG_ID_SYS_STATUS,),  # EXTENDED_STATUS
    3: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),  # RC_CHANNELS
    6: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),  # POSITION
    10: (M.MAVLINK_MSG_ID_ATTITUDE,),  # EXTRA1
    11: (M.MAVLINK_MSG_ID_VFR_HUD,),  # EXTRA2
}
DATA_STREAM_ALL = 0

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

FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official
CAPABILITIES = (
    1  # MISSION_FLOAT
    | 2  # PARAM_FLOAT
    | 8  # COMMAND_INT
    | 128  # SET_POSITION_TARGET_LOCAL_NED
    | 256  # SET_POSITION_TARGET_GLOBAL_INT
    | 8192  # MAVLINK2
)


#: counters every endpoint has from the start (more appear as events happen, e.g. tx.<MSG>)
BASE_COUNTERS = (
    "rx", "rx_msgs", "rx_bad", "rx_wrong_target", "rx_unknown", "rx_ignored", "rx_errors",
    "rx_heartbeats", "commands", "commands_unsupported", "setpoints", "setpoints_accepted",
    "setpoints_ignored", "manual_controls", "manual_controls_ignored", "rc_overrides",
    "rc_overrides_ignored", "param_unknown", "tx", "tx_errors",
)


def steps_due(now_s: float, next_wall_s: float, period_s: float, max_steps: int,
              speedup: float) -> tuple[int, float]:
    """World steps to run now and the next step's wall deadline (monotonic seconds).

    A step is due every ``period_s`` of wall time (``dt_s / speedup``); at most ``max_steps``
    run before the sockets are serviced again; behind by more than ``MAX_LAG_SIM_S`` of sim
    time, the deficit is dropped (sim time slips) instead of being run in a burst.

    >>> n, nxt = steps_due(10.0, 9.995, 0.001, 5, 10.0)  # 0.05 s sim behind at 10x: catch up
    >>> n, round(nxt, 6)
    (5, 10.0)
    >>> n, nxt = steps_due(10.0, 9.5, 0.001, 5, 10.0)  # 5 s sim behind: slip, no burst
    >>> n, round(nxt, 6)
    (1, 10.001)
    """
    if now_s - next_wall_s > MAX_LAG_SIM_S / speedup:
        next_wall_s = now_s
    steps = 0
    while next_wall_s <= now_s and steps < max_steps:
        next_wall_s += period_s
        steps += 1
    return steps, next_wall_s


def _clamp_int(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return 0
    return int(max(lo, min(hi, round(v))))


@dataclass
class _Stream:
    default_interval_s: float | None
    interval_s: float | None
    next_due_s: float = 0.0


@dataclass
class _Endpoint:
    """One UDP socket and the MAVLink system behind it."""

    name: str
    sysid: int
    sock: socket.socket
    streams: dict[int, _Stream]
    requestable: set[int]
    autopilot: RoverAutopilot | None = None
    index: int = -1
    compid: int = COMPONENT_ID
    peer: tuple[str, int] | None = None
    counters: dict[str, int] = field(default_factory=dict)
    ekf_frame: LocalNedFrame | None = None
    text_id: int = 0
    peers: dict[tuple[str, int], float] = field(default_factory=dict)  # addr -> last HB
    replying_to: tuple[str, int] | None = None  # set while handling a request
    boot_count: int = 0  # the autopilot's boot_count this endpoint's state belongs to

    def __post_init__(self) -> None:
        for key in BASE_COUNTERS:
            self.counters.setdefault(key, 0)
        self.encoder = SecureMAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.decoder = SecureMAVLink(None)
        self.decoder.robust_parsing = True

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


class SimulatorServer:
    """The simulated fleet over MAVLink/UDP (see the module docstring)."""

    def __init__(
        self,
        cfg: MissionConfig,
        *,
        speedup: float = 1.0,
        base_port: int | None = None,
        host: str | None = None,
        startup_delay_s: float | None = None,
        faults: Sequence[str | FaultSpec] = (),
        reboot_silence_s: float | None = None,
    ) -> None:
        """``faults`` (``KIND:VESSEL@TRIGGER``, :mod:`vehicle_sim.faults`) come on top of
        ``[sim] faults``; ``reboot_silence_s`` overrides ``[sim] reboot_silence_s``."""
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speedup: must be > 0 (got {speedup})")
        self.cfg = cfg
        self.speedup = float(speedup)
        self.host = cfg.sim.host if host is None else host
        self.base_port = cfg.sim.base_port if base_port is None else int(base_port)
        self.startup_delay_s = (
            cfg.sim.startup_delay_s if startup_delay_s is None else float(startup_delay_s)
        )
        self.dt_s = cfg.mission.dt_s
        self.origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        self.fleet = SimulatedFleet(cfg, startup_delay_s=self.startup_delay_s, faults=faults,
                                    reboot_silence_s=reboot_silence_s)
        self.world = self.fleet.world
        self.autopilots = self.fleet.autopilots
        self.faults = self.fleet.faults
        #: hold this while touching ``world`` / ``autopilots`` from another thread
        self.lock = threading.RLock()
        self._endpoints: list[_Endpoint] = []
        self._tracker: _Endpoint | None = None
        self._selector: selectors.BaseSelector | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._started = False
        self._stopped = False
        self._steps = 0
        self._tel_every = max(1, int(round(TELEMETRY_TICK_S / self.dt_s)))
        self.errors: list[str] = []  # unexpected exceptions caught in the loop (should stay empty)

    # --- lifecycle -----------------------------------------------------------------------------
    def start(self) -> SimulatorServer:
        """Bind every socket and start the simulation thread (raises OSError if a port is taken)."""
        if self._started:
            return self
        n = len(self.cfg.vessels)
        socks: list[socket.socket] = []
        try:
            for k in range(n + 1):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.setblocking(False)
                s.bind((self.host, 0 if self.base_port == 0 else self.base_port + k))
        except OSError:
            for s in socks:
                s.close()
            raise
        for i, v in enumerate(self.cfg.vessels):
            ep = _Endpoint(
                name=v.name,
                sysid=v.sysid,
                sock=socks[i],
                streams={m: _Stream(d, d) for m, d in VESSEL_DEFAULT_INTERVALS.items()},
                requestable=VESSEL_REQUESTABLE,
                autopilot=self.autopilots[i],
                index=i,
            )
            if v.signing_key_file:
                ep.set_signing_key(read_key_file(v.signing_key_file))
            self._endpoints.append(ep)
        self._tracker = _Endpoint(
            name="tracker",
            sysid=self.cfg.object.tracker_sysid,
            sock=socks[n],
            streams={m: _Stream(d, d) for m, d in TRACKER_DEFAULT_INTERVALS.items()},
            requestable=TRACKER_REQUESTABLE,
        )
        if self.cfg.object.tracker_signing_key_file:
            self._tracker.set_signing_key(read_key_file(self.cfg.object.tracker_signing_key_file))
        self._selector = selectors.DefaultSelector()
        for ep in self._all_endpoints():
            self._selector.register(ep.sock, selectors.EVENT_READ, ep)
        self._started = True
        self._thread = threading.Thread(target=self._run, name="vehicle-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the sockets (idempotent)."""
        if self._stopped or not self._started:
            self._stopped = True
            return
        self._stopped = True
        self._stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        if self._selector is not None:
            self._selector.close()
        for ep in self._all_endpoints():
            ep.sock.close()

    def __enter__(self) -> SimulatorServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def ports(self) -> dict[str, int]:
        """{vessel name: port, ..., "tracker": port} (after :meth:`start`)."""
        out = {ep.name: int(ep.sock.getsockname()[1]) for ep in self._endpoints}
        if self._tracker is not None:
            out["tracker"] = int(self._tracker.sock.getsockname()[1])
        return out

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """A snapshot: {vessel name | "tracker": {counter: value}}. ``tx.<MSG>`` counts what
        was sent per message type; ``tx`` all of it."""
        with self.lock:
            out = {}
            for ep in self._all_endpoints():
                c = dict(ep.counters)
                c.update({f"sig_{k}": v for k, v in ep.decoder.signing_counters().items()})
                out[ep.name] = c
            return out

    @property
    def sim_time_s(self) -> float:
        return float(self.world.time_s)

    def call(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` in step with the simulation (under :attr:`lock`)."""
        with self.lock:
            return fn()

    def status_line(self) -> str:
        with self.lock:
            parts = []
            for ep in self._endpoints:
                ap = ep.autopilot
                assert ap is not None
                p = self.world.vessel_pose(ep.index)
                parts.append(
                    f"{ep.name} {ap.mode_name}{' ARMED' if ap.armed else ''}"
                    f"{' LATCHED' if self.world.is_latched(ep.index) else ''}"
                    f" ({p[0]:.1f},{p[1]:.1f})"
                )
            o = self.world.object_pose
            return (
                f"t={self.world.time_s:.1f}s object ({o[0]:.2f},{o[1]:.2f},"
                f"{math.degrees(o[2]):.0f}deg) | " + " | ".join(parts)
            )

    def _all_endpoints(self) -> list[_Endpoint]:
        return self._endpoints + ([self._tracker] if self._tracker is not None else [])

    # --- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        assert self._selector is not None
        period = self.dt_s / self.speedup
        self._max_steps_per_pass = max(1, round(MAX_CATCHUP_SIM_S / self.dt_s))
        next_wall = time.monotonic()
        while not self._stop_event.is_set():
            timeout = min(max(0.0, next_wall - time.monotonic()), 0.05)
            try:
                events = self._selector.select(timeout)
            except (OSError, ValueError):
                if self._stop_event.is_set():
                    return
                raise
            with self.lock:
                for key, _mask in events:
                    self._drain(key.data)
                steps, next_wall = steps_due(time.monotonic(), next_wall, period,
                                             self._max_steps_per_pass, self.speedup)
                for _ in range(steps):
                    self._guarded(self._step)

    def _guarded(self, fn: Callable[[], None]) -> None:
        try:
            fn()
        except Exception as exc:  # never let one bad step kill the fleet
            msg = f"{type(exc).__name__}: {exc}"
            if len(self.errors) < 100:
                self.errors.append(msg)
            print(f"vehicle_sim: internal error: {msg}", file=sys.stderr)

    def _step(self) -> None:
        self.fleet.step()
        self._steps += 1
        now = self.world.time_s
        for ep in self._endpoints:
            if ep.autopilot is not None and ep.autopilot.boot_count != ep.boot_count:
                self._rebooted(ep)
            self._flush_texts(ep)
        if self._steps % self._tel_every == 0:
            for ep in self._all_endpoints():
                self._telemetry(ep, now)

    def _rebooted(self, ep: _Endpoint) -> None:
        """The endpoint's autopilot rebooted: what a fresh ArduPilot link starts with.
        Sequence numbers from 0, default stream rates (unrequested messages off), a new
        EKF origin (sent again once the new GPS fix sets it); the peers stay (the radio
        link's far end has not moved) and the signing key stays (ArduPilot stores it)."""
        ap = ep.autopilot
        assert ap is not None
        ep.boot_count = ap.boot_count
        ep.encoder.seq = 0
        ep.ekf_frame = None
        ep.text_id = 0
        back = ap.radio_down_until_s
        due = self.world.time_s if back is None or not math.isfinite(back) else back
        for st in ep.streams.values():
            st.interval_s = st.default_interval_s
            st.next_due_s = due
        ep.count("reboots")

    # --- receive -------------------------------------------------------------------------------
    def _drain(self, ep: _Endpoint) -> None:
        for _ in range(MAX_DATAGRAMS_PER_PASS):
            try:
                data, addr = ep.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                ep.count("rx_socket_errors")
                return
            ep.count("rx")
            self._handle_datagram(ep, data, addr)

    def _handle_datagram(self, ep: _Endpoint, data: bytes, addr: tuple[str, int]) -> None:
        if ep.autopilot is not None and not ep.autopilot.radio_up(self.world.time_s):
            ep.count("rx_radio_down")  # a dead or rebooting radio hears nothing
            return
        d = ep.decoder
        d.buf = bytearray()  # one datagram = whole messages; never glue datagrams together
        d.buf_index = 0
        d.expected_length = M.HEADER_LEN_V1 + 2
        d.have_prefix_error = False
        try:
            msgs = d.parse_buffer(data) or []
        except Exception:
            ep.count("rx_bad")
            return
        if not msgs:
            ep.count("rx_bad")  # an incomplete or empty datagram
            return
        for msg in msgs:
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                ep.count("rx_bad")
                continue
            ep.count("rx_msgs")
            ep.peer = addr
            ep.replying_to = addr
            try:
                self._dispatch(ep, msg, mtype)
            except Exception as exc:
                ep.count("rx_errors")
                if len(self.errors) < 100:
                    self.errors.append(f"{mtype}: {type(exc).__name__}: {exc}")
            finally:
                ep.replying_to = None

    def _addressed(self, ep: _Endpoint, target_system: int, target_component: int = 0) -> bool:
        if (target_system != 0 and target_system != ep.sysid) or (
            target_component != 0 and target_component != ep.compid
        ):
            ep.count("rx_wrong_target")
            return False
        return True

    def _dispatch(self, ep: _Endpoint, msg: Any, mtype: str) -> None:
        now = self.world.time_s
        src = int(msg.get_srcSystem())
        ap = ep.autopilot
        if mtype.startswith("UNKNOWN"):
            ep.count("rx_unknown")
            return
        if mtype == "HEARTBEAT":
            ep.count("rx_heartbeats")
            self._note_peer(ep, now)
            if ap is not None:
                ap.gcs_heartbeat(src, now)
            return
        if mtype == "SETUP_SIGNING":
            if self._addressed(ep, msg.target_system, msg.target_component):
                self._setup_signing(ep, msg)
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._addressed(ep, msg.target_system, msg.target_component):
                return
            ep.count("commands")
            self._command(ep, msg, src, now)
            return
        if mtype in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            if ap is None:
                ep.count("rx_ignored")
                return
            if not self._addressed(ep, msg.target_system, msg.target_component):
                return
            self._param(ep, ap, msg, mtype)
            return
        if mtype == "REQUEST_DATA_STREAM":
            if self._addressed(ep, msg.target_system, msg.target_component):
                self._request_data_stream(ep, msg, now)
            return
        if ap is None:
            ep.count("rx_ignored")
            return
        if mtype == "SET_MODE":
            if not self._addressed(ep, msg.target_system):
                return
            if msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, _ = ap.command_set_mode(int(msg.custom_mode), now)
            else:
                result = MAV_RESULT_FAILED
            # ArduPilot acks SET_MODE with a COMMAND_ACK whose command is the message id (11)
            self._send(ep, ep.encoder.command_ack_encode(
                M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, src, msg.get_srcComponent()))
            self._flush_texts(ep)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if not self._addressed(ep, msg.target_system, msg.target_component):
                return
            ep.count("setpoints")
            if self._setpoint(ep, ap, msg, now):
                ep.count("setpoints_accepted")
            else:
                ep.count("setpoints_ignored")
        elif mtype == "MANUAL_CONTROL":
            if int(msg.target) != ep.sysid:  # Rover: only control aimed at us (0 is not ours)
                ep.count("rx_wrong_target")
                return
            ep.count("manual_controls")
            if not ap.manual_control(int(msg.z), int(msg.y), src, now):
                ep.count("manual_controls_ignored")
        elif mtype == "RC_CHANNELS_OVERRIDE":
            if not self._addressed(ep, msg.target_system, msg.target_component):
                return
            ep.count("rc_overrides")
            if not ap.rc_override(int(msg.chan1_raw), int(msg.chan3_raw), src, now):
                ep.count("rc_overrides_ignored")
        else:
            ep.count("rx_ignored")

    def _note_peer(self, ep: _Endpoint, now: float) -> None:
        addr = ep.replying_to
        if addr is None:
            return
        for a, t in list(ep.peers.items()):
            if now - t > PEER_TIMEOUT_S:
                del ep.peers[a]
        if addr in ep.peers or len(ep.peers) < MAX_PEERS:
            ep.peers[addr] = now
        else:
            ep.count("peers_refused")

    def _setup_signing(self, ep: _Endpoint, msg: Any) -> None:
        ap = ep.autopilot
        ep.count("signing_setups")
        if ap is not None and ap.armed:
            ep.count("signing_setups_refused")
            self._send_text(ep, 3, "ERROR: Won't setup signing when armed")
            return
        key = bytes(bytearray(msg.secret_key))
        if key == bytes(32) and int(msg.initial_timestamp) == 0:
            ep.set_signing_key(None)
            self._send_text(ep, 6, "Signing disabled")
            return
        ep.set_signing_key(key, int(msg.initial_timestamp))
        self._send_text(ep, 6, f"Signing key set (id {key_id(key)})")

    # --- commands ------------------------------------------------------------------------------
    def _command(self, ep: _Endpoint, msg: Any, src: int, now: float) -> None:
        cmd = int(msg.command)
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        ap = ep.autopilot
        result = MAV_RESULT_UNSUPPORTED
        after: Callable[[], None] | None = None
        if cmd == CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(ep, _as_int(p[0]), p[1], now)
        elif cmd == CMD_REQUEST_MESSAGE:
            mid = _as_int(p[0])
            if mid in ep.requestable:
                result = MAV_RESULT_ACCEPTED

                def after() -> None:
                    self._send_by_id(ep, mid, now)
            else:
                result = MAV_RESULT_FAILED
        elif ap is None:
            result = MAV_RESULT_UNSUPPORTED
        elif cmd in AUTOPILOT_COMMANDS:
            handled = autopilot_command(ap, cmd, p, now)
            result = MAV_RESULT_UNSUPPORTED if handled is None else handled
        elif cmd == CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            result = ap.command_reboot(p[0], now)
            if result == MAV_RESULT_ACCEPTED:  # ACK first, then the reboot (as ArduPilot)

                def after() -> None:
                    ap.reboot(now, silence_s=self.faults.reboot_silence_s)
                    self._rebooted(ep)
        elif cmd == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = MAV_RESULT_ACCEPTED

            def after() -> None:
                self._send_by_id(ep, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now)
        elif cmd == CMD_GET_HOME_POSITION:
            result = MAV_RESULT_ACCEPTED

            def after() -> None:
                self._send_by_id(ep, M.MAVLINK_MSG_ID_HOME_POSITION, now)
        if result == MAV_RESULT_UNSUPPORTED:
            ep.count("commands_unsupported")
        self._send(ep, ep.encoder.command_ack_encode(
            cmd, result, 0, 0, src, msg.get_srcComponent()))
        if after is not None:
            after()
        self._flush_texts(ep)

    def _set_interval(self, ep: _Endpoint, mid: int, interval_us: float, now: float) -> int:
        st = ep.streams.get(mid)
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
        st.next_due_s = now
        return MAV_RESULT_ACCEPTED

    def _request_data_stream(self, ep: _Endpoint, msg: Any, now: float) -> None:
        ep.count("data_stream_requests")
        sid = int(msg.req_stream_id)
        rate = float(msg.req_message_rate)
        ids: tuple[int, ...]
        if sid == DATA_STREAM_ALL:
            ids = tuple(m for g in DATA_STREAM_GROUPS.values() for m in g)
        else:
            ids = DATA_STREAM_GROUPS.get(sid, ())
        for mid in ids:
            st = ep.streams.get(mid)
            if st is None:
                continue
            st.interval_s = None if (msg.start_stop == 0 or rate <= 0) else 1.0 / rate
            st.next_due_s = now

    # --- parameters ----------------------------------------------------------------------------
    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes | bytearray):
            raw = raw.decode("ascii", "replace")
        return str(raw).split("\x00", 1)[0]

    def _send_param(self, ep: _Endpoint, ap: RoverAutopilot, name: str) -> None:
        value = float(ap.params[name])
        self._send(ep, ep.encoder.param_value_encode(
            name.encode("ascii"), value, MAV_PARAM_TYPE_REAL32,
            len(ap.params), ap.params.index_of(name)))

    def _param(self, ep: _Endpoint, ap: RoverAutopilot, msg: Any, mtype: str) -> None:
        if mtype == "PARAM_REQUEST_LIST":
            ep.count("param_lists")
            for name in ap.params.names():
                self._send_param(ep, ap, name)
            return
        if mtype == "PARAM_REQUEST_READ":
            ep.count("param_reads")
            idx = int(msg.param_index)
            name = ap.params.name_at(idx) if idx >= 0 else self._param_name(msg.param_id)
            if name is None or name not in ap.params:
                ep.count("param_unknown")
                return
            self._send_param(ep, ap, name)
            return
        ep.count("param_sets")
        name = self._param_name(msg.param_id)
        if name not in ap.params:
            ep.count("param_unknown")
            return
        problem = param_value_problem(name, msg.param_value)
        if problem:
            ep.count("param_rejected")
            self._send_text(ep, 4, f"Param rejected: {problem}"[:50])
            self._send_param(ep, ap, name)  # the unchanged value
            return
        if not ap.params.set(name, float(msg.param_value)):
            ep.count("param_unknown")
            return
        self._send_param(ep, ap, name)

    # --- GUIDED setpoints ----------------------------------------------------------------------
    def _setpoint(self, ep: _Endpoint, ap: RoverAutopilot, msg: Any, now: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED, read as by
        :func:`~vehicle_sim.vehicle_commands.setpoint_local_ned`."""
        ok, problem = setpoint_local_ned(ap, int(msg.coordinate_frame), int(msg.type_mask),
                                         msg.vx, msg.vy, msg.yaw, msg.yaw_rate, now)
        if problem is not None:
            ep.count("setpoints_" + problem)
        return ok

    # --- send ----------------------------------------------------------------------------------
    def _destinations(self, ep: _Endpoint) -> list[tuple[str, int]]:
        if ep.replying_to is not None:
            return [ep.replying_to]
        now = self.world.time_s
        peers = [a for a, t in ep.peers.items() if now - t <= PEER_TIMEOUT_S]
        if peers:
            return peers
        return [ep.peer] if ep.peer is not None else []

    def _send(self, ep: _Endpoint, msg: Any) -> None:
        if ep.autopilot is not None and not ep.autopilot.radio_up(self.world.time_s):
            ep.count("tx_radio_down")
            return
        dests = self._destinations(ep)
        if not dests:
            ep.count("tx_no_peer")
            return
        try:
            buf = msg.pack(ep.encoder)
        except Exception as exc:
            ep.count("tx_pack_errors")
            if len(self.errors) < 100:
                self.errors.append(f"pack {msg.get_type()}: {exc}")
            return
        ep.encoder.seq = (ep.encoder.seq + 1) % 256
        sent = False
        for addr in dests:
            try:
                ep.sock.sendto(buf, addr)
                sent = True
            except OSError:
                ep.count("tx_errors")
        if not sent:
            return
        ep.count("tx")
        ep.count("tx." + msg.get_type())

    def _flush_texts(self, ep: _Endpoint) -> None:
        ap = ep.autopilot
        if ap is None:
            return
        texts = ap.pop_status_texts()
        if not ap.radio_up(self.world.time_s):
            return  # said while nobody could hear it
        for severity, text in texts:
            self._send_text(ep, severity, text)

    def _send_text(self, ep: _Endpoint, severity: int, text: str) -> None:
        raw = text.encode("ascii", "replace")
        if len(raw) <= 50:
            self._send(ep, ep.encoder.statustext_encode(severity, raw, 0, 0))
            return
        ep.text_id = ep.text_id % 65535 + 1  # MAVLink 2 chunked STATUSTEXT
        chunks = [raw[k:k + 50] for k in range(0, len(raw), 50)]
        for seq, chunk in enumerate(chunks):
            self._send(ep, ep.encoder.statustext_encode(severity, chunk, ep.text_id, seq))

    def _telemetry(self, ep: _Endpoint, now: float) -> None:
        if ep.peer is None and not ep.peers:
            return
        if ep.autopilot is not None and not ep.autopilot.radio_up(now):
            return
        for mid, st in ep.streams.items():
            if st.interval_s is None or now + 1e-9 < st.next_due_s:
                continue
            if not self._send_by_id(ep, mid, now):
                continue  # not available yet (no GPS fix): retry on the next tick
            st.next_due_s += st.interval_s
            if st.next_due_s <= now:
                st.next_due_s = now + st.interval_s

    def _send_by_id(self, ep: _Endpoint, mid: int, now: float) -> bool:
        msg = self._tracker_message(mid, now) if ep.autopilot is None else self._vessel_message(
            ep, mid, now)
        if msg is None:
            ep.count("tx_unavailable")
            return False
        self._send(ep, msg)
        return True

    # --- message contents ----------------------------------------------------------------------
    def _geodetic(self, xy: np.ndarray) -> tuple[int, int, int]:
        lat, lon, alt = self.origin.geodetic_from_enu(np.array([xy[0], xy[1], 0.0]))
        return degrees_to_e7(lat), degrees_to_e7(lon), int(round(alt * 1000.0))

    def _global_position(
        self, enc: Any, boot_ms: int, pose: np.ndarray, vel_enu: np.ndarray
    ) -> Any:
        lat, lon, alt = self._geodetic(pose[:2])
        v_ned = ned_from_enu(vel_enu)
        return enc.global_position_int_encode(
            boot_ms, lat, lon, alt, 0,
            _clamp_int(v_ned[0] * 100, -32768, 32767), _clamp_int(v_ned[1] * 100, -32768, 32767),
            0, heading_cdeg_from_theta_enu(float(pose[2])))

    def _ekf_frame(self, ep: _Endpoint) -> LocalNedFrame | None:
        ap = ep.autopilot
        if ap is None or ap.ekf_origin_world is None:
            return None
        if ep.ekf_frame is None:
            lat, lon, alt = self.origin.geodetic_from_enu(
                np.array([ap.ekf_origin_world[0], ap.ekf_origin_world[1], 0.0]))
            ep.ekf_frame = LocalNedFrame(self.origin, lat, lon, alt)
        return ep.ekf_frame

    def _vessel_rates(self, i: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(pose ENU, velocity ENU, theta rate CCW) of vessel i."""
        pose = self.world.vessel_pose(i)
        vel = self.world.vessel_velocity(i)
        return pose, vel, self.world.vessel_yaw_rate(i)

    def _vessel_message(self, ep: _Endpoint, mid: int, now: float) -> Any | None:
        ap = ep.autopilot
        assert ap is not None
        enc = ep.encoder
        i = ep.index
        boot_ms = ap.time_boot_ms(now)
        boot_us = int(round(ap.time_since_boot_s(now) * 1e6))
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if ap.mode == MODE_MANUAL:
                base |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            elif ap.mode == MODE_GUIDED:
                base |= MAV_MODE_FLAG_GUIDED_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
            elif ap.mode == MODE_HOLD:
                base |= MAV_MODE_FLAG_STABILIZE_ENABLED
            if ap.armed:
                base |= MAV_MODE_FLAG_SAFETY_ARMED
            return enc.heartbeat_encode(MAV_TYPE_SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA,
                                        base, ap.mode, ap.system_status, 3)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            present = 1 | 2 | 4 | 32 | (1 << 15) | (1 << 16)  # gyro accel mag gps motors rc
            health = present if ap.gps_ok(now) else present & ~32
            if not ap.startup_complete(now):
                health &= ~(1 | 2)  # "Gyros/Accels inconsistent" until start-up completes
            return enc.sys_status_encode(present, present, health, 100, 12600, -1, -1,
                                         0, 0, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            ch1, ch3 = ap.servo_outputs()
            pwm = [ch1, 0, ch3] + [0] * 13
            grip = ap.gripper_servo()
            if grip is not None:
                pwm[grip[0] - 1] = grip[1]
            return enc.servo_output_raw_encode(boot_us & 0xFFFFFFFF, 0, *pwm)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return enc.autopilot_version_encode(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                ep.sysid)
        pose, vel, rate = self._vessel_rates(i)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return enc.attitude_encode(boot_ms, 0.0, 0.0, yaw_ned_from_theta_enu(float(pose[2])),
                                       0.0, 0.0, -rate)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            hdg = heading_cdeg_from_theta_enu(float(pose[2])) // 100
            throttle = _clamp_int(abs(ap.throttle_fraction) * 100.0, 0, 100)
            return enc.vfr_hud_encode(0.0, float(np.hypot(vel[0], vel[1])), hdg, throttle,
                                      self.origin.alt_m, 0.0)
        if not ap.gps_ok(now):
            return None  # no fix yet: no positions, no origin
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self._global_position(enc, boot_ms, pose, vel)
        frame = self._ekf_frame(ep)
        if frame is None:
            return None
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            ned = frame.ned_from_world(pose[:2])
            v_ned = ned_from_enu(vel)
            return enc.local_position_ned_encode(boot_ms, float(ned[0]), float(ned[1]), 0.0,
                                                 float(v_ned[0]), float(v_ned[1]), 0.0)
        if mid == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return enc.gps_global_origin_encode(degrees_to_e7(frame.lat_deg),
                                                degrees_to_e7(frame.lon_deg),
                                                int(round(frame.alt_m * 1000.0)), boot_us)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            if ap.home_world is None:
                return None
            lat, lon, alt = self._geodetic(ap.home_world)
            ned = frame.ned_from_world(ap.home_world)
            return enc.home_position_encode(lat, lon, alt, float(ned[0]), float(ned[1]), 0.0,
                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, boot_us)
        return None

    def _tracker_message(self, mid: int, now: float) -> Any | None:
        assert self._tracker is not None
        enc = self._tracker.encoder
        boot_ms = int(round(now * 1000.0)) & 0xFFFFFFFF
        pose = self.world.object_pose
        vel = self.world.object_velocity
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return enc.heartbeat_encode(MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, 0, 0,
                                        MAV_STATE_ACTIVE, 3)
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return self._global_position(enc, boot_ms, pose, vel[:2])
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return enc.attitude_encode(boot_ms, 0.0, 0.0, yaw_ned_from_theta_enu(float(pose[2])),
                                       0.0, 0.0, -float(vel[2]))
        return None


__all__ = ["SimulatorServer"]
