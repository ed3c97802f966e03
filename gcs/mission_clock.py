"""The ground station's mission clock against MAVLink vehicles (no sockets, no threads).

Against real boats (speedup 1) mission time is wall time since the transport started.
Against a simulator running ``speedup`` times faster than real time it is the
*simulator's* clock (the ``time_boot_ms`` its systems share), carried forward between
messages by wall time x speedup, at most :data:`CLOCK_CARRY_S`: a busy host makes the
simulation slip behind wall time x speedup, and with its own clock the mission's times,
speeds, schedules and timeouts stay those of the boats. Used by
:class:`gcs.transport_mavlink.MavlinkFleetTransport`.
"""

from __future__ import annotations

import threading
import time

SIMULATOR_SILENT_WALL_S = 2.0  # a sped-up simulator silent this long (wall) has gone
CLOCK_CARRY_S = 0.5  # the simulator's clock is carried forward at most this far (mission s)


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


class MissionClock:
    """Mission time from the monotonic clock and the vehicles' own timestamps."""

    def __init__(self, speedup: float = 1.0) -> None:
        self.speedup = float(speedup)
        self._t0 = time.monotonic()
        self._lock = threading.Lock()
        self._anchor: tuple[float, float] | None = None  # (monotonic, mission time)
        self._offset_s: float | None = None

    @property
    def anchored(self) -> bool:
        """Whether a vehicle's timestamp has been seen (the simulator's clock is known)."""
        return self._anchor is not None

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
        anchor = self._anchor
        if self.speedup <= 1.0 or anchor is None:
            return wall_based
        rx, vt = anchor
        return vt + simulator_clock_carry_s(t - rx, self.speedup)

    def align_vehicle_clock(self, monotonic_s: float, vehicle_time_s: float) -> float:
        """The offset mapping a vehicle's clock to mission time (vehicle - offset). A
        sped-up simulator's systems share one clock, hence one offset, set by the first."""
        with self._lock:
            if self.speedup > 1.0 and self._offset_s is not None:
                return self._offset_s
            off = vehicle_time_s - self.mission_time(monotonic_s)
            if self.speedup > 1.0:
                self._offset_s = off
            return off

    def note_vehicle_time(self, monotonic_s: float, mission_time_s: float) -> None:
        with self._lock:
            a = self._anchor
            if a is None or mission_time_s >= a[1]:
                self._anchor = (monotonic_s, mission_time_s)


__all__ = ["CLOCK_CARRY_S", "SIMULATOR_SILENT_WALL_S", "MissionClock", "simulator_clock_carry_s"]
