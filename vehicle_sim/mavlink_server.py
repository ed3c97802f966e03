"""MAVLink 2 over UDP for the simulated fleet: one ArduPilot-Rover-like system per boat.

:class:`SimulatorServer` owns a :class:`~vehicle_sim.fleet.SimulatedFleet` (one
:class:`~vehicle_sim.world.World`, one :class:`~vehicle_sim.autopilot.RoverAutopilot` per
vessel, the fault schedule: what the in-process transport steps too). Every vessel is its
own MAVLink system (sysid from the config, component 1) on its own UDP socket, bound at
``host:base_port + i`` (``base_port`` 0: ephemeral ports, see :meth:`SimulatorServer.ports`);
the object tracker is system ``cfg.object.tracker_sysid`` (component 1, HEARTBEAT type
MAV_TYPE_GENERIC, autopilot MAV_AUTOPILOT_INVALID) on ``base_port + n``. Who gets what
from a socket is :mod:`vehicle_sim.mavlink_endpoint`; what the messages say is
:mod:`vehicle_sim.mavlink_telemetry`; commands and setpoints act on the autopilot through
:mod:`vehicle_sim.vehicle_commands`, parameters and signing setup through
:mod:`vehicle_sim.mavlink_inbound`; this module binds the sockets, runs the loop and
routes what arrives.

Signing, as ArduPilot does it: a vessel (or the tracker) whose config names a signing key
file signs everything it sends and ignores every frame not signed with that key (except
RADIO_STATUS / RADIO); SETUP_SIGNING installs a key at run time (refused while armed; an
all-zero key and timestamp turn signing off). Once a key is set, SETUP_SIGNING itself must
be signed with it. PARAM_SET values outside ArduPilot's documented range
(:mod:`asv_interface.ardupilot_params`) are refused.

One thread does everything: it waits on the sockets (selectors) until the next step's
wall deadline, handles what arrived, then steps the world at ``cfg.mission.dt_s`` of sim
time per step, paced to wall time / ``speedup`` (slipping, never bursting, on a slow host;
never outrunning a lagging GCS: :mod:`vehicle_sim.pacing`). Telemetry is scheduled in
simulation time on a 50 Hz tick (ArduPilot's GCS loop: 20 Hz requested -> 40/60 ms gaps).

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
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from asv_interface.config import MissionConfig
from asv_interface.frames import GeodeticOrigin
from asv_interface.mavlink_vocab import (
    MAV_CMD_GET_HOME_POSITION,
    MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)
from asv_interface.signing import read_key_file
from vehicle_sim.autopilot import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    RoverAutopilot,
)
from vehicle_sim.faults import FaultSpec
from vehicle_sim.fleet import SimulatedFleet
from vehicle_sim.mavlink_endpoint import (
    TRACKER_DEFAULT_INTERVALS,
    TRACKER_REQUESTABLE,
    VESSEL_DEFAULT_INTERVALS,
    VESSEL_REQUESTABLE,
    Endpoint,
    default_streams,
)
from vehicle_sim.mavlink_inbound import PARAM_MESSAGES, handle_param, setup_signing
from vehicle_sim.mavlink_telemetry import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, TelemetryEncoder
from vehicle_sim.pacing import (
    MAX_CATCHUP_SIM_S,
    TELEMETRY_TICK_S,
    SetpointView,
    effective_speedup,
    steps_due,
)
from vehicle_sim.telemetry_account import TelemetryAccount
from vehicle_sim.vehicle_commands import (
    AUTOPILOT_COMMANDS,
    as_int,
    autopilot_command,
    setpoint_local_ned,
)

M = mavlink2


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
        """``faults`` (``KIND:VESSEL@TRIGGER``, :mod:`asv_interface.fault_specs`) come on top of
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
        self._endpoints: list[Endpoint] = []
        self._tracker: Endpoint | None = None
        self._selector: selectors.BaseSelector | None = None
        self._thread: threading.Thread | None = None
        self._stop_event = threading.Event()
        self._started = False
        self._stopped = False
        self._steps = 0
        self._last_setpoint_sim_s: float | None = None  # newest GCS setpoint (effective_speedup)
        self._setpoint_view = SetpointView()  # what the GCS's setpoints were computed on
        self.real_time_steps = 0  # world steps run at real time because a sped-up GCS lagged
        self._tel_every = max(1, int(round(TELEMETRY_TICK_S / self.dt_s)))
        self.errors: list[str] = []  # unexpected exceptions caught in the loop (should stay empty)
        self.telemetry = TelemetryEncoder(self.world, self.origin)
        self.telemetry_account = TelemetryAccount()
        self._wall_started_s: float | None = None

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
            ep = Endpoint(
                name=v.name,
                sysid=v.sysid,
                sock=socks[i],
                streams=default_streams(VESSEL_DEFAULT_INTERVALS),
                requestable=VESSEL_REQUESTABLE,
                autopilot=self.autopilots[i],
                index=i,
                errors=self.errors,
            )
            if v.signing_key_file:
                ep.set_signing_key(read_key_file(v.signing_key_file))
            self._endpoints.append(ep)
        self._tracker = Endpoint(
            name="tracker",
            sysid=self.cfg.object.tracker_sysid,
            sock=socks[n],
            streams=default_streams(TRACKER_DEFAULT_INTERVALS),
            requestable=TRACKER_REQUESTABLE,
            errors=self.errors,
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
        self._release_endpoints()

    def _release_endpoints(self) -> None:
        """The end of :meth:`stop`: close the sockets (the workers' owner has none)."""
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

    def telemetry_stats(self) -> dict[str, float]:
        """Delivered / requested telemetry so far (:mod:`vehicle_sim.telemetry_account`),
        with the simulation and wall seconds run."""
        with self.lock:
            out = self.telemetry_account.snapshot(self._all_endpoints())
            out["sim_s"] = float(self.world.time_s)
            out["wall_s"] = (0.0 if self._wall_started_s is None
                             else time.monotonic() - self._wall_started_s)
            out["steps"] = self._steps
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

    def _all_endpoints(self) -> list[Endpoint]:
        return self._endpoints + ([self._tracker] if self._tracker is not None else [])

    # --- the loop ------------------------------------------------------------------------------
    def _run(self) -> None:
        assert self._selector is not None
        self._max_steps_per_pass = max(1, round(MAX_CATCHUP_SIM_S / self.dt_s))
        next_wall = self._wall_started_s = time.monotonic()
        while not self._stop_event.is_set():
            speedup = effective_speedup(self.speedup, self.world.time_s,
                                        self._last_setpoint_sim_s,
                                        self._setpoint_view.current(self.world.time_s))
            period = self.dt_s / speedup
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
                                             self._max_steps_per_pass, speedup)
                for _ in range(steps):
                    self._guarded(self._step)
                if speedup < self.speedup:
                    self.real_time_steps += steps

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
                ep.reset_after_reboot(now)
            ep.flush_texts(now)
        if self._steps % self._tel_every == 0:
            endpoints = self._all_endpoints()
            self.telemetry.send_due(endpoints, now)
            self.telemetry_account.update(endpoints, now, time.monotonic())

    # --- receive -------------------------------------------------------------------------------
    def _drain(self, ep: Endpoint) -> None:
        for data, addr in ep.datagrams():
            self._handle_datagram(ep, data, addr)

    def _handle_datagram(self, ep: Endpoint, data: bytes, addr: tuple[str, int]) -> None:
        if not ep.radio_up(self.world.time_s):
            ep.count("rx_radio_down")  # a dead or rebooting radio hears nothing
            return
        for msg in ep.parse(data):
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
                ep.error(f"{mtype}: {type(exc).__name__}: {exc}")
            finally:
                ep.replying_to = None

    def _dispatch(self, ep: Endpoint, msg: Any, mtype: str) -> None:
        now = self.world.time_s
        src = int(msg.get_srcSystem())
        ap = ep.autopilot
        if mtype.startswith("UNKNOWN"):
            ep.count("rx_unknown")
            return
        if mtype == "HEARTBEAT":
            ep.count("rx_heartbeats")
            ep.note_peer(now)
            if ap is not None:
                ap.gcs_heartbeat(src, now)
            return
        if mtype == "SETUP_SIGNING":
            if ep.addressed(msg.target_system, msg.target_component):
                setup_signing(ep, msg, now)
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            if not ep.addressed(msg.target_system, msg.target_component):
                return
            ep.count("commands")
            self._command(ep, msg, src, now)
            return
        if mtype in PARAM_MESSAGES:
            if ap is None:
                ep.count("rx_ignored")
                return
            if not ep.addressed(msg.target_system, msg.target_component):
                return
            handle_param(ep, ap, msg, mtype, now)
            return
        if mtype == "REQUEST_DATA_STREAM":
            if ep.addressed(msg.target_system, msg.target_component):
                ep.request_data_stream(msg, now)
            return
        if ap is None:
            ep.count("rx_ignored")
            return
        if mtype == "SET_MODE":
            if not ep.addressed(msg.target_system):
                return
            if msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, _ = ap.command_set_mode(int(msg.custom_mode), now)
            else:
                result = MAV_RESULT_FAILED
            # ArduPilot acks SET_MODE with a COMMAND_ACK whose command is the message id (11)
            ep.send(ep.encoder.command_ack_encode(
                M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, src, msg.get_srcComponent()), now)
            ep.flush_texts(now)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            if not ep.addressed(msg.target_system, msg.target_component):
                return
            ep.count("setpoints")
            self._last_setpoint_sim_s = now
            self._setpoint_view.note(now, ap.boot_time_s, msg.time_boot_ms)
            if self._setpoint(ep, ap, msg, now):
                ep.count("setpoints_accepted")
            else:
                ep.count("setpoints_ignored")
        elif mtype == "MANUAL_CONTROL":
            if int(msg.target) != ep.sysid:  # Rover: only control aimed at us (0 is not ours)
                ep.count("rx_wrong_target")
                return
            ep.count("manual_controls")
            self._last_setpoint_sim_s = now
            if not ap.manual_control(int(msg.z), int(msg.y), src, now):
                ep.count("manual_controls_ignored")
        elif mtype == "RC_CHANNELS_OVERRIDE":
            if not ep.addressed(msg.target_system, msg.target_component):
                return
            ep.count("rc_overrides")
            self._last_setpoint_sim_s = now
            if not ap.rc_override(int(msg.chan1_raw), int(msg.chan3_raw), src, now):
                ep.count("rc_overrides_ignored")
        else:
            ep.count("rx_ignored")

    # --- commands ------------------------------------------------------------------------------
    def _command(self, ep: Endpoint, msg: Any, src: int, now: float) -> None:
        cmd = int(msg.command)
        p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
        ap = ep.autopilot
        result = MAV_RESULT_UNSUPPORTED
        after: Callable[[], None] | None = None
        if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            result = ep.set_interval(as_int(p[0]), p[1], now)
        elif cmd == MAV_CMD_REQUEST_MESSAGE:
            mid = as_int(p[0])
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
        elif cmd == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            result = ap.command_reboot(p[0], now)
            if result == MAV_RESULT_ACCEPTED:  # ACK first, then the reboot (as ArduPilot)

                def after() -> None:
                    ap.reboot(now, silence_s=self.faults.reboot_silence_s)
                    ep.reset_after_reboot(self.world.time_s)
        elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = MAV_RESULT_ACCEPTED

            def after() -> None:
                self._send_by_id(ep, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now)
        elif cmd == MAV_CMD_GET_HOME_POSITION:
            result = MAV_RESULT_ACCEPTED

            def after() -> None:
                self._send_by_id(ep, M.MAVLINK_MSG_ID_HOME_POSITION, now)
        if result == MAV_RESULT_UNSUPPORTED:
            ep.count("commands_unsupported")
        ep.send(ep.encoder.command_ack_encode(
            cmd, result, 0, 0, src, msg.get_srcComponent()), now)
        if after is not None:
            after()
        ep.flush_texts(now)

    # --- GUIDED setpoints ----------------------------------------------------------------------
    def _setpoint(self, ep: Endpoint, ap: RoverAutopilot, msg: Any, now: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED, read as by
        :func:`~vehicle_sim.vehicle_commands.setpoint_local_ned`."""
        ok, problem = setpoint_local_ned(ap, int(msg.coordinate_frame), int(msg.type_mask),
                                         msg.vx, msg.vy, msg.yaw, msg.yaw_rate, now)
        if problem is not None:
            ep.count("setpoints_" + problem)
        return ok

    def _send_by_id(self, ep: Endpoint, mid: int, now: float) -> bool:
        """Message ``mid`` of ``ep`` now (a request); False if not available yet."""
        msg = self.telemetry.message(ep, mid, now)
        if msg is None:
            ep.count("tx_unavailable")
            return False
        ep.send(msg, now)
        return True


__all__ = ["SimulatorServer"]
