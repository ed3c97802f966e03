"""One vessel's (or the tracker's) MAVLink link as the fleet transport uses it.

A :class:`VesselChannel` is a :class:`gcs.link.VesselLink` plus its queue of command jobs
(run by the transport's :class:`gcs.command_pool.CommandPool`, in order) and the ground
station's side of the vessel's state: the latch belief, ready to arm,
refusal notes, reboots seen (its clock went back), its clock's offset to mission time and
the measured round trip. Acknowledged commands (:class:`gcs.command_codec.RunCommandLong`)
and telemetry-rate requests run on the pool's workers, so ACK waits, retries and timeouts never
block the control loop; :data:`EXECUTE` carries out each wire action of
:mod:`gcs.command_codec` over the link. Used by
:class:`gcs.transport_mavlink.MavlinkFleetTransport`.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from asv_interface.config import VesselConfig
from asv_interface.mavlink_vocab import (  # from pymavlink, not retyped
    MSG_ID_GPS_GLOBAL_ORIGIN,
    MSG_ID_HEARTBEAT,
    MSG_ID_LOCAL_POSITION_NED,
    MSG_ID_SERVO_OUTPUT_RAW,
)
from gcs.command_codec import (
    LatchWithoutGripper,
    RejectCommand,
    RunCommandLong,
    SendHeadingSpeed,
    SendThrottle,
    SendVelocity,
    command_outcome,
)
from gcs.command_pool import CommandPool
from gcs.commands import CommandResult, VesselCommands
from gcs.link import VesselLink
from gcs.params import VesselParams
from gcs.telemetry import gripper_servo_closed

if TYPE_CHECKING:
    from gcs.transport_mavlink import MavlinkFleetTransport

log = logging.getLogger("gcs.transport_mavlink")

SERVO_STREAM_HZ = 4.0  # the gripper servo's output, checked against the latch belief
FALLBACK_STREAM_FRACTION = 0.25  # of gcs.telemetry_hz, for LOCAL_POSITION_NED
RTT_SAMPLES = 7  # round trips kept per vessel (median)
RTT_PROBE_WALL_S = 2.0  # a heartbeat request this often measures the round trip
_STREAMS = "streams"  # worker job: (re)configure telemetry rates
_STOP = None


class VesselChannel:
    """One link plus its command jobs (run by a pool) and the transport-side vessel state."""

    def __init__(self, transport: MavlinkFleetTransport, index: int, name: str,
                 link: VesselLink, vcfg: VesselConfig | None, stream_ids: tuple[int, ...],
                 want_origin: bool, *, pool: CommandPool) -> None:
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
        self.jobs: collections.deque[Any] = collections.deque()
        self.pending: set[Any] = set()
        self.pool = pool
        self._retired = False  # its stop marker has run: no more jobs or idle passes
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
        self._rtt_median_s = 0.0  # of rtt_samples_s, kept by _note_rtt (read every tick)
        # (servo outputs, vcfg, servo_closed of them): gcs.fleet_observe, once per new output
        self.servo_memo: tuple[tuple[int, ...], VesselConfig | None, bool | None] | None = None
        self._last_rtt_probe = -1e9
        pool.add(self)
        link.add_connect_listener(self._on_connect)
        # the vehicle's own clock: (monotonic reception time, time_boot_ms / 1000) of the
        # newest message that carries one, and the offset that maps it to mission time
        self.vehicle_clock: tuple[float, float] | None = None
        self.vehicle_offset_s: float | None = None
        link.add_listener(self._on_message)

    def _on_message(self, msg: Any) -> None:  # receive loop: must not block
        tb = getattr(msg, "time_boot_ms", None)
        # (a plain int, the common case, decided by its type alone)
        if type(tb) is not int and (not isinstance(tb, int) or isinstance(tb, bool)):
            return
        now = time.monotonic()
        t_vehicle = tb / 1000.0
        clock, off = self.transport.clock, self.vehicle_offset_s
        if off is None:  # first message: align its clock with mission time
            off = self.vehicle_offset_s = clock.align_vehicle_clock(now, t_vehicle)
        else:
            vc = self.vehicle_clock
            if vc is not None and t_vehicle < vc[1] - 1.0:
                self._on_reboot(now, t_vehicle)
                off = self.vehicle_offset_s
                assert off is not None  # _on_reboot sets it
        self.vehicle_clock = (now, t_vehicle)
        self.link.vehicle_time_boot_ms = tb & 0xFFFFFFFF  # what setpoints are stamped with
        clock.note_vehicle_time(now, t_vehicle - off)

    def _on_reboot(self, now: float, t_vehicle: float) -> None:  # receive loop
        """Its clock went back: the autopilot rebooted. It comes back MANUAL, disarmed, with
        its gripper servo at its default (open), a new EKF origin and its default stream
        rates: count the boot, forget the latch, re-request origin and rates, and map its
        new clock to mission time on its own (it no longer shares the simulator's)."""
        with self.lock:
            self.boot_count += 1
            self.latched = False
        self.vehicle_offset_s = t_vehicle - self.transport.clock.mission_time(now)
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
        self.jobs.append(job)
        self.pool.schedule(self)
        return True

    def _on_connect(self, reconnected: bool) -> None:  # receive loop: must not block
        if reconnected:
            log.info("%s: link back after silence: re-requesting telemetry", self.name)
            self.link.telemetry.clear_origin()
        self.submit(_STREAMS)

    def set_note(self, text: str) -> None:
        with self.lock:
            self.note = (time.monotonic(), text)

    def stop(self) -> None:
        self.commands.cancel_pending(block=True)
        self.jobs.append(_STOP)  # after what is queued
        self.pool.schedule(self)

    # --- on a pool worker (gcs.command_pool) -------------------------------------------------
    def pool_has_jobs(self) -> bool:
        return bool(self.jobs) and not self._retired

    def pool_retired(self) -> bool:
        return self._retired

    def pool_run(self) -> None:
        """The next queued job (if any), then the idle work (RTT probe, origin request)."""
        if self._retired:
            return
        if self.jobs:
            job = self.jobs.popleft()
            if job is _STOP:
                self._retired = True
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
        return self._rtt_median_s

    def _note_rtt(self, r: CommandResult) -> None:
        if r.result is not None and r.attempts == 1:
            with self.lock:
                self.rtt_samples_s.append(r.elapsed_s * self.transport.speedup)
                samples = sorted(self.rtt_samples_s)
                self._rtt_median_s = samples[len(samples) // 2]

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
            # quarter of the rate it costs the receive loop (and the GIL) a quarter as much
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


def servo_closed(servo_us: tuple[int, ...], vcfg: VesselConfig | None) -> bool | None:
    if vcfg is None or not vcfg.has_gripper or not vcfg.gripper_servo_channel:
        return None
    return gripper_servo_closed(servo_us, vcfg.gripper_servo_channel, vcfg.gripper_grab_pwm,
                                vcfg.gripper_release_pwm)


# --- wire actions (gcs.command_codec) over one vessel's link -----------------------------------
def _send_velocity(ch: VesselChannel, a: SendVelocity) -> None:
    ch.commands.send_velocity_ned(a.north_mps, a.east_mps)


def _send_heading_speed(ch: VesselChannel, a: SendHeadingSpeed) -> None:
    ch.commands.send_heading_speed_ned(a.yaw_ned_rad, a.speed_mps)


def _send_throttle(ch: VesselChannel, a: SendThrottle) -> None:
    ch.commands.send_manual_control(a.z)


def _run_command_long(ch: VesselChannel, a: RunCommandLong) -> None:
    ch.submit(a)  # the worker sends it and waits for the ACK


def _latch_without_gripper(ch: VesselChannel, a: LatchWithoutGripper) -> None:
    with ch.lock:  # no gripper: it holds on by thrust alone
        ch.latched = a.grab


def _reject(ch: VesselChannel, a: RejectCommand) -> None:
    ch.set_note(a.reason)


EXECUTE: dict[type, Callable[[VesselChannel, Any], None]] = {
    SendVelocity: _send_velocity,
    SendHeadingSpeed: _send_heading_speed,
    SendThrottle: _send_throttle,
    RunCommandLong: _run_command_long,
    LatchWithoutGripper: _latch_without_gripper,
    RejectCommand: _reject,
}


__all__ = ["EXECUTE", "VesselChannel", "servo_closed"]
