"""The fleet transport over MAVLink: one :class:`gcs.link.VesselLink` per vessel (+ tracker).

Implements :class:`gcs.vessel.FleetTransport` for the mission runner:

- :meth:`MavlinkFleetTransport.observe` turns each link's telemetry cache into
  :class:`gcs.vessel.VesselState` (paper frame, via :mod:`gcs.frames` in the cache) and the
  tracker's GLOBAL_POSITION_INT + ATTITUDE into an :class:`gcs.vessel.ObjectState`
  (``None`` if the tracker was never heard or is silent > ``object_timeout_s``).
- :meth:`MavlinkFleetTransport.apply`: velocity setpoints and MANUAL_CONTROL throttle are
  sent at once; mode / arm / gripper requests go to that vessel's command worker thread
  (ACK wait, retry and timeout never block the control loop). A request equal to one
  still pending is dropped. Outcomes show up in later states: mode and armed from
  heartbeats, ``latched`` from ACCEPTED gripper ACKs, refusals in ``status_text`` and
  ``ready_to_arm``. A vessel configured with ``has_gripper = false`` holds on by thrust
  alone: a grab is not sent, ``latched`` becomes true at once (and false on release).
- On first contact and after each reconnect the worker requests GLOBAL_POSITION_INT,
  ATTITUDE and LOCAL_POSITION_NED at ``telemetry_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL) and
  GPS_GLOBAL_ORIGIN (MAV_CMD_REQUEST_MESSAGE, repeated until the vessel has sent one);
  for the tracker GLOBAL_POSITION_INT and ATTITUDE.
- :meth:`MavlinkFleetTransport.advance` sleeps to the next tick deadline
  (``period_s / speedup`` wall seconds apart, at most one period of catch-up when late).
- :meth:`MavlinkFleetTransport.close`: zero throttle and a zero velocity setpoint (a few
  times), HOLD with a bounded ACK wait, then close the links. The gripper is left as it is.
  Idempotent and safe to call from a signal handler.

Mission time is wall time since construction multiplied by ``speedup`` (for a simulator
running faster than real time). Message intervals are in the autopilot's own clock, which
for the bundled simulator is simulation time: ``telemetry_hz`` per mission second, i.e.
``telemetry_hz * speedup`` per wall second, without scaling the request. Heartbeats go at
``heartbeat_hz * max(1, speedup)`` wall Hz, so a sped-up autopilot's GCS failsafe (timed in
its clock) still sees them often enough.
"""

from __future__ import annotations

import collections
import logging
import math
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.command_codec import (
    LatchWithoutGripper,
    RejectCommand,
    RunCommandLong,
    SendHeadingSpeed,
    SendThrottle,
    SendVelocity,
    command_outcome,
    encode,
)
from gcs.commands import CommandResult, VesselCommands
from gcs.config import MissionConfig, VesselConfig
from gcs.frames import GeodeticOrigin, yaw_ned_from_theta_enu
from gcs.link import LinkStats, VesselLink
from gcs.params import VesselParams
from gcs.signing import SigningState, read_key_file
from gcs.telemetry import gripper_servo_closed
from gcs.vessel import (
    AddressedCommand,
    FleetState,
    ObjectState,
    VesselState,
)

log = logging.getLogger(__name__)

MSG_ID_HEARTBEAT = 0
MSG_ID_ATTITUDE = 30
MSG_ID_LOCAL_POSITION_NED = 32
MSG_ID_GLOBAL_POSITION_INT = 33
MSG_ID_GPS_GLOBAL_ORIGIN = 49
MSG_ID_SERVO_OUTPUT_RAW = 36
SERVO_STREAM_HZ = 4.0  # the gripper servo's output, checked against the latch belief

TRACKER_NAME = "tracker"
SIMULATOR_SILENT_WALL_S = 2.0  # a sped-up simulator silent this long (wall) has gone
FALLBACK_STREAM_FRACTION = 0.25  # of gcs.telemetry_hz, for LOCAL_POSITION_NED
CLOCK_CARRY_S = 0.5  # the simulator's clock is carried forward at most this far (mission s)
# A link is lost after gcs.link_timeout_s of mission time, but never on less than this much
# wall time: at speedup 10, 1.5 s of simulation is 150 ms, within a busy host's scheduling
# noise for one receive thread (real boats run at speedup 1, where the timeout is larger)
LINK_MIN_WALL_S = 0.5
RTT_SAMPLES = 7  # round trips kept per vessel (median)
RTT_PROBE_WALL_S = 2.0  # a heartbeat request this often measures the round trip
_STREAMS = "streams"  # worker job: (re)configure telemetry rates
_STOP = None


@dataclass(frozen=True)
class VesselCounters:
    """What the live status table shows per link."""

    name: str
    messages_rx: int
    loss_percent: float
    seconds_since_last: float
    setpoints_sent: int
    manual_controls_sent: int
    reconnects: int


def simulator_clock_carry_s(silent_wall_s: float, speedup: float) -> float:
    """How far (mission s) the mission clock runs on past a sped-up simulator's last
    timestamp after ``silent_wall_s`` of wall time without one: up to ``CLOCK_CARRY_S`` at
    once (messages come in bursts), then stopped (a starved simulator: its boats stopped
    with it), and after ``SIMULATOR_SILENT_WALL_S`` on again at the nominal rate (a dead one:
    the links time out). Continuous and never decreasing.

    >>> [round(simulator_clock_carry_s(w, 10.0), 2) for w in (0.01, 0.2, 1.9, 2.5)]
    [0.1, 0.5, 0.5, 5.5]
    """
    w = max(0.0, float(silent_wall_s))
    carry = min(w * speedup, CLOCK_CARRY_S)
    if w > SIMULATOR_SILENT_WALL_S:
        carry += (w - SIMULATOR_SILENT_WALL_S) * speedup
    return carry


class _Channel:
    """One link plus its command worker thread and the transport-side vessel state."""

    def __init__(self, transport: MavlinkFleetTransport, index: int, name: str,
                 link: VesselLink, vcfg: VesselConfig | None, stream_ids: tuple[int, ...],
                 want_origin: bool) -> None:
        self.transport = transport
        self.index = index
        self.name = name
        self.link = link
        self.vcfg = vcfg
        g = transport.cfg.gcs
        self.commands = VesselCommands(link, timeout_s=g.command_timeout_s,
                                       retries=g.command_retries)
        self.params = VesselParams(link, timeout_s=g.command_timeout_s,
                                   retries=g.command_retries)
        self.stream_ids = stream_ids
        self.want_origin = want_origin
        self.queue: queue.Queue[Any] = queue.Queue()
        self.pending: set[Any] = set()
        self.lock = threading.Lock()
        self.latched = False
        self.boot_count = 0  # reboots seen (its clock went back)
        self.gripper_commanded = False  # a grab / release of ours was ACCEPTED
        self.ready_to_arm = True
        self.note: tuple[float, str] | None = None  # (monotonic time, text)
        self.last_result: CommandResult | None = None
        self._last_origin_request = -1e9
        # round trips (mission s) of single-try requests answered at once: the link's RTT
        self.rtt_samples_s: collections.deque[float] = collections.deque(maxlen=RTT_SAMPLES)
        self._last_rtt_probe = -1e9
        self.worker = threading.Thread(target=self._work, name=f"gcs-cmd-{name}", daemon=True)
        link.add_connect_listener(self._on_connect)
        # the vehicle's own clock: (monotonic reception time, time_boot_ms / 1000) of the
        # newest message that carries one, and the offset that maps it to mission time
        self.vehicle_clock: tuple[float, float] | None = None
        self.vehicle_offset_s: float | None = None
        link.add_listener(self._on_message)

    def _on_message(self, msg: Any) -> None:  # receive thread: must not block
        tb = getattr(msg, "time_boot_ms", None)
        if not isinstance(tb, int) or isinstance(tb, bool):
            return
        now = time.monotonic()
        t_vehicle = tb / 1000.0
        if self.vehicle_offset_s is None:  # first message: align its clock with mission time
            self.vehicle_offset_s = self.transport.align_vehicle_clock(now, t_vehicle)
        elif self.vehicle_clock is not None and t_vehicle < self.vehicle_clock[1] - 1.0:
            self._on_reboot(now, t_vehicle)
        self.vehicle_clock = (now, t_vehicle)
        self.transport.note_vehicle_time(now, t_vehicle - self.vehicle_offset_s)

    def _on_reboot(self, now: float, t_vehicle: float) -> None:  # receive thread
        """Its clock went back: the autopilot rebooted. It comes back MANUAL, disarmed, with
        its gripper servo at its default (open), a new EKF origin and its default stream
        rates: count the boot, forget the latch, re-request origin and rates, and map its
        new clock to mission time on its own (it no longer shares the simulator's)."""
        with self.lock:
            self.boot_count += 1
            self.latched = False
        self.vehicle_offset_s = t_vehicle - self.transport.mission_time(now)
        log.warning("%s: rebooted (time_boot_ms went back to %.1f s): re-requesting "
                    "telemetry", self.name, t_vehicle)
        self.link.telemetry.clear_origin()
        self.link.telemetry.clear_servo_outputs()
        self.submit(_STREAMS)

    def vehicle_time_s(self) -> float | None:
        """Mission time of this vessel's newest timestamped message (its own clock)."""
        vc, off = self.vehicle_clock, self.vehicle_offset_s
        return None if vc is None or off is None else vc[1] - off

    # --- called from other threads -----------------------------------------------------------
    def submit(self, job: Any) -> bool:
        """Queue a job unless an equal one is pending; False if dropped."""
        with self.lock:
            if job in self.pending:
                return False
            self.pending.add(job)
        self.queue.put(job)
        return True

    def _on_connect(self, reconnected: bool) -> None:  # receive thread: must not block
        if reconnected:
            log.info("%s: link back after silence: re-requesting telemetry", self.name)
            self.link.telemetry.clear_origin()
        self.submit(_STREAMS)

    def set_note(self, text: str) -> None:
        with self.lock:
            self.note = (time.monotonic(), text)

    def stop(self) -> None:
        self.commands.cancel_pending(block=True)
        self.queue.put(_STOP)

    # --- worker thread -----------------------------------------------------------------------
    def _work(self) -> None:
        while True:
            try:
                job = self.queue.get(timeout=0.5)
            except queue.Empty:
                job = None
            else:
                if job is _STOP:
                    return
                try:
                    self._run(job)
                except Exception:
                    log.exception("%s: command job %r failed", self.name, job)
                finally:
                    with self.lock:
                        self.pending.discard(job)
            try:
                self._idle()
            except Exception:
                log.exception("%s: origin request failed", self.name)

    def rtt_s(self) -> float:
        """Median of the recent round trips (mission s); 0 before the first."""
        with self.lock:
            samples = sorted(self.rtt_samples_s)
        return samples[len(samples) // 2] if samples else 0.0

    def _note_rtt(self, r: CommandResult) -> None:
        if r.result is not None and r.attempts == 1:
            with self.lock:
                self.rtt_samples_s.append(r.elapsed_s * self.transport.speedup)

    def _idle(self) -> None:
        if (self.vcfg is not None and self.link.heard and self.link.healthy()
                and time.monotonic() - self._last_rtt_probe > RTT_PROBE_WALL_S):
            # a cheap acknowledged request now and then keeps the RTT estimate current
            self._last_rtt_probe = time.monotonic()
            self._request_heartbeat()
        if (self.want_origin and self.link.heard and self.link.healthy()
                and not self.link.telemetry.has_origin
                and time.monotonic() - self._last_origin_request > 5.0):
            self._last_origin_request = time.monotonic()
            self.commands.request_message(MSG_ID_GPS_GLOBAL_ORIGIN, retries=0,
                                          statustext_grace_s=0.0)

    def _run(self, job: Any) -> None:
        if job == _STREAMS:
            self._configure_streams()
        elif isinstance(job, RunCommandLong):
            r = self.commands.command_long(job.command, job.params)
            self._record(r, job.what)
            outcome = command_outcome(job, r.result, r.status_text, r.attempts)
            if outcome.confirm:
                self._request_heartbeat()
            with self.lock:
                if outcome.ready_to_arm is not None:
                    self.ready_to_arm = outcome.ready_to_arm
                if outcome.latched is not None:
                    self.latched = outcome.latched
                    self.gripper_commanded = True
            if outcome.note is not None:
                self.set_note(outcome.note)
        else:
            log.warning("%s: unknown job %r", self.name, job)

    def _request_heartbeat(self) -> None:
        """Mode / armed come from heartbeats (1 Hz): ask for one now after a change."""
        self._note_rtt(self.commands.request_message(MSG_ID_HEARTBEAT, retries=0,
                                                     statustext_grace_s=0.0))

    def _record(self, r: CommandResult, what: str) -> None:
        prev, self.last_result = self.last_result, r
        text = r.describe()
        repeated = prev is not None and prev.describe() == text
        level = logging.DEBUG if r.accepted or repeated else logging.INFO
        log.log(level, "%s: %s -> %s", self.name, what, text)

    def _configure_streams(self) -> None:
        for msg_id in self.stream_ids:
            # LOCAL_POSITION_NED is only the fallback for a missing GLOBAL_POSITION_INT: at a
            # quarter of the rate it costs the receive threads (and the GIL) a quarter as much
            hz = self.transport.telemetry_request_hz
            if msg_id == MSG_ID_LOCAL_POSITION_NED:
                hz *= FALLBACK_STREAM_FRACTION
            elif msg_id == MSG_ID_SERVO_OUTPUT_RAW:
                hz = min(hz, SERVO_STREAM_HZ)
            r = self.commands.set_message_interval(msg_id, hz, statustext_grace_s=0.0)
            if r.cancelled:
                return
            if not r.accepted:
                log.warning("%s: message %d at %.1f Hz: %s", self.name, msg_id, hz, r.describe())
        if self.want_origin:
            self._last_origin_request = time.monotonic()
            r = self.commands.request_message(MSG_ID_GPS_GLOBAL_ORIGIN, retries=0,
                                              statustext_grace_s=0.0)
            if not r.accepted and not r.cancelled:
                log.info("%s: GPS_GLOBAL_ORIGIN not (yet) available: %s", self.name,
                         r.describe())


def _servo_closed(servo_us: tuple[int, ...], vcfg: VesselConfig | None) -> bool | None:
    if vcfg is None or not vcfg.has_gripper or not vcfg.gripper_servo_channel:
        return None
    return gripper_servo_closed(servo_us, vcfg.gripper_servo_channel, vcfg.gripper_grab_pwm,
                                vcfg.gripper_release_pwm)


# --- wire actions (gcs.command_codec) over one vessel's link -----------------------------------
def _send_velocity(ch: _Channel, a: SendVelocity) -> None:
    ch.commands.send_velocity_ned(a.north_mps, a.east_mps)


def _send_heading_speed(ch: _Channel, a: SendHeadingSpeed) -> None:
    ch.commands.send_heading_speed_ned(a.yaw_ned_rad, a.speed_mps)


def _send_throttle(ch: _Channel, a: SendThrottle) -> None:
    ch.commands.send_manual_control(a.z)


def _run_command_long(ch: _Channel, a: RunCommandLong) -> None:
    ch.submit(a)  # the worker sends it and waits for the ACK


def _latch_without_gripper(ch: _Channel, a: LatchWithoutGripper) -> None:
    with ch.lock:  # no gripper: it holds on by thrust alone
        ch.latched = a.grab


def _reject(ch: _Channel, a: RejectCommand) -> None:
    ch.set_note(a.reason)


_EXECUTE: dict[type, Callable[[_Channel, Any], None]] = {
    SendVelocity: _send_velocity,
    SendHeadingSpeed: _send_heading_speed,
    SendThrottle: _send_throttle,
    RunCommandLong: _run_command_long,
    LatchWithoutGripper: _latch_without_gripper,
    RejectCommand: _reject,
}


def _signing_kwargs(key_file: str) -> dict[str, Any]:
    """VesselLink keyword arguments for a vessel's key file ("" = unsigned)."""
    if not key_file:
        return {}
    return {"signing_key": read_key_file(key_file), "signing_state": SigningState(key_file)}


class MavlinkFleetTransport:
    """:class:`gcs.vessel.FleetTransport` over one MAVLink link per vessel."""

    def __init__(
        self,
        cfg: MissionConfig,
        *,
        speedup: float = 1.0,
        connections: dict[str, str] | None = None,
        tracker_connection: str | None = None,
        object_timeout_s: float = 1.0,
        close_timeout_s: float = 3.0,
        reconnect_silence_s: float = 3.0,
    ) -> None:
        if speedup <= 0:
            raise ValueError("speedup must be > 0")
        self.cfg = cfg
        self.speedup = float(speedup)
        self.object_timeout_s = float(object_timeout_s)
        self.close_timeout_s = float(close_timeout_s)
        # per second of the autopilot's clock (= mission time; see the module docstring)
        self.telemetry_request_hz = cfg.gcs.telemetry_hz
        self.world_origin = GeodeticOrigin(*cfg.sim.geodetic_origin)
        conns = dict(connections or {})
        unknown = set(conns) - {v.name for v in cfg.vessels}
        if unknown:
            raise ValueError(f"connections: unknown vessel names {sorted(unknown)}")
        g = cfg.gcs
        hb_hz = g.heartbeat_hz * max(1.0, self.speedup)
        self._t0 = time.monotonic()
        self._clock_lock = threading.Lock()
        self._clock_anchor: tuple[float, float] | None = None  # (monotonic, mission time)
        self._clock_offset_s: float | None = None
        self._last_t = -math.inf
        self._next_deadline: float | None = None
        self._closed = False
        self._close_guard = threading.Lock()
        self._close_done = threading.Event()
        self._closer: int | None = None
        self.vessels: list[_Channel] = []
        self.tracker: _Channel | None = None
        n = len(cfg.vessels)
        try:
            for i, v in enumerate(cfg.vessels):
                conn = (conns.get(v.name) or v.connection
                        or f"udpout:{cfg.sim.host}:{cfg.sim.base_port + i}")
                link = VesselLink(conn, target_sysid=v.sysid, gcs_sysid=g.sysid,
                                  gcs_compid=g.compid, heartbeat_hz=hb_hz, name=v.name,
                                  world_origin=self.world_origin,
                                  reconnect_silence_s=reconnect_silence_s, start=False,
                                  link_id=i, udp_peer=v.udp_peer,
                                  **_signing_kwargs(v.signing_key_file))
                self.vessels.append(_Channel(
                    self, i, v.name, link, v,
                    (MSG_ID_GLOBAL_POSITION_INT, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED)
                    + ((MSG_ID_SERVO_OUTPUT_RAW,)
                       if v.has_gripper and v.gripper_servo_channel else ()),
                    want_origin=True))
            tconn = (tracker_connection or cfg.object.tracker_connection
                     or f"udpout:{cfg.sim.host}:{cfg.sim.base_port + n}")
            tlink = VesselLink(tconn, target_sysid=cfg.object.tracker_sysid, gcs_sysid=g.sysid,
                               gcs_compid=g.compid, heartbeat_hz=hb_hz, name=TRACKER_NAME,
                               world_origin=self.world_origin, heartbeat_compid_filter=False,
                               reconnect_silence_s=reconnect_silence_s, start=False,
                               link_id=n, udp_peer=cfg.object.tracker_udp_peer,
                               **_signing_kwargs(cfg.object.tracker_signing_key_file))
            self.tracker = _Channel(self, n, TRACKER_NAME, tlink, None,
                                    (MSG_ID_GLOBAL_POSITION_INT, MSG_ID_ATTITUDE),
                                    want_origin=False)
        except Exception:
            for ch in self._channels():
                ch.link.close()
            raise
        for ch in self._channels():
            ch.worker.start()
            ch.link.start()

    def _channels(self) -> list[_Channel]:
        return self.vessels + ([self.tracker] if self.tracker is not None else [])

    # --- clock -------------------------------------------------------------------------------
    def mission_time(self, monotonic_s: float | None = None) -> float:
        """The mission clock at monotonic time ``monotonic_s`` (now by default).

        Against real boats (speedup 1): wall seconds since the transport started. Against
        a sped-up simulator: the *simulator's* clock (its ``time_boot_ms``, one clock for
        all its systems), carried forward between messages by wall time x speedup but by
        no more than ``CLOCK_CARRY_S``. A busy host makes the simulation slip behind wall
        time x speedup; with its own clock the mission's times, speeds, schedules and
        timeouts stay those of the boats. (Before the first timestamped message: wall time
        x speedup. After ``SIMULATOR_SILENT_WALL_S`` of silence the clock runs on from the
        simulator's last time at the nominal rate, so link timeouts fire for a simulator
        that died; it never jumps to wall time x speedup, which a slipped simulation is far
        behind.)
        """
        t = time.monotonic() if monotonic_s is None else monotonic_s
        wall_based = (t - self._t0) * self.speedup
        anchor = self._clock_anchor
        if self.speedup <= 1.0 or anchor is None:
            return wall_based
        rx, vt = anchor
        return vt + simulator_clock_carry_s(t - rx, self.speedup)

    def align_vehicle_clock(self, monotonic_s: float, vehicle_time_s: float) -> float:
        """The offset mapping a vehicle's clock to mission time (vehicle - offset). A
        sped-up simulator's systems share one clock, hence one offset, set by the first."""
        with self._clock_lock:
            if self.speedup > 1.0 and self._clock_offset_s is not None:
                return self._clock_offset_s
            off = vehicle_time_s - self.mission_time(monotonic_s)
            if self.speedup > 1.0:
                self._clock_offset_s = off
            return off

    def note_vehicle_time(self, monotonic_s: float, mission_time_s: float) -> None:
        with self._clock_lock:
            a = self._clock_anchor
            if a is None or mission_time_s >= a[1]:
                self._clock_anchor = (monotonic_s, mission_time_s)

    def advance(self, period_s: float) -> None:
        """Sleep until the next tick deadline (period_s of mission time after the last)."""
        p = max(0.0, period_s) / self.speedup
        now = time.monotonic()
        target = (now if self._next_deadline is None else self._next_deadline) + p
        if target < now - p:  # late by more than a period: drop the debt
            target = now - p
        self._next_deadline = target
        if target > now:
            time.sleep(target - now)

    # --- FleetTransport ----------------------------------------------------------------------
    def observe(self) -> FleetState:
        now = time.monotonic()
        t = max(self.mission_time(now), self._last_t)  # never backwards
        self._last_t = t
        ages = self._telemetry_ages_s(now, t)
        states = []
        for ch in self.vessels:
            snap = ch.link.telemetry.snapshot(now)
            with ch.lock:
                latched, ready, note = ch.latched, ch.ready_to_arm, ch.note
                boots = ch.boot_count
                commanded = ch.gripper_commanded
            servo = _servo_closed(snap.servo_outputs_us, ch.vcfg)
            if not commanded:
                # a ground station started over a latched fleet (gcs run --resume) learns
                # the grippers' state from their servos until it commands them itself
                latched = latched if servo is None else servo
            text = ""
            last = snap.last_status_text
            if last is not None:
                text = last.text
            if note is not None and (last is None or note[0] >= last.time):
                text = note[1]
            vel = snap.velocity_world_mps
            age_s = ages[ch.index]
            states.append(VesselState(
                index=ch.index, name=ch.name, time_s=t, pose_world=snap.pose_world,
                velocity_world_mps=np.zeros(2) if vel is None else np.asarray(vel, dtype=float),
                mode=snap.mode, armed=snap.armed, latched=latched,
                link_healthy=(age_s <= self.cfg.gcs.link_timeout_s
                              or ch.link.seconds_since_last_message(now) <= LINK_MIN_WALL_S),
                telemetry_age_s=age_s,
                link_rtt_s=ch.rtt_s(), boot_count=boots,
                gripper_servo_closed=servo,
                ready_to_arm=ready or snap.armed,
                status_text=text,
            ))
        return FleetState(time_s=t, vessels=tuple(states), object=self._object_state(now))

    def gripper_states(self) -> list[bool | None]:
        """Each vessel's gripper as this ground station knows it: from its own ACCEPTED
        grab / release, else from the gripper servo's output; None: not known yet."""
        out: list[bool | None] = []
        for ch in self.vessels:
            with ch.lock:
                if ch.gripper_commanded or (ch.vcfg is not None and not ch.vcfg.has_gripper):
                    out.append(ch.latched)
                    continue
            out.append(_servo_closed(ch.link.telemetry.snapshot(time.monotonic())
                                     .servo_outputs_us, ch.vcfg))
        return out

    def _telemetry_ages_s(self, now: float, t: float) -> list[float]:
        """How long each vessel has been silent, in mission time (the one clock).

        Against real boats (speedup 1) that is wall time since its last message. Against a
        sped-up simulator, mission time is the simulator's own clock (:meth:`mission_time`),
        so a vessel is silent only if the simulation has moved on without it: a starved
        simulator (every clock stopped together) is not a lost link, and one silent for
        ``SIMULATOR_SILENT_WALL_S`` of wall time is (the clock falls back to the wall).
        """
        wall = [ch.link.seconds_since_last_message(now) for ch in self.vessels]
        if self.speedup <= 1.0 or self._clock_anchor is None:
            return [w * self.speedup for w in wall]
        return [w * self.speedup if vt is None else max(0.0, t - vt)
                for w, vt in zip(wall, (ch.vehicle_time_s() for ch in self.vessels),
                                 strict=True)]

    def _object_state(self, now: float) -> ObjectState | None:
        if self.tracker is None:
            return None
        snap = self.tracker.link.telemetry.snapshot(now)
        pose = snap.pose_world
        if pose is None or snap.position_time is None:
            return None
        if now - snap.position_time > self.object_timeout_s:
            return None
        vel = snap.velocity_world_mps if snap.velocity_world_mps is not None else np.zeros(2)
        rate = snap.yaw_rate_enu_radps or 0.0
        t_pose = (self.tracker.vehicle_time_s() if self.speedup > 1.0 else None)
        if t_pose is None:
            t_pose = self.mission_time(snap.position_time)
        return ObjectState(time_s=t_pose, pose_world=pose,
                           velocity_world=np.array([vel[0], vel[1], rate]), source="tracker")

    def apply(self, commands: Sequence[AddressedCommand]) -> None:
        """Each command through :func:`gcs.command_codec.encode`, then executed as its wire
        action: setpoints and throttle sent at once, acknowledged commands queued to the
        vessel's worker (an equal one still pending is dropped)."""
        if self._closed:
            return
        for index, cmd in commands:
            if not 0 <= index < len(self.vessels):
                raise ValueError(f"command for vessel index {index}: only "
                                 f"{len(self.vessels)} vessels")
            ch = self.vessels[index]
            assert ch.vcfg is not None
            action = encode(cmd, ch.vcfg)
            if action is not None:
                _EXECUTE[type(action)](ch, action)

    def close(self) -> None:
        """Zero throttle, HOLD (bounded ACK wait), close links. Idempotent."""
        if not self._close_guard.acquire(blocking=False):
            # someone is closing (or has closed); wait for it unless it is us (signal path)
            if not self._close_done.is_set() and not self._closing_here():
                self._close_done.wait(self.close_timeout_s + 3.0)
            return
        self._closer = threading.get_ident()
        self._closed = True
        try:
            self._safe_stop()
        finally:
            for ch in self._channels():
                ch.link.close()
            self._close_done.set()

    def _closing_here(self) -> bool:
        return self._closer == threading.get_ident()

    def _safe_stop(self) -> None:
        channels = self._channels()
        for ch in channels:
            ch.stop()
        for k in range(3):
            for ch in self.vessels:
                ch.commands.send_manual_control(0)
                # a boat still in GUIDED: stop on its own heading (a zero velocity vector
                # would turn it north until HOLD lands)
                pose = ch.link.telemetry.snapshot(time.monotonic()).pose_world
                if pose is not None:
                    ch.commands.send_heading_speed_ned(yaw_ned_from_theta_enu(float(pose[2])),
                                                       0.0)
            if k < 2:
                time.sleep(0.03)
        deadline = time.monotonic() + self.close_timeout_s
        per_try = max(0.2, min(self.cfg.gcs.command_timeout_s, self.close_timeout_s / 2.5))
        results: dict[str, CommandResult] = {}

        def hold(ch: _Channel) -> None:
            results[ch.name] = ch.commands.set_mode(
                "HOLD", timeout_s=per_try, retries=1, lock_timeout_s=per_try, urgent=True)

        threads = []
        for ch in self.vessels:
            if not ch.link.heard:
                continue
            th = threading.Thread(target=hold, args=(ch,), name=f"gcs-hold-{ch.name}",
                                  daemon=True)
            th.start()
            threads.append(th)
        for th in threads:
            th.join(max(0.0, deadline - time.monotonic()))
        for name, r in results.items():
            log.log(logging.INFO if r.accepted else logging.WARNING, "%s: HOLD on close: %s",
                    name, r.describe())
        self.hold_results = dict(results)  # issue 9: the status table's final modes
        for ch in channels:
            if ch.worker.is_alive() and ch.worker is not threading.current_thread():
                ch.worker.join(max(0.05, deadline - time.monotonic()))

    # --- status / helpers --------------------------------------------------------------------
    def counters(self) -> dict[str, VesselCounters]:
        """Per link (vessels, then the tracker): traffic and health counters."""
        out = {}
        for ch in self._channels():
            s = ch.link.stats()
            out[ch.name] = VesselCounters(
                name=ch.name, messages_rx=s.messages_rx, loss_percent=s.loss_percent,
                seconds_since_last=s.seconds_since_last,
                setpoints_sent=ch.commands.setpoints_sent,
                manual_controls_sent=ch.commands.manual_controls_sent,
                reconnects=s.reconnects)
        return out

    def link_stats(self) -> dict[str, dict[str, Any]]:
        """:meth:`counters` as plain dicts for the live status table (``loss_pct`` etc.)."""
        out: dict[str, dict[str, Any]] = {}
        for ch in self._channels():
            s: LinkStats = ch.link.stats()
            out[ch.name] = {
                "connected": s.connected,
                "messages_rx": s.messages_rx,
                "messages_lost": s.messages_lost,
                "loss_pct": s.loss_percent,
                "seconds_since_last": s.seconds_since_last,
                "reconnects": s.reconnects,
                "messages_tx": s.messages_tx,
                "setpoints_sent": ch.commands.setpoints_sent,
                "manual_controls_sent": ch.commands.manual_controls_sent,
                "signed": s.signed,
                "rejected_unsigned": s.rejected_unsigned,
                "rejected_bad_signature": s.rejected_bad_signature,
                "rejected_replayed": s.rejected_replayed,
                "other_systems_rx": s.other_systems_rx,
                "foreign_address_rx": s.foreign_address_rx,
                "telemetry_rejected": s.telemetry_rejected,
            }
        return out

    def wait_for_links(self, timeout_s: float, *, include_tracker: bool = True,
                       require_pose: bool = False) -> list[str]:
        """Poll until every link has been heard (and has a pose); the names still missing."""
        deadline = time.monotonic() + timeout_s
        while True:
            missing = []
            for ch in self._channels():
                if ch is self.tracker and not include_tracker:
                    continue
                ok = ch.link.heard
                if ok and require_pose:
                    ok = ch.link.telemetry.snapshot(time.monotonic()).pose_world is not None
                if not ok:
                    missing.append(ch.name)
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.02)

    def link(self, name: str) -> VesselLink:
        return self._channel(name).link

    def vessel_commands(self, name: str) -> VesselCommands:
        """Blocking command API of one vessel (for tools; not from the control loop)."""
        return self._channel(name).commands

    def vessel_params(self, name: str) -> VesselParams:
        return self._channel(name).params

    def read_safety_params(self, names: Sequence[str], *, link_timeout_s: float | None = None
                           ) -> dict[str, dict[str, float | None]]:
        """Each vessel's parameters ``names`` read over its link (PARAM_REQUEST_READ with
        retries, all vessels at once), after waiting up to ``link_timeout_s`` (default
        ``gcs.arm_timeout_s``) for the links; None for a parameter that never came back,
        and for every parameter of a vessel never heard (the pre-flight check,
        gcs/preflight.py)."""
        wait = self.cfg.gcs.arm_timeout_s if link_timeout_s is None else link_timeout_s
        self.wait_for_links(wait, include_tracker=False)

        def read(ch: _Channel) -> dict[str, float | None]:
            if not ch.link.heard:
                return dict.fromkeys(names)
            # a lossy radio: more tries than a command gets (10 tries through 20 % loss
            # each way fail once in ~25000 reads), still bounded
            params = VesselParams(ch.link, timeout_s=self.cfg.gcs.command_timeout_s,
                                  retries=max(9, self.cfg.gcs.command_retries))
            out: dict[str, float | None] = {}
            for n in names:
                pv = params.get(n)
                out[n] = None if pv is None else pv.value
            return out

        results: dict[str, dict[str, float | None]] = {}
        threads = [threading.Thread(target=lambda ch=ch: results.__setitem__(ch.name, read(ch)),
                                    name=f"gcs-params-{ch.name}", daemon=True)
                   for ch in self.vessels]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        return {ch.name: results.get(ch.name, dict.fromkeys(names)) for ch in self.vessels}

    def last_command_result(self, name: str) -> CommandResult | None:
        return self._channel(name).last_result

    def _channel(self, name: str) -> _Channel:
        for ch in self._channels():
            if ch.name == name:
                return ch
        raise KeyError(name)

    def __enter__(self) -> MavlinkFleetTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

