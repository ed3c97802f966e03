"""Thread-safe telemetry cache of one MAVLink vehicle (an ASV or the object tracker).

The link's receive thread calls :meth:`TelemetryCache.update` with every message from its
vehicle; any thread takes a consistent :meth:`TelemetryCache.snapshot`. Raw MAVLink values
are kept as received and turned into the paper (world ENU) frame once per message, through
:mod:`asv_interface.frames` only: on the receive side, as each message that changes what the
control tick's ``observe`` reads arrives (the view the cache keeps for it,
:func:`gcs.telemetry_fleet.cache_view`), else when first read:

- position: GLOBAL_POSITION_INT lat/lon -> world ENU via the world's ``GeodeticOrigin``;
  when that is missing (or older than ``fallback_after_s`` while LOCAL_POSITION_NED keeps
  coming), LOCAL_POSITION_NED through *this vehicle's own* EKF origin (GPS_GLOBAL_ORIGIN ->
  ``LocalNedFrame``). Real boats each have their own EKF origin; none is assumed shared.
- heading: the more recent of ATTITUDE.yaw and GLOBAL_POSITION_INT.hdg (NED, clockwise
  from north) -> theta (ENU, counter-clockwise from east).
- velocity: GLOBAL_POSITION_INT vx/vy (cm/s NED), else LOCAL_POSITION_NED vx/vy (m/s NED).

Every field used is checked at this boundary (:mod:`gcs.telemetry_checks`): finite and in
its documented range (latitude/longitude, heading centidegrees, yaw within +-2 pi, speeds
and yaw rates no boat reaches, positions within 50 km of the world origin). A message that fails is
dropped and counted in :attr:`TelemetryCache.rejected` (by message type), never raised:
one bad number must neither crash the ground station nor move its view of a vessel.

Times are ``time.monotonic()`` seconds of reception.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from asv_interface.frames import (
    GeodeticOrigin,
    LocalNedFrame,
    e7_to_degrees,
    enu_from_ned,
    enu_velocity_from_ned_cm_s,
    yaw_rate_enu_from_ned,
)
from asv_interface.mavlink_vocab import (
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_TYPE_GCS,
    ROVER_MODE_NAMES,
    ROVER_MODE_NUMBERS,
)
from gcs.telemetry_checks import CHECKS, MAX_LOCAL_M
from gcs.telemetry_fleet import (
    CachedView,
    cache_view,
    cache_view_after_attitude,
    cache_view_after_fix,
    fleet_views,
    heading_rad,
)

#: the messages that change what observe reads (gcs.telemetry_fleet.cache_view)
_VIEW_TYPES = frozenset({"ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "LOCAL_POSITION_NED",
                         "GPS_GLOBAL_ORIGIN", "STATUSTEXT", "SERVO_OUTPUT_RAW"})


def rover_mode_name(custom_mode: int) -> str:
    """ArduPilot Rover ``custom_mode`` -> mode name (``MODE_<n>`` if unknown).

    >>> rover_mode_name(15), rover_mode_name(2)
    ('GUIDED', 'MODE_2')
    """
    return ROVER_MODE_NAMES.get(int(custom_mode), f"MODE_{int(custom_mode)}")


def rover_mode_number(mode_name: str) -> int:
    """Mode name (case-insensitive) -> Rover ``custom_mode``; ValueError if unknown.

    >>> rover_mode_number("hold")
    4
    """
    try:
        return ROVER_MODE_NUMBERS[mode_name.strip().upper()]
    except KeyError:
        raise ValueError(
            f"unknown Rover mode {mode_name!r} (one of {sorted(ROVER_MODE_NUMBERS)})"
        ) from None


@dataclass(frozen=True)
class StatusText:
    time: float  # monotonic seconds of reception
    severity: int
    text: str
    chunk_id: int = 0  # MAVLink 2 STATUSTEXT.id: != 0 for a text sent in 50-char chunks


def merge_statustexts(msgs: list[Any]) -> list[str]:
    """STATUSTEXT messages -> texts, joining MAVLink 2 chunks (same ``id``, chunk_seq > 0)."""
    out: list[str] = []
    last_id = 0
    for m in msgs:
        cid, seq = int(getattr(m, "id", 0) or 0), int(getattr(m, "chunk_seq", 0) or 0)
        if cid and seq > 0 and out and cid == last_id:
            out[-1] += str(m.text)
        else:
            out.append(str(m.text))
        last_id = cid
    return out


@dataclass(frozen=True)
class TelemetrySnapshot:
    """One vehicle's state at ``time`` (monotonic), world quantities in the paper frame."""

    time: float
    messages: int = 0  # messages seen by the cache
    # HEARTBEAT
    heartbeat_time: float | None = None
    mav_type: int | None = None
    autopilot: int | None = None
    custom_mode: int | None = None
    mode: str = "UNKNOWN"
    armed: bool = False
    system_status: int | None = None
    # position / attitude in the world (paper) frame
    position_world_m: np.ndarray | None = None  # [x east, y north]
    position_source: str | None = None  # "global" | "local"
    position_time: float | None = None
    theta_rad: float | None = None
    heading_time: float | None = None
    velocity_world_mps: np.ndarray | None = None  # [east, north]
    yaw_rate_enu_radps: float | None = None  # theta-dot (CCW positive), from ATTITUDE
    # raw geodetic
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_m: float | None = None
    global_time: float | None = None
    # this vehicle's own EKF origin and its local position in it
    ekf_origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m
    local_ned_m: np.ndarray | None = None  # [north, east, down]
    local_time: float | None = None
    # misc
    status_texts: tuple[StatusText, ...] = ()
    sys_status: dict[str, Any] = field(default_factory=dict)
    servo_outputs_us: tuple[int, ...] = ()

    @property
    def pose_world(self) -> np.ndarray | None:
        """[x_m, y_m, theta_rad] in the paper frame, or None until position and heading exist."""
        if self.position_world_m is None or self.theta_rad is None:
            return None
        return np.array([self.position_world_m[0], self.position_world_m[1], self.theta_rad])

    @property
    def last_status_text(self) -> StatusText | None:
        return self.status_texts[-1] if self.status_texts else None


class TelemetryCache:
    """Latest telemetry of one vehicle; ``update`` from one thread, ``snapshot`` from any."""

    def __init__(
        self,
        world_origin: GeodeticOrigin | None = None,
        *,
        autopilot_compid: int | None = 1,
        status_text_history: int = 8,
        fallback_after_s: float = 1.0,
    ) -> None:
        self.world_origin = world_origin
        self.autopilot_compid = autopilot_compid
        self.fallback_after_s = fallback_after_s
        self._lock = threading.Lock()
        self._messages = 0
        self._hb: Any = None
        self._hb_time: float | None = None
        self._gpi: Any = None
        self._gpi_time: float | None = None
        self._att: Any = None
        self._att_time: float | None = None
        self._lpn: Any = None
        self._lpn_time: float | None = None
        self._origin: tuple[float, float, float] | None = None
        self._ekf_frame: LocalNedFrame | None = None
        self._texts: deque[StatusText] = deque(maxlen=max(1, status_text_history))
        self._sys_status: dict[str, Any] = {}
        self._servo: tuple[int, ...] = ()
        #: messages dropped at the boundary, by message type (gcs.telemetry_checks)
        self.rejected: dict[str, int] = {}
        self.last_rejection = ""
        # (message, ..., its conversions): each message is converted once (see snapshot)
        self._hb_memo: tuple[Any, dict[str, Any]] | None = None
        self._gpi_memo: tuple[Any, Any, Any] | None = None
        self._lpn_memo: tuple[Any, Any] | None = None
        self._local_xy_memo: tuple[Any, Any, np.ndarray] | None = None
        #: gcs.telemetry_fleet.cache_view, kept up to date by update_typed (None: read it anew)
        self._view: CachedView | None = None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    # --- writer side (the link's receive thread) --------------------------------------------
    def update(self, msg: Any, now: float) -> bool:
        """Take one message; False (and counted) if its fields are out of range."""
        return self.update_typed(msg.get_type(), msg, now)

    def update_typed(self, mtype: str, msg: Any, now: float) -> bool:
        """:meth:`update` of a message whose ``get_type()`` is ``mtype`` (the receive
        path's, which knows it already)."""
        check = CHECKS.get(mtype)  # problem_of_type, without its call
        try:
            problem = "" if check is None else check(mtype, msg)
        except Exception as exc:  # a field of the wrong type: as bad as out of range
            problem = f"{mtype}: {type(exc).__name__}"
        world = self.world_origin
        if not problem and mtype == "GLOBAL_POSITION_INT" and world is not None \
                and not (msg.lat == 0 and msg.lon == 0) \
                and not world.surely_within_m(msg.lat, msg.lon, 0.9 * MAX_LOCAL_M):
            e, n = world.enu_xy_from_geodetic(e7_to_degrees(msg.lat), e7_to_degrees(msg.lon),
                                              0.0)
            if not (math.isfinite(e) and math.isfinite(n) and math.hypot(e, n) <= MAX_LOCAL_M):
                problem = f"{mtype}: more than {MAX_LOCAL_M / 1000:g} km from the world origin"
        if problem:
            with self._lock:
                self.rejected[mtype] = self.rejected.get(mtype, 0) + 1
                self.last_rejection = problem
            return False
        with self._lock:
            self._messages += 1
            if mtype == "ATTITUDE":  # the hottest two first
                self._att, self._att_time = msg, now
            elif mtype == "GLOBAL_POSITION_INT":
                if msg.lat == 0 and msg.lon == 0:  # no fix yet
                    return True
                self._gpi, self._gpi_time = msg, now
            elif mtype == "HEARTBEAT":
                if msg.type == MAV_TYPE_GCS:
                    return True
                if (self.autopilot_compid is not None
                        and msg.get_srcComponent() != self.autopilot_compid):
                    return True
                self._hb, self._hb_time = msg, now
            elif mtype == "LOCAL_POSITION_NED":
                self._lpn, self._lpn_time = msg, now
            elif mtype == "GPS_GLOBAL_ORIGIN":
                origin = (e7_to_degrees(msg.latitude), e7_to_degrees(msg.longitude),
                          msg.altitude / 1000.0)
                if origin != self._origin:
                    self._origin = origin
                    self._ekf_frame = (LocalNedFrame(self.world_origin, *origin)
                                       if self.world_origin is not None else None)
            elif mtype == "STATUSTEXT":
                cid = int(getattr(msg, "id", 0) or 0)
                seq = int(getattr(msg, "chunk_seq", 0) or 0)
                last = self._texts[-1] if self._texts else None
                if cid and seq > 0 and last is not None and last.chunk_id == cid:
                    self._texts[-1] = StatusText(now, last.severity, last.text + str(msg.text),
                                                 cid)
                else:
                    self._texts.append(StatusText(now, int(msg.severity), str(msg.text), cid))
            elif mtype == "SYS_STATUS":
                self._sys_status = {
                    "voltage_battery_mv": msg.voltage_battery,
                    "current_battery_ca": msg.current_battery,
                    "battery_remaining_pct": msg.battery_remaining,
                    "sensors_present": msg.onboard_control_sensors_present,
                    "sensors_enabled": msg.onboard_control_sensors_enabled,
                    "sensors_health": msg.onboard_control_sensors_health,
                    "drop_rate_comm": msg.drop_rate_comm,
                }
            elif mtype == "SERVO_OUTPUT_RAW":
                self._servo = tuple(int(getattr(msg, f"servo{i}_raw", 0) or 0)
                                    for i in range(1, 17))
            # the view made now, on the receive side (the fix's conversion too): observe
            # reads it (gcs.telemetry_fleet)
            if mtype == "ATTITUDE":
                self._view = cache_view_after_attitude(self, now)
            elif mtype == "GLOBAL_POSITION_INT":
                self._view = cache_view_after_fix(self, now)
            elif mtype in _VIEW_TYPES:
                self._view = cache_view(self, now)
        return True

    def clear_servo_outputs(self) -> None:
        """Forget the servo outputs (after a reboot: the new boot's will come)."""
        with self._lock:
            self._servo = ()
            self._view = None

    def clear_origin(self) -> None:
        """Forget the EKF origin (e.g. after a reconnect: the vehicle may have rebooted)."""
        with self._lock:
            self._origin = None
            self._ekf_frame = None
            self._view = None

    # --- reader side -------------------------------------------------------------------------
    @property
    def has_origin(self) -> bool:
        with self._lock:
            return self._origin is not None

    def snapshot(self, now: float) -> TelemetrySnapshot:
        with self._lock:
            hb, hb_t = self._hb, self._hb_time
            gpi, gpi_t = self._gpi, self._gpi_time
            att, att_t = self._att, self._att_time
            lpn, lpn_t = self._lpn, self._lpn_time
            origin, frame = self._origin, self._ekf_frame
            texts = tuple(self._texts)
            sys_status = dict(self._sys_status)
            servo = self._servo
            count = self._messages

        kw: dict[str, Any] = {"time": now, "messages": count, "status_texts": texts,
                              "sys_status": sys_status, "servo_outputs_us": servo,
                              "ekf_origin": origin}
        if hb is not None:
            kw.update(heartbeat_time=hb_t, **self._heartbeat_fields(hb))
        if gpi is not None:
            lat, lon, alt, _, _ = self._global_view(gpi)
            kw.update(lat_deg=lat, lon_deg=lon, alt_m=alt, global_time=gpi_t)
        if lpn is not None:
            kw.update(local_ned_m=self._local_view(lpn)[0].copy(), local_time=lpn_t)
        xy, source, pos_t, vel = self._position(now, gpi, gpi_t, lpn, lpn_t, frame)
        if source is not None:
            kw.update(position_world_m=xy, position_source=source, position_time=pos_t)
        if vel is not None:
            kw.update(velocity_world_mps=vel)
        theta, heading_t = heading_rad(gpi, gpi_t, att, att_t)
        if theta is not None:
            kw.update(theta_rad=theta, heading_time=heading_t)
        if att is not None:
            # body yaw rate about "down" -> rate about "up" (a level hull: body z ~ down)
            kw.update(yaw_rate_enu_radps=yaw_rate_enu_from_ned(att.yawspeed))
        return TelemetrySnapshot(**kw)

    def vessel_view(self, now: float) -> VesselView:
        """What the fleet transport's ``observe`` needs of :meth:`snapshot` (the same values,
        without building the whole snapshot): :func:`gcs.telemetry_fleet.fleet_views` of
        this cache alone - ``observe`` reads the whole fleet in that one pass, so the two
        are one implementation (tests/test_telemetry_view.py holds it to the snapshot)."""
        v = fleet_views([self], now)
        return VesselView(v.poses[0], v.velocities[0], v.modes[0], v.armed[0],
                          v.servo_outputs_us[0], v.last_status_texts[0])

    # --- conversions, each done once per message (the readers share them) -------------------
    def _heartbeat_fields(self, hb: Any) -> dict[str, Any]:
        memo = self._hb_memo
        if memo is not None and memo[0] is hb:
            return memo[1]
        fields = {"mav_type": int(hb.type), "autopilot": int(hb.autopilot),
                  "custom_mode": int(hb.custom_mode), "mode": rover_mode_name(hb.custom_mode),
                  "armed": bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
                  "system_status": int(hb.system_status)}
        self._hb_memo = (hb, fields)
        return fields

    def _global_view(self, gpi: Any) -> tuple[float, float, float, tuple[float, float] | None,
                                              tuple[float, float]]:
        """GLOBAL_POSITION_INT -> (lat, lon, alt, world (x, y) or None, world velocity
        (east, north)), the floats every reader shares (converted once per message, by the
        receive side: :meth:`update_typed`)."""
        memo = self._gpi_memo
        world = self.world_origin
        if memo is not None and memo[0] is gpi and memo[1] is world:
            return memo[2]
        lat, lon, alt = _geodetic_deg(gpi)
        xy = world.enu_xy_from_geodetic(lat, lon, alt) if world is not None else None
        view = (lat, lon, alt, xy, enu_velocity_from_ned_cm_s(gpi.vx, gpi.vy))
        self._gpi_memo = (gpi, world, view)
        return view

    def _local_view(self, lpn: Any) -> tuple[np.ndarray, np.ndarray]:
        """LOCAL_POSITION_NED -> ([north, east, down], world velocity); shared arrays."""
        memo = self._lpn_memo
        if memo is not None and memo[0] is lpn:
            return memo[1]
        view = (np.array([lpn.x, lpn.y, lpn.z]), enu_from_ned(np.array([lpn.vx, lpn.vy])))
        self._lpn_memo = (lpn, view)
        return view

    def _local_xy(self, lpn: Any, frame: LocalNedFrame) -> np.ndarray:
        memo = self._local_xy_memo
        if memo is not None and memo[0] is lpn and memo[1] is frame:
            return memo[2]
        xy = frame.world_from_ned(np.array([lpn.x, lpn.y]))
        self._local_xy_memo = (lpn, frame, xy)
        return xy

    def _position(self, now: float, gpi: Any, gpi_t: float | None, lpn: Any,
                  lpn_t: float | None, frame: LocalNedFrame | None
                  ) -> tuple[np.ndarray | None, str | None, float | None, np.ndarray | None]:
        """:meth:`_position_shared` as fresh float arrays."""
        xy, source, pos_t, vel = self._position_shared(now, gpi, gpi_t, lpn, lpn_t, frame)
        return (None if xy is None else np.array(xy, dtype=float), source, pos_t,
                None if vel is None else np.array(vel, dtype=float))

    def _position_shared(self, now: float, gpi: Any, gpi_t: float | None, lpn: Any,
                         lpn_t: float | None, frame: LocalNedFrame | None
                         ) -> tuple[Any, str | None, float | None, Any]:
        """(world xy, "global" | "local" | None, its time, world velocity), the memos' own
        values (a fix's float pairs, LOCAL_POSITION_NED's arrays: copy before handing them
        out): GLOBAL_POSITION_INT, else (missing, or older than ``fallback_after_s`` while
        LOCAL_POSITION_NED keeps coming) LOCAL_POSITION_NED through the vessel's EKF
        frame."""
        view = self._global_view(gpi) if gpi is not None else None
        global_xy = view[3] if view is not None else None
        use_local = lpn is not None and frame is not None and (
            global_xy is None
            or (lpn_t is not None and gpi_t is not None
                and now - gpi_t > self.fallback_after_s and lpn_t > gpi_t)
        )
        if use_local:
            assert frame is not None
            return self._local_xy(lpn, frame), "local", lpn_t, self._local_view(lpn)[1]
        if global_xy is not None:
            assert view is not None
            return global_xy, "global", gpi_t, view[4]
        if lpn is not None:  # no frame yet: velocity is frame-origin independent
            return None, None, None, self._local_view(lpn)[1]
        return None, None, None, None


def _geodetic_deg(gpi: Any) -> tuple[float, float, float]:
    """GLOBAL_POSITION_INT's (latitude deg, longitude deg, altitude m)."""
    return e7_to_degrees(gpi.lat), e7_to_degrees(gpi.lon), gpi.alt / 1000.0


class VesselView(NamedTuple):
    """:meth:`TelemetryCache.vessel_view`: the fields of :class:`TelemetrySnapshot` of the
    same names (``last_status_text``: its property)."""

    pose_world: np.ndarray | None
    velocity_world_mps: np.ndarray | None
    mode: str
    armed: bool
    servo_outputs_us: tuple[int, ...]
    last_status_text: StatusText | None


def gripper_servo_closed(servo_outputs_us: tuple[int, ...], channel: int, grab_pwm: int,
                         release_pwm: int) -> bool | None:
    """The gripper's state as its servo output shows it (SERVO_OUTPUT_RAW, channel 1-16):
    True nearer GRIP_GRAB, False nearer GRIP_RELEASE, None if unknown (no such channel
    reported, 0, or halfway: GRIP_NEUTRAL).

    >>> gripper_servo_closed((1500, 0, 1500, 0, 0, 0, 0, 0, 1900), 9, 1900, 1100)
    True
    >>> gripper_servo_closed((1500, 0, 1500, 0, 0, 0, 0, 0, 1100), 9, 1900, 1100)
    False
    >>> gripper_servo_closed((1500, 0, 1500), 9, 1900, 1100) is None
    True
    """
    if not 1 <= channel <= len(servo_outputs_us):
        return None
    pwm = int(servo_outputs_us[channel - 1])
    if pwm <= 0 or grab_pwm == release_pwm:
        return None
    frac = (pwm - release_pwm) / (grab_pwm - release_pwm)  # 0 release .. 1 grab
    if frac >= 0.75:
        return True
    if frac <= 0.25:
        return False
    return None
