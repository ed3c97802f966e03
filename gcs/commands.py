"""Commands to one vehicle over its :class:`gcs.link.VesselLink`.

Acknowledged commands (COMMAND_LONG -> COMMAND_ACK): each call blocks its caller (run them
on a worker thread, never the control loop) until an ACK with a final result arrives, the
per-attempt ``timeout_s`` passes ``retries`` + 1 times (each resend has ``confirmation``
incremented, as MAVLink specifies), or :meth:`VesselCommands.cancel_pending` is called.
MAV_RESULT_IN_PROGRESS extends the wait. The result carries the autopilot's STATUSTEXTs
received while the command was in flight (e.g. "Arm: Gyros/Accels inconsistent"); after a
refusal without one, it waits up to ``statustext_grace_s`` for the reason to arrive.

Fire-and-forget senders (no ACK exists): GUIDED velocity setpoints and MANUAL_CONTROL.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any

from asv_interface.mavlink_fast import MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED
from asv_interface.mavlink_vocab import (
    ARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_GRIPPER,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_FRAME_LOCAL_NED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_NAMES,
    TYPE_MASK_VELOCITY_ONLY,
    TYPE_MASK_VELOCITY_YAW,
)
from gcs.link import MAVLinkMessage, VesselLink
from gcs.telemetry import merge_statustexts, rover_mode_number

COMMAND_NAMES: dict[int, str] = {
    MAV_CMD_DO_SET_MODE: "set mode",
    MAV_CMD_DO_GRIPPER: "gripper",
    MAV_CMD_COMPONENT_ARM_DISARM: "arm/disarm",
    MAV_CMD_SET_MESSAGE_INTERVAL: "set message interval",
    MAV_CMD_REQUEST_MESSAGE: "request message",
}


@dataclass(frozen=True)
class CommandResult:
    """Outcome of one acknowledged command."""

    command: int
    accepted: bool
    result: int | None  # MAV_RESULT; None: no final ACK (timed out or cancelled)
    attempts: int
    elapsed_s: float
    status_texts: tuple[str, ...] = ()
    cancelled: bool = False

    @property
    def timed_out(self) -> bool:
        return self.result is None and not self.cancelled

    @property
    def result_name(self) -> str:
        if self.result is None:
            return "CANCELLED" if self.cancelled else "TIMEOUT"
        return MAV_RESULT_NAMES.get(self.result, str(self.result))

    @property
    def status_text(self) -> str:
        """The last STATUSTEXT received around the command ("" if none)."""
        return self.status_texts[-1] if self.status_texts else ""

    def describe(self) -> str:
        """One line for a status column, e.g. ``arm/disarm: FAILED (Arm: ...)``."""
        what = COMMAND_NAMES.get(self.command, f"command {self.command}")
        if self.timed_out:
            return f"{what}: no response after {self.attempts} tries"
        tail = f" ({self.status_text})" if self.status_text and not self.accepted else ""
        return f"{what}: {self.result_name}{tail}"


class VesselCommands:
    """Acknowledged commands and setpoint senders for one vessel."""

    def __init__(
        self,
        link: VesselLink,
        *,
        timeout_s: float = 1.5,
        retries: int = 3,
        statustext_grace_s: float = 0.3,
    ) -> None:
        self.link = link
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.statustext_grace_s = float(statustext_grace_s)
        self._lock = threading.Lock()  # one acknowledged command in flight per link
        self._cancel_gen = 0
        self._blocked = False  # after cancel_pending(block=True): only urgent commands run
        self._active: list[Any] = []
        self._active_lock = threading.Lock()
        self.setpoints_sent = 0
        self.manual_controls_sent = 0

    # --- acknowledged commands ---------------------------------------------------------------
    def command_long(
        self,
        command: int,
        params: tuple[float, ...] = (),
        *,
        timeout_s: float | None = None,
        retries: int | None = None,
        lock_timeout_s: float | None = None,
        urgent: bool = False,
        statustext_grace_s: float | None = None,
    ) -> CommandResult:
        """Send COMMAND_LONG and wait for its final COMMAND_ACK (see module docstring).

        ``urgent`` commands run even after ``cancel_pending(block=True)`` (the safe stop).
        """
        p = [float(x) for x in params][:7]
        p += [0.0] * (7 - len(p))
        timeout = self.timeout_s if timeout_s is None else float(timeout_s)
        tries = 1 + max(0, self.retries if retries is None else int(retries))
        start = time.monotonic()
        gen = self._cancel_gen
        if self._blocked and not urgent:
            return CommandResult(command, False, None, 0, 0.0, cancelled=True)
        acquired = self._lock.acquire(timeout=-1 if lock_timeout_s is None else lock_timeout_s)
        if not acquired:
            return CommandResult(command, False, None, 0, time.monotonic() - start,
                                 cancelled=True)
        try:
            if self._blocked and not urgent:
                return CommandResult(command, False, None, 0, 0.0, cancelled=True)
            grace = self.statustext_grace_s if statustext_grace_s is None else statustext_grace_s
            return self._command_long_locked(command, p, timeout, tries, start, gen, grace)
        finally:
            self._lock.release()

    def _command_long_locked(self, command: int, p: list[float], timeout: float, tries: int,
                             start: float, gen: int, grace: float) -> CommandResult:
        link = self.link
        target, gcs = link.target_sysid, link.gcs_sysid

        def is_ack(m: MAVLinkMessage) -> bool:
            if m.get_type() != "COMMAND_ACK" or m.command != command:
                return False
            tsys = getattr(m, "target_system", 0)  # MAVLink 2 extension; 0 when absent
            return tsys in (0, gcs)

        def is_text(m: MAVLinkMessage) -> bool:
            return m.get_type() == "STATUSTEXT"

        with link.waiter(is_ack) as acks, link.waiter(is_text) as texts:
            with self._active_lock:
                self._active += [acks, texts]
            try:
                result: int | None = None
                attempts = 0
                cancelled = False
                for attempt in range(tries):
                    if gen != self._cancel_gen or link.closed:
                        cancelled = True
                        break
                    attempts += 1
                    link.send(link.mav.command_long_encode(
                        target, link.target_compid, command, attempt & 0xFF, *p))
                    deadline = time.monotonic() + timeout
                    while True:
                        ack = acks.wait(deadline - time.monotonic())
                        if ack is None:
                            break
                        if int(ack.result) == MAV_RESULT_IN_PROGRESS:
                            deadline = time.monotonic() + timeout
                            continue
                        result = int(ack.result)
                        break
                    if result is not None:
                        break
                    if acks.interrupted:
                        cancelled = True
                        break
                raw = texts.drain()
                if (result is not None and result != MAV_RESULT_ACCEPTED and not raw
                        and not acks.interrupted and grace > 0):
                    m = texts.wait(grace)
                    if m is not None:
                        time.sleep(0.01)  # let the rest of a chunked text arrive
                        raw = [m, *texts.drain()]
                collected = merge_statustexts(raw)
            finally:
                with self._active_lock:
                    for w in (acks, texts):
                        if w in self._active:
                            self._active.remove(w)
        return CommandResult(
            command=command, accepted=result == MAV_RESULT_ACCEPTED, result=result,
            attempts=attempts, elapsed_s=time.monotonic() - start,
            status_texts=tuple(collected), cancelled=cancelled and result is None,
        )

    def cancel_pending(self, *, block: bool = False) -> None:
        """Abort the command in flight (and any already waiting for the lock) now.

        With ``block``, later non-urgent commands return "cancelled" at once (shutdown).
        """
        if block:
            self._blocked = True
        self._cancel_gen += 1
        with self._active_lock:
            active = list(self._active)
        for w in active:
            w.interrupt()

    def set_mode(self, mode: str | int, **kw: Any) -> CommandResult:
        """MAV_CMD_DO_SET_MODE (param1 = CUSTOM_MODE_ENABLED, param2 = Rover mode number)."""
        number = rover_mode_number(mode) if isinstance(mode, str) else int(mode)
        return self.command_long(MAV_CMD_DO_SET_MODE,
                                 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number), **kw)

    def arm(self, arm: bool = True, *, force: bool = False, **kw: Any) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM (param2 = 21196 skips the checks: use with care)."""
        return self.command_long(MAV_CMD_COMPONENT_ARM_DISARM,
                                 (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0), **kw)

    def gripper(self, grab: bool, *, instance: int = 1, **kw: Any) -> CommandResult:
        """MAV_CMD_DO_GRIPPER (param1 = instance, param2 = 1 grab / 0 release)."""
        return self.command_long(MAV_CMD_DO_GRIPPER, (instance, 1.0 if grab else 0.0), **kw)

    def set_message_interval(self, msg_id: int, hz: float, **kw: Any) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ``hz`` > 0 a rate, 0 the default, < 0 disable."""
        if hz > 0:
            interval_us = 1e6 / hz
        elif hz == 0:
            interval_us = 0.0
        else:
            interval_us = -1.0
        return self.command_long(MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us), **kw)

    def request_message(self, msg_id: int, *params: float, **kw: Any) -> CommandResult:
        """MAV_CMD_REQUEST_MESSAGE: send ``msg_id`` once (params 2..7 message-specific)."""
        return self.command_long(MAV_CMD_REQUEST_MESSAGE, (msg_id, *params), **kw)

    # --- fire-and-forget ---------------------------------------------------------------------
    def send_velocity_ned(self, vn_mps: float, ve_mps: float,
                          max_speed_mps: float | None = None) -> bool:
        """GUIDED velocity setpoint: SET_POSITION_TARGET_LOCAL_NED, velocity only.

        A velocity vector does not depend on the frame's origin, so the vessel's own EKF
        origin does not matter here (position setpoints would be in that frame). What goes
        out is finite and no faster than ``max_speed_mps`` (the direction is kept); a
        non-finite component is not sent at all (False): a zero vector would make Rover
        steer north (docs/ardupilot_behaviour.md).
        """
        try:
            finite = math.isfinite(float(vn_mps)) and math.isfinite(float(ve_mps))
        except (TypeError, ValueError):
            finite = False
        if not finite:
            return False
        vn_mps, ve_mps = bounded_velocity(vn_mps, ve_mps, max_speed_mps)
        ok = _send_position_target(self.link, TYPE_MASK_VELOCITY_ONLY, float(vn_mps),
                                   float(ve_mps), 0.0)
        if ok:
            self.setpoints_sent += 1
        return ok

    def send_heading_speed_ned(self, yaw_ned_rad: float, speed_mps: float,
                               max_speed_mps: float | None = None) -> bool:
        """GUIDED heading + signed speed: SET_POSITION_TARGET_LOCAL_NED, velocity + yaw.

        Rover uses |v| as the speed and the sign of vx as its direction (< 0 astern), and
        the yaw field as the heading, so vx = speed, vy = 0 whatever the heading is. A
        non-finite heading is not sent (False); the speed is finite (else 0) and within
        ``max_speed_mps`` by construction.
        """
        if not math.isfinite(float(yaw_ned_rad)):
            return False
        yaw_ned_rad = math.remainder(float(yaw_ned_rad), 2.0 * math.pi)
        speed_mps = float(speed_mps) if math.isfinite(float(speed_mps)) else 0.0
        if max_speed_mps is not None:
            speed_mps = max(-max_speed_mps, min(max_speed_mps, speed_mps))
        ok = _send_position_target(self.link, TYPE_MASK_VELOCITY_YAW, float(speed_mps), 0.0,
                                   float(yaw_ned_rad))
        if ok:
            self.setpoints_sent += 1
        return ok

    def send_manual_control(self, z: int, y: int = 0) -> bool:
        """MANUAL_CONTROL to the vessel: z throttle (-1000..1000), y steering (0 neutral).

        Rover only obeys this from sysid SYSID_MYGCS (255 by default): the link's sysid.
        """
        link = self.link
        # an int in range (the codec's throttle, neutral steering) is its own bounded value
        zi = z if type(z) is int and -1000 <= z <= 1000 else _bounded_int(z, 1000)
        yi = 0 if type(y) is int and y == 0 else _bounded_int(y, 1000)
        target = link.target_sysid
        ok = link.send_fields(
            MANUAL_CONTROL, (0, yi, zi, 0, 0, target, *_ZEROS_10),
            lambda: link.mav.manual_control_encode(target, 0, yi, zi, 0, 0))
        if ok:
            self.manual_controls_sent += 1
        return ok


_ZEROS_10 = (0,) * 10  # MANUAL_CONTROL's extension fields (buttons2 .. aux6)


def _send_position_target(link: VesselLink, type_mask: int, vx: float, vy: float,
                          yaw: float) -> bool:
    """SET_POSITION_TARGET_LOCAL_NED (velocity, and yaw if the mask says so)."""
    t_ms, target, comp = link.setpoint_time_boot_ms(), link.target_sysid, link.target_compid
    return link.send_fields(
        SET_POSITION_TARGET_LOCAL_NED,
        (t_ms, 0.0, 0.0, 0.0, vx, vy, 0.0, 0.0, 0.0, 0.0, yaw, 0.0, type_mask, target, comp,
         MAV_FRAME_LOCAL_NED),
        lambda: link.mav.set_position_target_local_ned_encode(
            t_ms, target, comp, MAV_FRAME_LOCAL_NED, type_mask, 0.0, 0.0, 0.0, vx, vy, 0.0,
            0.0, 0.0, 0.0, yaw, 0.0))


def _bounded_int(v: Any, limit: int) -> int:
    """``v`` as an int in [-limit, limit]; non-finite or non-numeric -> 0 (neutral).

    >>> _bounded_int(float("nan"), 1000), _bounded_int(3.4e38, 1000), _bounded_int(-7.9, 1000)
    (0, 1000, -7)
    """
    try:
        f = float(v)
    except (TypeError, ValueError):
        return 0
    if not math.isfinite(f):
        return 0
    return int(max(-limit, min(limit, int(f))))


def bounded_velocity(vn: Any, ve: Any, max_speed_mps: float | None) -> tuple[float, float]:
    """A velocity that is finite and at most ``max_speed_mps`` long (direction kept).

    >>> [round(v, 9) for v in bounded_velocity(3.0, 4.0, 2.0)]
    [1.2, 1.6]
    >>> bounded_velocity(float("inf"), 1.0, 2.0)
    (0.0, 0.0)
    """
    try:
        a, b = float(vn), float(ve)
    except (TypeError, ValueError):
        return 0.0, 0.0
    if not (math.isfinite(a) and math.isfinite(b)):
        return 0.0, 0.0
    if max_speed_mps is not None:
        limit = max(0.0, float(max_speed_mps)) if math.isfinite(max_speed_mps) else 0.0
        n = math.hypot(a, b)
        if n > limit:
            scale = limit / n if n > 0 else 0.0
            a, b = a * scale, b * scale
    return a, b


__all__ = ["CommandResult", "VesselCommands"]
