"""The fleet's state in shared memory, for the endpoint workers of ``--workers K``.

The owner process (physics + autopilots, :mod:`vehicle_sim.worker_server`) publishes,
every telemetry tick, one float64 row per vessel (pose, velocity, yaw rate, mode, armed,
system status, boot count and time, GPS / start-up times, radio silence, servo outputs,
gripper, throttle, EKF origin, home) plus the object and the simulation time into a
:class:`StateBoard` under a sequence lock (the writer makes the sequence odd while it
writes; a reader retries until it saw the same even number before and after its copy).
An endpoint worker (:mod:`vehicle_sim.sim_worker`) reads a snapshot into a
:class:`MirrorWorld` and one :class:`MirrorAutopilot` per vessel: read-only stand-ins with
the accessors :class:`~vehicle_sim.mavlink_telemetry.TelemetryEncoder` and
:class:`~vehicle_sim.mavlink_endpoint.Endpoint` use, returning the same floats (a float64
round trip is exact), so the frames a worker sends are the ones the single process sends
from the same state. No sockets here.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from vehicle_sim.autopilot import RoverAutopilot
from vehicle_sim.world import World

# one vessel row (float64); NaN = None
POSE, VEL, YAW_RATE = slice(0, 3), slice(3, 5), 5
MODE, ARMED, STATUS, BOOT_COUNT, BOOT_TIME, GPS_FIX, STARTUP = 6, 7, 8, 9, 10, 11, 12
RADIO_DOWN, CH1, CH3, GRIP_CH, GRIP_PWM, THROTTLE = 13, 14, 15, 16, 17, 18
EKF, HOME = slice(19, 21), slice(21, 23)
ROW = 23
HEADER = 2  # sequence, simulation time
OBJECT = 6  # object pose, object velocity


def _opt_xy(v: np.ndarray | None) -> tuple[float, float]:
    return (math.nan, math.nan) if v is None else (float(v[0]), float(v[1]))


def gripper_key(ap: RoverAutopilot) -> tuple[int, bool, int]:
    """What :meth:`~vehicle_sim.autopilot.RoverAutopilot.gripper_servo` follows (its
    parameters' version, whether the gripper is configured, its PWM)."""
    return ap.params.version, ap._gripper_configured, ap._gripper_pwm


def vessel_row(world: World, ap: RoverAutopilot, i: int,
               grip_cache: dict[int, tuple[Any, Any]] | None = None) -> list[float]:
    """Vessel ``i``'s row (see the layout constants); ``grip_cache`` keeps each vessel's
    ``gripper_servo()`` while :func:`gripper_key` says it is unchanged (it scans 16
    parameters)."""
    x, y = world.vessel_xy(i)  # (the same floats as vessel_pose(i), without the array)
    vx, vy = world.vessel_velocity_xy(i)
    if grip_cache is None:
        grip = ap.gripper_servo()
    else:
        key = gripper_key(ap)
        kept = grip_cache.get(i)
        if kept is None or kept[0] != key:
            kept = grip_cache[i] = (key, ap.gripper_servo())
        grip = kept[1]
    ch1, ch3 = ap.servo_outputs()
    down = ap.radio_down_until_s
    return [
        float(x), float(y), world.vessel_theta(i), float(vx), float(vy),
        float(world.vessel_yaw_rate(i)), float(ap.mode), float(ap.armed),
        float(ap.system_status), float(ap.boot_count), float(ap.boot_time_s),
        float(ap._gps_fix_s), float(ap.startup_delay_s),
        math.nan if down is None else float(down), float(ch1), float(ch3),
        math.nan if grip is None else float(grip[0]),
        math.nan if grip is None else float(grip[1]), float(ap.throttle_fraction),
        *_opt_xy(ap.ekf_origin_world), *_opt_xy(ap.home_world),
    ]


class StateBoard:
    """``n`` vessel rows + the object + a header in one shared-memory block."""

    def __init__(self, n: int, name: str | None = None) -> None:
        self.n = n
        size = 8 * (HEADER + OBJECT + n * ROW)
        self.owner = name is None
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=size)
        else:
            # (a spawned worker shares the owner's resource tracker: its registration of the
            # block is the owner's, which unlinks it - or the tracker, if the owner is killed)
            self.shm = shared_memory.SharedMemory(name=name)
        buf = np.ndarray((HEADER + OBJECT + n * ROW,), dtype=np.float64, buffer=self.shm.buf)
        self._all = buf
        self._body = buf[HEADER:]
        self.retries = 0
        self._grip: dict[int, tuple[Any, Any]] = {}

    @property
    def name(self) -> str:
        return self.shm.name

    def publish(self, world: World, autopilots: Sequence[RoverAutopilot], now_s: float) -> None:
        """Write one snapshot (the writer side of the sequence lock)."""
        rows: list[float] = [*map(float, world.object_pose), *map(float, world.object_velocity)]
        for i, ap in enumerate(autopilots):
            rows.extend(vessel_row(world, ap, i, self._grip))
        data = np.array(rows, dtype=np.float64)
        a = self._all
        a[0] += 1.0  # odd: writing
        self._body[:] = data
        a[1] = now_s
        a[0] += 1.0  # even: done

    def read(self) -> tuple[float, list[float], list[list[float]]]:
        """(simulation time, object pose + velocity, vessel rows) of one whole snapshot."""
        a = self._all
        while True:
            seq = a[0]
            if seq % 2.0 == 0.0:
                body = self._body.copy()
                now = float(a[1])
                if a[0] == seq:
                    break
            self.retries += 1
        rows = body[OBJECT:].reshape(self.n, ROW).tolist()
        return now, body[:OBJECT].tolist(), rows

    def close(self) -> None:
        del self._all, self._body
        self.shm.close()
        if self.owner:
            self.shm.unlink()


class MirrorWorld:
    """The :class:`~vehicle_sim.world.World` accessors telemetry uses, from a snapshot."""

    def __init__(self, n: int) -> None:
        self.rows: list[list[float]] = [[math.nan] * ROW for _ in range(n)]
        self.time_s = 0.0
        self.object_pose = np.zeros(3)
        self.object_velocity = np.zeros(3)

    def load(self, now_s: float, obj: list[float], rows: list[list[float]]) -> None:
        self.time_s = now_s
        self.object_pose = np.array(obj[:3])
        self.object_velocity = np.array(obj[3:6])
        self.rows = rows

    @property
    def vessel_count(self) -> int:
        return len(self.rows)

    def vessel_pose(self, i: int) -> np.ndarray:
        return np.array(self.rows[i][POSE])

    def vessel_xy(self, i: int) -> tuple[float, float]:
        r = self.rows[i]
        return r[0], r[1]

    def vessel_theta(self, i: int) -> float:
        return self.rows[i][2]

    def vessel_velocity(self, i: int) -> np.ndarray:
        return np.array(self.rows[i][VEL])

    def vessel_velocity_xy(self, i: int) -> tuple[float, float]:
        r = self.rows[i]
        return r[3], r[4]

    def vessel_yaw_rate(self, i: int) -> float:
        return self.rows[i][YAW_RATE]


def _xy_or_none(r: list[float], s: slice) -> np.ndarray | None:
    x, y = r[s]
    return None if math.isnan(x) else np.array([x, y])


class MirrorAutopilot:
    """The read side of a :class:`~vehicle_sim.autopilot.RoverAutopilot` (what telemetry
    and the endpoint ask), from vessel ``index``'s row of ``world``. A GCS heartbeat is
    handed to ``on_heartbeat`` (the worker forwards it to the owner); status texts are the
    owner's, so there are none here."""

    has_status_texts = False

    def __init__(self, world: MirrorWorld, index: int,
                 on_heartbeat: Callable[[int, int], None] | None = None) -> None:
        self._world = world
        self.index = index
        self._on_heartbeat = on_heartbeat

    @property
    def _r(self) -> list[float]:
        return self._world.rows[self.index]

    def gcs_heartbeat(self, sender_sysid: int, now_s: float) -> None:
        if self._on_heartbeat is not None:
            self._on_heartbeat(self.index, sender_sysid)

    def pop_status_texts(self) -> list[tuple[int, str]]:
        return []

    @property
    def mode(self) -> int:
        return int(self._r[MODE])

    @property
    def armed(self) -> bool:
        return bool(self._r[ARMED])

    @property
    def system_status(self) -> int:
        return int(self._r[STATUS])

    @property
    def boot_count(self) -> int:
        return int(self._r[BOOT_COUNT])

    @property
    def radio_down_until_s(self) -> float | None:
        v = self._r[RADIO_DOWN]
        return None if math.isnan(v) else v

    def radio_up(self, now_s: float) -> bool:
        until = self.radio_down_until_s
        return until is None or now_s >= until

    def time_since_boot_s(self, now_s: float) -> float:
        return max(0.0, now_s - self._r[BOOT_TIME])

    def time_boot_ms(self, now_s: float) -> int:
        return int(round(self.time_since_boot_s(now_s) * 1000.0)) & 0xFFFFFFFF

    def gps_ok(self, now_s: float) -> bool:
        return self.time_since_boot_s(now_s) >= self._r[GPS_FIX]

    def startup_complete(self, now_s: float) -> bool:
        return self.time_since_boot_s(now_s) >= self._r[STARTUP]

    def servo_outputs(self) -> tuple[int, int]:
        r = self._r
        return int(r[CH1]), int(r[CH3])

    def gripper_servo(self) -> tuple[int, int] | None:
        r = self._r
        return None if math.isnan(r[GRIP_CH]) else (int(r[GRIP_CH]), int(r[GRIP_PWM]))

    @property
    def throttle_fraction(self) -> float:
        return self._r[THROTTLE]

    @property
    def ekf_origin_world(self) -> np.ndarray | None:
        return _xy_or_none(self._r, EKF)

    @property
    def home_world(self) -> np.ndarray | None:
        return _xy_or_none(self._r, HOME)


def stand_in(obj: object) -> Any:
    """``obj`` where a World / autopilot / socket is typed: a mirror has every accessor its
    readers use (None: a socket the owner's relay endpoints never touch)."""
    return obj


__all__ = ["MirrorAutopilot", "MirrorWorld", "StateBoard", "stand_in", "vessel_row"]
